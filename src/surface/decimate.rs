//! Decimation of a labelled mesh to a target vertex count that keeps walls shared and every
//! class intact: half-edge collapses (a vertex moves onto a neighbour, so positions stay on
//! the input surface) ordered by quadric error (Garland and Heckbert 1997, "Surface
//! simplification using quadric error metrics", SIGGRAPH), each refused when it would change
//! topology, class structure or fold a face.
//!
//! The mesh is treated as a stratified complex. *Feature edges* are those without exactly two
//! faces of one class (the junction lines where walls meet outer surfaces, class borders,
//! open borders). A vertex with no feature edge may collapse onto any neighbour; one on a
//! feature line (two feature edges of the same kind) only along the line; any other vertex
//! (where lines meet) never moves. A collapse u → v is refused unless
//! - the link condition holds: the common neighbours of u and v are exactly the third
//!   vertices of the faces on edge uv (and no two of them span a face with both u and v), so
//!   the complex, hence every part's closed surface, keeps its topology;
//! - along a feature line, u and v have no common feature neighbour (a loop keeps ≥ 3 edges);
//! - no class loses its last face;
//! - no moved face turns by more than `max_normal_change_deg` or becomes a sliver.
//!
//! Walls stay shared because there is only one vertex buffer: a collapse moves every face
//! around u, whatever its class. Self-intersections between nearby sheets are not prevented;
//! check with `mesh.quality()`.

use super::SurfaceError;
use crate::mesh::{ClassKind, LabeledMesh};
use glam::{DMat4, DVec3, DVec4, Vec3};
use serde::{Deserialize, Serialize};
use std::cmp::Reverse;
use std::collections::BinaryHeap;

/// Settings of [`decimate`]; missing JSON fields take the defaults.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct DecimateOptions {
    /// Stop when this many vertices remain (or no allowed collapse is left). Default 2000.
    pub target_vertices: usize,
    /// Largest rotation of a moved face's normal, in degrees. Default 45.
    pub max_normal_change_deg: f64,
    /// Smallest shape quality 4√3·area / Σ edge² (1 for equilateral) of a moved face, unless
    /// the face was already worse. Default 0.1.
    pub min_quality: f64,
}

impl Default for DecimateOptions {
    fn default() -> Self {
        Self {
            target_vertices: 2000,
            max_normal_change_deg: 45.0,
            min_quality: 0.1,
        }
    }
}

/// What [`decimate`] did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct DecimateStats {
    /// Vertices of the input.
    pub vertices_before: usize,
    /// Vertices of the output.
    pub vertices_after: usize,
    /// Triangles of the output.
    pub faces_after: usize,
    /// Half-edge collapses made.
    pub collapses: usize,
    /// The target was not reached: every remaining collapse was refused.
    pub stopped_early: bool,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Kind {
    Free,
    Line,
    Corner,
}

struct Work {
    pos: Vec<DVec3>,
    tris: Vec<[u32; 3]>,
    class: Vec<u32>,
    alive: Vec<bool>,
    vfaces: Vec<Vec<u32>>,
    quadric: Vec<DMat4>,
    class_faces: Vec<usize>,
    cos_limit: f64,
    min_quality: f64,
    /// Length² weight of the cost, so that flat regions decimate evenly.
    length_weight: f64,
}

fn quality(a: DVec3, b: DVec3, c: DVec3) -> f64 {
    let area2 = (b - a).cross(c - a).length();
    let sum = a.distance_squared(b) + b.distance_squared(c) + c.distance_squared(a);
    if sum > 0.0 {
        2.0 * 3f64.sqrt() * area2 / sum
    } else {
        0.0
    }
}

impl Work {
    fn neighbours(&self, u: u32) -> Vec<u32> {
        let mut n: Vec<u32> = self.vfaces[u as usize]
            .iter()
            .flat_map(|&f| self.tris[f as usize])
            .filter(|&w| w != u)
            .collect();
        n.sort_unstable();
        n.dedup();
        n
    }

