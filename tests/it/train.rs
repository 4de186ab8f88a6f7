//! The training loop on tiny configs: finite losses, overfitting one case, exact resume, a
//! new run refusing an old one (and `--force` removing only the run's files), `printmesh
//! train` killed at random moments resuming to the uninterrupted run, training on wgpu
//! following the CPU, and config errors. Timings are printed (run with `--nocapture`), never asserted.
//!
//! The tests hold one lock: `Device::seed` may be process-global, and two trainers
//! initialising at once would interleave their random draws.

use std::io::{BufRead, BufReader, Read};
use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use burn::tensor::Device;
use glam::DVec3;
use printmesh::template::{Organ, Template};
use printmesh::train::{
    Augmentation, Checkpoint, LEARNING_CURVE, PreparedCase, RUN_FILES, Start, StepLog,
    StepProgress, TrainConfig, TrainError, TrainObserver, Trainer, ValidationLog, View,
    WEIGHTS_FILE, load_case, prepare_case, train,
};
use printmesh::volume::physical::Resampling;
use printmesh::volume::preprocess::Crop;
use printmesh::weights;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Hippocampus phantoms on a 32³ grid, network grid 16³, one decoder stage, few points.
fn tiny(out: &Path, count: u64, steps: usize) -> TrainConfig {
    let json = format!(
        r#"{{
            "organ": "hippocampus",
            "dataset": {{ "layout": {{ "kind": "synthetic", "organ": "hippocampus",
                          "count": {count}, "options": {{ "grid": [32, 32, 32] }} }} }},
            "grid": [16, 16, 16],
            "template_level": 0,
            "decoder_stages": 1,
            "decoder_hidden": 16,
            "unet_levels": 2,
            "unet_base_channels": 4,
            "points_per_class": 64,
            "steps": {steps},
            "seed": 7,
            "output_dir": {out:?}
        }}"#
    );
    TrainConfig::from_json(&json).expect("tiny config parses")
}

/// Keeps everything a run reports.
#[derive(Default)]
struct Recorder {
    steps: Vec<(StepLog, StepProgress)>,
    validations: Vec<ValidationLog>,
    notes: Vec<String>,
}

impl TrainObserver for Recorder {
    fn step(&mut self, row: &StepLog, progress: &StepProgress) {
        self.steps.push((row.clone(), *progress));
    }

    fn validation(&mut self, row: &ValidationLog) {
        self.validations.push(row.clone());
    }

    fn note(&mut self, text: &str) {
        self.notes.push(text.to_string());
    }
}

/// The names in `dir`, sorted.
fn names_in(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

fn totals(log: &[StepLog]) -> Vec<f64> {
    log.iter().map(|r| r.losses.total).collect()
}

fn csv_rows(dir: &Path) -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(dir.join("train_log.csv")).unwrap();
    text.lines()
        .skip(1)
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect()
}

/// `extra_datasets` add training cases after the dataset's own, under prefixed ids (the
/// same seeds twice are two cases), and never a validation case; a wrong organ there is
/// named by its place in the list.
#[test]
fn extra_datasets_train_beside_the_dataset_and_never_validate() {
    let _rng = crate::common::burn_rng_exclusive();
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = tiny(dir.path(), 3, 8);
    cfg.validation_cases = 1;
    cfg.validation_every = 8;
    let extra = |organ: &str, count: u64| -> printmesh::dataset::DatasetConfig {
        serde_json::from_str(&format!(
            r#"{{"layout": {{"kind": "synthetic", "organ": "{organ}", "count": {count},
                 "options": {{"grid": [32, 32, 32], "context": 2.0}}}}}}"#
        ))
        .unwrap()
    };
    cfg.extra_datasets = vec![extra("hippocampus", 2)];
    let (train_cases, validation) = cfg.cases().unwrap();
    let ids = |cases: &[printmesh::dataset::Case]| -> Vec<String> {
        cases.iter().map(|c| c.id.clone()).collect()
    };
    assert_eq!(
        ids(&train_cases),
        [
            "hippocampus_0",
            "hippocampus_1",
            "extra1_hippocampus_0",
            "extra1_hippocampus_1"
        ]
    );
    assert_eq!(ids(&validation), ["hippocampus_2"]);
    // The extra cases are the phantoms of their own options, not the dataset's.
    let printmesh::dataset::CaseSource::Phantom { options, .. } = &train_cases[2].source else {
        panic!("a phantom case");
    };
    assert_eq!(options.context, 2.0);
    let back = TrainConfig::from_json(&cfg.to_json()).unwrap();
    assert_eq!(back.extra_datasets, cfg.extra_datasets);

    let t = train(cfg.clone(), Start::New, &mut Recorder::default()).unwrap();
    let trained: std::collections::BTreeSet<&str> = t.log.iter().map(|r| r.case.as_str()).collect();
    println!("cases trained on: {trained:?}");
    assert!(
        trained.iter().any(|c| c.starts_with("extra1_")),
        "{trained:?}"
    );
    assert!(!trained.contains("hippocampus_2"), "{trained:?}");
    assert_eq!(t.validation.last().map(|v| v.cases), Some(1));

    cfg.extra_datasets.push(extra("heart", 1));
    let err = cfg.validate().unwrap_err().to_string();
    assert!(
        err.contains("extra_datasets[1] is synthetic heart but organ is hippocampus"),
        "{err}"
    );
}

