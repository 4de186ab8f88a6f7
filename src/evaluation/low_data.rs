//! The low-data experiment: the same training config on 10%, 25%, 50%, 100% (or any
//! fractions) of its training cases with a fixed step budget, each model evaluated on the
//! held-out cases against the voxel baseline of its own U-Net. Writes `low_data.csv`,
//! `low_data.md` and `chamfer.png` / `normal_consistency.png` (x: training cases; blue:
//! printmesh, orange: voxel baseline).

use std::path::PathBuf;

use burn::tensor::Device;
use serde::{Deserialize, Serialize};

use super::{EvalConfig, ModelEntry, Row, VOXEL_BASELINE, evaluate};
use crate::dataset::{DatasetConfig, Layout};
use crate::metrics::SurfaceAgreement;
use crate::plot::{BLUE, Chart, ORANGE, Series, line_chart_png};
use crate::reconstruct::Model;
use crate::train::{Checkpoint, TrainConfig, WEIGHTS_FILE, checkpoint_path, train};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LowDataConfig {
    /// The base training config (synthetic dataset).
    pub train: PathBuf,
    pub fractions: Vec<f64>,
    /// Steps of every run.
    pub steps: usize,
    /// Held-out cases; default: the evaluation's default (10 phantoms from seed 1000).
    #[serde(default)]
    pub dataset: Option<DatasetConfig>,
    #[serde(default = "default_points")]
    pub points_per_class: usize,
    /// Where the runs' logs, checkpoints and weights go.
    pub runs_dir: PathBuf,
    /// Where the tables and plots go.
    pub output_dir: PathBuf,
}

fn default_points() -> usize {
    5000
}

/// One point of the experiment: a method trained on `cases` training cases.
#[derive(Clone, Debug, PartialEq)]
pub struct Point {
    pub fraction: f64,
    pub cases: u64,
    pub method: String,
    /// Mean over held-out cases of the mean over classes (parts and walls).
    pub chamfer: f64,
    pub normal_consistency: f64,
    pub dice: f64,
}

impl LowDataConfig {
    pub fn from_json(text: &str) -> Result<Self, String> {
        let c: Self = serde_json::from_str(text).map_err(|e| e.to_string())?;
        if c.fractions.is_empty() || c.fractions.iter().any(|f| !(*f > 0.0 && *f <= 1.0)) {
            return Err("fractions must be a non-empty list of numbers in (0, 1]".into());
        }
        if c.steps == 0 {
            return Err("steps must be >= 1".into());
        }
        Ok(c)
    }
}

/// The training config of one fraction: the first `fraction` of the training seeds (at least
/// one), the same validation cases, `steps` steps.
fn fraction_config(
    base: &TrainConfig,
    c: &LowDataConfig,
    fraction: f64,
) -> Result<(TrainConfig, u64), String> {
    let mut cfg = base.clone();
    let Layout::Synthetic { count, .. } = cfg.dataset().layout else {
        return Err("the low-data experiment needs a synthetic training dataset".into());
    };
    let val = cfg.validation_cases as u64;
    let train_cases = count.saturating_sub(val).max(1);
    let n = ((train_cases as f64 * fraction).round() as u64).clamp(1, train_cases);
    let mut dataset = cfg.dataset();
    if let Layout::Synthetic { count, .. } = &mut dataset.layout {
        *count = n + val;
    }
    cfg.dataset = Some(dataset);
    cfg.steps = c.steps;
    cfg.output_dir = c.runs_dir.join(format!("cases_{n:03}"));
    Ok((cfg, n))
}

fn mean(values: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = values.fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    if n == 0 { f64::NAN } else { s / n as f64 }
}

/// Means over `method`'s cases of the mean over its classes of Chamfer and NC, and of Dice.
fn summarise(rows: &[Row], method: &str) -> (f64, f64, f64) {
    let of = || rows.iter().filter(|r| r.method == method);
    let over_classes = |f: fn(&SurfaceAgreement) -> f64| {
        mean(of().map(|r| {
            mean(
                r.metrics
                    .classes
                    .iter()
                    .filter_map(|c| c.agreement.as_ref())
                    .map(f),
            )
        }))
    };
    let dice = mean(of().map(|r| mean(r.metrics.dice.iter().map(|d| d.unwrap_or(0.0)))));
    (
        over_classes(|a| a.chamfer),
        over_classes(|a| a.normal_consistency),
        dice,
    )
}

