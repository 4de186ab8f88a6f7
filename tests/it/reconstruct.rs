//! Reconstruction, library and CLI: a small untrained model checks the plumbing (topology,
//! classes, world placement, mirrored scans, bad input, the written files read by independent
//! tools); the shipped heart model checks the result on held-out phantoms.

use std::path::Path;
use std::process::Command;

use burn::tensor::Device;
use glam::DMat4;
use printmesh::mesh::export::{MeshFormat, export};
use printmesh::phantom::{PhantomOptions, generate};
use printmesh::reconstruct::service::shipped_model;
use printmesh::reconstruct::{
    Model, ReconstructError, defaults::default_weights, part_dice, reconstruct,
};
use printmesh::template::data::TemplateMesh;
use printmesh::template::{Organ, Template, TemplateSpec};
use printmesh::volume::physical::Resampling;
use printmesh::volume::preprocess::{Crop, Normalisation};
use printmesh::volume::{ImageVolume, ReadOptions, WriteOptions, read_volume_path, write_nifti};
use printmesh::weights::{
    self, DecoderMeta, Dtype, ModelMeta, PreprocessingMeta, TemplateMeta, UNetMeta, WeightsMeta,
};

/// An untrained hippocampus model: 16³ grid, 2-level U-Net, 2 decoder stages on level 1.
fn tiny_model_bytes(crop: Crop) -> Vec<u8> {
    tiny_model_bytes_with(crop, None)
}

/// The same around a given template mesh (the data-based template) instead of the preset.
fn tiny_model_bytes_with(crop: Crop, mesh: Option<TemplateMesh>) -> Vec<u8> {
    let spec = TemplateSpec::from_json(Organ::Hippocampus.spec_json()).unwrap();
    let classes = spec.class_table().unwrap();
    let unet = UNetMeta {
        in_channels: 1,
        classes: classes.parts().count() + 1,
        levels: 2,
        base_channels: 4,
    };
    let meta = WeightsMeta {
        model: ModelMeta {
            unet,
            decoder: DecoderMeta {
                feature_channels: unet.config().feature_channels().iter().sum(),
                stages: 2,
                hidden: 8,
                graph_convs: 2,
                neighbourhood_points: 0,
            },
            mesh_trained: true,
        },
        template: TemplateMeta {
            spec,
            classes,
            subdivision_level: 1,
            mesh,
        },
        preprocessing: PreprocessingMeta {
            grid: [16, 16, 16],
            normalisation: Normalisation::PerInstance,
            crop_margin: 0.1,
            crop,
            resampling: Default::default(),
            organ_size_mm: None,
        },
    };
    let device = Device::flex();
    device.seed(11);
    weights::save(&meta.model.init(&device), &meta, Dtype::F32).unwrap()
}

fn hippocampus(seed: u64) -> (ImageVolume, printmesh::volume::LabelVolume) {
    let p = generate(
        Organ::Hippocampus,
        seed,
        &PhantomOptions {
            grid: Some([32, 32, 32]),
            ..PhantomOptions::default()
        },
    )
    .unwrap();
    (p.image, p.labels)
}

#[test]
fn a_data_based_template_travels_in_the_weights_file_and_is_what_the_decoder_deforms() {
    let _rng = crate::common::burn_rng_shared();
    let spec = TemplateSpec::from_json(Organ::Hippocampus.spec_json()).unwrap();
    let (scan, labels) = hippocampus(5);
    let data = Template::from_labels(spec, &labels, 200).unwrap();
    let bytes = tiny_model_bytes_with(Crop::Full, Some(TemplateMesh::of(&data.mesh)));
    let device = Device::flex();
    let model = Model::from_bytes(&bytes, &device).unwrap();
    assert_eq!(model.template.mesh, data.mesh);
    assert_eq!(model.topology.stages[0].mesh.triangles, data.mesh.triangles);
    // Not the preset: a different mesh than the glued spheres at the same level.
    let preset = Template::preset(Organ::Hippocampus, 1).unwrap();
    assert_ne!(
        model.template.mesh.num_vertices(),
        preset.mesh.num_vertices()
    );
    match reconstruct(&model, &scan, &device) {
        Ok(rec) => {
            assert_eq!(rec.mesh.triangles, model.topology.stages[1].mesh.triangles);
            assert_eq!(rec.stages[0].mesh.triangles, data.mesh.triangles);
        }
        Err(ReconstructError::NothingFound(_)) => {} // an untrained net may see nothing
        Err(e) => panic!("{e}"),
    }
}