#[test]
fn tiny_run_logs_finite_losses_validates_and_checkpoints() {
    let _rng = crate::common::burn_rng_exclusive();
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = tiny(dir.path(), 3, 4);
    cfg.validation_cases = 1;
    cfg.validation_every = 2;
    let t0 = Instant::now();
    let mut heard = Recorder::default();
    let t = train(cfg, Start::New, &mut heard).unwrap();
    println!("4 steps in {:.1} s", t0.elapsed().as_secs_f64());
    assert_eq!(t.log.len(), 4);
    // The observer heard every step and validation as they were logged.
    let rows: Vec<StepLog> = heard.steps.iter().map(|(r, _)| r.clone()).collect();
    assert_eq!(rows, t.log);
    for (k, (_, p)) in heard.steps.iter().enumerate() {
        assert_eq!((p.completed, p.steps), (k + 1, 4), "{p:?}");
        assert!(p.seconds_per_step > 0.0 && p.eta_seconds >= 0.0, "{p:?}");
    }
    assert_eq!(heard.steps[3].1.eta_seconds, 0.0);
    assert_eq!(heard.validations, t.validation);
    for r in &t.log {
        println!("step {}: {:?} ({:.2} s)", r.step, r.losses, r.seconds);
        assert!(
            r.losses.as_array().iter().all(|v| v.is_finite()),
            "step {}: {:?}",
            r.step,
            r.losses
        );
        assert!(r.losses.chamfer > 0.0, "Chamfer is supervised");
    }
    let rows = csv_rows(dir.path());
    assert_eq!(rows.len(), 4);
    let header = std::fs::read_to_string(dir.path().join("train_log.csv")).unwrap();
    assert!(header.starts_with(
        "step,case,cross_entropy,dice,chamfer,edge,uniformity,normal,laplacian,junction,total,seconds"
    ));
    for row in &rows {
        assert_eq!(row.len(), 12);
        for v in &row[2..] {
            assert!(v.parse::<f64>().unwrap().is_finite());
        }
    }
    // The validation case is never trained on.
    let val_id = "hippocampus_2";
    assert!(t.log.iter().all(|r| r.case != val_id), "{:?}", t.log);
    assert_eq!(t.validation.len(), 2);
    assert!(t.validation.iter().all(|v| v.losses.total.is_finite()));
    let val = std::fs::read_to_string(dir.path().join("val_log.csv")).unwrap();
    assert_eq!(val.lines().count(), 3, "{val}");
    assert!(dir.path().join("checkpoint.pmck").is_file());
    assert!(dir.path().join("config.json").is_file());
    // No temporary checkpoint left behind.
    let names: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names.len(), 6, "{names:?}");
    // The learning curve reads as a PNG (CRCs, zlib) with the training (blue) and
    // validation (orange) curves drawn.
    let png = dir.path().join(LEARNING_CURVE);
    let report = crate::common::run_json(
        "python3",
        &[
            "tests/tools/read_png.py",
            crate::common::path_str(&png),
            "31,90,200",
            "235,120,20",
        ],
        "python3 (standard library only)",
    );
    assert_eq!(
        (report["width"].as_u64(), report["height"].as_u64()),
        (Some(800), Some(480))
    );
    for colour in ["31,90,200", "235,120,20"] {
        assert!(report["counts"][colour].as_u64().unwrap() > 20, "{report}");
    }
    // The run's weights file holds exactly the trained parameters, bit for bit, and says what
    // the network, template and preprocessing were.
    let bytes = std::fs::read(dir.path().join(WEIGHTS_FILE)).unwrap();
    let (meta, tensors) = weights::load(&bytes).unwrap();
    assert_eq!(meta, t.weights_meta());
    assert_eq!(meta.preprocessing.grid, [16, 16, 16]);
    assert_eq!(meta.preprocessing.resampling, Resampling::Isotropic);
    // The organ sizes recorded are the labels' boxes of the training cases, measured here
    // from the phantoms themselves.
    let sizes: Vec<f64> = t
        .config
        .dataset()
        .cases()
        .unwrap()
        .iter()
        .take(2)
        .map(|c| labels_box_mm(&c.load(&Default::default()).unwrap().1))
        .collect();
    let [lo, hi] = meta
        .preprocessing
        .organ_size_mm
        .expect("organ sizes recorded");
    let (want_lo, want_hi) = (sizes[0].min(sizes[1]), sizes[0].max(sizes[1]));
    // (stored rounded to 0.01 mm)
    assert!(
        (lo - want_lo).abs() <= 0.005 && (hi - want_hi).abs() <= 0.005,
        "{lo} {hi} vs {sizes:?}"
    );
    assert_eq!(
        meta.model.unet.classes, 3,
        "background + 2 hippocampus parts"
    );
    let trained = weights::module_tensors(&t.net).unwrap();
    assert_eq!(tensors.len(), trained.len());
    for (name, tensor) in &trained {
        let loaded = &tensors[name];
        assert_eq!(loaded.shape, tensor.shape, "{name}");
        let same = loaded
            .values
            .iter()
            .zip(&tensor.values)
            .all(|(a, b)| a.to_bits() == b.to_bits());
        assert!(same, "{name} differs after the round trip");
    }
    let (_, net) = weights::load_network(&bytes, &Device::flex()).unwrap();
    assert_eq!(weights::module_tensors(&net).unwrap(), trained);
}

/// Fraction of the ground-truth surface's vertices of part class `class` that lie on the
/// boundary of the resampled label `label`: within one grid voxel there is a voxel of the part
/// and one of something else.
fn on_label_boundary(p: &PreparedCase, class: u32, label: i64) -> f64 {
    let [nx, ny, nz] = p.grid.map(|n| n as i64);
    let at = |i: i64, j: i64, k: i64| {
        (i >= 0 && j >= 0 && k >= 0 && i < nx && j < ny && k < nz)
            .then(|| p.labels[(i + nx * (j + ny * k)) as usize])
    };
    let faces = p.surface.faces_of_class(class);
    let (mut hits, mut total) = (0usize, 0usize);
    for &f in &faces {
        let v = p.surface.corners(f as usize)[0];
        let g = (v.as_dvec3() + DVec3::ONE)
            * 0.5
            * DVec3::new(nx as f64 - 1.0, ny as f64 - 1.0, nz as f64 - 1.0);
        let c = g.round().as_i64vec3();
        let mut near = Vec::new();
        for dk in -1..=1 {
            for dj in -1..=1 {
                for di in -1..=1 {
                    near.extend(at(c.x + di, c.y + dj, c.z + dk));
                }
            }
        }
        total += 1;
        if near.contains(&label) && near.iter().any(|&l| l != label) {
            hits += 1;
        }
    }
    hits as f64 / total as f64
}