    fn edge_faces(&self, a: u32, b: u32) -> Vec<u32> {
        self.vfaces[a as usize]
            .iter()
            .copied()
            .filter(|&f| self.tris[f as usize].contains(&b))
            .collect()
    }

    /// Sorted classes of the faces on edge ab, if it is a feature edge.
    fn feature(&self, a: u32, b: u32) -> Option<Vec<u32>> {
        let faces = self.edge_faces(a, b);
        let mut classes: Vec<u32> = faces.iter().map(|&f| self.class[f as usize]).collect();
        classes.sort_unstable();
        (faces.len() != 2 || classes[0] != classes[1]).then_some(classes)
    }

    fn kind(&self, u: u32) -> (Kind, Vec<u32>) {
        let mut lines = Vec::new();
        let mut signature: Vec<Vec<u32>> = Vec::new();
        for w in self.neighbours(u) {
            if let Some(s) = self.feature(u, w) {
                lines.push(w);
                signature.push(s);
            }
        }
        let kind = match lines.len() {
            0 => Kind::Free,
            2 if signature[0] == signature[1] => Kind::Line,
            _ => Kind::Corner,
        };
        (kind, lines)
    }

    fn third(&self, f: u32, a: u32, b: u32) -> u32 {
        self.tris[f as usize]
            .into_iter()
            .find(|&w| w != a && w != b)
            .unwrap_or(a)
    }

    /// Whether u may collapse onto v (see the module docs).
    fn allowed(&self, u: u32, v: u32, kind: Kind, lines: &[u32]) -> bool {
        match kind {
            Kind::Corner => return false,
            Kind::Line if !lines.contains(&v) => return false,
            _ => {}
        }
        let on_edge = self.edge_faces(u, v);
        if on_edge.is_empty() {
            return false;
        }
        let mut opposite: Vec<u32> = on_edge.iter().map(|&f| self.third(f, u, v)).collect();
        opposite.sort_unstable();
        opposite.dedup();
        let (nu, nv) = (self.neighbours(u), self.neighbours(v));
        let common: Vec<u32> = nu
            .iter()
            .copied()
            .filter(|w| nv.binary_search(w).is_ok())
            .collect();
        if common != opposite {
            return false;
        }
        // No face (a, b, u) with (a, b, v) also a face: that would fold a tetrahedron flat.
        for (i, &a) in opposite.iter().enumerate() {
            for &b in &opposite[i + 1..] {
                let has = |x: u32| {
                    self.vfaces[x as usize].iter().any(|&f| {
                        let t = self.tris[f as usize];
                        t.contains(&a) && t.contains(&b)
                    })
                };
                if has(u) && has(v) {
                    return false;
                }
            }
        }
        if kind == Kind::Line {
            let (_, v_lines) = self.kind(v);
            if lines.iter().any(|w| *w != v && v_lines.contains(w)) {
                return false;
            }
        }
        // Classes keep at least one face.
        let mut removed: Vec<u32> = on_edge.iter().map(|&f| self.class[f as usize]).collect();
        removed.sort_unstable();
        for c in removed.chunk_by(|a, b| a == b) {
            if self.class_faces[c[0] as usize] <= c.len() {
                return false;
            }
        }
        // Geometry of the faces that move.
        let pv = self.pos[v as usize];
        for &f in &self.vfaces[u as usize] {
            let t = self.tris[f as usize];
            if t.contains(&v) {
                continue;
            }
            let old = t.map(|w| self.pos[w as usize]);
            let new = t.map(|w| if w == u { pv } else { self.pos[w as usize] });
            let (n0, n1) = (
                (old[1] - old[0]).cross(old[2] - old[0]),
                (new[1] - new[0]).cross(new[2] - new[0]),
            );
            let (l0, l1) = (n0.length(), n1.length());
            if l1.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater)
                || n0.dot(n1) < self.cos_limit * l0 * l1
            {
                return false;
            }
            let q = quality(new[0], new[1], new[2]);
            if q < self.min_quality && q < quality(old[0], old[1], old[2]) {
                return false;
            }
        }
        true
    }

    fn cost(&self, u: u32, v: u32) -> f64 {
        let p = self.pos[v as usize];
        let h = DVec4::new(p.x, p.y, p.z, 1.0);
        let q = self.quadric[u as usize] + self.quadric[v as usize];
        let c =
            h.dot(q * h).max(0.0) + self.length_weight * p.distance_squared(self.pos[u as usize]);
        if c.is_finite() { c } else { f64::MAX }
    }

    /// The cheapest allowed collapse of u.
    fn best(&self, u: u32) -> Option<(f64, u32)> {
        if self.vfaces[u as usize].is_empty() {
            return None;
        }
        let (kind, lines) = self.kind(u);
        if kind == Kind::Corner {
            return None;
        }
        let candidates = if kind == Kind::Line {
            lines.clone()
        } else {
            self.neighbours(u)
        };
        // Cheapest first; the (costlier) validity check stops at the first allowed one.
        let mut costed: Vec<(f64, u32)> = candidates
            .into_iter()
            .map(|v| (self.cost(u, v), v))
            .collect();
        costed.sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
        costed
            .into_iter()
            .find(|&(_, v)| self.allowed(u, v, kind, &lines))
    }

    fn collapse(&mut self, u: u32, v: u32) {
        let faces = std::mem::take(&mut self.vfaces[u as usize]);
        for f in faces {
            let t = self.tris[f as usize];
            if t.contains(&v) {
                self.alive[f as usize] = false;
                self.class_faces[self.class[f as usize] as usize] -= 1;
                for w in t {
                    if w != u {
                        self.vfaces[w as usize].retain(|&g| g != f);
                    }
                }
            } else {
                self.tris[f as usize] = t.map(|w| if w == u { v } else { w });
                self.vfaces[v as usize].push(f);
            }
        }
        let qu = self.quadric[u as usize];
        self.quadric[v as usize] += qu;
    }
}

