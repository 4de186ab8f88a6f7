//! The low-data experiment: the same training config on 10%, 25%, 50%, 100% (or any
//! fractions) of its training cases with a fixed step budget, each model evaluated on the
//! held-out cases against the voxel baseline of its own U-Net. Writes `low_data.csv`,
//! `low_data.md` and `chamfer.png` / `normal_consistency.png` (x: training cases; blue:
//! printmesh, orange: voxel baseline).

use std::path::PathBuf;

use burn::tensor::Device;
use serde::{Deserialize, Serialize};

use super::{EvalConfig, EvalError, ModelEntry, Row, VOXEL_BASELINE, evaluate};
use crate::dataset::{DatasetConfig, Layout};
use crate::metrics::SurfaceAgreement;
use crate::plot::{BLUE, Chart, ORANGE, Series, line_chart_png};
use crate::reconstruct::{Model, ReconstructError};
use crate::train::{
    Checkpoint, Start, TrainConfig, TrainError, TrainObserver, WEIGHTS_FILE, checkpoint_path,
    run_files, train,
};

/// Why the experiment cannot go on, each naming the file or config field.
#[derive(Debug, thiserror::Error)]
pub enum LowDataError {
    /// The config is not JSON of the expected shape (the message names the field).
    #[error("{0}")]
    Json(#[from] serde_json::Error),
    /// A config value is out of range.
    #[error("{0}")]
    Config(&'static str),
    /// The base training config or a run's weights file cannot be read.
    #[error("cannot read {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// The base training config does not parse or is not valid.
    #[error("{path}: {source}")]
    TrainConfig {
        /// The base config's path.
        path: PathBuf,
        /// What is wrong with it.
        source: Box<TrainError>,
    },
    /// Fractions of a dataset need a count of cases to take them of.
    #[error("the low-data experiment needs a synthetic training dataset")]
    NotSynthetic,
    /// A run failed to train (or resume).
    #[error(transparent)]
    Train(Box<TrainError>),
    /// A run's weights file does not load.
    #[error("{path}: {source}")]
    Weights {
        /// The weights file.
        path: PathBuf,
        /// Why it does not load.
        source: ReconstructError,
    },
    /// A run's evaluation failed.
    #[error(transparent)]
    Eval(#[from] EvalError),
}

impl From<TrainError> for LowDataError {
    fn from(e: TrainError) -> Self {
        Self::Train(Box::new(e))
    }
}

/// Hears about the experiment as it goes (the library never prints); also hears every
/// run's training, as a [`TrainObserver`]. `()` ignores everything.
pub trait LowDataObserver: TrainObserver {
    /// Before training (or resuming) the run of `fraction`: `cases` training cases, `steps`
    /// steps. Not called for a run that finished before.
    fn training(&mut self, _fraction: f64, _cases: u64, _steps: usize) {}
    /// After each point was measured (printmesh, then the voxel baseline, per fraction).
    fn point(&mut self, _point: &Point) {}
}

/// The silent observer.
impl LowDataObserver for () {}

/// The experiment (JSON, unknown fields refused).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LowDataConfig {
    /// The base training config (synthetic dataset).
    pub train: PathBuf,
    /// Fractions of the base config's training cases, each in (0, 1]; a run trains on
    /// `round(fraction × cases)` of them, at least one.
    pub fractions: Vec<f64>,
    /// Steps of every run: one budget, so the sizes compare data, not training time.
    pub steps: usize,
    /// Held-out cases; default: the evaluation's default (10 phantoms from seed 1000).
    #[serde(default)]
    pub dataset: Option<DatasetConfig>,
    /// Points sampled per class and surface for the metrics. Default 5000.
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
    /// The fraction of the training cases.
    pub fraction: f64,
    /// The training cases it came to.
    pub cases: u64,
    /// `"printmesh"` or [`VOXEL_BASELINE`].
    pub method: String,
    /// Chamfer distance: mean over held-out cases of the mean over classes (parts and walls).
    pub chamfer: f64,
    /// Normal consistency, averaged as `chamfer`.
    pub normal_consistency: f64,
    /// Dice: mean over held-out cases of the mean over parts (a missing part counts 0).
    pub dice: f64,
}

impl LowDataConfig {
    /// Parses and checks a JSON config.
    pub fn from_json(text: &str) -> Result<Self, LowDataError> {
        let c: Self = serde_json::from_str(text)?;
        if c.fractions.is_empty() || c.fractions.iter().any(|f| !(*f > 0.0 && *f <= 1.0)) {
            return Err(LowDataError::Config(
                "fractions must be a non-empty list of numbers in (0, 1]",
            ));
        }
        if c.steps == 0 {
            return Err(LowDataError::Config("steps must be >= 1"));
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
) -> Result<(TrainConfig, u64), LowDataError> {
    let mut cfg = base.clone();
    let Layout::Synthetic { count, .. } = cfg.dataset().layout else {
        return Err(LowDataError::NotSynthetic);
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

/// Trains (or resumes, or reuses a finished run) and evaluates every fraction, telling
/// `observer` about the training and every point. Runs train on the CPU; `device` runs the
/// evaluation.
pub fn run(
    c: &LowDataConfig,
    device: &Device,
    clock: &dyn Fn() -> f64,
    observer: &mut impl LowDataObserver,
) -> Result<Vec<Point>, LowDataError> {
    let text = std::fs::read_to_string(&c.train).map_err(|source| LowDataError::Read {
        path: c.train.clone(),
        source,
    })?;
    let base = TrainConfig::from_json(&text).map_err(|e| LowDataError::TrainConfig {
        path: c.train.clone(),
        source: Box::new(e),
    })?;
    let mut points = Vec::new();
    for &fraction in &c.fractions {
        let (cfg, n) = fraction_config(&base, c, fraction)?;
        let ck = checkpoint_path(&cfg.output_dir);
        let done = Checkpoint::read(&ck)
            .map(|k| k.header.step >= cfg.steps)
            .unwrap_or(false);
        if !done {
            observer.training(fraction, n, cfg.steps);
            // An interrupted run (checkpointed or not) is continued, never started over.
            let start = if run_files(&cfg.output_dir).is_empty() {
                Start::New
            } else {
                Start::Resume
            };
            train(cfg.clone(), start, observer)?;
        }
        let weights = cfg.output_dir.join(WEIGHTS_FILE);
        let bytes = std::fs::read(&weights).map_err(|source| LowDataError::Read {
            path: weights.clone(),
            source,
        })?;
        let model = Model::from_bytes(&bytes, device).map_err(|source| LowDataError::Weights {
            path: weights.clone(),
            source,
        })?;
        let eval = EvalConfig {
            organ: base.organ,
            dataset: c.dataset.clone(),
            models: vec![ModelEntry {
                name: "printmesh".into(),
                weights: Some(weights),
                localiser: None,
            }],
            voxel_baseline: true,
            untangled: false,
            fitted: false,
            points_per_class: c.points_per_class,
            wall_tolerance_mm: None,
            seed: 0,
            output_dir: c.output_dir.clone(),
        };
        let evaluation = evaluate(
            &eval,
            &[("printmesh".into(), model)],
            device,
            clock,
            &mut |_| {},
        )?;
        // Every point of the curve averages over the same cases: a miss stops the experiment.
        if let Some(f) = evaluation.failures.first() {
            return Err(EvalError::Case {
                case: f.case.clone(),
                source: f.message.clone().into(),
            }
            .into());
        }
        let rows = evaluation.rows;
        for method in ["printmesh", VOXEL_BASELINE] {
            let (chamfer, normal_consistency, dice) = summarise(&rows, method);
            let point = Point {
                fraction,
                cases: n,
                method: method.into(),
                chamfer,
                normal_consistency,
                dice,
            };
            observer.point(&point);
            points.push(point);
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