/// Largest side (mm) of the world box of a label volume's foreground voxel centres.
fn labels_box_mm(labels: &printmesh::volume::LabelVolume) -> f64 {
    let [nx, ny, _] = labels.dims;
    let (mut lo, mut hi) = (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY));
    for (i, &l) in labels.data.iter().enumerate() {
        if l != 0 {
            let v = DVec3::new(
                (i % nx) as f64,
                ((i / nx) % ny) as f64,
                (i / (nx * ny)) as f64,
            );
            let w = labels.affine.transform_point3(v);
            lo = lo.min(w);
            hi = hi.max(w);
        }
    }
    (hi - lo).max_element()
}

/// A `crop: labels` step on the full view sees the whole scan on an isotropic grid: the
/// grid's world box holds every voxel centre of the scan, its spacing is the same along x,
/// y and z, and the organ fills less of it than of the crop.
#[test]
fn a_full_view_shows_the_whole_scan_on_an_isotropic_grid() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = tiny(dir.path(), 1, 1);
    cfg.crop = Crop::Labels;
    let template = Template::preset(Organ::Hippocampus, 0).unwrap();
    let case = cfg.dataset().cases().unwrap().remove(0);
    let loaded = load_case(&case, &cfg, &template.mesh.classes).unwrap();
    let m = loaded.full_mapping.grid_to_world;
    let steps = [m.x_axis, m.y_axis, m.z_axis].map(|c| c.truncate());
    for (a, c) in steps.iter().enumerate() {
        // World-aligned: the grid's axis a is the world's axis a.
        assert!((c.length() - c[a].abs()).abs() < 1e-9, "axis {a}: {c:?}");
        assert!(
            (c.length() - steps[0].length()).abs() < 1e-9,
            "spacings {steps:?}"
        );
    }
    let n = DVec3::from_array(cfg.grid.map(|n| (n - 1) as f64));
    let (g0, g1) = (m.transform_point3(DVec3::ZERO), m.transform_point3(n));
    let (glo, ghi) = (g0.min(g1), g0.max(g1));
    let image = &loaded.image;
    for corner in 0..8 {
        let v = DVec3::from_array(std::array::from_fn(|a| {
            if corner >> a & 1 == 1 {
                (image.dims[a] - 1) as f64
            } else {
                0.0
            }
        }));
        let w = image.affine.transform_point3(v);
        assert!(
            w.cmpge(glo - 1e-9).all() && w.cmple(ghi + 1e-9).all(),
            "corner {w} outside"
        );
    }
    let foreground = |p: &PreparedCase| p.labels.iter().filter(|&&l| l != 0).count();
    let crop = prepare_case(&loaded, cfg.view(false), None).unwrap();
    let full = prepare_case(&loaded, cfg.view(true), None).unwrap();
    assert!(
        foreground(&full) * 2 < foreground(&crop),
        "full view {} organ voxels, crop {}",
        foreground(&full),
        foreground(&crop)
    );
    assert!((loaded.organ_size_mm - labels_box_mm(&loaded.labels)).abs() < 1e-9);
}

#[test]
fn augmentation_moves_image_labels_and_surface_together() {
    let _rng = crate::common::burn_rng_exclusive();
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = tiny(dir.path(), 1, 1);
    cfg.grid = [32, 32, 32];
    let template = Template::preset(Organ::Hippocampus, 0).unwrap();
    let case = cfg.dataset().cases().unwrap().remove(0);
    let loaded = load_case(&case, &cfg, &template.mesh.classes).unwrap();
    let strong = Augmentation {
        rotation_deg: 40.0,
        scale: 0.2,
        intensity: 0.3,
        shift: 0.15,
    };
    let view = View {
        augmentation: &strong,
        ..cfg.view(false)
    };
    let plain = prepare_case(&loaded, view, None).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let moved = prepare_case(&loaded, view, Some(&mut rng)).unwrap();
    assert_ne!(
        plain.labels, moved.labels,
        "the augmentation changed nothing"
    );
    for (label, class) in [(1i64, 0u32), (2, 1)] {
        for p in [&plain, &moved] {
            // The labels and the surface of a part describe the same solid however the grid
            // moved: the surface runs along the resampled labels' boundary.
            let fraction = on_label_boundary(p, class, label);
            println!("part {label}: {fraction}");
            assert!(
                fraction > 0.9,
                "part {label}: {fraction} of the surface on the boundary"
            );
        }
    }
    // The check has teeth: the unmoved surface does not fit the moved labels.
    let mut mixed = moved.clone();
    mixed.surface = plain.surface.clone();
    assert!(on_label_boundary(&mixed, 0, 1) < 0.8 && on_label_boundary(&mixed, 1, 2) < 0.8);
    // The parts did move on the grid.
    let changed = plain
        .labels
        .iter()
        .zip(&moved.labels)
        .filter(|(a, b)| a != b)
        .count();
    assert!(
        changed > plain.labels.len() / 50,
        "{changed} voxels changed"
    );
    // A second draw from the same seed is the same augmentation (reproducible runs).
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let again = prepare_case(&loaded, view, Some(&mut rng)).unwrap();
    assert_eq!(again.image, moved.image);
    // A shift alone translates the grid: every surface point moves by the same offset in
    // network coordinates, by at most the shift (±0.15 of the side is ±0.3 of [-1, 1]).
    let shift_only = Augmentation {
        shift: 0.15,
        ..Augmentation::default()
    };
    let shifted = prepare_case(
        &loaded,
        View {
            augmentation: &shift_only,
            ..view
        },
        Some(&mut ChaCha8Rng::seed_from_u64(4)),
    )
    .unwrap();
    let offset = shifted.surface.positions[0] - plain.surface.positions[0];
    assert!(offset.length() > 0.01 && offset.abs().max_element() <= 0.3 + 1e-4);
    for (a, b) in shifted
        .surface
        .positions
        .iter()
        .zip(&plain.surface.positions)
    {
        assert!((*a - *b - offset).length() < 1e-4, "not one translation");
    }
    assert!(
        strong.validate().is_ok()
            && Augmentation {
                scale: 0.9,
                ..strong
            }
            .validate()
            .unwrap_err()
            .to_string()
            .contains("augmentation.scale")
    );
}

