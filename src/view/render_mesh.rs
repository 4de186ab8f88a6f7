//! A labelled mesh as the viewer's GPU vertex buffer: flat-shaded triangles (each face's three
//! corners with the face normal and class id), wall faces first so that one draw call can show
//! the walls opaque and a second the parts see-through.

use crate::mesh::{ClassKind, LabeledMesh};
use glam::Vec3;

/// Bytes per vertex: position (3 × f32), normal (3 × f32), class id (u32).
pub const VERTEX_BYTES: usize = 28;

/// The vertex buffer of one mesh, ready to upload.
#[derive(Clone, Debug, PartialEq)]
pub struct RenderMesh {
    /// `VERTEX_BYTES` per vertex, little endian, three vertices per triangle.
    pub bytes: Vec<u8>,
    /// Vertices in `bytes` (three per face).
    pub vertex_count: u32,
    /// The first `wall_vertex_count` vertices belong to wall faces.
    pub wall_vertex_count: u32,
    /// Per-axis min and max of the mesh's positions, to frame the camera.
    pub bounds: (Vec3, Vec3),
}

impl RenderMesh {
    /// The buffer of `mesh`: walls first, then parts, each in face order.
    pub fn new(mesh: &LabeledMesh) -> Self {
        let normals = mesh.face_normals();
        let is_wall = |f: usize| {
            matches!(
                mesh.classes.classes[mesh.face_class[f] as usize].kind,
                ClassKind::Wall { .. }
            )
        };
        let (walls, parts): (Vec<usize>, Vec<usize>) =
            (0..mesh.num_faces()).partition(|&f| is_wall(f));
        let mut bytes = Vec::with_capacity(mesh.num_faces() * 3 * VERTEX_BYTES);
        for &f in walls.iter().chain(&parts) {
            let n = normals[f];
            for &v in &mesh.triangles[f] {
                let p = mesh.positions[v as usize];
                for x in p.to_array().into_iter().chain(n.to_array()) {
                    bytes.extend_from_slice(&x.to_le_bytes());
                }
                bytes.extend_from_slice(&mesh.face_class[f].to_le_bytes());
            }
        }
        Self {
            vertex_count: (mesh.num_faces() * 3) as u32,
            wall_vertex_count: (walls.len() * 3) as u32,
            bytes,
            bounds: mesh.bounds(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::template::{Organ, Template};

    fn read_f32(b: &[u8], at: usize) -> f32 {
        f32::from_le_bytes(b[at..at + 4].try_into().unwrap())
    }

    #[test]
    fn every_face_is_three_vertices_walls_first_with_unit_normals() {
        let t = Template::preset(Organ::Heart, 1).unwrap();
        let mesh = &t.mesh;
        let r = RenderMesh::new(mesh);
        assert_eq!(r.vertex_count as usize, mesh.num_faces() * 3);
        assert_eq!(r.bytes.len(), r.vertex_count as usize * VERTEX_BYTES);
        let walls: usize = mesh
            .classes
            .walls()
            .map(|w| mesh.faces_of_class(w).len())
            .sum();
        assert!(walls > 0);
        assert_eq!(r.wall_vertex_count as usize, walls * 3);
        for v in 0..r.vertex_count as usize {
            let at = v * VERTEX_BYTES;
            let class = u32::from_le_bytes(r.bytes[at + 24..at + 28].try_into().unwrap());
            let wall = matches!(
                mesh.classes.classes[class as usize].kind,
                ClassKind::Wall { .. }
            );
            assert_eq!(wall, v < r.wall_vertex_count as usize, "vertex {v}");
            let n = Vec3::new(
                read_f32(&r.bytes, at + 12),
                read_f32(&r.bytes, at + 16),
                read_f32(&r.bytes, at + 20),
            );
            assert!((n.length() - 1.0).abs() < 1e-4);
        }
        // The bounds hold every position and are reached by some.
        let (lo, hi) = r.bounds;
        assert!(
            mesh.positions
                .iter()
                .all(|p| p.cmpge(lo).all() && p.cmple(hi).all())
        );
        assert!(mesh.positions.iter().any(|p| p.x == lo.x));
    }
}