/// Trains (or resumes, or reuses a finished run) and evaluates every fraction.
pub fn run(
    c: &LowDataConfig,
    device: &Device,
    clock: &dyn Fn() -> f64,
) -> Result<Vec<Point>, String> {
    let text = std::fs::read_to_string(&c.train)
        .map_err(|e| format!("cannot read {}: {e}", c.train.display()))?;
    let base = TrainConfig::from_json(&text).map_err(|e| format!("{}: {e}", c.train.display()))?;
    let mut points = Vec::new();
    for &fraction in &c.fractions {
        let (cfg, n) = fraction_config(&base, c, fraction)?;
        let ck = checkpoint_path(&cfg.output_dir);
        let done = Checkpoint::read(&ck)
            .map(|k| k.header.step >= cfg.steps)
            .unwrap_or(false);
        if !done {
            println!(
                "training on {n} cases ({:.0}%) for {} steps",
                fraction * 100.0,
                cfg.steps
            );
            train(cfg.clone(), ck.is_file(), true).map_err(|e| e.to_string())?;
        }
        let weights = cfg.output_dir.join(WEIGHTS_FILE);
        let bytes = std::fs::read(&weights)
            .map_err(|e| format!("cannot read {}: {e}", weights.display()))?;
        let model =
            Model::from_bytes(&bytes, device).map_err(|e| format!("{}: {e}", weights.display()))?;
        let eval = EvalConfig {
            organ: base.organ,
            dataset: c.dataset.clone(),
            models: vec![ModelEntry {
                name: "printmesh".into(),
                weights: Some(weights),
            }],
            voxel_baseline: true,
            untangled: false,
            points_per_class: c.points_per_class,
            wall_tolerance_mm: None,
            seed: 0,
            output_dir: c.output_dir.clone(),
        };
        let rows = evaluate(
            &eval,
            &[("printmesh".into(), model)],
            device,
            clock,
            &mut |_| {},
        )?;
        for method in ["printmesh", VOXEL_BASELINE] {
            let (chamfer, normal_consistency, dice) = summarise(&rows, method);
            println!(
                "{n} cases, {method}: CD×1e-3 {:.3}, NC {normal_consistency:.3}, Dice {dice:.3}",
                chamfer * 1e3
            );
            points.push(Point {
                fraction,
                cases: n,
                method: method.into(),
                chamfer,
                normal_consistency,
                dice,
            });
        }
    }
    Ok(points)
}

/// `low_data.csv`, `low_data.md`, `chamfer.png`, `normal_consistency.png` as (name, bytes).
pub fn outputs(points: &[Point], steps: usize, command: &str) -> Vec<(&'static str, Vec<u8>)> {
    let mut csv = String::from("fraction,training_cases,method,chamfer,normal_consistency,dice\n");
    let mut md = format!(
        "# Low-data experiment\n\n`{command}`. Mean over the held-out cases of the mean over \
         classes (parts and walls) that the method produced — a voxel segmentation that misses a \
         chamber has neither that part nor its walls, so its mean covers fewer classes; Dice \
         counts a missing part as 0. Every run has the same {steps}-step budget. Plots: x = \
         training cases, blue = printmesh, orange = voxel baseline; `chamfer.png` (CD, lower \
         is better), `normal_consistency.png` (higher is better).\n\n| training cases | method | CD×1e-3 | NC | Dice |\n|---|---|---|---|---|\n"
    );
    for p in points {
        csv.push_str(&format!(
            "{},{},{},{:e},{},{}\n",
            p.fraction, p.cases, p.method, p.chamfer, p.normal_consistency, p.dice
        ));
        md.push_str(&format!(
            "| {} ({:.0}%) | {} | {:.3} | {:.3} | {:.3} |\n",
            p.cases,
            p.fraction * 100.0,
            p.method,
            p.chamfer * 1e3,
            p.normal_consistency,
            p.dice
        ));
    }
    let chart = |title: &str, y_label: &str, f: &dyn Fn(&Point) -> f64| {
        let series = |method: &str, colour| Series {
            name: method.into(),
            points: points
                .iter()
                .filter(|p| p.method == method)
                .map(|p| (p.cases as f64, f(p)))
                .collect(),
            colour,
            markers: true,
        };
        line_chart_png(
            &Chart {
                title,
                x_label: "training cases",
                y_label,
                log_y: false,
            },
            &[series("printmesh", BLUE), series(VOXEL_BASELINE, ORANGE)],
        )
    };
    vec![
        ("low_data.csv", csv.into_bytes()),
        ("low_data.md", md.into_bytes()),
        (
            "chamfer.png",
            chart("Chamfer vs training size", "CD *1E-3", &|p| p.chamfer * 1e3),
        ),
        (
            "normal_consistency.png",
            chart("Normal consistency vs training size", "NC", &|p| {
                p.normal_consistency
            }),
        ),
    ]
}