#[test]
fn overfits_one_repeated_case() {
    let _rng = crate::common::burn_rng_exclusive();
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = tiny(dir.path(), 1, 30);
    cfg.lr = 3e-3;
    let t0 = Instant::now();
    let t = train(cfg, Start::New, &mut ()).unwrap();
    let secs = t0.elapsed().as_secs_f64();
    let tot = totals(&t.log);
    let first = &t.log[0].losses;
    let last = &t.log.last().unwrap().losses;
    println!("30 steps on one case in {secs:.1} s; totals {tot:.4?}");
    println!("step 0: {first:?}\nstep 29: {last:?}");
    assert!(t.log.iter().all(|r| r.case == t.log[0].case));
    let tail = tot[tot.len() - 3..].iter().sum::<f64>() / 3.0;
    assert!(
        tail < 0.9 * tot[0],
        "mean of the last 3 totals {tail} is not below 90% of step 0's {}",
        tot[0]
    );
}

/// With every mesh loss weight 0 the U-Net trains alone: its parameters move, the decoder's
/// stay at their initialisation, the log's mesh terms are 0, and the weights file says so.
/// Such weights refuse to give a mesh, and serve as a localiser.
#[test]
fn voxels_only_training_moves_the_unet_alone_and_its_weights_give_no_mesh() {
    let _rng = crate::common::burn_rng_exclusive();
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = tiny(dir.path(), 2, 4);
    cfg.lr = 1e-3;
    cfg.loss_weights = printmesh::loss::LossWeights {
        chamfer: 0.0,
        edge: 0.0,
        uniformity: 0.0,
        normal: 0.0,
        laplacian: 0.0,
        ..Default::default()
    };
    let mut t = Trainer::new(cfg).unwrap();
    let start = parameters(&t);
    t.run(&mut ()).unwrap();
    let end = parameters(&t);
    // `parameters` names the mesh decoder's `decoder.stages.…` (the U-Net has a `decoder` too).
    let (decoder, unet): (Vec<_>, Vec<_>) =
        start.keys().partition(|k| k.starts_with("decoder.stages."));
    assert!(!decoder.is_empty() && !unet.is_empty());
    let moved = |keys: &[&String]| {
        keys.iter()
            .flat_map(|k| start[*k].values.iter().zip(&end[*k].values))
            .map(|(a, b)| f64::from(a - b).abs())
            .fold(0.0, f64::max)
    };
    assert!(moved(&unet) > 0.0, "the U-Net did not train");
    assert_eq!(moved(&decoder), 0.0, "the decoder trained");
    for row in &t.log {
        let l = &row.losses;
        assert!(l.cross_entropy > 0.0 && l.dice > 0.0, "{l:?}");
        assert_eq!(
            [
                l.chamfer,
                l.edge,
                l.uniformity,
                l.normal,
                l.laplacian,
                l.junction
            ],
            [0.0; 6],
            "step {}",
            row.step
        );
        assert!(
            (l.total - l.cross_entropy - l.dice).abs() < 1e-6 * l.total,
            "{l:?}"
        );
    }
    let bytes = std::fs::read(dir.path().join(WEIGHTS_FILE)).unwrap();
    let device = Device::flex();
    let model = printmesh::reconstruct::Model::from_bytes(&bytes, &device).unwrap();
    assert!(!model.meta.model.mesh_trained);
    let p = printmesh::phantom::generate(Organ::Hippocampus, 5, &Default::default()).unwrap();
    let Err(e) = printmesh::reconstruct::reconstruct(&model, &p.image, &device) else {
        panic!("weights trained for voxels only gave a mesh");
    };
    assert!(e.to_string().contains("voxels only"), "{e}");
    // Its segmentation alone it gives: on the scan's grid, labels of its parts.
    let seg = printmesh::reconstruct::voxel_segmentation(&model, &p.image, &device).unwrap();
    assert_eq!((seg.dims, seg.affine), (p.image.dims, p.image.affine));
    assert!(seg.data.iter().all(|&l| l <= 2));
    // `printmesh eval` scores it as a voxel result; the derived methods (the voxel baseline)
    // still come from the first mesh model, listed after it.
    let eval_dir = tempfile::tempdir().unwrap();
    let config = printmesh::evaluation::EvalConfig::from_json(&format!(
        r#"{{"organ": "hippocampus", "points_per_class": 500, "output_dir": {:?},
            "dataset": {{"layout": {{"kind": "synthetic", "organ": "hippocampus", "count": 1, "first_seed": 1001}}}}}}"#,
        eval_dir.path()
    ))
    .unwrap();
    let models = vec![
        (
            "plain U-Net".to_string(),
            printmesh::reconstruct::Model::from_bytes(&bytes, &device).unwrap(),
        ),
        (
            "printmesh".to_string(),
            printmesh::reconstruct::service::shipped_model(Organ::Hippocampus, &device).unwrap(),
        ),
    ];
    let ev =
        printmesh::evaluation::evaluate(&config, &models, &device, &|| 0.0, &mut |_| {}).unwrap();
    // The 4-step U-Net marks far more than a hippocampus on this case: a result the
    // evaluation records under its name, as it does for a mesh model that misses.
    let scored: Vec<&str> = ev.rows.iter().map(|r| r.method.as_str()).collect();
    let missed: Vec<&str> = ev.failures.iter().map(|f| f.method.as_str()).collect();
    assert_eq!(
        (scored.as_slice(), missed.as_slice()),
        (
            ["printmesh", printmesh::evaluation::VOXEL_BASELINE].as_slice(),
            ["plain U-Net"].as_slice()
        ),
        "{:?}",
        ev.failures
    );
    assert!(
        ev.failures[0].message.contains("was not found"),
        "{:?}",
        ev.failures
    );
    // The voxel baseline is the shipped model's (good), not the plain U-Net's.
    let d: Vec<f64> = ev.rows[1].metrics.dice.iter().flatten().copied().collect();
    let mean = d.iter().sum::<f64>() / d.len() as f64;
    assert!(d.len() == 2 && mean > 0.7, "{d:?}");
    // It is accepted as the localiser of a model of the same organ.
    let shipped = printmesh::reconstruct::service::shipped_model(Organ::Hippocampus, &device)
        .unwrap()
        .with_localiser(printmesh::reconstruct::Model::from_bytes(&bytes, &device).unwrap());
    assert!(shipped.is_ok(), "{:?}", shipped.err());
}