/// Decimates `mesh` to about `options.target_vertices` vertices (see the module docs).
pub fn decimate(
    mesh: &LabeledMesh,
    options: &DecimateOptions,
) -> Result<(LabeledMesh, DecimateStats), SurfaceError> {
    mesh.validate()?;
    let n = mesh.num_vertices();
    let pos: Vec<DVec3> = mesh.positions.iter().map(|p| p.as_dvec3()).collect();
    let mut vfaces = vec![Vec::new(); n];
    let mut quadric = vec![DMat4::ZERO; n];
    let mut total_area = 0.0;
    for (f, t) in mesh.triangles.iter().enumerate() {
        let [a, b, c] = t.map(|v| pos[v as usize]);
        let cross = (b - a).cross(c - a);
        let area = 0.5 * cross.length();
        total_area += area;
        let normal = cross.normalize_or_zero();
        let plane = DVec4::new(normal.x, normal.y, normal.z, -normal.dot(a));
        let k = DMat4::from_cols(
            plane * plane.x,
            plane * plane.y,
            plane * plane.z,
            plane * plane.w,
        ) * area;
        for &v in t {
            vfaces[v as usize].push(f as u32);
            quadric[v as usize] += k;
        }
    }
    let mut class_faces = vec![0usize; mesh.classes.len()];
    for &c in &mesh.face_class {
        class_faces[c as usize] += 1;
    }
    let mean_area = total_area / mesh.num_faces().max(1) as f64;
    let cos_limit = if options.max_normal_change_deg.is_finite() {
        options
            .max_normal_change_deg
            .clamp(0.0, 180.0)
            .to_radians()
            .cos()
    } else {
        -1.0
    };
    let mut w = Work {
        pos,
        tris: mesh.triangles.clone(),
        class: mesh.face_class.clone(),
        alive: vec![true; mesh.num_faces()],
        vfaces,
        quadric,
        class_faces,
        cos_limit,
        min_quality: if options.min_quality.is_finite() {
            options.min_quality
        } else {
            0.0
        },
        length_weight: 1e-2 * mean_area,
    };
    let mut used = w.vfaces.iter().filter(|f| !f.is_empty()).count();
    let before = used;
    let mut stamp = vec![0u32; n];
    let mut heap: BinaryHeap<Reverse<(u64, u32, u32, u32)>> = BinaryHeap::new();
    let key = |c: f64| c.max(0.0).to_bits();
    for u in 0..n as u32 {
        if let Some((c, v)) = w.best(u) {
            heap.push(Reverse((key(c), u, v, 0)));
        }
    }
    let mut collapses = 0;
    while used > options.target_vertices {
        let Some(Reverse((_, u, v, s))) = heap.pop() else {
            break;
        };
        if s != stamp[u as usize]
            || w.vfaces[u as usize].is_empty()
            || w.vfaces[v as usize].is_empty()
        {
            continue;
        }
        let (kind, lines) = w.kind(u);
        if !w.allowed(u, v, kind, &lines) {
            stamp[u as usize] += 1;
            if let Some((c, v)) = w.best(u) {
                heap.push(Reverse((key(c), u, v, stamp[u as usize])));
            }
            continue;
        }
        w.collapse(u, v);
        used -= 1;
        collapses += 1;
        let mut touched = w.neighbours(v);
        touched.push(v);
        for x in touched {
            stamp[x as usize] += 1;
            if let Some((c, y)) = w.best(x) {
                heap.push(Reverse((key(c), x, y, stamp[x as usize])));
            }
        }
    }
    // Compact: alive faces, used vertices in their original order.
    let mut new_index = vec![u32::MAX; n];
    let mut positions: Vec<Vec3> = Vec::new();
    for (v, index) in new_index.iter_mut().enumerate() {
        if !w.vfaces[v].is_empty() {
            *index = positions.len() as u32;
            positions.push(mesh.positions[v]);
        }
    }
    let mut triangles = Vec::new();
    let mut face_class = Vec::new();
    for f in 0..w.tris.len() {
        if w.alive[f] {
            triangles.push(w.tris[f].map(|v| new_index[v as usize]));
            face_class.push(w.class[f]);
        }
    }
    debug_assert!(
        mesh.classes
            .classes
            .iter()
            .all(|c| matches!(c.kind, ClassKind::Part | ClassKind::Wall { .. }))
    );
    let out = LabeledMesh::new(positions, triangles, face_class, mesh.classes.clone())?;
    let stats = DecimateStats {
        vertices_before: before,
        vertices_after: out.num_vertices(),
        faces_after: out.num_faces(),
        collapses,
        stopped_early: used > options.target_vertices,
    };
    Ok((out, stats))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::test_meshes::two_tets;

    #[test]
    fn nothing_to_collapse_in_two_tetrahedra() {
        // Every vertex of two glued tetrahedra is a corner or would break the link condition.
        let m = two_tets();
        let (d, stats) = decimate(
            &m,
            &DecimateOptions {
                target_vertices: 0,
                ..Default::default()
            },
        )
        .unwrap();
        assert_eq!(d, m);
        assert!(stats.stopped_early);
        assert_eq!(stats.collapses, 0);
    }

    #[test]
    fn subdivided_tetrahedra_decimate_and_stay_valid() {
        let m = two_tets().subdivided(3);
        let (d, stats) = decimate(
            &m,
            &DecimateOptions {
                target_vertices: 40,
                ..Default::default()
            },
        )
        .unwrap();
        assert!(stats.vertices_after < m.num_vertices());
        let q = d.quality();
        assert!(q.is_valid(), "{:?}", q.problems());
        assert_eq!(d.faces_per_class().iter().filter(|&&c| c == 0).count(), 0);
    }
}
