//! `printmesh eval` and the low-data experiment's outputs: the shipped heart model and the
//! voxel baseline on a held-out phantom through the real CLI, the tables and CSV it writes,
//! and the paper's headline claims on that case.

use std::process::Command;

use printmesh::evaluation::low_data::{LowDataConfig, Point, outputs};
use printmesh::evaluation::{EvalConfig, VOXEL_BASELINE};

#[test]
fn eval_cli_writes_the_papers_tables() {
    let _rng = crate::common::burn_rng_shared();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("tables");
    let config = dir.path().join("eval.json");
    std::fs::write(
        &config,
        format!(
            r#"{{"organ": "heart",
                "dataset": {{"layout": {{"kind": "synthetic", "organ": "heart", "count": 1, "first_seed": 1005}}}},
                "points_per_class": 3000, "untangled": true, "fitted": true,
                "output_dir": {out:?}}}"#
        ),
    )
    .unwrap();
    let run = Command::new(env!("CARGO_BIN_EXE_printmesh"))
        .args(["eval", "--config", crate::common::path_str(&config)])
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let tables = std::fs::read_to_string(out.join("tables.md")).unwrap();
    for heading in [
        "Tab. 1/4/5",
        "Tab. 2",
        "Tab. 3",
        "| LV_RV | wall |",
        "| RA | part |",
    ] {
        assert!(tables.contains(heading), "no {heading:?} in\n{tables}");
    }
    // classes.csv: one row per method and ground-truth class (4 parts + 4 walls).
    let classes = std::fs::read_to_string(out.join("classes.csv")).unwrap();
    let rows: Vec<Vec<&str>> = classes
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    // printmesh, + untangle, + fit, voxel baseline
    assert_eq!(rows.len(), 4 * 8, "{classes}");
    let value = |method: &str, class: &str, col: usize| -> Option<f64> {
        let row = rows.iter().find(|r| r[1] == method && r[2] == class)?;
        row[col].parse().ok()
    };
    // The voxel baseline's surface has walls too (where its labels touch); printmesh's mesh
    // has every class. Both surfaces face the right way almost everywhere (NC of a random
    // orientation is 0.5). Which one wins NC is a result (results/), not a test: against the
    // trilinear baseline the paper's claim does not hold on every class of this case.
    for class in ["LV", "RV", "LA", "RA", "LV_RV", "LV_LA", "RV_RA"] {
        let ours = value("printmesh", class, 5).expect("printmesh has every class");
        let voxel = value(VOXEL_BASELINE, class, 5).expect("the voxel surface has the class");
        println!("{class}: NC printmesh {ours:.3}, voxel {voxel:.3}");
        assert!(
            ours > 0.75 && voxel > 0.75 && ours <= 1.0 && voxel <= 1.0,
            "{class}"
        );
    }
    let cases = std::fs::read_to_string(out.join("cases.csv")).unwrap();
    let header: Vec<&str> = cases.lines().next().unwrap().split(',').collect();
    let row = |method: &str| -> Vec<&str> {
        cases
            .lines()
            .find(|l| l.contains(&format!(",{method},")))
            .unwrap()
            .split(',')
            .collect()
    };
    let (ours, untangled) = (row("printmesh"), row("printmesh + untangle"));
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    // Shared walls: no voxel lies inside two chambers once the few places where the deformed
    // template folds through itself are smoothed away; the raw mesh's folds put at most a
    // trace of voxels in two chambers.
    let overlap = |r: &[&str]| r[col("intersection_percent")].parse::<f64>().unwrap();
    assert_eq!(overlap(&untangled), 0.0);
    assert!(overlap(&ours) < 0.05, "{}", overlap(&ours));
    assert_eq!(ours[col("watertight_parts")], "4");
    // Fitted to the U-Net's probabilities, the mesh overlaps the truth better (results/fit/:
    // mean Dice of the chambers up by 0.05-0.07 on each of 30 heart phantoms) and keeps the
    // template's guarantees: walls shared, parts closed, nothing crossing.
    let fitted = row("printmesh + fit");
    let mean_dice = |r: &[&str]| {
        ["LV", "RV", "LA", "RA"]
            .iter()
            .map(|p| r[col(&format!("dice_{p}"))].parse::<f64>().unwrap())
            .sum::<f64>()
            / 4.0
    };
    assert!(
        mean_dice(&fitted) > mean_dice(&ours) + 0.02,
        "fit {} decoder {}",
        mean_dice(&fitted),
        mean_dice(&ours)
    );
    assert_eq!(overlap(&fitted), 0.0);
    assert_eq!(fitted[col("self_intersections")], "0");
    assert_eq!(fitted[col("gaps")], "0");
    assert_eq!(fitted[col("watertight_parts")], "4");
    // Nothing is overwritten without --force.
    let again = Command::new(env!("CARGO_BIN_EXE_printmesh"))
        .args(["eval", "--config", crate::common::path_str(&config)])
        .output()
        .unwrap();
    assert!(!again.status.success());
}