#[test]
fn untrained_model_gives_the_template_topology_in_the_scan_world() {
    let _rng = crate::common::burn_rng_shared();
    let device = Device::flex();
    for crop in [Crop::Full, Crop::Labels] {
        let model = Model::from_bytes(&tiny_model_bytes(crop), &device).unwrap();
        let (scan, _) = hippocampus(4);
        let rec = match reconstruct(&model, &scan, &device) {
            Ok(r) => r,
            // An untrained net may see no foreground at all: the error must say so.
            Err(ReconstructError::NothingFound(what)) => {
                assert_eq!(what, "hippocampus");
                continue;
            }
            Err(e) => panic!("{e}"),
        };
        // Topology and classes are the template's, subdivided once per later stage.
        let last = &model.topology.stages[1].mesh;
        assert_eq!(rec.mesh.triangles, last.triangles);
        assert_eq!(rec.mesh.face_class, last.face_class);
        assert_eq!(rec.mesh.classes, model.template.mesh.classes);
        let names: Vec<&str> = rec.stages.iter().map(|s| s.name.as_str()).collect();
        assert_eq!(
            names,
            ["template", "aligned template", "stage 1", "stage 2"]
        );
        // The grid sits in the scan's world: its corners are the scan's (whole scan) or inside.
        let corner = |m: DMat4, v: [f64; 3]| m.transform_point3(v.into());
        let scan_hi = corner(scan.affine, [31.0; 3]);
        let grid_hi = corner(rec.mapping.grid_to_world, [15.0; 3]);
        if crop == Crop::Full {
            assert!(scan_hi.distance(grid_hi) < 1e-6, "{scan_hi} vs {grid_hi}");
        }
        assert!(rec.mesh.positions.iter().all(|p| p.is_finite()));
        let steps: Vec<&str> = rec.timings.iter().map(|t| t.step).collect();
        assert!(
            steps.contains(&"decoder") && steps.contains(&"alignment"),
            "{steps:?}"
        );
        let seg = rec.segmentation_on_scan(&scan);
        assert_eq!(seg.dims, scan.dims);
        assert_eq!(seg.affine, scan.affine);
        assert!(seg.data.iter().all(|&l| l <= 2));
    }
}

#[test]
fn mirrored_scans_keep_parts_outward() {
    let _rng = crate::common::burn_rng_shared();
    // The same voxels under an affine that mirrors x (as a file stored left-to-right would):
    // the template's parts must still enclose positive volume in the world.
    let device = Device::flex();
    let model = Model::from_bytes(&tiny_model_bytes(Crop::Full), &device).unwrap();
    let (scan, _) = hippocampus(2);
    let mut mirrored = scan.clone();
    mirrored.affine = DMat4::from_scale([-1.0, 1.0, 1.0].into()) * scan.affine;
    for s in [&scan, &mirrored] {
        let rec = reconstruct(&model, s, &device).unwrap();
        for stage in &rec.stages[..2] {
            for part in stage.mesh.quality().parts {
                assert!(
                    part.volume > 0.0,
                    "{}: {} has volume {}",
                    stage.name,
                    part.name,
                    part.volume
                );
            }
        }
    }
}

#[test]
fn bad_scans_are_refused_with_the_reason() {
    let _rng = crate::common::burn_rng_shared();
    let device = Device::flex();
    let model = Model::from_bytes(&tiny_model_bytes(Crop::Full), &device).unwrap();
    let (mut scan, _) = hippocampus(1);
    scan.data[100] = f32::NAN;
    let e = reconstruct(&model, &scan, &device).unwrap_err().to_string();
    assert!(e.contains("voxel 100") && e.contains("NaN"), "{e}");
    let flat = ImageVolume::new([32, 32, 1], vec![0.0; 1024], DMat4::IDENTITY).unwrap();
    let e = reconstruct(&model, &flat, &device).unwrap_err().to_string();
    assert!(e.contains("at least 2 voxels"), "{e}");
    // Weights that are not a printmesh file, and a truncated one.
    let e = Model::from_bytes(b"not weights", &device)
        .err()
        .unwrap()
        .to_string();
    assert!(e.starts_with("weights:"), "{e}");
    let bytes = tiny_model_bytes(Crop::Full);
    let e = Model::from_bytes(&bytes[..bytes.len() - 7], &device)
        .err()
        .unwrap()
        .to_string();
    assert!(e.starts_with("weights:"), "{e}");
}

fn printmesh(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_printmesh"))
        .args(args)
        .output()
        .expect("runs printmesh")
}

fn write(path: &Path, bytes: &[u8]) {
    std::fs::write(path, bytes).unwrap();
}

