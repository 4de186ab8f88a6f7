//! Binary little-endian PLY: shared vertices, faces with a per-face `class_id`, and the class
//! table as `comment class ...` header lines (PLY's only place for metadata).

use super::{ExportError, MeshFormat, check_count, class_lines};
use crate::mesh::LabeledMesh;

const FORMAT: MeshFormat = MeshFormat::Ply;

pub(super) fn write(mesh: &LabeledMesh) -> Result<Vec<u8>, ExportError> {
    // Indices and class ids are PLY `int` (i32).
    check_count(
        FORMAT,
        "vertices",
        mesh.num_vertices() as u64,
        i32::MAX as u64 + 1,
    )?;
    check_count(
        FORMAT,
        "classes",
        mesh.classes.len() as u64,
        i32::MAX as u64 + 1,
    )?;
    let mut out = header(mesh).into_bytes();
    out.reserve(12 * mesh.num_vertices() + 17 * mesh.num_faces());
    for p in &mesh.positions {
        for v in p.to_array() {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    for (t, &class) in mesh.triangles.iter().zip(&mesh.face_class) {
        out.push(3);
        for &v in t {
            // Lossless: every index is below the vertex count checked above.
            out.extend_from_slice(&(v as i32).to_le_bytes());
        }
        out.extend_from_slice(&(class as i32).to_le_bytes());
    }
    Ok(out)
}

fn header(mesh: &LabeledMesh) -> String {
    let mut lines = vec![
        "ply".to_string(),
        "format binary_little_endian 1.0".into(),
        format!("comment printmesh {}", env!("CARGO_PKG_VERSION")),
    ];
    lines.extend(
        class_lines(&mesh.classes)
            .into_iter()
            .map(|l| format!("comment class {l}")),
    );
    lines.extend([
        format!("element vertex {}", mesh.num_vertices()),
        "property float x".into(),
        "property float y".into(),
        "property float z".into(),
        format!("element face {}", mesh.num_faces()),
        "property list uchar int vertex_indices".into(),
        "property int class_id".into(),
        "end_header".into(),
    ]);
    lines.join("\n") + "\n"
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::test_meshes::two_tets;

    #[test]
    fn header_declares_the_class_table_and_both_elements() {
        let m = two_tets();
        let bytes = write(&m).unwrap();
        let end = b"end_header\n";
        let split = bytes.windows(end.len()).position(|w| w == end).unwrap() + end.len();
        let header = std::str::from_utf8(&bytes[..split]).unwrap();
        let want = format!(
            "ply\nformat binary_little_endian 1.0\ncomment printmesh {}\n\
             comment class 0 A part\ncomment class 1 B part\ncomment class 2 A_B wall A B\n\
             element vertex 5\nproperty float x\nproperty float y\nproperty float z\n\
             element face 7\nproperty list uchar int vertex_indices\nproperty int class_id\nend_header\n",
            env!("CARGO_PKG_VERSION")
        );
        assert_eq!(header, want);
        assert_eq!(bytes.len() - split, 5 * 12 + 7 * 17);
    }

    #[test]
    fn body_holds_positions_then_faces_with_class_ids() {
        let m = two_tets();
        let bytes = write(&m).unwrap();
        let body = &bytes[bytes.len() - (5 * 12 + 7 * 17)..];
        let f32_at = |o: usize| f32::from_le_bytes(body[o..o + 4].try_into().unwrap());
        let i32_at = |o: usize| i32::from_le_bytes(body[o..o + 4].try_into().unwrap());
        assert_eq!(
            [f32_at(36), f32_at(40), f32_at(44)],
            m.positions[3].to_array()
        );
        for f in 0..7 {
            let o = 60 + 17 * f;
            assert_eq!(body[o], 3);
            let tri = [i32_at(o + 1), i32_at(o + 5), i32_at(o + 9)].map(|v| v as u32);
            assert_eq!(tri, m.triangles[f]);
            assert_eq!(i32_at(o + 13) as u32, m.face_class[f]);
        }
    }
}
