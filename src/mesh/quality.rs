//! Validity checks and quality figures of a labelled mesh: what a template must satisfy and
//! what a simulation user needs to know (closed parts, shared walls, self-intersections,
//! edge-length uniformity, triangle angles).

use super::LabeledMesh;
use super::geometry::{enclosed_volume, min_angle_deg};
use super::intersect::self_intersections;
use super::topology::{DisjointSets, edge_key};
use glam::Vec3;
use serde::Serialize;
use std::collections::HashMap;

/// A part's closed surface (own faces + its walls).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PartCheck {
    /// The part's class id.
    pub class: u32,
    /// The part's class name.
    pub name: String,
    /// Triangles of its closed surface (own faces and walls).
    pub faces: usize,
    /// Every edge has exactly two faces, traversed in opposite directions.
    pub closed_and_oriented: bool,
    /// The faces around every vertex form one disk.
    pub vertex_manifold: bool,
    /// V − E + F of the closed surface: 2 for a sphere, 0 for a torus, 4 for two spheres.
    pub euler_characteristic: i64,
    /// Enclosed volume in the mesh's units cubed (mm³ for a scan-world mesh).
    pub volume: f64,
}

impl PartCheck {
    /// A closed, consistently oriented 2-manifold sphere with positive volume.
    pub fn is_valid_sphere(&self) -> bool {
        self.closed_and_oriented
            && self.vertex_manifold
            && self.euler_characteristic == 2
            && self.volume > 0.0
    }
}

/// A wall, checked through the parts it separates.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct WallCheck {
    /// The wall's class id.
    pub class: u32,
    /// The wall's class name.
    pub name: String,
    /// Its triangles.
    pub faces: usize,
    /// Names of its parts `a` and `b`.
    pub parts: [String; 2],
    /// Non-empty, and both its parts' closed surfaces are valid spheres, which they can only
    /// be if the wall's triangles use the same vertex indices as both parts' outer faces.
    pub shared: bool,
}

/// Everything [`LabeledMesh::quality`] measures: validity (closed parts, shared walls, no
/// duplicate vertices, no self-intersections) and the figures a simulation user asks for.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct QualityReport {
    /// Number of vertices.
    pub vertices: usize,
    /// Number of triangles.
    pub faces: usize,
    /// Triangles of each class, indexed by class id.
    pub faces_per_class: Vec<usize>,
    /// Edge-connected pieces of the whole mesh (1 for a template of touching parts; the
    /// lungs' two separate lungs give 2).
    pub components: usize,
    /// Mean length of the unique edges, in the mesh's units.
    pub edge_length_mean: f64,
    /// Coefficient of variation (std / mean) of the unique edges' lengths.
    pub edge_length_cv: f64,
    /// Smallest interior angle of any triangle, degrees (60 is the equilateral best).
    pub min_angle_deg: f64,
    /// Mean over triangles of each one's smallest angle, degrees.
    pub mean_min_angle_deg: f64,
    /// Vertices that coincide with another vertex (within 1e-6 of the bounding-box diagonal).
    pub duplicate_vertices: usize,
    /// Face pairs that intersect beyond what they share by index ([`super::intersect`]).
    pub self_intersecting_pairs: usize,
    /// One check per part class, in id order.
    pub parts: Vec<PartCheck>,
    /// One check per wall class, in id order.
    pub walls: Vec<WallCheck>,
}

impl QualityReport {
    /// Human-readable list of every failed property; empty when the mesh is valid.
    pub fn problems(&self) -> Vec<String> {
        let mut out = Vec::new();
        for p in &self.parts {
            if !p.closed_and_oriented {
                out.push(format!(
                    "part {}: closed surface is not closed and consistently oriented",
                    p.name
                ));
            }
            if !p.vertex_manifold {
                out.push(format!(
                    "part {}: closed surface is not vertex-manifold",
                    p.name
                ));
            }
            if p.euler_characteristic != 2 {
                out.push(format!(
                    "part {}: Euler characteristic {} (a sphere has 2)",
                    p.name, p.euler_characteristic
                ));
            }
            if p.volume <= 0.0 {
                out.push(format!(
                    "part {}: volume {} is not positive",
                    p.name, p.volume
                ));
            }
        }
        for w in &self.walls {
            if !w.shared {
                out.push(format!(
                    "wall {}: not shared exactly by {} and {}",
                    w.name, w.parts[0], w.parts[1]
                ));
            }
        }
        if self.duplicate_vertices > 0 {
            out.push(format!("{} duplicated vertices", self.duplicate_vertices));
        }
        if self.self_intersecting_pairs > 0 {
            out.push(format!(
                "{} self-intersecting face pairs",
                self.self_intersecting_pairs
            ));
        }
        out
    }

    /// Whether [`QualityReport::problems`] is empty.
    pub fn is_valid(&self) -> bool {
        self.problems().is_empty()
    }
}

