//! Binary STL, one file per part. STL has no labels and no shared vertices, so each part is
//! written as its own closed, outward surface (own faces + every wall it touches): exactly the
//! solid a slicer or volume mesher expects. Parts with no faces at all get no file.

use super::{ExportError, ExportFile, MeshFormat, check_count};
use crate::mesh::LabeledMesh;
use crate::mesh::geometry::triangle_cross;
use crate::mesh::surfaces::Surface;

const FORMAT: MeshFormat = MeshFormat::Stl;
const HEADER_LEN: usize = 80;
/// Normal, three corners (12 f32) and the 2-byte attribute count.
const FACET_LEN: usize = 50;

pub(super) fn write(mesh: &LabeledMesh) -> Result<Vec<ExportFile>, ExportError> {
    let mut files = Vec::new();
    for part in mesh.classes.parts() {
        let surface = mesh.closed_surface(part);
        if surface.triangles.is_empty() {
            continue;
        }
        let name = mesh.classes.get(part).map_or("", |c| c.name.as_str());
        files.push(ExportFile {
            suffix: format!("_{name}"),
            bytes: encode(&surface, name)?,
        });
    }
    Ok(files)
}

fn encode(surface: &Surface, part: &str) -> Result<Vec<u8>, ExportError> {
    check_count(
        FORMAT,
        "triangles in one part",
        surface.triangles.len() as u64,
        u64::from(u32::MAX),
    )?;
    let mut out = Vec::with_capacity(HEADER_LEN + 4 + FACET_LEN * surface.triangles.len());
    // Must not start with "solid", or some readers take the file for ASCII STL.
    let title = format!(
        "printmesh {} binary STL, part {part}, outward closed surface",
        env!("CARGO_PKG_VERSION")
    );
    let mut header = [b' '; HEADER_LEN];
    let n = title.len().min(HEADER_LEN);
    header[..n].copy_from_slice(&title.as_bytes()[..n]);
    out.extend_from_slice(&header);
    out.extend_from_slice(&(surface.triangles.len() as u32).to_le_bytes());
    for t in &surface.triangles {
        let [a, b, c] = t.map(|v| surface.positions[v as usize]);
        let normal = triangle_cross(a, b, c).normalize_or_zero();
        for p in [normal, a, b, c] {
            for v in p.to_array() {
                out.extend_from_slice(&v.to_le_bytes());
            }
        }
        out.extend_from_slice(&0u16.to_le_bytes());
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::test_meshes::two_tets;
    use glam::Vec3;

    #[test]
    fn one_file_per_part_of_the_right_length() {
        let m = two_tets();
        let files = write(&m).unwrap();
        let suffixes: Vec<&str> = files.iter().map(|f| f.suffix.as_str()).collect();
        assert_eq!(suffixes, ["_A", "_B"]);
        for f in &files {
            // Each tetrahedron: 3 own faces + the wall.
            assert_eq!(f.bytes.len(), 84 + 50 * 4);
            assert_eq!(u32::from_le_bytes(f.bytes[80..84].try_into().unwrap()), 4);
            assert!(f.bytes.starts_with(b"printmesh "));
            let header = std::str::from_utf8(&f.bytes[..80]).unwrap();
            assert!(
                header.contains(&format!("part {}", &f.suffix[1..])),
                "{header}"
            );
        }
    }

    #[test]
    fn facets_carry_the_outward_unit_normal() {
        let m = two_tets();
        let files = write(&m).unwrap();
        let read = |b: &[u8], o: usize| {
            Vec3::from_array(std::array::from_fn(|k| {
                f32::from_le_bytes(b[o + 4 * k..o + 4 * k + 4].try_into().unwrap())
            }))
        };
        for (f, sign) in files.iter().zip([1.0, -1.0]) {
            // The wall is the first face of both closed surfaces; it points out of A (+z), into B.
            let normal = read(&f.bytes, 84);
            assert!((normal - sign * Vec3::Z).length() < 1e-6, "{normal}");
            let centroid: Vec3 = (0..3)
                .map(|k| read(&f.bytes, 84 + 12 + 12 * k))
                .sum::<Vec3>()
                / 3.0;
            assert!(centroid.z.abs() < 1e-6);
        }
    }

    #[test]
    fn part_without_faces_gets_no_file() {
        let mut m = two_tets();
        m.classes.classes.push(crate::mesh::ClassInfo {
            name: "C".into(),
            colour: [0.5; 3],
            kind: crate::mesh::ClassKind::Part,
            supervised: false,
        });
        assert_eq!(write(&m).unwrap().len(), 2);
    }
}
