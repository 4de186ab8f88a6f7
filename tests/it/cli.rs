//! The `printmesh` binary as a user runs it: every organ at levels 0..=3 writes a GLB the
//! Khronos validator accepts and prints passing checks; bad arguments fail with a message and
//! a non-zero exit; nothing existing is overwritten without --force.

use crate::common::check_gltf;
use printmesh::template::{Organ, Template};
use std::path::Path;
use std::process::{Command, Output};

fn printmesh(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_printmesh"))
        .args(args)
        .output()
        .expect("the binary runs")
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

fn arg(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn template_writes_a_valid_glb_for_every_organ_and_level() {
    let dir = tempfile::tempdir().unwrap();
    for organ in Organ::ALL {
        for levels in 0..=3u32 {
            let out = dir.path().join(format!("{}_{levels}.glb", organ.name()));
            let run = printmesh(&[
                "template",
                "--organ",
                organ.name(),
                "--subdivisions",
                &levels.to_string(),
                "-o",
                arg(&out),
            ]);
            let stdout = text(&run.stdout);
            assert!(
                run.status.success(),
                "{} L{levels}: {}",
                organ.name(),
                text(&run.stderr)
            );
            assert!(stdout.contains("valid: ok"), "{stdout}");
            assert!(!stdout.contains("FAIL"), "{stdout}");
            let expected = Template::preset(organ, levels).unwrap().mesh;
            assert!(
                stdout.contains(&format!(
                    "vertices {}   faces {}",
                    expected.num_vertices(),
                    expected.num_faces()
                )),
                "{stdout}"
            );
            for class in &expected.classes.classes {
                assert!(stdout.contains(&class.name), "{stdout}");
            }
            check_gltf(&format!("{} L{levels}", organ.name()), &expected, &out);
        }
    }
}

#[test]
fn json_report_and_per_part_stl() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("lungs.stl");
    let run = printmesh(&[
        "template",
        "--organ",
        "lungs",
        "--subdivisions",
        "1",
        "--json",
        "-o",
        arg(&out),
    ]);
    assert!(run.status.success(), "{}", text(&run.stderr));
    let report: serde_json::Value =
        serde_json::from_slice(&run.stdout).expect("--json prints JSON");
    assert_eq!(report["self_intersecting_pairs"], 0);
    assert_eq!(report["parts"].as_array().unwrap().len(), 5);
    for part in ["LR", "MR", "UR", "LL", "UL"] {
        let file = dir.path().join(format!("lungs_{part}.stl"));
        let bytes = std::fs::read(&file).unwrap_or_else(|e| panic!("{}: {e}", file.display()));
        let triangles = u32::from_le_bytes(bytes[80..84].try_into().unwrap()) as usize;
        assert_eq!(bytes.len(), 84 + 50 * triangles);
    }
}

#[test]
fn existing_output_is_kept_unless_forced() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("heart.obj");
    std::fs::write(&out, b"precious").unwrap();
    let run = printmesh(&["template", "--organ", "heart", "-o", arg(&out)]);
    assert!(!run.status.success());
    assert!(
        text(&run.stderr).contains("--force"),
        "{}",
        text(&run.stderr)
    );
    assert_eq!(std::fs::read(&out).unwrap(), b"precious");
    let run = printmesh(&["template", "--organ", "heart", "--force", "-o", arg(&out)]);
    assert!(run.status.success(), "{}", text(&run.stderr));
    assert!(std::fs::read_to_string(&out).unwrap().contains("g LV_RV"));
}