#[test]
fn cli_writes_a_valid_glb_and_a_segmentation_on_the_scan_grid() {
    let _rng = crate::common::burn_rng_shared();
    let dir = tempfile::tempdir().unwrap();
    let d = |name: &str| dir.path().join(name);
    write(&d("tiny.safetensors"), &tiny_model_bytes(Crop::Full));
    let (scan, _) = hippocampus(6);
    write(
        &d("scan.nii.gz"),
        &write_nifti(&scan, &WriteOptions { gzip: true }).unwrap(),
    );
    let s = |p: &Path| crate::common::path_str(p).to_string();
    let args = [
        "reconstruct".to_string(),
        s(&d("scan.nii.gz")),
        "--weights".into(),
        s(&d("tiny.safetensors")),
        "-o".into(),
        s(&d("mesh.glb")),
        "--segmentation".into(),
        s(&d("seg.nii.gz")),
        "--stages".into(),
        // The library's `reconstruct` below is the decoder's mesh, not fitted.
        "--no-fit".into(),
    ];
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let out = printmesh(&args);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}\n{stdout}",
        String::from_utf8_lossy(&out.stderr)
    );
    for step in ["read scan", "load model", "decoder", "total"] {
        assert!(stdout.contains(step), "no timing for {step}:\n{stdout}");
    }
    // The GLB passes the Khronos validator with one draw call per non-empty class.
    let device = Device::flex();
    // The same weights file (a fresh tiny model could differ: `Device::seed` is shared by the
    // tests running in parallel), and the scan as the CLI read it (the file stores the affine
    // in float32).
    let model = Model::from_bytes(&std::fs::read(d("tiny.safetensors")).unwrap(), &device).unwrap();
    let read = read_volume_path(d("scan.nii.gz"), &ReadOptions::default()).unwrap();
    let rec = reconstruct(&model, &read.volume, &device).unwrap();
    crate::common::check_gltf("reconstruction", &rec.mesh, &d("mesh.glb"));
    assert!(
        std::fs::read(d("mesh.glb")).unwrap()
            == export(&rec.mesh, MeshFormat::Glb).unwrap()[0].bytes,
        "the CLI wrote something else than the library reconstructs"
    );
    // The teaching stages: template, aligned template, each decoder stage, all valid glTF.
    for (k, stage) in rec.stages.iter().enumerate() {
        let file = d(&format!("mesh_{k}_{}.glb", stage.name.replace(' ', "_")));
        crate::common::check_gltf(&stage.name, &stage.mesh, &file);
    }
    // nibabel reads the segmentation on the scan's grid and affine, labels within 0..=2.
    let seg = crate::common::run_json(
        "python3",
        &[
            "tests/tools/nibabel_report.py",
            "nifti",
            crate::common::path_str(&d("seg.nii.gz")),
        ],
        "python3 -m pip install nibabel==5.5.0",
    );
    assert_eq!(seg["shape"], serde_json::json!([32, 32, 32]));
    let affine: Vec<f64> = seg["affine"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|row| row.as_array().unwrap().iter().map(|v| v.as_f64().unwrap()))
        .collect();
    let expected = scan.affine.transpose().to_cols_array(); // row-major
    for (a, b) in affine.iter().zip(expected) {
        assert!((a - b).abs() < 1e-4, "{affine:?} vs {expected:?}");
    }
    assert!(seg["max"].as_f64().unwrap() <= 2.0 && seg["min"].as_f64().unwrap() >= 0.0);

    // Nothing is overwritten without --force.
    let again = printmesh(&args);
    assert!(!again.status.success());
    assert!(String::from_utf8_lossy(&again.stderr).contains("exists"));
    // A corrupt weights file is named in the error.
    write(&d("bad.safetensors"), &[7u8; 40]);
    let out = printmesh(&[
        "reconstruct",
        crate::common::path_str(&d("scan.nii.gz")),
        "--weights",
        crate::common::path_str(&d("bad.safetensors")),
        "-o",
        crate::common::path_str(&d("other.glb")),
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("bad.safetensors") && err.contains("weights"),
        "{err}"
    );
    assert!(!d("other.glb").exists());
}

/// The shipped heart model on held-out phantoms (seeds never used in training).
#[test]
fn shipped_heart_model_on_held_out_phantoms() {
    let _rng = crate::common::burn_rng_shared();
    let device = Device::flex();
    let model = shipped_model(Organ::Heart, &device).expect("a heart model ships");
    assert!(
        model.localiser.is_some(),
        "the shipped heart model comes with its localiser"
    );
    let mut clean = 0;
    let seeds = 1000..1004u64;
    for seed in seeds.clone() {
        let p = generate(Organ::Heart, seed, &PhantomOptions::default()).unwrap();
        let rec = reconstruct(&model, &p.image, &device).unwrap();
        let q = rec.mesh.quality();
        // Walls are shared by construction; every part's closed surface stays watertight.
        for part in &q.parts {
            assert!(
                part.closed_and_oriented && part.vertex_manifold,
                "seed {seed}: {part:?}"
            );
        }
        let seg = rec.segmentation_on_scan(&p.image);
        let dice = part_dice(&rec.mesh, &seg, &p.labels).unwrap();
        let mesh: Vec<f64> = dice.iter().map(|d| d.mesh.unwrap_or(0.0)).collect();
        let unet: Vec<f64> = dice.iter().map(|d| d.segmentation.unwrap_or(0.0)).collect();
        println!(
            "seed {seed}: Dice LV/RV/LA/RA mesh {mesh:.3?}, U-Net {unet:.3?}, self-intersecting pairs {}",
            q.self_intersecting_pairs
        );
        for (d, (m, u)) in dice.iter().zip(mesh.iter().zip(&unet)) {
            assert!(*m > 0.7, "seed {seed}: {} mesh Dice {m}", d.name);
            assert!(*u > 0.75, "seed {seed}: {} U-Net Dice {u}", d.name);
        }
        clean += (q.self_intersecting_pairs == 0) as usize;
    }
    println!(
        "{clean}/{} held-out cases without self-intersections",
        seeds.count()
    );
}

