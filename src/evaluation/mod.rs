//! `printmesh eval` (native): every method on the same held-out cases, measured by
//! [`metrics::evaluate_mesh`](crate::metrics::evaluate_mesh), written as the paper's tables.
//!
//! Methods: every mesh model of the config (printmesh's unified template by default; the
//! independent-spheres baseline and the ablations are models too, trained by the configs in
//! `results/`), and the voxel baseline: the first model's U-Net argmax segmentation → the
//! multi-label surface, as nnU-Net users mesh their labels. A model whose mesh has no wall
//! classes (independent spheres) gets its walls by proximity, as the paper does for baselines.

pub mod low_data;
pub mod report;

use std::path::PathBuf;

use burn::tensor::Device;
use serde::{Deserialize, Serialize};

use crate::dataset::{DatasetConfig, Layout};
use crate::mesh::LabeledMesh;
use crate::mesh::untangle::{UNTANGLE_PASSES, untangle};
use crate::metrics::{CaseMetrics, EvalCase, evaluate_mesh};
use crate::phantom::{OrganPhantom, PhantomOptions};
use crate::reconstruct::{Model, defaults::weights_or_default, reconstruct};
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
    /// The mesh models; default: the shipped model of `organ`, named "printmesh".
    #[serde(default)]
    pub models: Vec<ModelEntry>,
    /// Also the voxel baseline (from the first model's U-Net).
    #[serde(default = "default_true")]
    pub voxel_baseline: bool,
    /// Also the first model's mesh after `printmesh reconstruct --untangle` (self-intersections
    /// smoothed away), as the method "<name> + untangle".
    #[serde(default)]
    pub untangled: bool,
    /// Points sampled per class and surface for Chamfer and normal consistency.
    #[serde(default = "default_points")]
    pub points_per_class: usize,
    /// Faces of a part within this distance (mm) of another part form their wall, for models
    /// without wall classes; default 1.5 × the scan's smallest voxel spacing.
    #[serde(default)]
    pub wall_tolerance_mm: Option<f64>,
    #[serde(default)]
    pub seed: u64,
    /// Where `tables.md`, `classes.csv` and `cases.csv` go (created if missing).
    pub output_dir: PathBuf,
}

/// A named mesh model: a weights file, or the shipped model when `weights` is absent.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelEntry {
    pub name: String,
    #[serde(default)]
    pub weights: Option<PathBuf>,
}

/// The voxel baseline's name in the tables.
pub const VOXEL_BASELINE: &str = "voxel (U-Net argmax)";

fn default_true() -> bool {
    true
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
        if let Some(t) = c.wall_tolerance_mm
            && !(t.is_finite() && t > 0.0)
        {
            return Err(format!("wall_tolerance_mm = {t} must be a positive number"));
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

    /// The models, with the default filled in.
    pub fn models(&self) -> Vec<ModelEntry> {
        if self.models.is_empty() {
            vec![ModelEntry {
                name: "printmesh".into(),
                weights: None,
            }]
        } else {
            self.models.clone()
        }
    }

    /// Loads every model (shipped or from its file).
    pub fn load_models(&self, device: &Device) -> Result<Vec<(String, Model)>, String> {
        self.models()
            .into_iter()
            .map(|entry| {
                let (bytes, _) = weights_or_default(entry.weights.as_deref(), self.organ)?;
                let model = Model::from_bytes(&bytes, device)
                    .map_err(|e| format!("model {:?}: {e}", entry.name))?;
                Ok((entry.name, model))
            })
            .collect()
    }
}

/// One method on one case.
#[derive(Clone, Debug)]
pub struct Row {
    pub case: String,
    pub method: String,
    pub metrics: CaseMetrics,
    pub seconds: f64,
}

/// Runs every method on every case; `progress` hears about each finished row.
pub fn evaluate(
    config: &EvalConfig,
    models: &[(String, Model)],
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
        let tolerance = config
            .wall_tolerance_mm
            .unwrap_or(1.5 * labels.spacing().min_element());
        let eval_case = EvalCase {
            labels: &labels,
            surface: &truth,
            normalise,
            wall_tolerance: tolerance as f32,
        };
        let mut push = |method: &str, mesh: &LabeledMesh, seconds| -> Result<(), String> {
            let metrics = evaluate_mesh(mesh, &eval_case, config.points_per_class, config.seed)
                .map_err(fail)?;
            let row = Row {
                case: case.id.clone(),
                method: method.to_string(),
                metrics,
                seconds,
            };
            progress(&row);
            rows.push(row);
            Ok(())
        };
        for (k, (name, model)) in models.iter().enumerate() {
            let t0 = clock();
            let rec = reconstruct(model, &image, device).map_err(|e| fail(e.to_string()))?;
            let seconds = clock() - t0;
            push(name, &rec.mesh, seconds)?;
            if k == 0 && config.untangled {
                let t1 = clock();
                let mut mesh = rec.mesh.clone();
                untangle(&mut mesh, UNTANGLE_PASSES);
                push(&format!("{name} + untangle"), &mesh, seconds + clock() - t1)?;
            }
            if k == 0 && config.voxel_baseline {
                let t1 = clock();
                let mesh = extract(&rec.segmentation_on_scan(&image), &spec)
                    .map_err(|e| fail(e.to_string()))?;
                push(VOXEL_BASELINE, &mesh, seconds + clock() - t1)?;
            }
        }
    }
    Ok(rows)
}
