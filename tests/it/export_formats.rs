//! Every export format, read back by independent tools: the Khronos glTF-Validator for GLB
//! (tests/tools/validate_gltf.mjs); meshio, trimesh and VTK's own legacy reader for OBJ, PLY,
//! VTK and STL (tests/tools/read_meshes.py). Needs `npm ci` at the repository root and
//! `pip install meshio trimesh vtk`; without them the test fails and says so.

use crate::common::{NPM_HINT, check_gltf, path_str, run_json};
use printmesh::mesh::export::{MeshFormat, export, write_export};
use printmesh::mesh::geometry::enclosed_volume;
use printmesh::mesh::{ClassInfo, ClassKind, ClassTable, LabeledMesh};
use printmesh::template::{Organ, Template};
use serde_json::Value;
use std::collections::{BTreeMap, HashMap};
use std::path::PathBuf;

const PIP_HINT: &str = "install Python 3 and run `pip install meshio trimesh vtk`";

/// The meshes every format is checked on: hand-built glued cubes and every organ template.
fn meshes_under_test() -> Vec<(String, LabeledMesh)> {
    let templates = Organ::ALL.map(|organ| {
        let t = Template::preset(organ, 2).expect("preset template builds");
        (format!("template_{}", organ.name()), t.mesh)
    });
    let mut meshes = vec![
        // Two cubes glued along one face: the smallest mesh with a wall, subdivided twice so the
        // wall has interior vertices shared by both parts.
        (
            "two_cubes".into(),
            glued_cubes(&[([0, 0, 0], 0), ([1, 0, 0], 1)], &["A", "B"]).subdivided(2),
        ),
        // An L of three cubes (RV beside LV, LA on top of LV): walls LV_RV and LV_LA meet along
        // an edge that RV's top and LA's side also touch, so one edge carries four classes.
        (
            "three_cubes".into(),
            glued_cubes(
                &[([0, 0, 0], 0), ([1, 0, 0], 1), ([0, 0, 1], 2)],
                &["LV", "RV", "LA"],
            )
            .subdivided(1),
        ),
    ];
    meshes.extend(templates);
    meshes
}

/// Unit cubes on an integer grid, each labelled with a part. Every cube face next to empty
/// space becomes a face of its part (outward); every face between two parts becomes a face of
/// their wall class (oriented out of the lower part id, as `ClassKind::Wall` requires). The
/// result is scaled and shifted off the integers so coordinates are not exactly representable
/// decimals, which exercises the text formats' round trip and the glTF min/max check.
fn glued_cubes(cells: &[([i32; 3], u32)], part_names: &[&str]) -> LabeledMesh {
    let label: HashMap<[i32; 3], u32> = cells.iter().copied().collect();
    let mut classes: Vec<ClassInfo> = part_names
        .iter()
        .enumerate()
        .map(|(i, name)| ClassInfo {
            name: (*name).into(),
            colour: [0.2 + 0.3 * i as f32, 0.5, 0.8 - 0.25 * i as f32],
            kind: ClassKind::Part,
            supervised: true,
        })
        .collect();
    let mut wall_class: BTreeMap<(u32, u32), u32> = BTreeMap::new();
    let mut vertex: HashMap<[i32; 3], u32> = HashMap::new();
    let mut positions = Vec::new();
    let (mut triangles, mut face_class) = (Vec::new(), Vec::new());
    for &(cell, part) in cells {
        for axis in 0..3 {
            for side in [0, 1] {
                let mut next = cell;
                next[axis] += 2 * side - 1;
                let class = match label.get(&next) {
                    None => part,
                    Some(&other) if other == part => continue,
                    Some(&other) if other < part => continue, // written by the lower part
                    Some(&other) => *wall_class.entry((part, other)).or_insert_with(|| {
                        classes.push(ClassInfo {
                            name: format!(
                                "{}_{}",
                                part_names[part as usize], part_names[other as usize]
                            ),
                            colour: [0.9, 0.9, 0.1],
                            kind: ClassKind::Wall { a: part, b: other },
                            supervised: true,
                        });
                        classes.len() as u32 - 1
                    }),
                };
                // Corners (0,0),(1,0),(1,1),(0,1) in the two following axes wind around +axis.
                let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
                let mut quad = [[0, 0], [1, 0], [1, 1], [0, 1]].map(|[du, dv]| {
                    let mut p = cell;
                    p[axis] += side;
                    p[u] += du;
                    p[v] += dv;
                    *vertex.entry(p).or_insert_with(|| {
                        positions.push(
                            glam::Vec3::new(p[0] as f32, p[1] as f32, p[2] as f32) * 0.37
                                + glam::Vec3::new(10.1, -3.3, 5.7),
                        );
                        positions.len() as u32 - 1
                    })
                });
                if side == 0 {
                    quad.reverse();
                }
                triangles.extend([[quad[0], quad[1], quad[2]], [quad[0], quad[2], quad[3]]]);
                face_class.extend([class; 2]);
            }
        }
    }
    LabeledMesh::new(positions, triangles, face_class, ClassTable { classes })
        .expect("a valid test mesh")
}