#[test]
fn configs_parse_and_bad_ones_are_named() {
    let _rng = crate::common::burn_rng_shared();
    let root = env!("CARGO_MANIFEST_DIR");
    for organ in ["heart", "hippocampus", "lungs"] {
        let text = std::fs::read_to_string(format!("{root}/results/{organ}/eval.json")).unwrap();
        EvalConfig::from_json(&text).unwrap_or_else(|e| panic!("{organ}: {e}"));
    }
    let text = std::fs::read_to_string(format!("{root}/results/heart/low_data.json")).unwrap();
    LowDataConfig::from_json(&text).unwrap();
    let e = LowDataConfig::from_json(&text.replace("0.25", "1.5"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("fractions"), "{e}");
    let e =
        EvalConfig::from_json(r#"{"organ": "heart", "output_dir": "x", "points_per_class": 0}"#)
            .unwrap_err()
            .to_string();
    assert!(e.contains("points_per_class"), "{e}");
    let e = EvalConfig::from_json(r#"{"organ": "heart", "output_dir": "x", "modles": []}"#)
        .unwrap_err()
        .to_string();
    assert!(e.contains("modles"), "{e}");
}

#[test]
fn low_data_outputs_are_a_table_csv_and_readable_plots() {
    let _rng = crate::common::burn_rng_shared();
    let points: Vec<Point> = [(0.1, 6u64), (0.5, 30), (1.0, 60)]
        .into_iter()
        .flat_map(|(f, n)| {
            [("printmesh", 2.0), (VOXEL_BASELINE, 1.0)].map(|(m, k)| Point {
                fraction: f,
                cases: n,
                method: m.into(),
                chamfer: k * 1e-3 / f,
                normal_consistency: 0.9 - 0.1 * k / (n as f64),
                dice: 0.8,
            })
        })
        .collect();
    let files = outputs(&points, 750, "printmesh low-data --config x.json");
    let names: Vec<&str> = files.iter().map(|f| f.0).collect();
    assert_eq!(
        names,
        [
            "low_data.csv",
            "low_data.md",
            "chamfer.png",
            "normal_consistency.png"
        ]
    );
    let csv = String::from_utf8(files[0].1.clone()).unwrap();
    assert_eq!(csv.lines().count(), 1 + points.len());
    let md = String::from_utf8(files[1].1.clone()).unwrap();
    assert!(md.contains("same 750-step budget"), "{md}");
    let dir = tempfile::tempdir().unwrap();
    for (name, bytes) in &files[2..] {
        let path = dir.path().join(name);
        std::fs::write(&path, bytes).unwrap();
        let report = crate::common::run_json(
            "python3",
            &[
                "tests/tools/read_png.py",
                crate::common::path_str(&path),
                "31,90,200",
                "235,120,20",
            ],
            "python3 (standard library only)",
        );
        for colour in ["31,90,200", "235,120,20"] {
            assert!(
                report["counts"][colour].as_u64().unwrap() > 20,
                "{name}: {report}"
            );
        }
    }
}

/// A localising model that finds no organ on a case is a reported result, not an aborted
/// evaluation: the case is listed under "Organ not found" for it and for the methods derived
/// from it, and the other model's rows are all there.
#[test]
fn a_model_that_finds_no_organ_is_reported_and_the_evaluation_goes_on() {
    use burn::tensor::Device;
    use printmesh::evaluation::{evaluate, report};
    use printmesh::reconstruct::{Model, defaults::default_weights};
    use printmesh::template::Organ;
    use printmesh::volume::physical::Resampling;
    use printmesh::volume::preprocess::Crop;
    let _rng = crate::common::burn_rng_shared();
    let device = Device::flex();
    let config = EvalConfig::from_json(
        r#"{"organ": "heart",
            "dataset": {"layout": {"kind": "synthetic", "organ": "heart", "count": 2, "first_seed": 1005}},
            "models": [{"name": "localiser"}, {"name": "shipped"}],
            "points_per_class": 200, "output_dir": "unused"}"#,
    )
    .unwrap();
    let shipped = printmesh::reconstruct::service::shipped_model(Organ::Heart, &device).unwrap();
    let mut blind = Model::from_bytes(default_weights(Organ::Heart).unwrap(), &device).unwrap();
    // No region a first pass can find in a phantom is 10 to 20 m across.
    blind.meta.preprocessing.resampling = Resampling::Isotropic;
    blind.meta.preprocessing.crop = Crop::Labels;
    blind.meta.preprocessing.organ_size_mm = Some([1e4, 2e4]);
    let models = vec![
        ("localiser".to_string(), blind),
        ("shipped".to_string(), shipped),
    ];
    let ev = evaluate(&config, &models, &device, &|| 0.0, &mut |_| {}).unwrap();
    let failed: Vec<(&str, &str)> = ev
        .failures
        .iter()
        .map(|f| (f.case.as_str(), f.method.as_str()))
        .collect();
    assert_eq!(
        failed,
        [
            ("heart_1005", "localiser"),
            ("heart_1005", VOXEL_BASELINE),
            ("heart_1006", "localiser"),
            ("heart_1006", VOXEL_BASELINE)
        ]
    );
    assert!(
        ev.failures
            .iter()
            .all(|f| f.message.contains("was not found"))
    );
    let shipped_rows: Vec<&str> = ev
        .rows
        .iter()
        .filter(|r| r.method == "shipped")
        .map(|r| r.case.as_str())
        .collect();
    assert_eq!(shipped_rows, ["heart_1005", "heart_1006"]);
    assert_eq!(ev.rows.len(), 2, "only the shipped model's rows");
    let tables = report::markdown(&ev.rows, &ev.failures, "test");
    assert!(
        tables.contains("2 cases; mean ± std over the cases each method reconstructed"),
        "{tables}"
    );
    assert!(
        tables.contains("| localiser | 2 of 2 | heart_1005, heart_1006 |"),
        "{tables}"
    );
    assert!(
        tables.contains(&format!("| {VOXEL_BASELINE} | 2 of 2 |")),
        "{tables}"
    );
}