/// The shipped heart pair on hearts inside a torso (held-out body phantoms): the localiser's
/// box lands near the heart, and the fine model's recentred passes move it onto the heart.
/// On these two seeds a single pass in the localiser's box gave mesh Dice 0.19–0.66 per part
/// (LV 0.37 and 0.31) with the heart model shipped before this one
/// (results/heart/mr_mix/before.safetensors); the recentred search gives over 0.75 on every
/// part.
#[test]
fn shipped_heart_pair_finds_the_heart_inside_a_torso() {
    let _rng = crate::common::burn_rng_shared();
    let device = Device::flex();
    let model = shipped_model(Organ::Heart, &device).expect("a heart model ships");
    let options = PhantomOptions {
        grid: Some([128; 3]),
        context: 2.5,
        random_appearance: 0.2,
        ..PhantomOptions::default()
    };
    for seed in [2000u64, 2006] {
        let p = generate(Organ::Heart, seed, &options).unwrap();
        let rec = reconstruct(&model, &p.image, &device).unwrap();
        let seg = rec.segmentation_on_scan(&p.image);
        // The segmentation alone (what a voxels-only model gives) is the same pass: the
        // localiser's search, the recentred box, the crop, the same probabilities.
        let alone = printmesh::reconstruct::voxel_segmentation(&model, &p.image, &device).unwrap();
        assert!(
            alone == seg,
            "body seed {seed}: the segmentation alone differs"
        );
        let dice = part_dice(&rec.mesh, &seg, &p.labels).unwrap();
        let mesh: Vec<f64> = dice.iter().map(|d| d.mesh.unwrap_or(0.0)).collect();
        println!("body seed {seed}: mesh Dice LV/RV/LA/RA {mesh:.3?}");
        for (d, m) in dice.iter().zip(&mesh) {
            assert!(*m > 0.75, "body seed {seed}: {} mesh Dice {m}", d.name);
        }
    }
}

/// A hippocampus phantom in a head (seed 1004, a 96³ field 2.5× the hippocampus's, 30 %
/// random contrasts): the field a localiser or a loose box faces.
fn hippocampus_in_a_head() -> printmesh::phantom::Phantom {
    let options = PhantomOptions {
        grid: Some([96; 3]),
        context: 2.5,
        random_appearance: 0.3,
        ..PhantomOptions::default()
    };
    generate(Organ::Hippocampus, 1004, &options).unwrap()
}

/// A box drawn far too loosely (the hippocampus's box grown by 150 % on every side: about
/// twice as large as any box of training) is searched with a box of the hippocampus's size,
/// not framed whole: the mesh matches the truth as it does with a tight box, and the
/// network's last box is the organ's size. Framed whole, the same box gave Dice 0.54 / 0.65
/// and a 67 mm network box (the release before this test).
#[test]
fn a_box_drawn_far_too_loosely_is_searched_not_framed() {
    use printmesh::volume::orientation::WorldBox;
    use printmesh::volume::preprocess::VoxelBox;
    let _rng = crate::common::burn_rng_shared();
    let device = Device::flex();
    let model = shipped_model(Organ::Hippocampus, &device).unwrap();
    let p = hippocampus_in_a_head();
    let organ = WorldBox::of_voxels(&p.labels, VoxelBox::of_labels(&p.labels).unwrap());
    let loose = organ.with_margin(1.5);
    let [_, largest] = model.meta.preprocessing.organ_size_mm.unwrap();
    assert!(
        loose.extent().max_element() > 2.0 * largest,
        "{:?}",
        loose.extent()
    );
    let clock = || 0.0;
    let rec = burn::tensor::read_sync(printmesh::reconstruct::reconstruct_async(
        &model,
        &p.image,
        printmesh::reconstruct::Region::Box(loose),
        &device,
        &clock,
        &mut (),
    ))
    .unwrap();
    let seg = rec.segmentation_on_scan(&p.image);
    let dice = part_dice(&rec.mesh, &seg, &p.labels).unwrap();
    let searched = rec.mapping.world_box().extent().max_element();
    println!(
        "loose box {:.0} mm, network box {searched:.0} mm, organ {:.0} mm; mesh Dice {:?}",
        loose.extent().max_element(),
        organ.extent().max_element(),
        dice.iter().map(|d| d.mesh).collect::<Vec<_>>()
    );
    assert!(
        searched < 1.5 * organ.extent().max_element(),
        "{searched} mm"
    );
    for d in &dice {
        let m = d.mesh.unwrap_or(0.0);
        assert!(m > 0.85, "{} mesh Dice {m}", d.name);
    }
}

/// A head holding two hippocampi, one each side of its midline: [`hippocampus_in_a_head`] and
/// its mirror image side by side.
struct TwoHippocampi {
    head: ImageVolume,
    /// Labels of the hippocampus on the patient's right (+x) and left, on the head's grid.
    right_truth: Vec<u16>,
    left_truth: Vec<u16>,
    /// World x of the plane between the two halves (RAS mm).
    seam: f64,
}

