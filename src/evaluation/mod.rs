//! `printmesh eval` (native): every method on the same held-out cases, measured by
//! [`metrics::evaluate_mesh`](crate::metrics::evaluate_mesh), written as the paper's tables.
//!
//! Methods: every mesh model of the config (printmesh's unified template by default; the
//! independent-spheres baseline and the ablations are models too, trained by the configs in
//! `results/`), and the voxel baseline: the first model's U-Net class probabilities on the
//! crop printmesh used, resampled trilinearly to the scan's grid before the argmax (the
//! strongest voxel result the same network gives) → the multi-label surface, as nnU-Net users
//! mesh their labels. A model whose mesh has no wall
//! classes (independent spheres) gets its walls by proximity, as the paper does for baselines.
//!
//! The library never prints: [`evaluate`] reports every finished row to its caller, and
//! [`low_data::run`] reports to a [`low_data::LowDataObserver`].

pub mod low_data;
pub mod report;

use std::path::PathBuf;

use burn::tensor::Device;
use serde::{Deserialize, Serialize};

use crate::dataset::{DatasetConfig, DatasetError, Layout};
use crate::mesh::LabeledMesh;
use crate::mesh::untangle::{UNTANGLE_PASSES, untangle};
use crate::metrics::{CaseMetrics, EvalCase, evaluate_mesh};
use crate::phantom::OrganPhantom;
use crate::reconstruct::fit::{FIT_PASSES, fit_to_probabilities};
use crate::reconstruct::service::with_shipped_localiser;
use crate::reconstruct::service::{ServiceError, Weights};
use crate::reconstruct::{Model, ReconstructError, reconstruct, voxel_segmentation};
use crate::surface::{LabelSpec, extract};
use crate::template::Organ;
use crate::volume::ReadOptions;
use crate::volume::preprocess::{GridMapping, VoxelBox};

/// Why an evaluation cannot run, each naming the config field, model or case.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// The config is not JSON of the expected shape (the message names the field).
    #[error("{0}")]
    Json(#[from] serde_json::Error),
    /// A config value is out of range.
    #[error("{0}")]
    Config(String),
    /// The held-out cases cannot be listed.
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    /// A model's weights file cannot be read (or no model ships for the organ).
    #[error(transparent)]
    Weights(#[from] ServiceError),
    /// A model's weights do not describe a network and template that build.
    #[error("model {name:?}: {source}")]
    Model {
        /// The model's name in the config.
        name: String,
        /// Why it does not load.
        source: ReconstructError,
    },
    /// A case cannot be read, reconstructed or measured.
    #[error("case {case}: {source}")]
    Case {
        /// The case's id.
        case: String,
        /// What failed.
        source: Box<dyn std::error::Error + Send + Sync>,
    },
}

impl EvalError {
    /// A `map_err` adapter: `source` stopped the evaluation of case `case`.
    fn in_case<E>(case: &str) -> impl Fn(E) -> Self + '_
    where
        E: Into<Box<dyn std::error::Error + Send + Sync>>,
    {
        move |source| Self::Case {
            case: case.to_string(),
            source: source.into(),
        }
    }
}

/// What to evaluate (JSON, unknown fields refused).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvalConfig {
    /// The organ (required): the parts whose labels the cases carry, and the shipped model.
    pub organ: Organ,
    /// The cases; default: 10 synthetic phantoms with seeds 1000.. (never used in training).
    #[serde(default)]
    pub dataset: Option<DatasetConfig>,
    /// The models; default: the shipped model of `organ`, named "printmesh". Weights trained
    /// for voxels only (a plain U-Net: every mesh loss weight 0) are evaluated as a voxel
    /// result, their segmentation meshed as the voxel baseline's is.
    #[serde(default)]
    pub models: Vec<ModelEntry>,
    /// Also the voxel baseline (from the first mesh model's U-Net). Default true.
    #[serde(default = "default_true")]
    pub voxel_baseline: bool,
    /// Also the first mesh model's mesh after `printmesh reconstruct --untangle` (self-intersections
    /// smoothed away), as the method `"<name> + untangle"`. Default false.
    #[serde(default)]
    pub untangled: bool,
    /// Also the first mesh model's mesh fitted to its U-Net's probabilities
    /// ([`crate::reconstruct::fit`], what `printmesh reconstruct` writes unless given `--no-fit`), as the method
    /// `"<name> + fit"`. Default false.
    #[serde(default)]
    pub fitted: bool,
    /// Points sampled per class and surface for Chamfer and normal consistency, in
    /// `1..=1000000`. Default 5000.
    #[serde(default = "default_points")]
    pub points_per_class: usize,
    /// Faces of a part within this distance (mm) of another part form their wall, for models
    /// without wall classes; default 1.5 × the scan's smallest voxel spacing.
    #[serde(default)]
    pub wall_tolerance_mm: Option<f64>,
    /// Seeds the surface samples of the metrics. Default 0.
    #[serde(default)]
    pub seed: u64,
    /// Where `tables.md`, `classes.csv` and `cases.csv` go (required; created if missing).
    pub output_dir: PathBuf,
}

