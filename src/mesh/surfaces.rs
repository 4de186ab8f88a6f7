//! Surfaces carved out of a labelled mesh: a part's closed surface (its own faces plus every
//! wall that touches it, all oriented outward) and the submesh of any class.

use super::{ClassKind, LabeledMesh};
use glam::Vec3;

/// A plain triangle surface with its own compact vertex buffer.
#[derive(Clone, Debug, PartialEq)]
pub struct Surface {
    /// The vertices the triangles use, in order of first use.
    pub positions: Vec<Vec3>,
    /// Triangles, indexing `positions`.
    pub triangles: Vec<[u32; 3]>,
    /// For each vertex, its index in the mesh it was cut from.
    pub source_vertex: Vec<u32>,
}

impl LabeledMesh {
    /// Triangles of part `part`'s closed surface, indexing this mesh's vertex buffer, every
    /// one oriented outward of the part. Walls are stored oriented out of their part `a`, so
    /// they are flipped for part `b`.
    pub fn closed_surface_triangles(&self, part: u32) -> Vec<[u32; 3]> {
        self.triangles
            .iter()
            .zip(&self.face_class)
            .filter_map(|(&t, &c)| match self.classes.get(c)?.kind {
                ClassKind::Part if c == part => Some(t),
                ClassKind::Wall { a, .. } if a == part => Some(t),
                ClassKind::Wall { b, .. } if b == part => Some([t[0], t[2], t[1]]),
                _ => None,
            })
            .collect()
    }

    /// The closed surface of `part` as a standalone surface.
    pub fn closed_surface(&self, part: u32) -> Surface {
        compact(&self.positions, self.closed_surface_triangles(part))
    }

    /// The faces of class `class` (part or wall) as a standalone surface.
    pub fn class_surface(&self, class: u32) -> Surface {
        let tris = self
            .faces_of_class(class)
            .iter()
            .map(|&f| self.triangles[f as usize])
            .collect();
        compact(&self.positions, tris)
    }
}

/// Keeps only the vertices the triangles use, renumbered in order of first use.
pub fn compact(positions: &[Vec3], triangles: Vec<[u32; 3]>) -> Surface {
    let mut new_index = vec![u32::MAX; positions.len()];
    let mut source_vertex = Vec::new();
    let triangles = triangles
        .into_iter()
        .map(|t| {
            t.map(|v| {
                if new_index[v as usize] == u32::MAX {
                    new_index[v as usize] = source_vertex.len() as u32;
                    source_vertex.push(v);
                }
                new_index[v as usize]
            })
        })
        .collect();
    let positions = source_vertex
        .iter()
        .map(|&v| positions[v as usize])
        .collect();
    Surface {
        positions,
        triangles,
        source_vertex,
    }
}

#[cfg(test)]
mod tests {
    use crate::mesh::geometry::enclosed_volume;
    use crate::mesh::test_meshes::two_tets;

    #[test]
    fn both_parts_of_two_tets_are_closed_outward_tetrahedra() {
        let m = two_tets();
        for (part, apex_height) in [(0, 1.0), (1, 1.0)] {
            let s = m.closed_surface(part);
            assert_eq!(s.triangles.len(), 4);
            assert_eq!(s.positions.len(), 4);
            let v = enclosed_volume(&s.positions, &s.triangles);
            assert!(
                (v - 0.5 * apex_height / 3.0).abs() < 1e-7,
                "part {part}: volume {v}"
            );
        }
        // The wall is shared: the same three vertex indices appear in both closed surfaces.
        let wall = m.triangles[0];
        let t0 = m.closed_surface_triangles(0);
        let t1 = m.closed_surface_triangles(1);
        assert!(t0.contains(&wall));
        assert!(t1.contains(&[wall[0], wall[2], wall[1]]));
    }

    #[test]
    fn class_surface_of_the_wall_is_one_triangle() {
        let s = two_tets().class_surface(2);
        assert_eq!(s.triangles, vec![[0, 1, 2]]);
        assert_eq!(s.source_vertex, vec![0, 1, 2]);
    }
}