/// Every float parameter of the trainer's network, by name.
fn parameters(t: &Trainer) -> weights::TensorMap {
    let mut all = weights::module_tensors(&t.net.unet).unwrap();
    for (name, v) in weights::module_tensors(&t.net.decoder).unwrap() {
        all.insert(format!("decoder.{name}"), v);
    }
    all
}

/// ‖a − b‖₂ over all parameters.
fn distance(a: &weights::TensorMap, b: &weights::TensorMap) -> f64 {
    assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>());
    a.values()
        .zip(b.values())
        .flat_map(|(x, y)| x.values.iter().zip(&y.values))
        .map(|(x, y)| f64::from(x - y).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// Training on wgpu (lavapipe in CI, which tests/run.sh installs, or a GPU) follows the CPU run:
/// the same initial network, the same losses at every step, and after the steps weights much
/// closer to the CPU's than either is to the start (a wrong gradient on either backend moves
/// the weights elsewhere by about one update).
#[test]
fn wgpu_training_matches_flex() {
    let _rng = crate::common::burn_rng_exclusive();
    use burn::tensor::DeviceKind;
    let steps = 3;
    let run = |device: Device| {
        let dir = tempfile::tempdir().unwrap();
        let mut cfg = tiny(dir.path(), 2, steps);
        cfg.lr = 1e-3;
        let mut t = Trainer::new_on(cfg, device).unwrap();
        let start = parameters(&t);
        let t0 = Instant::now();
        t.run(&mut ()).unwrap();
        (
            start,
            parameters(&t),
            t.log.clone(),
            t0.elapsed().as_secs_f64(),
        )
    };
    let (cpu_start, cpu_end, cpu_log, cpu_s) = run(Device::flex().autodiff());
    let (gpu_start, gpu_end, gpu_log, gpu_s) =
        run(Device::wgpu(DeviceKind::DefaultDevice).autodiff());
    assert_eq!(
        distance(&cpu_start, &gpu_start),
        0.0,
        "the same initial network"
    );
    let moved = distance(&cpu_start, &cpu_end);
    let apart = distance(&cpu_end, &gpu_end);
    println!(
        "{steps} steps: flex {cpu_s:.1} s, wgpu {gpu_s:.1} s; weights moved {moved:.3e}, \
         wgpu vs flex {apart:.3e}"
    );
    for (c, g) in cpu_log.iter().zip(&gpu_log) {
        assert_eq!(c.case, g.case);
        let (a, b) = (c.losses.as_array(), g.losses.as_array());
        println!("step {}: flex {:?}\n        wgpu {:?}", c.step, a, b);
        for (x, y) in a.iter().zip(&b) {
            assert!(
                (x - y).abs() <= 1e-3 * x.abs().max(1e-3),
                "step {}: flex {a:?} vs wgpu {b:?}",
                c.step
            );
        }
    }
    assert_eq!(gpu_log.len(), steps);
    assert!(
        moved > 0.0 && apart < 0.02 * moved,
        "moved {moved:e}, apart {apart:e}"
    );
}

#[test]
fn resume_continues_exactly() {
    let _rng = crate::common::burn_rng_exclusive();
    // No BURN_DEVICE: the restored Adam state is made on the training device itself (see
    // `RestoreOn` in src/train/mod.rs), never on burn's default device (wgpu, which panics
    // where there is no GPU adapter).
    let straight_dir = tempfile::tempdir().unwrap();
    let split_dir = tempfile::tempdir().unwrap();
    let straight = train(tiny(straight_dir.path(), 2, 4), Start::New, &mut ()).unwrap();

    let first = train(tiny(split_dir.path(), 2, 2), Start::New, &mut ()).unwrap();
    assert_eq!(first.step, 2);
    drop(first);
    // What a kill leaves: a row cut short mid-append and a temporary checkpoint.
    let log = split_dir.path().join("train_log.csv");
    let mut text = std::fs::read_to_string(&log).unwrap();
    text.push_str("2,hippocampus_1,1.7e0,8.5");
    std::fs::write(&log, text).unwrap();
    let temp = split_dir.path().join(".checkpoint.pmck.Ab12Cd.tmp");
    std::fs::write(&temp, b"half a checkpoint").unwrap();
    let mut heard = Recorder::default();
    let resumed = train(tiny(split_dir.path(), 2, 4), Start::Resume, &mut heard).unwrap();
    println!("notes: {:?}", heard.notes);
    assert!(
        heard.notes.iter().any(|n| n.contains("torn last line")),
        "{:?}",
        heard.notes
    );
    assert!(
        heard
            .notes
            .iter()
            .any(|n| n.contains(".checkpoint.pmck.Ab12Cd.tmp")),
        "{:?}",
        heard.notes
    );
    assert!(!temp.exists());
    assert_eq!(
        resumed.log.len(),
        2,
        "only steps 2 and 3 run after the resume"
    );

    let a = csv_rows(straight_dir.path());
    let b = csv_rows(split_dir.path());
    assert_eq!(a.len(), 4);
    assert_eq!(b.len(), 4, "the resumed log continues the first one");
    for (ra, rb) in a.iter().zip(&b) {
        println!("straight {:?}\nresumed  {:?}", &ra[..10], &rb[..10]);
        // step, case and every loss term; the seconds column differs.
        assert_eq!(ra[..10], rb[..10]);
    }
    for (x, y) in straight.log[2..].iter().zip(&resumed.log) {
        assert_eq!(x.step, y.step);
        for (p, q) in x.losses.as_array().iter().zip(y.losses.as_array()) {
            assert!((p - q).abs() <= 1e-6 * p.abs().max(1.0), "{x:?} vs {y:?}");
        }
    }
    println!(
        "resume: max |Δ| over steps 2-3 = {:e}",
        straight.log[2..]
            .iter()
            .zip(&resumed.log)
            .flat_map(|(x, y)| x
                .losses
                .as_array()
                .into_iter()
                .zip(y.losses.as_array())
                .map(|(p, q)| (p - q).abs()))
            .fold(0.0, f64::max)
    );

    // A changed network cannot resume from that checkpoint.
    let mut other = tiny(split_dir.path(), 2, 6);
    other.unet_base_channels = 8;
    let err = Trainer::resume(other).err().expect("refused");
    assert!(matches!(err, TrainError::Resume(_)), "{err}");
}

#[test]
fn a_new_run_refuses_an_old_one_and_force_removes_only_its_files() {
    let _rng = crate::common::burn_rng_exclusive();
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("notes.txt"), b"the user's own file").unwrap();
    drop(train(tiny(d, 2, 2), Start::New, &mut ()).unwrap());
    let mut run: Vec<String> = RUN_FILES.iter().map(|f| f.to_string()).collect();
    run.retain(|f| f != "val_log.csv"); // no validation in this run
    let mut expected = run.clone();
    expected.push("notes.txt".into());
    expected.sort();
    assert_eq!(names_in(d), expected);

    // Without --resume or --force: refused before anything is touched, naming the folder,
    // what is there and both flags.
    let before: Vec<Vec<u8>> = run
        .iter()
        .map(|f| std::fs::read(d.join(f)).unwrap())
        .collect();
    let err = train(tiny(d, 2, 3), Start::New, &mut ())
        .err()
        .expect("refused");
    let msg = err.to_string();
    println!("{msg}");
    assert!(matches!(err, TrainError::RunExists { .. }), "{msg}");
    for part in [
        &d.display().to_string(),
        "checkpoint.pmck",
        "model.safetensors",
        "train_log.csv",
        "config.json",
        "--resume",
        "--force",
    ] {
        assert!(msg.contains(part), "{part:?} not in {msg}");
    }
    let after: Vec<Vec<u8>> = run
        .iter()
        .map(|f| std::fs::read(d.join(f)).unwrap())
        .collect();
    assert!(before == after, "a refused run changed the old one");

    // --force: the old run's files go, the user's stays, and the new run is a fresh one.
    let mut heard = Recorder::default();
    let t = train(tiny(d, 2, 2), Start::Force, &mut heard).unwrap();
    assert_eq!(t.log.len(), 2);
    assert_eq!(
        heard.notes.iter().filter(|n| n.contains("--force")).count(),
        5
    );
    assert_eq!(names_in(d), expected);
    let steps: Vec<String> = csv_rows(d).iter().map(|r| r[0].clone()).collect();
    assert_eq!(steps, ["0", "1"], "one run in the log, not two");
    assert_eq!(
        std::fs::read_to_string(d.join("notes.txt")).unwrap(),
        "the user's own file"
    );
    drop(t);

    // A run killed before its first checkpoint (here: the checkpoint removed) resumes from
    // step 0, its log rows once each.
    std::fs::remove_file(d.join("checkpoint.pmck")).unwrap();
    let mut heard = Recorder::default();
    let t = train(tiny(d, 2, 2), Start::Resume, &mut heard).unwrap();
    assert_eq!(t.log.len(), 2);
    assert!(
        heard.notes.iter().any(|n| n.contains("from step 0")),
        "{:?}",
        heard.notes
    );
    assert_eq!(csv_rows(d).len(), 2);
}

