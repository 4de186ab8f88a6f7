//! The training loop on tiny configs: finite losses, overfitting one case, exact resume, and
//! config errors. Timings are printed (run with `--nocapture`), never asserted.
//!
//! The tests hold one lock: `Device::seed` may be process-global, and two trainers
//! initialising at once would interleave their random draws.

use std::path::Path;
use std::sync::Mutex;
use std::time::Instant;

use burn::tensor::Device;
use glam::DVec3;
use printmesh::template::{Organ, Template};
use printmesh::train::{
    Augmentation, LEARNING_CURVE, PreparedCase, StepLog, StepProgress, TrainConfig, TrainError,
    TrainObserver, Trainer, ValidationLog, WEIGHTS_FILE, load_case, prepare_case, train,
};
use printmesh::weights;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

static LOCK: Mutex<()> = Mutex::new(());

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
}

impl TrainObserver for Recorder {
    fn step(&mut self, row: &StepLog, progress: &StepProgress) {
        self.steps.push((row.clone(), *progress));
    }

    fn validation(&mut self, row: &ValidationLog) {
        self.validations.push(row.clone());
    }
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

#[test]
fn tiny_run_logs_finite_losses_validates_and_checkpoints() {
    let _g = LOCK.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = tiny(dir.path(), 3, 4);
    cfg.validation_cases = 1;
    cfg.validation_every = 2;
    let t0 = Instant::now();
    let mut heard = Recorder::default();
    let t = train(cfg, false, &mut heard).unwrap();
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
        "step,case,cross_entropy,dice,chamfer,edge,uniformity,normal,laplacian,total,seconds"
    ));
    for row in &rows {
        assert_eq!(row.len(), 11);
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

#[test]
fn augmentation_moves_image_labels_and_surface_together() {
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
    };
    let plain = prepare_case(&loaded, cfg.normalisation, &strong, None).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let moved = prepare_case(&loaded, cfg.normalisation, &strong, Some(&mut rng)).unwrap();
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
    let again = prepare_case(&loaded, cfg.normalisation, &strong, Some(&mut rng)).unwrap();
    assert_eq!(again.image, moved.image);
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
    let _g = LOCK.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = tiny(dir.path(), 1, 30);
    cfg.lr = 3e-3;
    let t0 = Instant::now();
    let t = train(cfg, false, &mut ()).unwrap();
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

#[test]
fn resume_continues_exactly() {
    let _g = LOCK.lock().unwrap_or_else(|e| e.into_inner());
    // No BURN_DEVICE: the restored Adam state is made on the training device itself (see
    // `RestoreOn` in src/train/mod.rs), never on burn's default device (wgpu, which panics
    // where there is no GPU adapter).
    let straight_dir = tempfile::tempdir().unwrap();
    let split_dir = tempfile::tempdir().unwrap();
    let straight = train(tiny(straight_dir.path(), 2, 4), false, &mut ()).unwrap();

    let first = train(tiny(split_dir.path(), 2, 2), false, &mut ()).unwrap();
    assert_eq!(first.step, 2);
    drop(first);
    let resumed = train(tiny(split_dir.path(), 2, 4), true, &mut ()).unwrap();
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
fn bad_configs_give_clear_errors() {
    let msg = |json: &str| TrainConfig::from_json(json).unwrap_err().to_string();
    // Every committed config parses; a template whose parts are not the organ's is refused.
    let root = env!("CARGO_MANIFEST_DIR");
    for path in [
        "models/heart.json",
        "models/hippocampus.json",
        "models/lungs.json",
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
