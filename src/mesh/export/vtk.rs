//! Legacy ASCII VTK polydata (ParaView, 3D Slicer, meshio): shared points, triangles as
//! POLYGONS, and `class_id` as integer cell data. ASCII because the legacy binary variant is
//! big-endian and readers disagree on it; the text is still exact (f32 Display round-trips).

use super::{ExportError, MeshFormat, check_count, encode_error};
use crate::mesh::LabeledMesh;
use std::fmt::Write;

const FORMAT: MeshFormat = MeshFormat::Vtk;

pub(super) fn write(mesh: &LabeledMesh) -> Result<Vec<u8>, ExportError> {
    // Older VTK readers hold point ids and the POLYGONS size (4 per triangle) in a C `int`.
    check_count(
        FORMAT,
        "vertices",
        mesh.num_vertices() as u64,
        i32::MAX as u64 + 1,
    )?;
    check_count(
        FORMAT,
        "faces",
        mesh.num_faces() as u64,
        i32::MAX as u64 / 4,
    )?;
    let mut out = String::with_capacity(32 * mesh.num_vertices() + 24 * mesh.num_faces() + 256);
    write_text(mesh, &mut out).map_err(encode_error(FORMAT))?;
    Ok(out.into_bytes())
}

fn write_text(mesh: &LabeledMesh, out: &mut String) -> std::fmt::Result {
    writeln!(out, "# vtk DataFile Version 3.0")?;
    // The title line is limited to 256 characters: keep it to the producer.
    writeln!(
        out,
        "printmesh {} labelled surface mesh",
        env!("CARGO_PKG_VERSION")
    )?;
    writeln!(out, "ASCII")?;
    writeln!(out, "DATASET POLYDATA")?;
    writeln!(out, "POINTS {} float", mesh.num_vertices())?;
    for p in &mesh.positions {
        writeln!(out, "{} {} {}", p.x, p.y, p.z)?;
    }
    let n = mesh.num_faces();
    writeln!(out, "POLYGONS {n} {}", 4 * n)?;
    for [a, b, c] in &mesh.triangles {
        writeln!(out, "3 {a} {b} {c}")?;
    }
    writeln!(out, "CELL_DATA {n}")?;
    writeln!(out, "SCALARS class_id int 1")?;
    writeln!(out, "LOOKUP_TABLE default")?;
    for c in &mesh.face_class {
        writeln!(out, "{c}")?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::test_meshes::two_tets;

    #[test]
    fn sections_and_counts() {
        let m = two_tets();
        let text = String::from_utf8(write(&m).unwrap()).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines[0], "# vtk DataFile Version 3.0");
        assert_eq!(lines[2..5], ["ASCII", "DATASET POLYDATA", "POINTS 5 float"]);
        assert_eq!(lines[5], "0 0 0");
        assert_eq!(lines[8], "0.2 0.2 -1");
        assert_eq!(lines[10], "POLYGONS 7 28");
        assert_eq!(lines[11], "3 0 1 2");
        assert_eq!(
            lines[18..21],
            [
                "CELL_DATA 7",
                "SCALARS class_id int 1",
                "LOOKUP_TABLE default"
            ]
        );
        let labels: Vec<u32> = lines[21..].iter().map(|l| l.parse().unwrap()).collect();
        assert_eq!(labels, m.face_class);
    }
}