impl LabeledMesh {
    /// Runs every check. Cost: one BVH self-intersection pass plus linear work. The
    /// topology and the per-edge and per-face figures are freed before the intersection
    /// pass, whose BVH is the largest thing built here.
    pub fn quality(&self) -> QualityReport {
        // What `Topology` would give (its sorted unique edges, its components of faces
        // sharing an edge) from one sorted list of (edge, face), 12 bytes a corner, instead
        // of the whole topology with its per-edge and per-vertex lists.
        let mut corners: Vec<([u32; 2], u32)> = Vec::with_capacity(3 * self.num_faces());
        for (f, t) in self.triangles.iter().enumerate() {
            corners.extend((0..3).map(|k| (edge_key(t[k], t[(k + 1) % 3]), f as u32)));
        }
        corners.sort_unstable();
        let mut lengths = Vec::new();
        let mut sets = DisjointSets::new(self.num_faces());
        for group in corners.chunk_by(|x, y| x.0 == y.0) {
            let [a, b] = group[0].0;
            lengths.push(self.positions[a as usize].distance(self.positions[b as usize]) as f64);
            for w in group.windows(2) {
                sets.union(w[0].1, w[1].1);
            }
        }
        drop(corners);
        let (mean, cv) = mean_and_cv(&lengths);
        drop(lengths);
        let components = sets.labels().1;
        drop(sets);
        let angles: Vec<f64> = (0..self.num_faces())
            .map(|f| {
                let [a, b, c] = self.corners(f);
                min_angle_deg(a, b, c)
            })
            .collect();
        let min_angle = angles.iter().copied().fold(f64::INFINITY, f64::min);
        let mean_min_angle = angles.iter().sum::<f64>() / angles.len().max(1) as f64;
        drop(angles);
        let parts: Vec<PartCheck> = self
            .classes
            .parts()
            .map(|p| {
                let tris = self.closed_surface_triangles(p);
                let (closed_and_oriented, vertex_manifold, euler) = surface_topology(&tris);
                PartCheck {
                    class: p,
                    name: self.classes.classes[p as usize].name.clone(),
                    faces: tris.len(),
                    closed_and_oriented,
                    vertex_manifold,
                    euler_characteristic: euler,
                    volume: enclosed_volume(&self.positions, &tris),
                }
            })
            .collect();
        let faces_per_class = self.faces_per_class();
        let walls = self
            .classes
            .walls()
            .map(|w| {
                let [a, b] = self.classes.wall_parts(w).unwrap_or(["?", "?"]);
                let valid =
                    |name: &str| parts.iter().any(|p| p.name == name && p.is_valid_sphere());
                WallCheck {
                    class: w,
                    name: self.classes.classes[w as usize].name.clone(),
                    faces: faces_per_class[w as usize],
                    parts: [a.to_string(), b.to_string()],
                    shared: faces_per_class[w as usize] > 0 && valid(a) && valid(b),
                }
            })
            .collect();
        QualityReport {
            vertices: self.num_vertices(),
            faces: self.num_faces(),
            faces_per_class,
            components,
            edge_length_mean: mean,
            edge_length_cv: cv,
            min_angle_deg: min_angle,
            mean_min_angle_deg: mean_min_angle,
            duplicate_vertices: count_duplicate_vertices(&self.positions),
            self_intersecting_pairs: self_intersections(&self.positions, &self.triangles).len(),
            parts,
            walls,
        }
    }
}

fn mean_and_cv(values: &[f64]) -> (f64, f64) {
    let n = values.len().max(1) as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
    (mean, if mean > 0.0 { var.sqrt() / mean } else { 0.0 })
}

/// (closed and consistently oriented, vertex-manifold, Euler characteristic V − E + F) of a
/// triangle set, counting only the vertices it uses.
///
/// Sorted lists rather than hash maps (12 bytes a corner at the most, one list at a time): a
/// part of a large surface has millions of triangles, and this runs on every part.
pub fn surface_topology(triangles: &[[u32; 3]]) -> (bool, bool, i64) {
    let corners = |t: &[u32; 3]| {
        let [a, b, c] = *t;
        [(a, b, c), (b, c, a), (c, a, b)]
    };
    // Directed edges, with repeats: closed and oriented when each occurs once and so does its
    // reverse.
    let mut edges: Vec<(u32, u32)> = Vec::with_capacity(3 * triangles.len());
    edges.extend(triangles.iter().flat_map(corners).map(|(u, v, _)| (u, v)));
    edges.sort_unstable();
    let once = edges.windows(2).all(|w| w[0] != w[1]);
    let closed = once
        && edges
            .iter()
            .all(|&(u, v)| edges.binary_search(&(v, u)).is_ok());
    for e in &mut edges {
        *e = (e.0.min(e.1), e.0.max(e.1));
    }
    edges.sort_unstable();
    edges.dedup();
    let undirected = edges.len();
    drop(edges);
    // Link of each vertex: the edges opposite to it in its faces, grouped by vertex.
    let mut links: Vec<(u32, (u32, u32))> = Vec::with_capacity(3 * triangles.len());
    links.extend(
        triangles
            .iter()
            .flat_map(corners)
            .map(|(u, v, w)| (w, (u, v))),
    );
    links.sort_unstable();
    let mut vertices = 0i64;
    let mut manifold = true;
    let mut link = Vec::new();
    for group in links.chunk_by(|a, b| a.0 == b.0) {
        vertices += 1;
        if manifold {
            link.clear();
            link.extend(group.iter().map(|&(_, e)| e));
            manifold = is_single_cycle(&link);
        }
    }
    let euler = vertices - undirected as i64 + triangles.len() as i64;
    (closed, manifold, euler)
}

