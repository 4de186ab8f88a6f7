//! Glues labelled convex cells into ONE labelled triangle mesh: coincident vertices are
//! welded, a polygon shared by cells of two different parts becomes a wall face (stored once,
//! oriented out of the lower-id part), a polygon shared within one part disappears, and
//! every other polygon is an outer face of its part.

use super::TemplateError;
use super::cell::ConvexCell;
use crate::mesh::{ClassTable, LabeledMesh};
use glam::DVec3;
use std::collections::BTreeMap;

const WELD: f64 = 1e-7;

/// One cell and the part (class id) it belongs to.
pub struct PlacedCell {
    /// The cell, at its place.
    pub cell: ConvexCell,
    /// Its part's class id.
    pub part: u32,
}

/// The one mesh of all `cells` with `classes` as its table: fails if two parts touch without
/// a declared wall, a declared wall has no face, or three cells share a face.
pub fn assemble(cells: &[PlacedCell], classes: &ClassTable) -> Result<LabeledMesh, TemplateError> {
    let mut points: Vec<DVec3> = Vec::new();
    let mut weld = |p: DVec3| -> u32 {
        match points.iter().position(|q| q.distance(p) < WELD) {
            Some(i) => i as u32,
            None => {
                points.push(p);
                points.len() as u32 - 1
            }
        }
    };
    // (vertex loop, part) of every cell face, in global vertex ids.
    let mut polygons: Vec<(Vec<u32>, u32)> = Vec::new();
    for placed in cells {
        let ids: Vec<u32> = placed.cell.vertices.iter().map(|&p| weld(p)).collect();
        for face in &placed.cell.faces {
            polygons.push((face.iter().map(|&i| ids[i]).collect(), placed.part));
        }
    }
    for (poly, _) in &mut polygons {
        *poly = insert_t_junction_vertices(&points, poly);
    }
    let mut groups: BTreeMap<Vec<u32>, Vec<usize>> = BTreeMap::new();
    for (i, (poly, _)) in polygons.iter().enumerate() {
        let mut key = poly.clone();
        key.sort_unstable();
        groups.entry(key).or_default().push(i);
    }
    let mut faces: Vec<(Vec<u32>, u32)> = Vec::new();
    for members in groups.values() {
        match members.as_slice() {
            [only] => faces.push(polygons[*only].clone()),
            [i, j] => {
                let (i, j) = (*i, *j);
                let (pi, pj) = (polygons[i].1, polygons[j].1);
                if pi == pj {
                    continue; // interior of one part
                }
                let wall = classes.wall_between(pi, pj).ok_or_else(|| {
                    TemplateError::UndeclaredWall(
                        classes.classes[pi as usize].name.clone(),
                        classes.classes[pj as usize].name.clone(),
                    )
                })?;
                let outward_of_a = if pi < pj { i } else { j };
                faces.push((polygons[outward_of_a].0.clone(), wall));
            }
            _ => {
                return Err(TemplateError::Arrangement(
                    "more than two cells share one face".into(),
                ));
            }
        }
    }
    let mut triangles = Vec::new();
    let mut face_class = Vec::new();
    for (poly, class) in faces {
        let is_wall = classes.classes[class as usize].kind != crate::mesh::ClassKind::Part;
        for t in triangulate(&mut points, &poly, is_wall) {
            triangles.push(t);
            face_class.push(class);
        }
    }
    let positions = points.iter().map(|p| p.as_vec3()).collect();
    let mesh = LabeledMesh::new(positions, triangles, face_class, classes.clone())
        .map_err(|e| TemplateError::Arrangement(e.to_string()))?;
    for wall in classes.walls() {
        if mesh.faces_of_class(wall).is_empty() {
            let name = &classes.classes[wall as usize].name;
            return Err(TemplateError::MissingWall(name.clone()));
        }
    }
    Ok(mesh)
}

/// Adds to a polygon loop every welded vertex lying inside one of its edges (where a
/// neighbouring cell's face was split), so that no T-junction remains.
fn insert_t_junction_vertices(points: &[DVec3], poly: &[u32]) -> Vec<u32> {
    let mut out = Vec::with_capacity(poly.len());
    for k in 0..poly.len() {
        let (a, b) = (poly[k], poly[(k + 1) % poly.len()]);
        out.push(a);
        let (pa, pb) = (points[a as usize], points[b as usize]);
        let dir = pb - pa;
        let len2 = dir.length_squared();
        let mut inside: Vec<(f64, u32)> = (0..points.len() as u32)
            .filter(|&v| v != a && v != b)
            .filter_map(|v| {
                let t = (points[v as usize] - pa).dot(dir) / len2;
                let off = (pa + dir * t).distance(points[v as usize]);
                (t > 1e-9 && t < 1.0 - 1e-9 && off < WELD).then_some((t, v))
            })
            .collect();
        inside.sort_by(|x, y| x.0.total_cmp(&y.0));
        out.extend(inside.into_iter().map(|(_, v)| v));
    }
    out
}

/// Triangles of a planar convex polygon, keeping its winding: a triangle as is, a strictly
/// convex quad of an outer surface along its shorter diagonal, anything else as a fan around
/// a new centre vertex. Walls always get the fan: their boundary becomes a circle, and a
/// corner triangle with all three vertices on that circle would flatten at every level.
fn triangulate(points: &mut Vec<DVec3>, poly: &[u32], fan: bool) -> Vec<[u32; 3]> {
    let p = |i: usize| points[poly[i] as usize];
    let collinear_corner = (0..poly.len()).any(|k| {
        let (a, b, c) = (
            p((k + poly.len() - 1) % poly.len()),
            p(k),
            p((k + 1) % poly.len()),
        );
        (b - a).cross(c - b).length() < 1e-9 * (b - a).length() * (c - b).length()
    });
    match poly.len() {
        3 => vec![[poly[0], poly[1], poly[2]]],
        4 if !collinear_corner && !fan => {
            if p(0).distance(p(2)) <= p(1).distance(p(3)) {
                vec![[poly[0], poly[1], poly[2]], [poly[0], poly[2], poly[3]]]
            } else {
                vec![[poly[1], poly[2], poly[3]], [poly[1], poly[3], poly[0]]]
            }
        }
        n => {
            let centre = (0..n).map(p).sum::<DVec3>() / n as f64;
            points.push(centre);
            let c = points.len() as u32 - 1;
            (0..n).map(|k| [c, poly[k], poly[(k + 1) % n]]).collect()
        }
    }
}