/// One launch of `printmesh train` and how it ended.
struct Launch {
    resumed: bool,
    killed: bool,
    /// When the kill was sent, seconds after the launch.
    at: f64,
    stderr: String,
}

/// When a launch is killed.
#[derive(Clone, Copy, Debug)]
enum Kill {
    /// This long after the first step line whose step is a checkpoint step, i.e. while the
    /// run writes that checkpoint, its weights and its learning curve.
    InCheckpoint(Duration),
    /// This long after the launch.
    After(Duration),
    /// Never: the launch runs to the end.
    Never,
}

/// Runs `printmesh train --config cfg` (with `--resume` when the folder already holds a
/// run), killing it (SIGKILL) as `kill` says.
fn launch(cfg: &Path, run_dir: &Path, kill: Kill) -> Launch {
    let resumed = !printmesh::train::run_files(run_dir).is_empty();
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_printmesh"));
    cmd.args(["train", "--config", crate::common::path_str(cfg)]);
    if resumed {
        cmd.arg("--resume");
    }
    let start = Instant::now();
    let mut child = cmd
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("printmesh");
    let (tx, rx) = mpsc::channel::<String>();
    let stdout = child.stdout.take().unwrap();
    let reader = std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            let _ = tx.send(line);
        }
    });
    let mut stderr = child.stderr.take().unwrap();
    let err_reader = std::thread::spawn(move || {
        let mut text = String::new();
        let _ = stderr.read_to_string(&mut text);
        text
    });
    let mut at = f64::NAN;
    let mut send_kill = |child: &mut std::process::Child, delay: Duration| {
        std::thread::sleep(delay);
        at = start.elapsed().as_secs_f64();
        let _ = child.kill();
    };
    match kill {
        Kill::InCheckpoint(delay) => {
            // "step k/N ..." with k a multiple of checkpoint_every (2).
            let checkpoint_step = |l: &str| {
                l.strip_prefix("step ")
                    .and_then(|r| r.split('/').next())
                    .and_then(|k| k.parse::<usize>().ok())
                    .is_some_and(|k| k % 2 == 0)
            };
            if rx.iter().any(|l| checkpoint_step(&l)) {
                send_kill(&mut child, delay);
            }
        }
        Kill::After(delay) => send_kill(&mut child, delay),
        Kill::Never => {}
    }
    let status = child.wait().unwrap();
    reader.join().unwrap();
    let stderr = err_reader.join().unwrap();
    use std::os::unix::process::ExitStatusExt;
    let killed = status.signal() == Some(9);
    assert!(killed || status.success(), "{status}: {stderr}");
    Launch {
        resumed,
        killed,
        at,
        stderr,
    }
}