#[test]
fn bad_arguments_fail_with_a_message() {
    let dir = tempfile::tempdir().unwrap();
    let glb = dir.path().join("t.glb");
    let cases: [(&[&str], &str); 5] = [
        (
            &["template", "--organ", "liver", "-o", arg(&glb)],
            "unknown organ",
        ),
        (&["template", "--organ", "heart", "-o", "mesh.xyz"], ".glb"),
        (
            &[
                "template",
                "--organ",
                "heart",
                "--subdivisions",
                "9",
                "-o",
                arg(&glb),
            ],
            "subdivisions",
        ),
        (&["template", "-o", arg(&glb)], "--organ"),
        (
            &[
                "template",
                "--spec",
                "/nonexistent/spec.json",
                "-o",
                arg(&glb),
            ],
            "cannot read",
        ),
    ];
    for (args, needle) in cases {
        let run = printmesh(args);
        assert!(!run.status.success(), "{args:?} succeeded");
        let stderr = text(&run.stderr);
        assert!(stderr.contains(needle), "{args:?}: {stderr}");
    }
    let spec = dir.path().join("spec.json");
    std::fs::write(&spec, "{\"organ\": \"x\", \"parts\": []").unwrap();
    let run = printmesh(&["template", "--spec", arg(&spec), "-o", arg(&glb)]);
    assert!(!run.status.success());
    assert!(
        text(&run.stderr).contains("not valid JSON"),
        "{}",
        text(&run.stderr)
    );
    assert!(!glb.exists(), "nothing is written on failure");
}

#[test]
fn help_is_available_everywhere() {
    for args in [&["--help"][..], &["template", "--help"][..]] {
        let run = printmesh(args);
        assert!(run.status.success());
        assert!(text(&run.stdout).contains("Usage"), "{}", text(&run.stdout));
    }
    assert!(text(&printmesh(&["template", "--help"]).stdout).contains("--subdivisions"));
}

/// What a user does with a segmentation: make a phantom, inspect it, mesh its labels.
#[test]
fn phantom_info_and_surface() {
    let dir = tempfile::tempdir().unwrap();
    let run = printmesh(&[
        "phantom",
        "--organ",
        "hippocampus",
        "--seed",
        "5",
        "--count",
        "2",
        "-o",
        arg(dir.path()),
    ]);
    assert!(run.status.success(), "{}", text(&run.stderr));
    let labels = dir.path().join("hippocampus_5_label.nii.gz");
    for name in [
        "hippocampus_5_image.nii.gz",
        "hippocampus_6_image.nii.gz",
        "hippocampus_6_label.nii.gz",
        "hippocampus_labels.json",
    ] {
        assert!(dir.path().join(name).is_file(), "{name} missing");
    }
    // Writing the same phantoms again is refused without --force.
    let again = printmesh(&[
        "phantom",
        "--organ",
        "hippocampus",
        "--seed",
        "5",
        "-o",
        arg(dir.path()),
    ]);
    assert!(!again.status.success() && text(&again.stderr).contains("--force"));

    let info = printmesh(&["info", arg(&labels)]);
    let out = text(&info.stdout);
    assert!(info.status.success(), "{}", text(&info.stderr));
    assert!(
        out.contains("NIfTI-1") && out.contains("3 distinct values"),
        "{out}"
    );
    let json = printmesh(&["info", "--json", arg(&labels)]);
    let v: serde_json::Value = serde_json::from_slice(&json.stdout).unwrap();
    assert_eq!(v["labels"].as_array().unwrap().len(), 3);
    assert_eq!(v["dims"], serde_json::json!([48, 48, 48]));

    let mesh = dir.path().join("hippocampus.glb");
    let spec = dir.path().join("hippocampus_labels.json");
    let surface = printmesh(&[
        "surface",
        arg(&labels),
        "--labels",
        arg(&spec),
        "-o",
        arg(&mesh),
    ]);
    let out = text(&surface.stdout);
    assert!(surface.status.success(), "{}", text(&surface.stderr));
    assert!(
        out.contains("anterior_posterior") && out.contains("valid: ok"),
        "{out}"
    );
    let bytes = std::fs::read(&mesh).unwrap();
    assert_eq!(&bytes[..4], b"glTF");

    // An 8-bit image (every value 0..=255 present, as in the DICOM MR of tests/it/dicom.rs) is
    // an image, not a 256-label map; 200 sparse labels are labels.
    for (name, values, is_labels) in [
        (
            "ramp_u8.nii",
            (0..256u32).map(|v| v as f32).collect::<Vec<_>>(),
            false,
        ),
        (
            "sparse_labels.nii",
            (0..200u32).map(|v| (v * 7) as f32).collect(),
            true,
        ),
    ] {
        let n = values.len();
        let vol = printmesh::volume::Volume::new([n, 1, 1], values, glam::DMat4::IDENTITY).unwrap();
        let path = dir.path().join(name);
        printmesh::volume::write_nifti_path(&path, &vol).unwrap();
        let info = printmesh(&["info", arg(&path)]);
        let out = text(&info.stdout);
        assert!(info.status.success(), "{}", text(&info.stderr));
        assert_eq!(out.contains("(a label map)"), is_labels, "{name}: {out}");
        assert_eq!(out.contains("an image)"), !is_labels, "{name}: {out}");
    }

    let bad = dir.path().join("broken.nii");
    std::fs::write(
        &bad,
        &std::fs::read(dir.path().join("hippocampus_5_image.nii.gz")).unwrap()[..40],
    )
    .unwrap();
    let run = printmesh(&["info", arg(&bad)]);
    assert!(!run.status.success());
    assert!(
        text(&run.stderr).contains("broken.nii"),
        "{}",
        text(&run.stderr)
    );
}