fn two_hippocampi() -> TwoHippocampi {
    let p = hippocampus_in_a_head();
    let [nx, ny, nz] = p.image.dims;
    let spacing = p.image.affine.x_axis.x;
    assert!(
        spacing > 0.0 && p.image.affine.y_axis.x == 0.0 && p.image.affine.z_axis.x == 0.0,
        "the phantom is stored RAS: {:?}",
        p.image.affine
    );
    // The mirror goes on the side of the field away from the hippocampus, so that the two lie
    // well apart. `mirror_low`: the mirror image takes x below the phantom's field.
    let labelled: Vec<usize> = (0..p.labels.data.len())
        .filter(|&i| p.labels.data[i] != 0)
        .map(|i| i % nx)
        .collect();
    let mean_i = labelled.iter().sum::<usize>() as f64 / labelled.len() as f64;
    let mirror_low = mean_i > nx as f64 / 2.0;
    // Doubled along x: voxel i of the head is the phantom's i − nx (mirror_low) or i, and the
    // mirror's the phantom's reflected index.
    let source = |i: usize| -> (usize, bool) {
        match (mirror_low, i < nx) {
            (true, true) => (nx - 1 - i, true),
            (true, false) => (i - nx, false),
            (false, true) => (i, false),
            (false, false) => (2 * nx - 1 - i, true),
        }
    };
    let mut affine = p.image.affine;
    if mirror_low {
        affine.w_axis.x -= nx as f64 * spacing;
    }
    let dims = [2 * nx, ny, nz];
    let (mut image, mut original, mut mirrored) = (vec![], vec![], vec![]);
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..2 * nx {
                let (si, is_mirror) = source(i);
                let at = si + nx * (j + ny * k);
                image.push(p.image.data[at]);
                let label = p.labels.data[at];
                original.push(if is_mirror { 0 } else { label });
                mirrored.push(if is_mirror { label } else { 0 });
            }
        }
    }
    let head = ImageVolume::new(dims, image, affine).unwrap();
    let seam = affine.w_axis.x + (nx as f64 - 0.5) * spacing;
    // RAS: the right is +x, so the phantom itself is the right hippocampus when the mirror
    // took the low x.
    let (right_truth, left_truth) = if mirror_low {
        (original, mirrored)
    } else {
        (mirrored, original)
    };
    TwoHippocampi {
        head,
        right_truth,
        left_truth,
        seam,
    }
}