struct Exported {
    _dir: tempfile::TempDir,
    /// Written paths per format; STL has one per part, keyed by part name.
    paths: HashMap<MeshFormat, Vec<(String, PathBuf)>>,
}

fn export_all(name: &str, mesh: &LabeledMesh) -> Exported {
    let dir = tempfile::tempdir().expect("a temporary directory");
    let mut paths = HashMap::new();
    for format in MeshFormat::ALL {
        let path = dir.path().join(format!("{name}.{}", format.extension()));
        assert_eq!(MeshFormat::from_path(&path).unwrap(), format);
        let files = export(mesh, format).unwrap_or_else(|e| panic!("{name}: {format}: {e}"));
        let written =
            write_export(&path, &files, false).unwrap_or_else(|e| panic!("{name}: {format}: {e}"));
        let named = files
            .iter()
            .zip(written)
            .map(|(f, p)| (f.suffix.trim_start_matches('_').to_string(), p))
            .collect();
        paths.insert(format, named);
    }
    Exported { _dir: dir, paths }
}

fn assert_points(name: &str, format: &str, got: &Value, mesh: &LabeledMesh) {
    let got: Vec<[f64; 3]> = serde_json::from_value(got.clone()).unwrap();
    assert_eq!(
        got.len(),
        mesh.num_vertices(),
        "{name} {format}: vertex count"
    );
    for (i, (g, p)) in got.iter().zip(&mesh.positions).enumerate() {
        // Bit-exact: binary f32, or text written with round-trip precision.
        assert_eq!(
            g.map(|v| v as f32),
            p.to_array(),
            "{name} {format}: vertex {i}"
        );
    }
}

fn assert_faces(name: &str, format: &str, got: &Value, want: &[[u32; 3]]) {
    let got: Vec<[u32; 3]> = serde_json::from_value(got.clone()).unwrap();
    assert_eq!(got, want, "{name} {format}: triangles");
}

fn check_readers(name: &str, mesh: &LabeledMesh, files: &Exported) {
    let main = |f: MeshFormat| path_str(&files.paths[&f][0].1).to_string();
    let mut args = vec!["tests/tools/read_meshes.py".to_string()];
    for (flag, format) in [
        ("--obj", MeshFormat::Obj),
        ("--ply", MeshFormat::Ply),
        ("--vtk", MeshFormat::Vtk),
    ] {
        args.extend([flag.to_string(), main(format)]);
    }
    for (part, path) in &files.paths[&MeshFormat::Stl] {
        args.extend(["--stl".to_string(), format!("{part}={}", path_str(path))]);
    }
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let read = run_json("python3", &args, PIP_HINT);

    for format in ["obj", "ply", "vtk"] {
        let r = &read[format];
        assert_eq!(r["num_vertices"], mesh.num_vertices(), "{name} {format}");
        assert_eq!(r["num_faces"], mesh.num_faces(), "{name} {format}");
        assert_points(name, format, &r["points"], mesh);
        if format != "obj" {
            assert_faces(name, format, &r["faces"], &mesh.triangles);
        }
    }
    // OBJ lists the faces group by group, in class order.
    let by_class: Vec<[u32; 3]> = (0..mesh.classes.len() as u32)
        .flat_map(|c| mesh.faces_of_class(c))
        .map(|f| mesh.triangles[f as usize])
        .collect();
    assert_faces(name, "obj", &read["obj"]["faces"], &by_class);
    for format in ["ply", "vtk"] {
        let ids: Vec<u32> = serde_json::from_value(read[format]["class_ids"].clone()).unwrap();
        assert_eq!(ids, mesh.face_class, "{name} {format}: class_id cell data");
    }
    let comments: Vec<String> = serde_json::from_value(read["ply"]["comments"].clone()).unwrap();
    for (id, class) in mesh.classes.classes.iter().enumerate() {
        let prefix = format!("class {id} {} ", class.name);
        assert!(
            comments.iter().any(|c| c.starts_with(&prefix)),
            "{name} ply: no comment {prefix:?} in {comments:?}"
        );
    }
    assert_eq!(read["ply"]["format"], "format binary_little_endian 1.0");

    let groups: BTreeMap<String, usize> =
        serde_json::from_value(read["obj"]["groups"].clone()).unwrap();
    let want: BTreeMap<String, usize> = mesh
        .classes
        .classes
        .iter()
        .zip(mesh.faces_per_class())
        .filter(|&(_, n)| n > 0)
        .map(|(c, n)| (c.name.clone(), n))
        .collect();
    assert_eq!(groups, want, "{name} obj: faces per group");

    let parts: Vec<u32> = mesh.classes.parts().collect();
    assert_eq!(
        read["stl"].as_object().map(|o| o.len()),
        Some(parts.len()),
        "{name}: one STL per part"
    );
    for part in parts {
        let part_name = &mesh.classes.classes[part as usize].name;
        let surface = mesh.closed_surface(part);
        let r = &read["stl"][part_name.as_str()];
        assert_eq!(
            r["num_faces"],
            surface.triangles.len(),
            "{name} {part_name}.stl: {r}"
        );
        assert_eq!(
            r["meshio_num_faces"],
            surface.triangles.len(),
            "{name} {part_name}.stl: {r}"
        );
        assert_eq!(
            r["num_vertices"],
            surface.positions.len(),
            "{name} {part_name}.stl: merged corners {r}"
        );
        assert_eq!(r["is_watertight"], true, "{name} {part_name}.stl: {r}");
        assert_eq!(
            r["is_winding_consistent"], true,
            "{name} {part_name}.stl: {r}"
        );
        let want = enclosed_volume(&surface.positions, &surface.triangles);
        let got = r["volume"].as_f64().expect("a volume");
        assert!(
            want > 0.0,
            "{name} {part_name}: closed surface must be outward"
        );
        assert!(
            (got - want).abs() <= 1e-5 * want,
            "{name} {part_name}.stl: trimesh volume {got}, mesh {want}"
        );
    }
    eprintln!(
        "{name}: OBJ, PLY, VTK and {} STL files read back by meshio {} / trimesh {} / VTK {}",
        read["stl"].as_object().map_or(0, |o| o.len()),
        read["meshio"],
        read["trimesh"],
        read["vtk_version"]
    );
}