/// A run resumed after most of its cases were met, or after it finished, has loaded few of its
/// cases or none: its weights file still records the organ sizes of all of them (the
/// localiser's size check reads them), byte for byte as the uninterrupted run's.
#[test]
fn resumed_runs_keep_the_organ_sizes_of_cases_met_before_the_resume() {
    let _rng = crate::common::burn_rng_exclusive();
    let root = tempfile::tempdir().unwrap();
    let straight = root.path().join("straight");
    Trainer::new(tiny(&straight, 4, 6))
        .unwrap()
        .run(&mut ())
        .unwrap();
    let want = std::fs::read(straight.join(WEIGHTS_FILE)).unwrap();
    let sizes = |bytes: &[u8]| {
        let model = printmesh::reconstruct::Model::from_bytes(bytes, &Device::flex()).unwrap();
        model.meta.preprocessing.organ_size_mm
    };
    let range = sizes(&want).expect("the run records its organ sizes");
    assert!(
        range[0] < range[1],
        "{range:?}: several cases of different sizes"
    );
    let resumed = root.path().join("resumed");
    Trainer::new(tiny(&resumed, 4, 5))
        .unwrap()
        .run(&mut ())
        .unwrap();
    for steps in [6, 6] {
        // The last step, then again on the finished run.
        let mut t = Trainer::resume(tiny(&resumed, 4, steps)).unwrap();
        t.run(&mut ()).unwrap();
        let got = std::fs::read(resumed.join(WEIGHTS_FILE)).unwrap();
        assert_eq!(sizes(&got), Some(range), "after resuming to {steps}");
        assert!(
            got == want,
            "the weights differ from the uninterrupted run's"
        );
    }
}

#[test]
fn killed_at_random_moments_a_run_resumes_to_the_uninterrupted_one() {
    let _rng = crate::common::burn_rng_exclusive();
    // Child processes: the lock only keeps the other training tests off the two cores, so
    // the delays mean what they say.
    let t0 = Instant::now();
    let root = tempfile::tempdir().unwrap();
    let config = |name: &str| {
        let out = root.path().join(name);
        let mut cfg = tiny(&out, 3, 12);
        cfg.checkpoint_every = 2;
        cfg.validation_every = 3;
        cfg.validation_cases = 1;
        let path = root.path().join(format!("{name}.json"));
        std::fs::write(&path, cfg.to_json()).unwrap();
        (path, out)
    };
    let (straight_cfg, straight) = config("straight");
    let (killed_cfg, killed) = config("killed");

    // The uninterrupted run sets the time scale of the kills.
    let clock = Instant::now();
    let reference = launch(&straight_cfg, &straight, Kill::Never);
    let whole = clock.elapsed();
    assert!(!reference.resumed && !reference.killed);
    println!("uninterrupted: {:.2} s", whole.as_secs_f64());

    // 12 kills from a seeded RNG: 3 while the run writes a checkpoint (the first of them
    // while it writes its very first), then 9 at a uniform moment of what is left of the run
    // (startup included), then one launch that runs to the end.
    let mut rng = ChaCha8Rng::seed_from_u64(15);
    let mut kills: Vec<Kill> = (0..3)
        .map(|_| Kill::InCheckpoint(Duration::from_micros(rng.random_range(0..3000))))
        .collect();
    kills.extend((0..9).map(|_| Kill::After(Duration::ZERO)));
    kills.push(Kill::Never);
    let mut launches = Vec::new();
    let (mut mid_write, mut before_first) = (0, 0);
    for mut kill in kills {
        if let Kill::After(_) = kill {
            let done = Checkpoint::read(&killed.join("checkpoint.pmck"))
                .map(|c| c.header.step)
                .unwrap_or(0);
            let left = whole.mul_f64((12 - done) as f64 / 12.0);
            kill = Kill::After(left.mul_f64(rng.random_range(0.0..1.0)));
        }
        let l = launch(&killed_cfg, &killed, kill);
        let step = Checkpoint::read(&killed.join("checkpoint.pmck"))
            .map(|c| c.header.step.to_string())
            .unwrap_or_else(|_| "none".into());
        let temps: Vec<String> = names_in(&killed)
            .into_iter()
            .filter(|n| n.ends_with(".tmp"))
            .collect();
        mid_write += usize::from(!temps.is_empty());
        before_first += usize::from(l.killed && step == "none");
        println!(
            "launch {} ({}): {kill:?}, {} at {:.3} s; checkpoint at step {step}; temporary \
             files {temps:?}; notes {:?}",
            launches.len(),
            if l.resumed { "--resume" } else { "new" },
            if l.killed { "killed" } else { "finished" },
            l.at,
            l.stderr
                .lines()
                .filter(|n| n.starts_with("note:"))
                .collect::<Vec<_>>()
        );
        launches.push(l);
    }
    let made = launches.iter().filter(|l| l.killed).count();
    println!(
        "{made} kills ({mid_write} mid-write, {before_first} before the first checkpoint was \
         in place), {} launches, {:.1} s in all",
        launches.len(),
        t0.elapsed().as_secs_f64()
    );
    assert!(
        made >= 8,
        "only {made} of the 12 kills hit a running launch"
    );
    assert!(!launches.last().unwrap().killed);

    // Nothing lost, nothing twice, nothing left over.
    let mut files: Vec<String> = RUN_FILES.iter().map(|f| f.to_string()).collect();
    files.sort();
    assert_eq!(names_in(&killed), files, "no temporary file is left behind");
    let a = csv_rows(&straight);
    let b = csv_rows(&killed);
    let steps: Vec<String> = b.iter().map(|r| r[0].clone()).collect();
    assert_eq!(steps, (0..12).map(|s| s.to_string()).collect::<Vec<_>>());
    for (ra, rb) in a.iter().zip(&b) {
        // step, case, every loss term and the total, bit for bit ({:e} prints the shortest
        // exact form); only the seconds differ.
        assert_eq!(ra[..ra.len() - 1], rb[..rb.len() - 1]);
    }
    for file in ["val_log.csv", "model.safetensors", "learning_curve.png"] {
        let x = std::fs::read(straight.join(file)).unwrap();
        let y = std::fs::read(killed.join(file)).unwrap();
        assert!(x == y, "{file} differs from the uninterrupted run's");
    }
    let val = std::fs::read_to_string(killed.join("val_log.csv")).unwrap();
    assert_eq!(
        val.lines().count(),
        1 + 4,
        "validations at steps 3, 6, 9, 12: {val}"
    );
    let (x, y) = (
        Checkpoint::read(&straight.join("checkpoint.pmck")).unwrap(),
        Checkpoint::read(&killed.join("checkpoint.pmck")).unwrap(),
    );
    assert_eq!(x.header.step, 12);
    assert_eq!(
        (
            &x.header.rng_seed,
            x.header.rng_stream,
            &x.header.rng_word_pos
        ),
        (
            &y.header.rng_seed,
            y.header.rng_stream,
            &y.header.rng_word_pos
        )
    );
    // The records' bytes hold random parameter ids, so they differ even between two
    // uninterrupted runs; the weights file above compares the network, and the last launch
    // started from a restored Adam state.
    let mut saved =
        TrainConfig::from_json(&std::fs::read_to_string(killed.join("config.json")).unwrap())
            .unwrap();
    saved.output_dir = straight.clone();
    assert_eq!(saved, x.header.config);
}