/// Positions and triangles of every primitive of a GLB (one shared vertex buffer), read with
/// the gltf crate.
fn glb_geometry(path: &Path) -> (Vec<glam::Vec3>, Vec<[u32; 3]>) {
    let glb = gltf::Gltf::from_slice(&std::fs::read(path).unwrap()).unwrap();
    let blob = glb.blob.as_deref();
    let mut positions = Vec::new();
    let mut triangles = Vec::new();
    for mesh in glb.document.meshes() {
        for prim in mesh.primitives() {
            let reader = prim.reader(|_| blob);
            if positions.is_empty() {
                positions = reader
                    .read_positions()
                    .unwrap()
                    .map(glam::Vec3::from)
                    .collect();
            }
            let idx: Vec<u32> = reader.read_indices().unwrap().into_u32().collect();
            triangles.extend(idx.chunks(3).map(|t| [t[0], t[1], t[2]]));
        }
    }
    (positions, triangles)
}

/// `reconstruct --no-fit --untangle` on a phantom whose raw mesh folds (lungs 1009: 33 crossing face
/// pairs): the file written has no self-intersection, the same triangles, and vertices moved
/// only near the folds.
#[test]
fn untangle_writes_an_intersection_free_mesh() {
    use printmesh::mesh::intersect::self_intersections;
    let dir = tempfile::tempdir().unwrap();
    let raw = dir.path().join("raw.glb");
    let fixed = dir.path().join("fixed.glb");
    // The decoder's own mesh (`--no-fit`): the fit smooths its own folds away already.
    let a = printmesh(&[
        "reconstruct",
        "--phantom",
        "lungs:1009",
        "--no-fit",
        "-o",
        arg(&raw),
    ]);
    assert!(a.status.success(), "{}", text(&a.stderr));
    let b = printmesh(&[
        "reconstruct",
        "--phantom",
        "lungs:1009",
        "--no-fit",
        "--untangle",
        "-o",
        arg(&fixed),
    ]);
    assert!(b.status.success(), "{}", text(&b.stderr));
    let out = text(&b.stdout);
    assert!(
        out.contains("untangle: ") && out.contains("-> 0 ("),
        "{out}"
    );
    let (p0, t0) = glb_geometry(&raw);
    let (p1, t1) = glb_geometry(&fixed);
    let before = self_intersections(&p0, &t0).len();
    assert!(before > 0, "the raw mesh of this phantom folds");
    assert_eq!(self_intersections(&p1, &t1).len(), 0);
    assert_eq!(t0, t1);
    let moved = p0.iter().zip(&p1).filter(|(a, b)| a != b).count();
    assert!(
        moved > 0 && moved < p0.len() / 10,
        "{moved} of {} vertices moved",
        p0.len()
    );
    assert!(
        out.contains(&format!(
            "untangle: {before} self-intersecting face pairs -> 0"
        )),
        "{out}"
    );
}