/// A named mesh model: a weights file, or the shipped model when `weights` is absent.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelEntry {
    /// The method's name in the tables.
    pub name: String,
    /// The weights file; default: the shipped model of the organ.
    #[serde(default)]
    pub weights: Option<PathBuf>,
    /// The weights file of a localiser for the model's first pass on a whole scan
    /// ([`crate::reconstruct::Model::localiser`], as `reconstruct --localiser`); default: the
    /// shipped localiser for the shipped model, none for a weights file.
    #[serde(default)]
    pub localiser: Option<PathBuf>,
}

/// The voxel baseline's name in the tables.
pub const VOXEL_BASELINE: &str = "voxel (trilinear U-Net probabilities)";

fn default_true() -> bool {
    true
}

fn default_points() -> usize {
    5000
}

impl EvalConfig {
    /// Parses and checks a JSON config.
    pub fn from_json(text: &str) -> Result<Self, EvalError> {
        let c: Self = serde_json::from_str(text)?;
        if c.points_per_class == 0 || c.points_per_class > 1_000_000 {
            return Err(EvalError::Config(format!(
                "points_per_class = {} must lie in 1..=1000000",
                c.points_per_class
            )));
        }
        if let Some(t) = c.wall_tolerance_mm
            && !(t.is_finite() && t > 0.0)
        {
            return Err(EvalError::Config(format!(
                "wall_tolerance_mm = {t} must be a positive number"
            )));
        }
        Ok(c)
    }

    /// The held-out cases, with the default filled in.
    pub fn dataset(&self) -> DatasetConfig {
        self.dataset.clone().unwrap_or(DatasetConfig {
            layout: Layout::Synthetic {
                organ: self.organ,
                count: 10,
                first_seed: 1000,
                options: Box::default(),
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
                localiser: None,
            }]
        } else {
            self.models.clone()
        }
    }

    /// Loads every model (shipped or from its file).
    pub fn load_models(&self, device: &Device) -> Result<Vec<(String, Model)>, EvalError> {
        self.models()
            .into_iter()
            .map(|entry| {
                let bytes = Weights::read_or_shipped(entry.weights.as_deref(), self.organ)?.bytes;
                let localiser = match &entry.localiser {
                    Some(path) => Some(Weights::read(path)?.bytes),
                    None => None,
                };
                // The shipped model comes with its shipped localiser, as on the command line.
                let model = Model::from_bytes(&bytes, device).and_then(|m| {
                    match (localiser, &entry.weights) {
                        (Some(l), _) => m.with_localiser(Model::from_bytes(&l, device)?),
                        (None, None) => with_shipped_localiser(m, device),
                        (None, Some(_)) => Ok(m),
                    }
                });
                match model {
                    Ok(model) => Ok((entry.name, model)),
                    Err(source) => Err(EvalError::Model {
                        name: entry.name,
                        source,
                    }),
                }
            })
            .collect()
    }
}

/// One method on one case.
#[derive(Clone, Debug)]
pub struct Row {
    /// The case's id.
    pub case: String,
    /// The method's name (a model's, `"<model> + untangle"` or [`VOXEL_BASELINE`]).
    pub method: String,
    /// Everything measured on the method's mesh.
    pub metrics: CaseMetrics,
    /// Wall-clock seconds the method took on the case (for a baseline derived from a model,
    /// the model's time included).
    pub seconds: f64,
}

/// A method that gave no mesh on a case: its model's first pass did not find the organ
/// ([`ReconstructError::NothingFound`], [`ReconstructError::RegionImplausible`]). A
/// localising model that misses is a result to report, not a reason to stop the evaluation.
#[derive(Clone, Debug, PartialEq)]
pub struct Failure {
    /// The case's id.
    pub case: String,
    /// The method's name (the model's, and the methods derived from it).
    pub method: String,
    /// What the reconstruction said.
    pub message: String,
}