/// Given no side, a whole head gives one hippocampus, and the CLI says which side of the
/// midline it lies on and how to ask for the other: the side named is the one where the
/// U-Net's segmentation, read back from the file the CLI wrote, lies.
#[test]
fn without_a_side_the_cli_says_which_hippocampus_came_out() {
    let _rng = crate::common::burn_rng_shared();
    let TwoHippocampi { head, seam, .. } = two_hippocampi();
    let dir = tempfile::tempdir().unwrap();
    let path = |name: &str| crate::common::path_str(&dir.path().join(name)).to_string();
    write(
        &dir.path().join("head.nii.gz"),
        &write_nifti(&head, &WriteOptions { gzip: true }).unwrap(),
    );
    let out = printmesh(&[
        "reconstruct",
        &path("head.nii.gz"),
        "--organ",
        "hippocampus",
        "--segmentation",
        &path("seg.nii.gz"),
        "-o",
        &path("mesh.glb"),
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let seg = read_volume_path(dir.path().join("seg.nii.gz"), &ReadOptions::default())
        .unwrap()
        .volume;
    let (mut sum, mut count) = (0.0, 0usize);
    for (idx, _) in seg.data.iter().enumerate().filter(|&(_, &l)| l != 0.0) {
        let i = idx % seg.dims[0];
        sum += seg
            .affine
            .transform_point3(glam::DVec3::new(i as f64, 0.0, 0.0))
            .x;
        count += 1;
    }
    assert!(count > 0, "an empty segmentation: {stdout}");
    let (side, other) = if sum / count as f64 > seam {
        ("right", "left")
    } else {
        ("left", "right")
    };
    let line = stdout
        .lines()
        .find(|l| l.starts_with("side: "))
        .unwrap_or_else(|| panic!("no side line: {stdout}"));
    assert!(
        line.contains(&format!(" {side} of the midline"))
            && line.contains(&format!("the patient's {side} one"))
            && line.contains(&format!("--side {other} reconstructs the other")),
        "segmentation on the {side} (x {:.1} against the seam {seam:.1}): {line}",
        sum / count as f64
    );
}

/// `--side` reconstructs the hippocampus asked for, and the two meshes mirror each other about
/// the midline. A side asked of the heart is refused, naming the organ.
#[test]
fn a_side_picks_that_side_s_hippocampus_of_a_head_that_holds_two() {
    use printmesh::reconstruct::side::{Side, midline_x};
    use printmesh::reconstruct::{Region, reconstruct_async};
    use printmesh::volume::LabelVolume;
    let _rng = crate::common::burn_rng_shared();
    let device = Device::flex();
    let model = shipped_model(Organ::Hippocampus, &device).unwrap();
    let TwoHippocampi {
        head,
        right_truth,
        left_truth,
        seam,
    } = two_hippocampi();
    let (dims, affine) = (head.dims, head.affine);
    let midline = midline_x(&head).unwrap();
    assert!(
        (midline - seam).abs() < 0.5 * affine.x_axis.x,
        "{midline} against {seam}"
    );
    let clock = || 0.0;
    let mut centroid_x = vec![];
    for (side, truth) in [(Side::Right, right_truth), (Side::Left, left_truth)] {
        let truth = LabelVolume::new(dims, truth, affine).unwrap();
        let rec = burn::tensor::read_sync(reconstruct_async(
            &model,
            &head,
            Region::Side(side),
            &device,
            &clock,
            &mut (),
        ))
        .unwrap();
        let seg = rec.segmentation_on_scan(&head);
        let dice = part_dice(&rec.mesh, &seg, &truth).unwrap();
        let positions = &rec.mesh.positions;
        let x = positions.iter().map(|p| f64::from(p.x)).sum::<f64>() / positions.len() as f64;
        println!(
            "{side:?}: mesh centroid x {x:.1} mm (midline {midline:.1}); mesh Dice {:?}",
            dice.iter().map(|d| d.mesh).collect::<Vec<_>>()
        );
        for d in &dice {
            let m = d.mesh.unwrap_or(0.0);
            assert!(m > 0.8, "{side:?}: {} mesh Dice {m}", d.name);
        }
        centroid_x.push(x);
    }
    let [right, left] = [centroid_x[0], centroid_x[1]];
    assert!(right > seam && left < seam, "{right} / {left} about {seam}");
    assert!(
        ((right - seam) - (seam - left)).abs() < 2.0,
        "the meshes do not mirror each other: {right} / {left} about {seam}"
    );

    let heart = shipped_model(Organ::Heart, &device).unwrap();
    let e = burn::tensor::read_sync(reconstruct_async(
        &heart,
        &head,
        Region::Side(Side::Left),
        &device,
        &clock,
        &mut (),
    ))
    .err()
    .unwrap();
    assert!(
        matches!(e, ReconstructError::NotPaired(ref o) if o == "heart"),
        "{e}"
    );
}

/// The other shipped models: watertight parts, shared walls, and a mesh and a segmentation
/// that find the organ (mean Dice over parts).
#[test]
fn shipped_hippocampus_and_lungs_models_give_valid_meshes() {
    let _rng = crate::common::burn_rng_shared();
    let device = Device::flex();
    for (organ, min_mean_dice) in [(Organ::Hippocampus, 0.7), (Organ::Lungs, 0.75)] {
        let model = Model::from_bytes(default_weights(organ).unwrap(), &device).unwrap();
        let p = generate(organ, 1001, &PhantomOptions::default()).unwrap();
        let rec = reconstruct(&model, &p.image, &device).unwrap();
        let q = rec.mesh.quality();
        assert!(
            q.parts
                .iter()
                .all(|p| p.closed_and_oriented && p.vertex_manifold),
            "{organ:?}"
        );
        assert!(q.walls.iter().all(|w| w.shared), "{organ:?}: {:?}", q.walls);
        let seg = rec.segmentation_on_scan(&p.image);
        let dice = part_dice(&rec.mesh, &seg, &p.labels).unwrap();
        let mesh: Vec<f64> = dice.iter().map(|d| d.mesh.unwrap_or(0.0)).collect();
        let unet: Vec<f64> = dice.iter().map(|d| d.segmentation.unwrap_or(0.0)).collect();
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        println!(
            "{organ:?}: Dice mesh {mesh:.3?}, U-Net {unet:.3?}, self-intersecting pairs {}",
            q.self_intersecting_pairs
        );
        assert!(
            mean(&mesh) > min_mean_dice,
            "{organ:?}: mean mesh Dice {mesh:?}"
        );
        assert!(
            mean(&unet) > min_mean_dice,
            "{organ:?}: mean U-Net Dice {unet:?}"
        );
    }
}

/// `v` (stored RAS) re-stored with voxel axes pointing along `code` (nibabel's orientation
/// letters, e.g. "LPS", "PIR"): the voxels are reordered and the affine changed so every voxel
/// keeps its world position, as another scanner would have written the same anatomy.
fn restored<T: Copy>(v: &printmesh::volume::Volume<T>, code: &str) -> printmesh::volume::Volume<T> {
    let axis_of = |c: char| -> (usize, bool) {
        match c {
            'R' => (0, true),
            'L' => (0, false),
            'A' => (1, true),
            'P' => (1, false),
            'S' => (2, true),
            'I' => (2, false),
            _ => panic!("orientation letter {c}"),
        }
    };
    let axes: Vec<(usize, bool)> = code.chars().map(axis_of).collect();
    let dims: [usize; 3] = std::array::from_fn(|a| v.dims[axes[a].0]);
    let mut t = DMat4::ZERO;
    for (a, &(w, positive)) in axes.iter().enumerate() {
        let mut col = glam::DVec4::ZERO;
        col[w] = if positive { 1.0 } else { -1.0 };
        *t.col_mut(a) = col;
        if !positive {
            t.w_axis[w] += (v.dims[w] - 1) as f64;
        }
    }
    t.w_axis.w = 1.0;
    let mut data = Vec::with_capacity(v.data.len());
    for k in 0..dims[2] {
        for j in 0..dims[1] {
            for i in 0..dims[0] {
                let o = t.transform_point3(glam::DVec3::new(i as f64, j as f64, k as f64));
                data.push(v.get(o.x as usize, o.y as usize, o.z as usize));
            }
        }
    }
    printmesh::volume::Volume::new(dims, data, v.affine * t).unwrap()
}

/// The same phantom stored RAS, LPS, LAS and PIR gives the same mesh in the world (the
/// network grid follows the world's axes, not the voxels'), and the same segmentation voxel
/// for voxel once reordered back; in every storage order the RV lies right of the LV (+x).
#[test]
fn every_storage_order_gives_the_same_world_mesh() {
    let _rng = crate::common::burn_rng_shared();
    let device = Device::flex();
    let model = shipped_model(Organ::Heart, &device).unwrap();
    storage_orders_agree(&model, &device);
}

/// The same for the model's own two passes (no localiser), and for the previous kind of
/// model (the whole scan stretched onto the grid, one pass): the region the first pass finds,
/// its margin and the isotropic box are all placed in world millimetres, so they too ignore
/// storage order, as the stretched grid along RAS does.
#[test]
fn every_storage_order_gives_the_same_world_mesh_without_a_localiser_and_stretched() {
    let _rng = crate::common::burn_rng_shared();
    let device = Device::flex();
    let model = Model::from_bytes(default_weights(Organ::Heart).unwrap(), &device).unwrap();
    assert_eq!(model.meta.preprocessing.resampling, Resampling::Isotropic);
    assert_eq!(model.meta.preprocessing.crop, Crop::Labels);
    storage_orders_agree(&model, &device);
    let bytes = std::fs::read(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/results/heart/previous.safetensors"
    ))
    .unwrap();
    let previous = Model::from_bytes(&bytes, &device).unwrap();
    assert_eq!(previous.meta.preprocessing.resampling, Resampling::Stretch);
    storage_orders_agree(&previous, &device);
}

/// A first pass that marks a region far smaller or larger than the organ was in training
/// is reported as "not found", naming the sizes, instead of deforming the template into it.
#[test]
fn a_found_region_of_implausible_size_is_not_the_organ() {
    let _rng = crate::common::burn_rng_shared();
    let device = Device::flex();
    let mut model = Model::from_bytes(default_weights(Organ::Heart).unwrap(), &device).unwrap();
    model.meta.preprocessing.resampling = Resampling::Isotropic;
    model.meta.preprocessing.crop = Crop::Labels;
    let p = generate(Organ::Heart, 1000, &PhantomOptions::default()).unwrap();
    // Whatever region the first pass marks lies inside the scan (a few hundred mm at most):
    // plausible for a model whose training organs measured 1 mm to 10 m, not for one whose
    // organs all measured 10 to 20 m.
    let fov = p.image.spacing() * glam::DVec3::from_array(p.image.dims.map(|n| n as f64));
    model.meta.preprocessing.organ_size_mm = Some([1.0, 1e4]);
    reconstruct(&model, &p.image, &device).expect("a region of any sane size is accepted");
    model.meta.preprocessing.organ_size_mm = Some([1e4, 2e4]);
    match reconstruct(&model, &p.image, &device) {
        Err(e @ ReconstructError::RegionImplausible { size_mm, .. }) => {
            assert!(
                size_mm > 0.0 && size_mm <= fov.max_element() * 2.0,
                "{size_mm} mm, field of view {fov}"
            );
            let text = e.to_string();
            assert!(
                text.contains("was not found") && text.contains("--roi"),
                "{text}"
            );
            // What it marked comes with the error, on the scan's own grid, where the heart is:
            // what `--segmentation` writes for the user to overlay.
            let marked = e.marked().expect("the marks of the pass");
            assert_eq!((marked.dims, marked.affine), (p.image.dims, p.image.affine));
            let (mut heart, mut hits) = (0usize, 0usize);
            for (&m, &t) in marked.data.iter().zip(&p.labels.data) {
                heart += (t != 0) as usize;
                hits += (m != 0 && t != 0) as usize;
            }
            assert!(
                hits as f64 > 0.9 * heart as f64,
                "{hits} of the heart's {heart} voxels marked"
            );
        }
        other => panic!("expected RegionImplausible, got {:?}", other.map(|_| ())),
    }
}

/// A whole-view model that sees the hippocampus inside a whole head (a field of view it never
/// saw in training) deforms its template across the head: the mesh, far larger than any
/// hippocampus in training, is reported as "not found" instead of returned. The model is the
/// hippocampus model shipped before the one trained on Colin27 too (results/hippocampus/):
/// a whole-view model, its organ sizes recorded by models/stamp_organ_sizes.sh.
#[test]
fn a_mesh_far_larger_than_the_organ_is_not_the_organ() {
    let _rng = crate::common::burn_rng_shared();
    let device = Device::flex();
    let path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("results/hippocampus/previous.safetensors");
    let model = Model::from_bytes(&std::fs::read(path).unwrap(), &device).unwrap();
    assert_eq!(model.meta.preprocessing.crop, Crop::Full);
    let [_, largest] = model
        .meta
        .preprocessing
        .organ_size_mm
        .expect("recorded sizes");
    let head = PhantomOptions {
        context: 3.0,
        ..PhantomOptions::default()
    };
    let p = generate(Organ::Hippocampus, 1000, &head).unwrap();
    match reconstruct(&model, &p.image, &device) {
        Err(
            e @ ReconstructError::RegionImplausible {
                what: "mesh",
                size_mm,
                ..
            },
        ) => {
            assert!(size_mm > 2.0 * largest, "{size_mm} mm");
            assert!(e.to_string().contains("the mesh is"), "{e}");
            let marked = e.marked().expect("the segmentation the mesh came from");
            assert_eq!(marked.dims, p.image.dims);
        }
        other => panic!(
            "expected RegionImplausible for the mesh, got {:?}",
            other.map(|_| ())
        ),
    }
    // The same hippocampus filling the view, as in training, is reconstructed.
    let (image, _) = hippocampus(1000);
    reconstruct(&model, &image, &device).expect("a hippocampus filling the view");
}

fn storage_orders_agree(model: &Model, device: &Device) {
    let p = generate(Organ::Heart, 1000, &PhantomOptions::default()).unwrap();
    let reference = reconstruct(model, &p.image, device).unwrap();
    let reference_seg = reference.segmentation_on_scan(&p.image);
    let voxel = p.image.spacing().min_element();
    let centroid = |mesh: &printmesh::mesh::LabeledMesh, part: &str| -> glam::DVec3 {
        let id = mesh
            .classes
            .classes
            .iter()
            .position(|c| c.name == part)
            .unwrap() as u32;
        let mut sum = glam::DVec3::ZERO;
        let mut n = 0.0;
        for (t, &c) in mesh.triangles.iter().zip(&mesh.face_class) {
            if c == id {
                for &v in t {
                    sum += mesh.positions[v as usize].as_dvec3();
                    n += 1.0;
                }
            }
        }
        sum / n
    };
    for code in ["RAS", "LPS", "LAS", "PIR"] {
        let scan = restored(&p.image, code);
        let labels = restored(&p.labels, code);
        let rec = reconstruct(model, &scan, device).unwrap();
        assert_eq!(rec.mesh.triangles, reference.mesh.triangles, "{code}");
        let worst = rec
            .mesh
            .positions
            .iter()
            .zip(&reference.mesh.positions)
            .map(|(a, b)| a.distance(*b) as f64)
            .fold(0.0, f64::max);
        assert!(
            worst < 0.05 * voxel,
            "{code}: vertices up to {worst:.4} mm from the RAS mesh (voxel {voxel:.3} mm)"
        );
        let q = rec.mesh.quality();
        assert!(
            q.parts
                .iter()
                .all(|p| p.closed_and_oriented && p.volume > 0.0),
            "{code}"
        );
        let lv = centroid(&rec.mesh, "LV");
        let rv = centroid(&rec.mesh, "RV");
        assert!(
            rv.x > lv.x,
            "{code}: RV at x {:.1}, LV at x {:.1}",
            rv.x,
            lv.x
        );
        // The segmentation on the scan's own grid, compared voxel by voxel with the RAS one
        // after reordering it the same way (nearest-neighbour ties may fall either side).
        let seg = rec.segmentation_on_scan(&scan);
        assert_eq!((seg.dims, seg.affine), (scan.dims, scan.affine), "{code}");
        let expected = restored(&reference_seg, code);
        let differ = seg
            .data
            .iter()
            .zip(&expected.data)
            .filter(|(a, b)| a != b)
            .count();
        assert!(
            differ * 1000 <= seg.data.len(),
            "{code}: {differ} of {} segmentation voxels differ",
            seg.data.len()
        );
        let dice = part_dice(&rec.mesh, &seg, &labels).unwrap();
        let ref_dice = part_dice(&reference.mesh, &reference_seg, &p.labels).unwrap();
        for (d, r) in dice.iter().zip(&ref_dice) {
            let (m, rm) = (d.mesh.unwrap(), r.mesh.unwrap());
            assert!(
                (m - rm).abs() < 0.01,
                "{code} {}: mesh Dice {m:.3} vs RAS {rm:.3}",
                d.name
            );
        }
    }
}