#[test]
fn every_format_reads_back_in_independent_tools() {
    for (name, mesh) in meshes_under_test() {
        let files = export_all(&name, &mesh);
        check_gltf(&name, &mesh, &files.paths[&MeshFormat::Glb][0].1);
        check_readers(&name, &mesh, &files);
    }
}

#[test]
fn cube_fixture_is_two_closed_unit_cubes() {
    // Guards the fixture itself: if it were wrong, the checks above would compare against garbage.
    let m = glued_cubes(&[([0, 0, 0], 0), ([1, 0, 0], 1)], &["A", "B"]);
    assert_eq!((m.num_vertices(), m.num_faces()), (12, 22));
    assert_eq!(m.faces_per_class(), [10, 10, 2]);
    for part in [0, 1] {
        let s = m.closed_surface(part);
        let v = enclosed_volume(&s.positions, &s.triangles);
        assert!((v - 0.37f64.powi(3)).abs() < 1e-6, "part {part}: {v}");
    }
}

#[test]
fn export_refuses_to_overwrite_a_previous_export() {
    let (name, mesh) = meshes_under_test().swap_remove(0);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(format!("{name}.stl"));
    let files = export(&mesh, MeshFormat::Stl).unwrap();
    let first = write_export(&path, &files, false).unwrap();
    let before: Vec<Vec<u8>> = first.iter().map(|p| std::fs::read(p).unwrap()).collect();
    let err = write_export(&path, &files, false).unwrap_err();
    assert!(err.to_string().contains("--force"), "{err}");
    assert_eq!(write_export(&path, &files, true).unwrap(), first);
    let after: Vec<Vec<u8>> = first.iter().map(|p| std::fs::read(p).unwrap()).collect();
    assert_eq!(before, after);
}

#[test]
fn gltf_validator_script_reports_a_broken_file() {
    // Guards the checker: an index past the vertex count must come out as an error, so a zero
    // above means something.
    let (name, mesh) = meshes_under_test().swap_remove(0);
    let mut bytes = export(&mesh, MeshFormat::Glb).unwrap().swap_remove(0).bytes;
    let len = bytes.len();
    // The file ends with the last class's u32 indices.
    bytes[len - 4..].copy_from_slice(&(mesh.num_vertices() as u32 + 7).to_le_bytes());
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(format!("{name}_broken.glb"));
    std::fs::write(&path, bytes).unwrap();
    let report = run_json(
        "node",
        &["tests/tools/validate_gltf.mjs", path_str(&path)],
        NPM_HINT,
    );
    assert!(report["numErrors"].as_u64() > Some(0), "{report:#}");
    let codes: Vec<&str> = report["messages"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|m| m["code"].as_str())
        .collect();
    assert!(codes.contains(&"ACCESSOR_INDEX_OOB"), "{codes:?}");
}