/// Everything an evaluation measured: a row per method and case that gave a mesh, and the
/// cases where a method found no organ.
#[derive(Clone, Debug)]
pub struct Evaluation {
    /// One row per (case, method) with a mesh, in case order.
    pub rows: Vec<Row>,
    /// One entry per (case, method) without one.
    pub failures: Vec<Failure>,
}

/// Runs every method on every case; `progress` hears about each finished row. A model that
/// finds no organ on a case is recorded in [`Evaluation::failures`] (with the methods derived
/// from it) and the evaluation goes on; any other error stops it.
pub fn evaluate(
    config: &EvalConfig,
    models: &[(String, Model)],
    device: &Device,
    clock: &dyn Fn() -> f64,
    progress: &mut dyn FnMut(&Row),
) -> Result<Evaluation, EvalError> {
    let cases = config.dataset().cases()?;
    let spec = LabelSpec::from_named(config.organ.parts());
    let mut rows = Vec::new();
    let mut failures = Vec::new();
    // The derived methods (untangle, fit, the voxel baseline) come from the first mesh model.
    let first_mesh_model = models.iter().position(|(_, m)| m.meta.model.mesh_trained);
    for case in &cases {
        let (image, labels) = case
            .load(&ReadOptions::default())
            .map_err(EvalError::in_case(&case.id))?;
        let truth = extract(&labels, &spec).map_err(EvalError::in_case(&case.id))?;
        let normalise = GridMapping::new(&labels, VoxelBox::all(labels.dims), [2, 2, 2])
            .map_err(EvalError::in_case(&case.id))?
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
        let mut push = |method: &str, mesh: &LabeledMesh, seconds| -> Result<(), EvalError> {
            let metrics = evaluate_mesh(mesh, &eval_case, config.points_per_class, config.seed)
                .map_err(EvalError::in_case(&case.id))?;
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
            let derived = Some(k) == first_mesh_model;
            // A model that finds no organ on the case fails its own method and those derived
            // from it; any other error stops the evaluation.
            let mut methods = vec![name.clone()];
            if derived && config.untangled {
                methods.push(format!("{name} + untangle"));
            }
            if derived && config.fitted {
                methods.push(format!("{name} + fit"));
            }
            if derived && config.voxel_baseline {
                methods.push(VOXEL_BASELINE.to_string());
            }
            let mut missed = |e: ReconstructError| match e {
                ReconstructError::NothingFound(_) | ReconstructError::RegionImplausible { .. } => {
                    failures.extend(methods.iter().map(|method| Failure {
                        case: case.id.clone(),
                        method: method.clone(),
                        message: e.to_string(),
                    }));
                    Ok(())
                }
                e => Err(EvalError::in_case(&case.id)(e)),
            };
            if !model.meta.model.mesh_trained {
                // Voxels-only weights (a plain U-Net): their segmentation, meshed.
                match voxel_segmentation(model, &image, device) {
                    Ok(seg) => {
                        let mesh = extract(&seg, &spec).map_err(EvalError::in_case(&case.id))?;
                        push(name, &mesh, clock() - t0)?;
                    }
                    Err(e) => missed(e)?,
                }
                continue;
            }
            let rec = match reconstruct(model, &image, device) {
                Ok(rec) => rec,
                Err(e) => {
                    missed(e)?;
                    continue;
                }
            };
            let seconds = clock() - t0;
            push(name, &rec.mesh, seconds)?;
            if derived && config.untangled {
                let t1 = clock();
                let mut mesh = rec.mesh.clone();
                untangle(&mut mesh, UNTANGLE_PASSES);
                push(&format!("{name} + untangle"), &mesh, seconds + clock() - t1)?;
            }
            if derived && config.fitted {
                let t1 = clock();
                let mut mesh = rec.mesh.clone();
                fit_to_probabilities(&mut mesh, &rec.probabilities, FIT_PASSES);
                push(&format!("{name} + fit"), &mesh, seconds + clock() - t1)?;
            }
            if derived && config.voxel_baseline {
                let t1 = clock();
                let mesh = extract(&rec.segmentation_on_scan(&image), &spec)
                    .map_err(EvalError::in_case(&case.id))?;
                push(VOXEL_BASELINE, &mesh, seconds + clock() - t1)?;
            }
        }
    }
    Ok(Evaluation { rows, failures })
}