#[test]
fn bad_configs_give_clear_errors() {
    let _rng = crate::common::burn_rng_exclusive();
    let msg = |json: &str| TrainConfig::from_json(json).unwrap_err().to_string();
    // Every committed config parses; a template whose parts are not the organ's is refused.
    let root = env!("CARGO_MANIFEST_DIR");
    for path in [
        "models/heart.json",
        "models/heart_localiser.json",
        "models/hippocampus.json",
        "models/hippocampus_localiser.json",
        "models/lungs.json",
        "results/hippocampus/colin27/mixed16.train.json",
        "results/heart/independent.train.json",
        "results/heart/no_walls.train.json",
    ] {
        let text = std::fs::read_to_string(Path::new(root).join(path)).unwrap();
        TrainConfig::from_json(&text).unwrap_or_else(|e| panic!("{path}: {e}"));
    }
    let text =
        std::fs::read_to_string(Path::new(root).join("results/heart/independent.train.json"))
            .unwrap()
            .replace("\"RA\"", "\"RightAtrium\"");
    let e = msg(&text);
    assert!(
        e.contains("template parts") && e.contains("RightAtrium"),
        "{e}"
    );
    let unknown = msg(r#"{"organ": "heart", "steps": 1, "output_dir": "x", "stpes": 3}"#);
    assert!(unknown.contains("unknown field `stpes`"), "{unknown}");
    let missing = msg(r#"{"organ": "heart", "output_dir": "x"}"#);
    assert!(missing.contains("missing field `steps`"), "{missing}");
    let organ = msg(r#"{"organ": "liver", "steps": 1, "output_dir": "x"}"#);
    assert!(organ.contains("liver"), "{organ}");
    let grid = msg(r#"{"organ": "heart", "steps": 1, "output_dir": "x", "grid": [30, 32, 32]}"#);
    assert!(
        grid.contains("divisible by 2^(unet_levels-1) = 4"),
        "{grid}"
    );
    let huge = msg(r#"{"organ": "heart", "steps": 1, "output_dir": "x",
            "grid": [1024, 1024, 1024], "unet_base_channels": 64}"#);
    assert!(huge.contains("MAX_GRID_VOXEL_CHANNELS"), "{huge}");
    let fraction =
        msg(r#"{"organ": "heart", "steps": 1, "output_dir": "x", "full_view_fraction": 1.5}"#);
    assert!(fraction.contains("full_view_fraction = 1.5"), "{fraction}");
    let window = msg(r#"{"organ": "heart", "steps": 1, "output_dir": "x",
            "normalisation": {"kind": "window", "lo": 600, "hi": -200}}"#);
    assert!(window.contains("window [600, -200]"), "{window}");
    let lr = msg(r#"{"organ": "heart", "steps": 1, "output_dir": "x", "lr": -1}"#);
    assert!(lr.contains("lr = -1"), "{lr}");
    let mismatch = msg(r#"{"organ": "heart", "steps": 1, "output_dir": "x",
            "dataset": {"layout": {"kind": "synthetic", "organ": "lungs", "count": 2}}}"#);
    assert!(
        mismatch.contains("synthetic lungs but organ is heart"),
        "{mismatch}"
    );
    for m in [&unknown, &grid, &lr, &mismatch] {
        assert!(m.starts_with("training config is not valid"), "{m}");
    }
    // Resuming with no checkpoint says where it looked.
    let dir = tempfile::tempdir().unwrap();
    let cfg = tiny(dir.path(), 1, 1);
    let err = Trainer::resume(cfg)
        .err()
        .expect("no checkpoint")
        .to_string();
    assert!(err.contains("checkpoint.pmck"), "{err}");
}

/// The cosine decay: `lr` at step 0, the mean of the two rates half way, `final_lr` at its
/// end and after (cos 0 = 1, cos π/2 = 0, cos π = −1); bad decays are refused by name.
#[test]
fn learning_rate_decays_on_a_cosine_and_holds() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = tiny(dir.path(), 4, 10);
    config.lr = 1e-3;
    assert_eq!(config.lr_at(0), 1e-3);
    assert_eq!(config.lr_at(500), 1e-3, "no decay: a constant rate");
    config.lr_decay = Some(printmesh::train::LrDecay {
        final_lr: 1e-4,
        steps: 100,
    });
    assert!((config.lr_at(0) - 1e-3).abs() < 1e-15);
    assert!((config.lr_at(50) - 5.5e-4).abs() < 1e-12);
    assert!(config.lr_at(25) > config.lr_at(50) && config.lr_at(50) > config.lr_at(75));
    assert!((config.lr_at(100) - 1e-4).abs() < 1e-15);
    assert!((config.lr_at(7000) - 1e-4).abs() < 1e-15);
    config.validate().expect("a valid decay");
    for (final_lr, steps) in [(2e-3, 100), (0.0, 100), (f64::NAN, 100), (1e-4, 0)] {
        config.lr_decay = Some(printmesh::train::LrDecay { final_lr, steps });
        let e = config.validate().unwrap_err().to_string();
        assert!(e.contains("lr_decay"), "{e}");
    }
}
