//! Wavefront OBJ: every vertex once, then one `g <class>` group per class. Groups only select
//! faces, so the faces of a wall and of both its parts keep indexing the same `v` lines.

use super::{ExportError, MeshFormat, class_lines, encode_error, triangles_by_class};
use crate::mesh::LabeledMesh;
use std::fmt::Write;

pub(super) fn write(mesh: &LabeledMesh) -> Result<Vec<u8>, ExportError> {
    let mut out = String::with_capacity(32 * (mesh.num_vertices() + mesh.num_faces()));
    write_text(mesh, &mut out).map_err(encode_error(MeshFormat::Obj))?;
    Ok(out.into_bytes())
}

fn write_text(mesh: &LabeledMesh, out: &mut String) -> std::fmt::Result {
    writeln!(out, "# printmesh {}", env!("CARGO_PKG_VERSION"))?;
    writeln!(
        out,
        "# {} vertices, {} faces, {} classes",
        mesh.num_vertices(),
        mesh.num_faces(),
        mesh.classes.len()
    )?;
    for line in class_lines(&mesh.classes) {
        writeln!(out, "# class {line}")?;
    }
    // f32 Display prints the shortest decimal that reads back to the same f32.
    for p in &mesh.positions {
        writeln!(out, "v {} {} {}", p.x, p.y, p.z)?;
    }
    for (class, tris) in mesh.classes.classes.iter().zip(triangles_by_class(mesh)) {
        // Empty groups would only make some readers create empty objects.
        if tris.is_empty() {
            continue;
        }
        writeln!(out, "g {}", class.name)?;
        for t in tris {
            // OBJ indices are 1-based; widen so index u32::MAX + 1 cannot wrap.
            let [a, b, c] = t.map(|v| u64::from(v) + 1);
            writeln!(out, "f {a} {b} {c}")?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::test_meshes::two_tets;

    #[test]
    fn vertices_once_then_faces_grouped_by_class() {
        let m = two_tets();
        let text = String::from_utf8(write(&m).unwrap()).unwrap();
        assert!(text.starts_with("# printmesh"));
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.iter().filter(|l| l.starts_with("v ")).count(), 5);
        assert_eq!(lines.iter().filter(|l| l.starts_with("f ")).count(), 7);
        let groups: Vec<&str> = lines.iter().filter_map(|l| l.strip_prefix("g ")).collect();
        assert_eq!(groups, ["A", "B", "A_B"]);
        // The wall group holds the wall's face with 1-based indices of the shared vertices.
        let wall = lines.iter().position(|l| *l == "g A_B").unwrap();
        assert_eq!(lines[wall + 1], "f 1 2 3");
        assert_eq!(lines.len(), wall + 2);
        assert!(lines.contains(&"v 0.2 0.2 -1"));
        assert!(lines.contains(&"# class 2 A_B wall A B"));
    }

    #[test]
    fn coordinates_round_trip_through_the_text() {
        let mut m = two_tets();
        m.positions[3] = glam::Vec3::new(0.1, 1.0e-7, -123_456.79);
        let text = String::from_utf8(write(&m).unwrap()).unwrap();
        let v: Vec<Vec<f32>> = text
            .lines()
            .filter_map(|l| l.strip_prefix("v "))
            .map(|l| l.split(' ').map(|x| x.parse().unwrap()).collect())
            .collect();
        assert_eq!(v[3], m.positions[3].to_array());
    }
}