/// Whether directed link edges u→v chain into exactly one cycle through all of them.
fn is_single_cycle(link: &[(u32, u32)]) -> bool {
    let mut next: HashMap<u32, u32> = HashMap::new();
    for &(u, v) in link {
        if next.insert(u, v).is_some() {
            return false;
        }
    }
    let Some(&(start, _)) = link.first() else {
        return false;
    };
    let mut at = start;
    for _ in 0..link.len() {
        match next.get(&at) {
            Some(&n) => at = n,
            None => return false,
        }
    }
    at == start && {
        // Walk once more to count the cycle's length.
        let mut len = 1;
        let mut v = next[&start];
        while v != start && len <= link.len() {
            v = next[&v];
            len += 1;
        }
        len == link.len()
    }
}

/// Number of vertices lying within 1e-6 × bounding-box diagonal of an earlier vertex.
pub fn count_duplicate_vertices(positions: &[Vec3]) -> usize {
    if positions.is_empty() {
        return 0;
    }
    let (lo, hi) = positions
        .iter()
        .fold((Vec3::INFINITY, Vec3::NEG_INFINITY), |(lo, hi), &p| {
            (lo.min(p), hi.max(p))
        });
    let eps = (1e-6 * lo.distance(hi)).max(f32::MIN_POSITIVE);
    let cell = |p: Vec3| ((p - lo) / eps).floor().as_ivec3();
    let mut grid: HashMap<glam::IVec3, Vec<u32>> = HashMap::new();
    let mut duplicates = 0;
    for (i, &p) in positions.iter().enumerate() {
        let c = cell(p);
        let mut found = false;
        'search: for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    let key = c + glam::IVec3::new(dx, dy, dz);
                    if let Some(list) = grid.get(&key)
                        && list
                            .iter()
                            .any(|&j| positions[j as usize].distance(p) <= eps)
                    {
                        found = true;
                        break 'search;
                    }
                }
            }
        }
        duplicates += found as usize;
        grid.entry(c).or_default().push(i as u32);
    }
    duplicates
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::test_meshes::two_tets;

    #[test]
    fn two_tets_are_valid_and_report_expected_figures() {
        let r = two_tets().quality();
        assert!(r.is_valid(), "{:?}", r.problems());
        assert_eq!(r.parts.len(), 2);
        assert!(
            r.parts
                .iter()
                .all(|p| p.euler_characteristic == 2 && p.faces == 4)
        );
        assert_eq!(r.walls.len(), 1);
        assert!(r.walls[0].shared);
        assert_eq!(r.components, 1);
    }

    #[test]
    fn a_duplicated_wall_vertex_breaks_sharing() {
        let mut m = two_tets();
        // Give part B's faces their own copy of vertex 0: the wall is no longer shared.
        m.positions.push(m.positions[0]);
        for f in 4..7 {
            for v in &mut m.triangles[f] {
                if *v == 0 {
                    *v = 5;
                }
            }
        }
        let r = m.quality();
        assert_eq!(r.duplicate_vertices, 1);
        assert!(!r.walls[0].shared);
        assert!(r.problems().iter().any(|p| p.contains("part B")));
    }

    #[test]
    fn flipped_face_is_not_consistently_oriented() {
        let mut m = two_tets();
        m.triangles[1].swap(1, 2);
        let r = m.quality();
        assert!(!r.parts[0].closed_and_oriented);
        assert!(r.parts[1].is_valid_sphere());
    }

    #[test]
    fn two_cones_touching_at_a_vertex_are_not_vertex_manifold() {
        // Two tetrahedra sharing only vertex 0: closed and oriented, but 0's link is two cycles.
        let tets = [
            [0, 1, 2],
            [0, 3, 1],
            [1, 3, 2],
            [2, 3, 0],
            [0, 4, 5],
            [0, 6, 4],
            [4, 6, 5],
            [5, 6, 0],
        ];
        let (closed, manifold, euler) = surface_topology(&tets);
        assert!(closed);
        assert!(!manifold);
        assert_eq!(euler, 7 - 12 + 8);
    }
}
