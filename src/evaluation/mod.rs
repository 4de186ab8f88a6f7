//! `printmesh eval` (native): every method on the same held-out cases, measured by
//! [`metrics::evaluate_mesh`](crate::metrics::evaluate_mesh), written as the paper's tables.
//!
//! Methods: `printmesh` (the unified template deformed by the decoder) and `voxel` (the same
//! U-Net's argmax segmentation → multi-label surface, as nnU-Net users mesh their labels).

pub mod report;

use std::path::PathBuf;

use burn::tensor::Device;
use serde::{Deserialize, Serialize};

use crate::dataset::{DatasetConfig, Layout};
use crate::metrics::{CaseMetrics, EvalCase, evaluate_mesh};
use crate::phantom::{OrganPhantom, PhantomOptions};
use crate::reconstruct::{Model, reconstruct};
use crate::surface::{LabelSpec, extract};
use crate::template::Organ;
use crate::volume::ReadOptions;
use crate::volume::preprocess::{GridMapping, VoxelBox};

/// What to evaluate (JSON, unknown fields refused).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvalConfig {
    pub organ: Organ,
    /// The cases; default: 10 synthetic phantoms with seeds 1000.. (never used in training).
    #[serde(default)]
    pub dataset: Option<DatasetConfig>,
    /// Weights file; default: the shipped model of `organ`.
    #[serde(default)]
    pub weights: Option<PathBuf>,
    #[serde(default = "default_methods")]
    pub methods: Vec<Method>,
    /// Points sampled per class and surface for Chamfer and normal consistency.
    #[serde(default = "default_points")]
    pub points_per_class: usize,
    #[serde(default)]
    pub seed: u64,
    /// Where `tables.md` and `metrics.csv` go (created if missing).
    pub output_dir: PathBuf,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    Printmesh,
    Voxel,
}

impl Method {
    pub fn name(self) -> &'static str {
        match self {
            Method::Printmesh => "printmesh",
            Method::Voxel => "voxel (U-Net argmax)",
        }
    }
}

fn default_methods() -> Vec<Method> {
    vec![Method::Printmesh, Method::Voxel]
}

fn default_points() -> usize {
    5000
}

impl EvalConfig {
    pub fn from_json(text: &str) -> Result<Self, String> {
        let c: Self = serde_json::from_str(text).map_err(|e| e.to_string())?;
        if c.points_per_class == 0 || c.points_per_class > 1_000_000 {
            return Err(format!(
                "points_per_class = {} must lie in 1..=1000000",
                c.points_per_class
            ));
        }
        if c.methods.is_empty() {
            return Err("methods must name at least one method".into());
        }
        Ok(c)
    }

    pub fn dataset(&self) -> DatasetConfig {
        self.dataset.clone().unwrap_or(DatasetConfig {
            layout: Layout::Synthetic {
                organ: self.organ,
                count: 10,
                first_seed: 1000,
                options: PhantomOptions::default(),
            },
            root: PathBuf::new(),
        })
    }
}

/// One method on one case.
#[derive(Clone, Debug)]
pub struct Row {
    pub case: String,
    pub method: Method,
    pub metrics: CaseMetrics,
    pub seconds: f64,
}

/// Runs every method on every case; `progress` hears about each finished row.
pub fn evaluate(
    config: &EvalConfig,
    model: &Model,
    device: &Device,
    clock: &dyn Fn() -> f64,
    progress: &mut dyn FnMut(&Row),
) -> Result<Vec<Row>, String> {
    let cases = config.dataset().cases().map_err(|e| e.to_string())?;
    let spec = LabelSpec::from_named(config.organ.parts());
    let mut rows = Vec::new();
    for case in &cases {
        let fail = |e: String| format!("case {}: {e}", case.id);
        let (image, labels) = case
            .load(&ReadOptions::default())
            .map_err(|e| fail(e.to_string()))?;
        let truth = extract(&labels, &spec).map_err(|e| fail(e.to_string()))?;
        let normalise = GridMapping::new(&labels, VoxelBox::all(labels.dims), [2, 2, 2])
            .map_err(fail)?
            .normalised_to_world_matrix()
            .inverse();
        let eval_case = EvalCase {
            labels: &labels,
            surface: &truth,
            normalise,
        };
        let t0 = clock();
        let rec = reconstruct(model, &image, device).map_err(|e| fail(e.to_string()))?;
        let shared = clock() - t0;
        for &method in &config.methods {
            let t = clock();
            let mesh = match method {
                Method::Printmesh => rec.mesh.clone(),
                Method::Voxel => extract(&rec.segmentation_on_scan(&image), &spec)
                    .map_err(|e| fail(e.to_string()))?,
            };
            let seconds = shared + clock() - t;
            let metrics = evaluate_mesh(&mesh, &eval_case, config.points_per_class, config.seed)
                .map_err(fail)?;
            let row = Row {
                case: case.id.clone(),
                method,
                metrics,
                seconds,
            };
            progress(&row);
            rows.push(row);
        }
    }
    Ok(rows)
}