/// The mean of the "Dice per part, mesh" line `reconstruct` prints for a phantom.
fn printed_mesh_dice(out: &str) -> f64 {
    let line = out
        .lines()
        .find(|l| l.contains("Dice per part, mesh"))
        .unwrap_or_else(|| panic!("no mesh Dice in\n{out}"));
    let values: Vec<f64> = line
        .split(':')
        .nth(1)
        .unwrap()
        .split(',')
        .map(|cell| cell.split_whitespace().last().unwrap().parse().unwrap())
        .collect();
    values.iter().sum::<f64>() / values.len() as f64
}

/// `reconstruct` fits the mesh to the U-Net's probabilities unless given `--no-fit`: the
/// fitted mesh overlaps the phantom's truth better than the decoder's own, has the same
/// triangles and no self-intersection, and is the last teaching stage.
#[test]
fn fit_writes_a_mesh_closer_to_the_truth_with_the_same_triangles() {
    use printmesh::mesh::intersect::self_intersections;
    let dir = tempfile::tempdir().unwrap();
    let raw = dir.path().join("raw.glb");
    let fitted = dir.path().join("fitted.glb");
    let a = printmesh(&[
        "reconstruct",
        "--phantom",
        "heart:1003",
        "--no-fit",
        "-o",
        arg(&raw),
    ]);
    assert!(a.status.success(), "{}", text(&a.stderr));
    assert!(!text(&a.stdout).contains("fit:"), "{}", text(&a.stdout));
    let b = printmesh(&[
        "reconstruct",
        "--phantom",
        "heart:1003",
        "--stages",
        "-o",
        arg(&fitted),
    ]);
    assert!(b.status.success(), "{}", text(&b.stderr));
    let out = text(&b.stdout);
    assert!(out.contains("fit: 20 passes"), "{out}");
    let (before, after) = (printed_mesh_dice(&text(&a.stdout)), printed_mesh_dice(&out));
    assert!(after > before + 0.02, "Dice {before:.3} -> {after:.3}");
    let (p0, t0) = glb_geometry(&raw);
    let (p1, t1) = glb_geometry(&fitted);
    assert_eq!(t0, t1);
    assert!(p0 != p1);
    assert_eq!(self_intersections(&p1, &t1).len(), 0);
    let stages: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with("fitted_"))
        .collect();
    let last = stages
        .iter()
        .find(|n| n.ends_with("_fitted_to_probabilities.glb"))
        .unwrap_or_else(|| panic!("no fitted stage among {stages:?}"));
    let (p2, _) = glb_geometry(&dir.path().join(last));
    assert_eq!(p2, p1, "the last stage is the mesh written");
}

/// When the organ is not found, `--segmentation` gets what the network marked instead, on
/// the scan's grid, and the message says where it is. In this phantom head (seed 1000, field
/// of view up to 3× the hippocampus) the shipped localiser marks a region a fifth of a
/// hippocampus's size (about 10 mm across), and the size check refuses it.
#[test]
fn not_found_writes_what_the_network_marked() {
    use printmesh::volume::{ReadOptions, read_volume_path};
    let dir = tempfile::tempdir().unwrap();
    let made = printmesh(&[
        "phantom",
        "--organ",
        "hippocampus",
        "--seed",
        "1000",
        "--context",
        "3",
        "-o",
        arg(dir.path()),
    ]);
    assert!(made.status.success(), "{}", text(&made.stderr));
    let scan = dir.path().join("hippocampus_1000_image.nii.gz");
    let marks = dir.path().join("marks.nii.gz");
    let run = printmesh(&[
        "reconstruct",
        arg(&scan),
        "--organ",
        "hippocampus",
        "-o",
        arg(&dir.path().join("mesh.glb")),
        "--segmentation",
        arg(&marks),
    ]);
    assert!(!run.status.success());
    let err = text(&run.stderr);
    assert!(
        err.contains("was not found") && err.contains("what the network marked instead is in"),
        "{err}"
    );
    assert!(!dir.path().join("mesh.glb").exists());
    let opts = ReadOptions::default();
    let image = read_volume_path(&scan, &opts).unwrap().volume;
    let labels = read_volume_path(&marks, &opts).unwrap().volume;
    assert_eq!((labels.dims, labels.affine), (image.dims, image.affine));
    assert!(labels.data.iter().any(|&v| v != 0.0), "nothing marked");
}
