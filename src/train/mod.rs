//! The native training loop (not compiled for wasm).
//!
//! One optimisation step per case (batch 1): load → crop to the labels' box with a margin →
//! resample to the network grid (image trilinear, labels nearest) → normalise → U-Net →
//! template alignment ([`fit_affine`](crate::model::align::fit_affine) on detached class
//! moments) → mesh-decoder stages → losses (CE + Dice on the voxels; per stage the per-class
//! Chamfer over every supervised part AND wall, between points sampled on the stage's mesh
//! ([`SurfaceSampler`](crate::loss::SurfaceSampler)) and on the case's ground-truth multi-label
//! surface in normalised coordinates, plus the regularisers) → Adam step.
//!
//! Determinism: the network is drawn on the CPU after `seed(config.seed)` and loaded onto
//! the training device (the same start on every backend); the data order
//! (one permutation of the training cases per epoch) and every surface sample come from a
//! ChaCha8 RNG seeded by `config.seed`, whose state is saved in the checkpoint, so a resumed
//! run logs exactly the losses of an uninterrupted one. `device.seed` may be process-global on
//! the backend: do not initialise two trainers concurrently in one process and expect equal
//! weights.
//!
//! Outputs in `output_dir` ([`RUN_FILES`]): `train_log.csv` (one row per step), `val_log.csv`
//! (one row per validation), `checkpoint.pmck` (see [`checkpoint`]), `model.safetensors` (the
//! weights format), `learning_curve.png` ([`crate::plot`]), `config.json`.
//!
//! A kill at any moment loses nothing that a resume cannot redo: every file is replaced
//! atomically ([`write_atomic`]), the logs grow by one synced append per row (a row a kill
//! tore is dropped on resume, with a note), and resuming cuts the logs back to the
//! checkpoint's step, so every row appears once. A new run refuses a folder that already
//! holds one ([`Start`]).
//!
//! The library never prints: a run reports its steps and validations to the
//! [`TrainObserver`] its caller passes (`()` hears nothing; `printmesh train` prints a line
//! per step).

pub mod checkpoint;
pub mod config;
pub mod step;

use std::collections::HashMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::module::{Module, ParamGroup};
use burn::optim::{
    Adam, AdamConfig, DynOptimizer, DynState, GradientsParams, LearningRate, ModuleOptimizer,
    StateSink, StateSource,
};
use burn::store::ModuleRecord;
use burn::tensor::kind::BridgeTensor;
use burn::tensor::{Bytes, Device};
use rand::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::dataset::{Case, DatasetError};
use crate::fsutil::write_atomic;
use crate::loss::{MeshIndex, supervised_classes};
use crate::model::align::{AlignConfig, TemplateMoments};
use crate::model::{DecoderTopology, MeshDecoderConfig, UNet3dConfig};
use crate::template::Template;
use crate::weights::{
    self, DecoderMeta, Dtype, ModelMeta, Network, PreprocessingMeta, TemplateMeta, UNetMeta,
    WeightsMeta,
};

pub use checkpoint::{CHECKPOINT_FILE, Checkpoint, CheckpointHeader, checkpoint_path};
pub use config::{LrDecay, TrainConfig};
pub use step::{
    Augmentation, LoadedCase, LossValues, PreparedCase, StaticParts, View, forward_losses,
    load_case, prepare_case,
};

/// Everything that can stop a training run, each saying what was wrong.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// A config value is out of range or the config does not parse; the message names the
    /// field and what is allowed.
    #[error("training config is not valid: {0}")]
    Config(String),
    /// The dataset cannot be listed or a case cannot be read.
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    /// A case was read but cannot be trained on (no labels, unknown label values, ...).
    #[error("case {case}: {message}")]
    Case {
        /// The case's id.
        case: String,
        /// What is wrong with it.
        message: String,
    },
    /// The template (preset, spec or data-based) does not build.
    #[error("template: {0}")]
    Template(String),
    /// A checkpoint or the run's weights file cannot be written or read back.
    #[error("checkpoint {path}: {message}")]
    Checkpoint {
        /// The file.
        path: PathBuf,
        /// What failed.
        message: String,
    },
    /// The checkpoint was written by a run with another config.
    #[error("cannot resume: {0}")]
    Resume(String),
    /// A log, config or plot in the output folder cannot be written.
    #[error("{path}: {source}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// A new run was asked for in a folder that already holds one.
    #[error(
        "{} already holds a training run ({}): pass --resume to continue it, or --force to \
         start over (removes those files and nothing else)",
        dir.display(),
        files.join(", ")
    )]
    RunExists {
        /// The output folder.
        dir: PathBuf,
        /// The run's files found there ([`RUN_FILES`]).
        files: Vec<String>,
    },
    /// The loss diverged: the run stops rather than write NaN weights.
    #[error("step {step} (case {case}): the loss is not finite ({values:?})")]
    NonFinite {
        /// The step (0-based) whose loss diverged.
        step: usize,
        /// The case of that step.
        case: String,
        /// Every loss term of that step.
        values: LossValues,
    },
}

/// One logged training step: a row of `train_log.csv`.
#[derive(Clone, Debug, PartialEq)]
pub struct StepLog {
    /// The step, 0-based (the row's first column).
    pub step: usize,
    /// The id of the case the step trained on.
    pub case: String,
    /// The loss terms of the step's forward pass, before the update.
    pub losses: LossValues,
    /// Wall-clock seconds of the step (loading, forward, backward, Adam).
    pub seconds: f64,
}

/// One validation pass: mean losses over the validation cases (a row of `val_log.csv`).
#[derive(Clone, Debug, PartialEq)]
pub struct ValidationLog {
    /// Steps completed when the pass ran.
    pub step: usize,
    /// Validation cases averaged over.
    pub cases: usize,
    /// Mean of every loss term over those cases.
    pub losses: LossValues,
}

/// Where a run stands after a step, for progress displays.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepProgress {
    /// Steps completed, those before a resume included.
    pub completed: usize,
    /// The step the run goes to (`config.steps`).
    pub steps: usize,
    /// Mean wall-clock seconds per step since this call of [`Trainer::run`] began (a resumed
    /// run does not count the steps of the interrupted one).
    pub seconds_per_step: f64,
    /// Estimated seconds left: `seconds_per_step` × the steps still to run.
    pub eta_seconds: f64,
}

/// Hears about a training run as it goes, so that the library never prints: `printmesh train`
/// prints a line per step, a test records the rows, `()` ignores everything. Called after
/// the row is in the CSV log, so an observer sees only what a kill would keep.
pub trait TrainObserver {
    /// After every step.
    fn step(&mut self, _row: &StepLog, _progress: &StepProgress) {}
    /// After every validation pass.
    fn validation(&mut self, _row: &ValidationLog) {}
    /// Something the run repaired or removed before it went on: a torn log row dropped on
    /// resume, a temporary file a kill left, the old run's files under [`Start::Force`].
    fn note(&mut self, _text: &str) {}
}

/// How [`train`] treats a run already in the output folder (one of [`RUN_FILES`] there).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Start {
    /// Start a new run; refuse with [`TrainError::RunExists`] if the folder holds one.
    New,
    /// Continue the folder's run from its checkpoint (from step 0 if it stopped before its
    /// first checkpoint); see [`Trainer::resume`].
    Resume,
    /// Remove the folder's run ([`remove_run`]: only the files a run writes) and start anew.
    Force,
}

/// The silent observer.
impl TrainObserver for () {}

/// A training run in progress.
pub struct Trainer {
    /// The run's config (for a resumed run: the caller's, equal to the checkpoint's but for
    /// the fields that may change).
    pub config: TrainConfig,
    /// The autodiff device the network trains on.
    pub device: Device,
    /// The network: U-Net and mesh decoder, as they stand after [`Self::step`] steps.
    pub net: Network,
    optimizer: ModuleOptimizer,
    statics: StaticParts,
    template: Template,
    train_cases: Vec<Case>,
    val_cases: Vec<Case>,
    cache: HashMap<String, LoadedCase>,
    /// The organ sizes (mm) of the training cases loaded before this run was resumed, from
    /// its checkpoint: a resumed run has only loaded the cases it has met since.
    sizes_before: Option<[f64; 2]>,
    rng: ChaCha8Rng,
    /// Steps completed.
    pub step: usize,
    /// The steps this `Trainer` ran (a resumed one starts empty; the CSV has them all).
    pub log: Vec<StepLog>,
    /// The validation passes this `Trainer` ran.
    pub validation: Vec<ValidationLog>,
    /// A new run (not resumed) that has not yet checked its output folder for an old one.
    fresh: bool,
    /// What resuming repaired, told to the observer when [`Self::run`] starts.
    notes: Vec<String>,
}

/// File name of the weights file a run writes next to its checkpoint.
pub const WEIGHTS_FILE: &str = "model.safetensors";

fn unet_config(config: &TrainConfig, parts: usize) -> UNet3dConfig {
    UNet3dConfig::new(1, parts + 1)
        .with_levels(config.unet_levels)
        .with_base_channels(config.unet_base_channels)
}

fn decoder_config(config: &TrainConfig, parts: usize) -> MeshDecoderConfig {
    let fc: usize = unet_config(config, parts).feature_channels().iter().sum();
    MeshDecoderConfig::new(fc)
        .with_stages(config.decoder_stages)
        .with_hidden(config.decoder_hidden)
        .with_graph_convs(config.graph_convs)
        .with_neighbourhood_points(config.neighbourhood_points)
}

/// Adam (Kingma & Ba 2015, "Adam: A Method for Stochastic Optimization"; burn's
/// implementation, default β₁ = 0.9, β₂ = 0.999, ε = 1e-5) for a network on `device`.
fn adam(device: &Device) -> ModuleOptimizer {
    let adam = AdamConfig::new().build();
    // The group matches every parameter and, added last, takes precedence over the fallback:
    // steps and saved states are Adam's own, only restoring a state differs.
    ModuleOptimizer::from(adam.clone()).with_group(
        ParamGroup::all(),
        RestoreOn {
            adam,
            device: device.clone().without_autodiff(),
        },
        None,
    )
}

/// Adam whose states, restored from a checkpoint, are made on the training device.
///
/// burn 0.22.1's `ModuleOptimizer::load_record` rebuilds every saved state on
/// `Device::default()` (the first compiled backend: wgpu in this build, unless `BURN_DEVICE`
/// names another) and moves it to its parameter's device only at the next step. Where no GPU
/// adapter exists that first placement panics, and otherwise it is a round trip through the
/// GPU. It does hand the device to the group's optimiser, which rebuilds the state, so this
/// wrapper swaps in the device the network trains on (without autodiff, where Adam keeps the
/// states it makes itself).
struct RestoreOn {
    adam: Adam,
    device: Device,
}

impl DynOptimizer for RestoreOn {
    fn step_dyn(
        &self,
        rank: usize,
        lr: LearningRate,
        tensor: BridgeTensor,
        grad: BridgeTensor,
        state: Option<DynState>,
    ) -> (BridgeTensor, Option<DynState>) {
        self.adam.step_dyn(rank, lr, tensor, grad, state)
    }

    fn to_device_dyn(&self, state: DynState, device: &Device) -> DynState {
        self.adam.to_device_dyn(state, device)
    }

    fn state_flatten(&self, prefix: &str, state: &DynState, out: &mut StateSink) {
        self.adam.state_flatten(prefix, state, out)
    }

    fn state_unflatten(
        &self,
        rank: usize,
        prefix: &str,
        src: &mut StateSource,
        _default_device: &Device,
    ) -> Option<DynState> {
        self.adam.state_unflatten(rank, prefix, src, &self.device)
    }
}

/// The learning curve (PNG) a run keeps up to date next to its logs.
pub const LEARNING_CURVE: &str = "learning_curve.png";

/// The run's config as it was started or last resumed.
pub const CONFIG_FILE: &str = "config.json";

const TRAIN_LOG: &str = "train_log.csv";
const VAL_LOG: &str = "val_log.csv";

/// Every file a run writes into its output folder: what makes a folder hold a run, and all
/// that [`remove_run`] removes (with the temporary files of these that a kill left), in this
/// order: the checkpoint first, so a removal cut short leaves a run that restarts from step 0.
pub const RUN_FILES: [&str; 6] = [
    CHECKPOINT_FILE,
    WEIGHTS_FILE,
    TRAIN_LOG,
    VAL_LOG,
    LEARNING_CURVE,
    CONFIG_FILE,
];

impl Trainer {
    /// A fresh run on the CPU autodiff device (`Device::flex().autodiff()`).
    pub fn new(config: TrainConfig) -> Result<Self, TrainError> {
        Self::new_on(config, Device::flex().autodiff())
    }

    /// A fresh run on `device` (an autodiff device).
    pub fn new_on(config: TrainConfig, device: Device) -> Result<Self, TrainError> {
        config.validate()?;
        let template = match &config.data_template {
            Some(d) => {
                let p = crate::phantom::generate(
                    config.organ,
                    d.seed,
                    &crate::phantom::PhantomOptions::default(),
                )
                .map_err(|e| TrainError::Template(e.to_string()))?;
                Template::from_labels(config.template_spec()?, &p.labels, d.target_vertices)
            }
            None => Template::build(config.template_spec()?, config.template_level),
        }
        .map_err(|e| TrainError::Template(e.to_string()))?;
        let classes = template.mesh.classes.clone();
        let parts = classes.parts().count();
        let (cases, val_cases) = config.cases()?;
        let topology = DecoderTopology::new(&template.mesh, config.decoder_stages, &device)
            .map_err(|e| TrainError::Config(e.to_string()))?;
        let supervised = supervised_classes(&classes);
        let class_faces = topology
            .stages
            .iter()
            .map(|s| {
                supervised
                    .iter()
                    .map(|&c| s.mesh.faces_of_class(c))
                    .collect()
            })
            .collect();
        let indices = topology
            .stages
            .iter()
            .map(|s| MeshIndex::from_mesh(&s.mesh, &device))
            .collect();
        let statics = StaticParts {
            template_moments: TemplateMoments::from_template(&template),
            align: AlignConfig::default(),
            topology,
            indices,
            supervised,
            class_faces,
            classes: parts + 1,
        };
        // Drawn on the CPU and loaded onto the device: each backend has its own random
        // generator, and the same config must start from the same network on every device (a
        // wgpu run is then comparable step by step with a CPU run).
        let cpu = Device::flex();
        cpu.seed(config.seed);
        let drawn = |e: weights::WeightsError| TrainError::Config(format!("initial network: {e}"));
        let unet_cfg = unet_config(&config, parts);
        let decoder_cfg = decoder_config(&config, parts);
        let unet = weights::module_tensors(&unet_cfg.init(&cpu)).map_err(drawn)?;
        let decoder = weights::module_tensors(&decoder_cfg.init(&cpu)).map_err(drawn)?;
        let net = Network {
            unet: weights::apply(unet_cfg.init(&device), unet).map_err(drawn)?,
            decoder: weights::apply(decoder_cfg.init(&device), decoder).map_err(drawn)?,
        };
        let rng = ChaCha8Rng::seed_from_u64(config.seed);
        Ok(Self {
            template,
            optimizer: adam(&device),
            net,
            device,
            statics,
            train_cases: cases,
            val_cases,
            cache: HashMap::new(),
            sizes_before: None,
            rng,
            step: 0,
            log: Vec::new(),
            validation: Vec::new(),
            fresh: true,
            notes: Vec::new(),
            config,
        })
    }

    /// Continues the run whose checkpoint is in `config.output_dir`. The checkpoint's config
    /// must equal `config` except for `steps`, `validation_every`, `checkpoint_every` and
    /// `output_dir` (the folder may have moved).
    /// The logs are cut back (atomically) to the checkpoint's step; a row a kill tore is
    /// dropped. A run that stopped before its first checkpoint (its `config.json` must match
    /// the same way) starts again from step 0; a folder with no run is an error.
    pub fn resume(config: TrainConfig) -> Result<Self, TrainError> {
        Self::resume_on(config, Device::flex().autodiff())
    }

    /// [`Self::resume`] on `device` (an autodiff device); the network and the Adam state are
    /// restored onto it.
    pub fn resume_on(config: TrainConfig, device: Device) -> Result<Self, TrainError> {
        let dir = config.output_dir.clone();
        let path = checkpoint_path(&dir);
        if path.symlink_metadata().is_err() {
            return Self::restart_on(config, device);
        }
        let ck = Checkpoint::read(&path)?;
        same_run(&ck.header.config, &config, &path)?;
        let mut t = Self::new_on(config, device)?;
        t.fresh = false;
        let ck_err = |m: String| TrainError::Checkpoint {
            path: path.clone(),
            message: m,
        };
        let record = ModuleRecord::from_bytes(Bytes::from_bytes_vec(ck.model))
            .map_err(|e| ck_err(format!("model record: {e}")))?;
        t.net = t
            .net
            .try_load_record(record)
            .map_err(|e| ck_err(format!("model record does not fit the network: {e}")))?;
        t.optimizer = adam(&t.device)
            .from_bytes(Bytes::from_bytes_vec(ck.optimizer))
            .map_err(|e| ck_err(format!("optimizer record: {e}")))?;
        let parse = |what: &str, s: &str, radix: u32| {
            u128::from_str_radix(s, radix).map_err(|e| ck_err(format!("bad {what}: {e}")))
        };
        let hex = &ck.header.rng_seed;
        if hex.len() != 64 || !hex.is_ascii() {
            return Err(ck_err("rng_seed must be 64 hex digits".into()));
        }
        let mut seed_bytes = [0u8; 32];
        seed_bytes[16..].copy_from_slice(&parse("rng_seed", &hex[..32], 16)?.to_le_bytes());
        seed_bytes[..16].copy_from_slice(&parse("rng_seed", &hex[32..], 16)?.to_le_bytes());
        let mut rng = ChaCha8Rng::from_seed(seed_bytes);
        rng.set_stream(ck.header.rng_stream);
        rng.set_word_pos(parse("rng_word_pos", &ck.header.rng_word_pos, 10)?);
        t.rng = rng;
        t.step = ck.header.step;
        t.sizes_before = ck.header.organ_size_mm;
        let kept = t.repair_logs(t.step)?;
        if kept != t.step {
            t.notes.push(format!(
                "{} holds {kept} rows of the {} steps before the checkpoint",
                dir.join(TRAIN_LOG).display(),
                t.step
            ));
        }
        Ok(t)
    }

    /// [`Self::resume_on`] of a folder without a checkpoint: a run killed before its first
    /// checkpoint has nothing to continue, so it starts again from step 0.
    fn restart_on(config: TrainConfig, device: Device) -> Result<Self, TrainError> {
        let dir = config.output_dir.clone();
        if run_files(&dir).is_empty() {
            return Err(TrainError::Resume(format!(
                "{} holds no training run (no {CHECKPOINT_FILE}): start one without --resume",
                dir.display()
            )));
        }
        let cfg_path = dir.join(CONFIG_FILE);
        match std::fs::read_to_string(&cfg_path) {
            Ok(text) => {
                let saved = TrainConfig::from_json(&text)
                    .map_err(|e| TrainError::Resume(format!("{}: {e}", cfg_path.display())))?;
                same_run(&saved, &config, &cfg_path)?;
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(source) => {
                return Err(TrainError::Io {
                    path: cfg_path,
                    source,
                });
            }
        }
        let mut t = Self::new_on(config, device)?;
        t.fresh = false;
        t.notes.push(format!(
            "{} has no {CHECKPOINT_FILE} yet (the run stopped before its first): starting \
             again from step 0",
            dir.display()
        ));
        t.repair_logs(0)?;
        Ok(t)
    }

    /// Cuts both logs back to the rows before step `step` (validations at `step` itself
    /// stay: they ran before that checkpoint was written); returns the training rows kept.
    fn repair_logs(&mut self, step: usize) -> Result<usize, TrainError> {
        let dir = &self.config.output_dir;
        let (kept, notes) = repair_log(&dir.join(TRAIN_LOG), &train_header(), step)?;
        self.notes.extend(notes);
        let (_, notes) = repair_log(&dir.join(VAL_LOG), &val_header(), step + 1)?;
        self.notes.extend(notes);
        Ok(kept)
    }

    /// The training case of step `step`: epoch `e = step / n` visits the cases in a
    /// permutation drawn from (seed, e) alone.
    fn case_index(&self, step: usize) -> usize {
        let n = self.train_cases.len();
        let epoch = (step / n) as u64;
        let mut order: Vec<usize> = (0..n).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(self.config.seed);
        rng.set_stream(epoch.wrapping_add(1));
        for i in (1..n).rev() {
            let j = (rng.next_u64() % (i as u64 + 1)) as usize;
            order.swap(i, j);
        }
        order[step % n]
    }

    fn loaded(&mut self, case: &Case) -> Result<LoadedCase, TrainError> {
        if let Some(p) = self.cache.get(&case.id) {
            return Ok(p.clone());
        }
        let template_classes = &self.statics.topology.stages[0].mesh.classes;
        let p = load_case(case, &self.config, template_classes)?;
        self.cache.insert(case.id.clone(), p.clone());
        Ok(p)
    }

    /// Runs one optimisation step (forward, losses, backward, an Adam update at
    /// `config.lr_at(step)`) and returns its log row; nothing is written to disk.
    pub fn train_step(&mut self) -> Result<StepLog, TrainError> {
        let t0 = Instant::now();
        let step = self.step;
        let case = self.train_cases[self.case_index(step)].clone();
        let loaded = self.loaded(&case)?;
        let sample_seed = self.rng.next_u64();
        // Drawn only when full views are on, so runs without them keep their RNG stream.
        let fraction = self.config.full_view_fraction;
        let full = fraction > 0.0 && step::unit_interval(&mut self.rng) < fraction;
        let prepared = prepare_case(&loaded, self.config.view(full), Some(&mut self.rng))?;
        let losses = forward_losses(
            &self.net,
            &self.statics,
            &prepared,
            &self.config,
            sample_seed,
            &self.device,
        );
        let values = losses.values();
        if !values.total.is_finite() {
            return Err(TrainError::NonFinite {
                step,
                case: case.id,
                values,
            });
        }
        let grads = losses.total.backward();
        let grads = GradientsParams::from_grads(grads, &self.net);
        self.net = self
            .optimizer
            .step(self.config.lr_at(step), self.net.clone(), grads);
        self.step += 1;
        let row = StepLog {
            step,
            case: case.id,
            losses: values,
            seconds: t0.elapsed().as_secs_f64(),
        };
        self.log.push(row.clone());
        Ok(row)
    }

    fn parts(&self) -> usize {
        self.template.mesh.classes.parts().count()
    }

    fn unet_config(&self) -> UNet3dConfig {
        unet_config(&self.config, self.parts())
    }

    fn decoder_config(&self) -> MeshDecoderConfig {
        decoder_config(&self.config, self.parts())
    }

    /// Mean losses over the validation cases (fixed sample seeds; no update, no RNG use).
    pub fn validate(&mut self) -> Result<ValidationLog, TrainError> {
        let cases = self.val_cases.clone();
        let mut sum = [0f64; LossValues::NAMES.len()];
        for (i, case) in cases.iter().enumerate() {
            let loaded = self.loaded(case)?;
            let prepared = prepare_case(&loaded, self.config.view(false), None)?;
            let v = forward_losses(
                &self.net,
                &self.statics,
                &prepared,
                &self.config,
                0xC0FFEE ^ i as u64,
                &self.device,
            )
            .values();
            for (s, x) in sum.iter_mut().zip(v.as_array()) {
                *s += x;
            }
        }
        let n = cases.len().max(1) as f64;
        let m = sum.map(|s| s / n);
        let row = ValidationLog {
            step: self.step,
            cases: cases.len(),
            losses: LossValues {
                cross_entropy: m[0],
                dice: m[1],
                chamfer: m[2],
                edge: m[3],
                uniformity: m[4],
                normal: m[5],
                laplacian: m[6],
                junction: m[7],
                total: m[8],
            },
        };
        self.validation.push(row.clone());
        Ok(row)
    }

    /// The current state as a checkpoint.
    pub fn checkpoint(&self) -> Result<Checkpoint, TrainError> {
        let path = checkpoint_path(&self.config.output_dir);
        let fail = |m: String| TrainError::Checkpoint {
            path: path.clone(),
            message: m,
        };
        let model = self
            .net
            .clone()
            .into_record()
            .into_bytes()
            .map_err(|e| fail(format!("model record: {e}")))?;
        let optimizer = self
            .optimizer
            .into_bytes()
            .map_err(|e| fail(format!("optimizer record: {e}")))?;
        let seed = self.rng.get_seed();
        let lo = u128::from_le_bytes(seed[..16].try_into().expect("16 bytes"));
        let hi = u128::from_le_bytes(seed[16..].try_into().expect("16 bytes"));
        Ok(Checkpoint {
            header: CheckpointHeader {
                step: self.step,
                rng_seed: format!("{hi:032x}{lo:032x}"),
                rng_stream: self.rng.get_stream(),
                rng_word_pos: self.rng.get_word_pos().to_string(),
                config: self.config.clone(),
                organ_size_mm: self.organ_size_range(),
            },
            model: model.to_vec(),
            optimizer: optimizer.to_vec(),
        })
    }

    /// Writes the checkpoint, and the network as a weights file ([`WEIGHTS_FILE`]), atomically
    /// into the output folder.
    pub fn save_checkpoint(&self) -> Result<PathBuf, TrainError> {
        let path = self.config.output_dir.join(WEIGHTS_FILE);
        let bytes = weights::save(&self.net, &self.weights_meta(), Dtype::F32).map_err(|e| {
            TrainError::Checkpoint {
                path: path.clone(),
                message: e.to_string(),
            }
        })?;
        write_atomic(&path, &bytes).map_err(|e| TrainError::Checkpoint {
            path: path.clone(),
            message: e.to_string(),
        })?;
        self.checkpoint()?.write(&self.config.output_dir)
    }

    /// Smallest and largest organ size (mm, [`LoadedCase::organ_size_mm`]) over the training
    /// cases loaded so far (after one epoch: all of them), a resumed run's included; `None`
    /// before any. Rounded to 0.01 mm, so the weights file's JSON stores them exactly.
    fn organ_size_range(&self) -> Option<[f64; 2]> {
        let round = |mm: f64| (mm * 100.0).round() / 100.0;
        let sizes = self
            .train_cases
            .iter()
            .filter_map(|c| self.cache.get(&c.id))
            .map(|l| round(l.organ_size_mm));
        let before = self.sizes_before.into_iter().flatten();
        sizes.chain(before).fold(None, |r, s| match r {
            None => Some([s, s]),
            Some([lo, hi]) => Some([lo.min(s), hi.max(s)]),
        })
    }

    /// What a weights file of this run says about the network, template and preprocessing.
    pub fn weights_meta(&self) -> WeightsMeta {
        let c = &self.config;
        let template = &self.template;
        WeightsMeta {
            model: ModelMeta {
                unet: UNetMeta::from(&self.unet_config()),
                decoder: DecoderMeta::from(&self.decoder_config()),
                mesh_trained: !c.loss_weights.voxels_only(),
            },
            template: TemplateMeta {
                spec: template.spec.clone(),
                classes: template.mesh.classes.clone(),
                subdivision_level: c.template_level,
                mesh: c
                    .data_template
                    .as_ref()
                    .map(|_| crate::template::data::TemplateMesh::of(&template.mesh)),
            },
            preprocessing: PreprocessingMeta {
                grid: c.grid,
                normalisation: c.normalisation,
                crop_margin: c.crop_margin,
                crop: c.crop,
                resampling: c.resampling,
                organ_size_mm: self.organ_size_range(),
            },
        }
    }

    /// Runs until `config.steps`, logging every step to `train_log.csv` and telling
    /// `observer`, validating and checkpointing as configured, and checkpointing at the end.
    /// A new run (from [`Self::new`]) refuses with [`TrainError::RunExists`] an output folder
    /// that already holds a run; temporary files a kill left there are removed.
    pub fn run(&mut self, observer: &mut impl TrainObserver) -> Result<(), TrainError> {
        let dir = self.config.output_dir.clone();
        let io = |path: PathBuf| move |source| TrainError::Io { path, source };
        std::fs::create_dir_all(&dir).map_err(io(dir.clone()))?;
        if self.fresh {
            let files = run_files(&dir);
            if !files.is_empty() {
                return Err(TrainError::RunExists {
                    dir,
                    files: files.iter().map(|f| f.to_string()).collect(),
                });
            }
            self.fresh = false;
        }
        for temp in remove_temps(&dir)? {
            self.notes
                .push(format!("removed {}, left by a killed run", temp.display()));
        }
        for note in self.notes.drain(..) {
            observer.note(&note);
        }
        let cfg_path = dir.join(CONFIG_FILE);
        write_atomic(&cfg_path, self.config.to_json().as_bytes()).map_err(io(cfg_path.clone()))?;
        let log_path = dir.join(TRAIN_LOG);
        let mut log = open_log(&log_path, &train_header())?;
        let val_path = dir.join(VAL_LOG);
        let start = self.step;
        let started = Instant::now();
        while self.step < self.config.steps {
            let row = self.train_step()?;
            let l = &row.losses;
            let line = format!(
                "{},{},{},{:.4}\n",
                row.step,
                row.case,
                l.as_array().map(|v| format!("{v:e}")).join(","),
                row.seconds
            );
            append_row(&mut log, &log_path, &line)?;
            let done = self.step - start;
            let per = started.elapsed().as_secs_f64() / done as f64;
            observer.step(
                &row,
                &StepProgress {
                    completed: self.step,
                    steps: self.config.steps,
                    seconds_per_step: per,
                    eta_seconds: per * (self.config.steps - self.step) as f64,
                },
            );
            let now = self.step;
            let every = |n: usize| n > 0 && now.is_multiple_of(n);
            if every(self.config.validation_every) && !self.val_cases.is_empty() {
                let v = self.validate()?;
                let mut f = open_log(&val_path, &val_header())?;
                let line = format!(
                    "{},{},{}\n",
                    v.step,
                    v.cases,
                    v.losses.as_array().map(|x| format!("{x:e}")).join(",")
                );
                append_row(&mut f, &val_path, &line)?;
                observer.validation(&v);
            }
            if every(self.config.checkpoint_every) {
                self.save_checkpoint()?;
                self.write_learning_curve()?;
            }
        }
        self.save_checkpoint()?;
        self.write_learning_curve()?;
        Ok(())
    }

    /// Writes [`LEARNING_CURVE`] from the CSV logs (so a resumed run plots its whole history).
    pub fn write_learning_curve(&self) -> Result<PathBuf, TrainError> {
        write_learning_curve(&self.config.output_dir)
    }
}

/// Writes `dir/`[`LEARNING_CURVE`] from the run's CSV logs in `dir`.
pub fn write_learning_curve(dir: &Path) -> Result<PathBuf, TrainError> {
    let totals = |name: &str| -> Vec<(usize, f64)> {
        let Ok(text) = std::fs::read_to_string(dir.join(name)) else {
            return Vec::new();
        };
        let mut lines = text.lines();
        let column = lines
            .next()
            .and_then(|h| h.split(',').position(|c| c == "total"));
        let Some(column) = column else {
            return Vec::new();
        };
        lines
            .filter_map(|l| {
                let cells: Vec<&str> = l.split(',').collect();
                Some((
                    cells.first()?.parse().ok()?,
                    cells.get(column)?.parse().ok()?,
                ))
            })
            .collect()
    };
    let png = crate::plot::learning_curve_png(&totals(TRAIN_LOG), &totals(VAL_LOG));
    let path = dir.join(LEARNING_CURVE);
    write_atomic(&path, &png).map_err(|source| TrainError::Io {
        path: path.clone(),
        source,
    })?;
    Ok(path)
}

/// Runs the training described by `config` on the CPU, telling `observer` about every step
/// and validation; `start` says what to do with a run already in the output folder.
pub fn train(
    config: TrainConfig,
    start: Start,
    observer: &mut impl TrainObserver,
) -> Result<Trainer, TrainError> {
    train_on(config, start, observer, Device::flex().autodiff())
}

/// [`train`] on any autodiff device (e.g. `Device::wgpu(..).autodiff()` on a GPU).
pub fn train_on(
    config: TrainConfig,
    start: Start,
    observer: &mut impl TrainObserver,
    device: Device,
) -> Result<Trainer, TrainError> {
    let mut t = match start {
        Start::New => Trainer::new_on(config, device)?,
        Start::Resume => Trainer::resume_on(config, device)?,
        Start::Force => {
            // Built first: a config that does not build must not cost the old run.
            let t = Trainer::new_on(config, device)?;
            for path in remove_run(&t.config.output_dir)? {
                observer.note(&format!("removed {} (--force)", path.display()));
            }
            t
        }
    };
    t.run(observer)?;
    Ok(t)
}

/// Which of [`RUN_FILES`] are in `dir` (a link counts as itself, even a dangling one).
pub fn run_files(dir: &Path) -> Vec<&'static str> {
    RUN_FILES
        .into_iter()
        .filter(|f| dir.join(f).symlink_metadata().is_ok())
        .collect()
}

/// Removes the run in `dir`: those of [`RUN_FILES`] that are there and the temporary files
/// of them a kill left; any other file stays. Returns what was removed.
pub fn remove_run(dir: &Path) -> Result<Vec<PathBuf>, TrainError> {
    let mut removed = remove_temps(dir)?;
    for name in run_files(dir) {
        let path = dir.join(name);
        std::fs::remove_file(&path).map_err(|source| TrainError::Io {
            path: path.clone(),
            source,
        })?;
        removed.push(path);
    }
    Ok(removed)
}

/// Removes the temporary files of [`RUN_FILES`] in `dir` ([`write_atomic`] names them
/// `.<name>.<random>.tmp`): only a kill mid-write leaves one.
fn remove_temps(dir: &Path) -> Result<Vec<PathBuf>, TrainError> {
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| TrainError::Io { path, source }
    };
    let entries = match std::fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(io(dir)(e)),
    };
    let mut removed = Vec::new();
    for entry in entries {
        let name = entry.map_err(io(dir))?.file_name();
        let name = name.to_string_lossy();
        let ours = RUN_FILES.iter().any(|f| {
            name.strip_prefix('.')
                .and_then(|n| n.strip_prefix(f))
                .is_some_and(|n| n.starts_with('.') && n.ends_with(".tmp"))
        });
        if ours {
            let path = dir.join(&*name);
            std::fs::remove_file(&path).map_err(io(&path))?;
            removed.push(path);
        }
    }
    Ok(removed)
}

fn names() -> String {
    LossValues::NAMES.join(",")
}

fn train_header() -> String {
    format!("step,case,{},seconds", names())
}

fn val_header() -> String {
    format!("step,cases,{}", names())
}

/// Errs unless `config` continues the run of `saved` (read from `file`): equal but for the
/// fields a resume may change.
fn same_run(saved: &TrainConfig, config: &TrainConfig, file: &Path) -> Result<(), TrainError> {
    let mut s = saved.clone();
    s.steps = config.steps;
    s.validation_every = config.validation_every;
    s.checkpoint_every = config.checkpoint_every;
    s.output_dir = config.output_dir.clone();
    if s == *config {
        return Ok(());
    }
    Err(TrainError::Resume(format!(
        "{} was written with a different config (only steps, validation_every and \
         checkpoint_every may change); saved config:\n{}",
        file.display(),
        saved.to_json()
    )))
}

/// Opens a CSV log for appending; a missing or empty one is first created (atomically) with
/// `header`.
fn open_log(path: &Path, header: &str) -> Result<std::fs::File, TrainError> {
    let io = |source| TrainError::Io {
        path: path.to_path_buf(),
        source,
    };
    let fresh = std::fs::metadata(path)
        .map(|m| m.len() == 0)
        .unwrap_or(true);
    if fresh {
        write_atomic(path, format!("{header}\n").as_bytes()).map_err(io)?;
    }
    std::fs::OpenOptions::new()
        .append(true)
        .open(path)
        .map_err(io)
}

/// Appends one row (ending in a newline) in one write and syncs it: a kill can tear at most
/// this row, which a resume drops, never one before it.
fn append_row(f: &mut std::fs::File, path: &Path, line: &str) -> Result<(), TrainError> {
    f.write_all(line.as_bytes())
        .and_then(|_| f.sync_data())
        .map_err(|source| TrainError::Io {
            path: path.to_path_buf(),
            source,
        })
}

/// Rewrites (atomically, when anything changes) a CSV log to `header` and its complete rows
/// whose step (first column) is below `keep_below`. A last line without its newline is a row
/// a kill tore, and any line of the wrong shape is damage: both are dropped with a note. A log
/// written before a loss term existed (its header names a subset of `header`'s columns) keeps
/// its rows, read by column name, with 0 for the terms it lacks: they were not in its loss.
/// Returns the rows kept and the notes; a missing log is left missing.
fn repair_log(
    path: &Path,
    header: &str,
    keep_below: usize,
) -> Result<(usize, Vec<String>), TrainError> {
    let bytes = match std::fs::read(path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok((0, Vec::new())),
        Err(source) => {
            return Err(TrainError::Io {
                path: path.to_path_buf(),
                source,
            });
        }
    };
    let text = String::from_utf8_lossy(&bytes);
    let columns: Vec<&str> = header.split(',').collect();
    let mut notes = Vec::new();
    let mut lines: Vec<&str> = text.split('\n').collect();
    let torn = lines.pop().unwrap_or_default();
    if !torn.is_empty() {
        notes.push(format!(
            "{}: dropped its torn last line (cut short by a kill): {torn:?}",
            path.display()
        ));
    }
    let written: Vec<&str> = lines
        .first()
        .map(|h| h.split(',').collect())
        .unwrap_or_default();
    // An older log: where each of `header`'s columns is in its rows (None: a term it lacked).
    let older = written != columns && written.iter().all(|c| columns.contains(c));
    let source: Option<Vec<Option<usize>>> = older.then(|| {
        let at = |c: &&str| written.iter().position(|w| w == c);
        columns.iter().map(at).collect()
    });
    let cells = if older { written.len() } else { columns.len() };
    let mut out = format!("{header}\n");
    let mut kept = 0;
    for (i, line) in lines.iter().enumerate().skip(1) {
        let row: Vec<&str> = line.split(',').collect();
        let step = row[0].parse::<usize>().ok();
        match step {
            Some(s) if row.len() == cells => {
                if s < keep_below {
                    match &source {
                        Some(source) => {
                            let cell = |c: &Option<usize>| c.map_or("0e0", |c| row[c]);
                            out.push_str(&source.iter().map(cell).collect::<Vec<_>>().join(","));
                        }
                        None => out.push_str(line),
                    }
                    out.push('\n');
                    kept += 1;
                }
            }
            _ => notes.push(format!(
                "{}: dropped line {} (not a row of {cells} columns): {line:?}",
                path.display(),
                i + 1
            )),
        }
    }
    if lines.first().is_some_and(|h| *h != header) {
        notes.push(format!("{}: header rewritten", path.display()));
    }
    if out != text {
        write_atomic(path, out.as_bytes()).map_err(|source| TrainError::Io {
            path: path.to_path_buf(),
            source,
        })?;
    }
    Ok((kept, notes))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A log written before the junction term existed keeps every row on resume, the term 0.
    #[test]
    fn a_log_without_a_newer_term_keeps_its_rows_with_the_term_zero() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(TRAIN_LOG);
        let old =
            "step,case,cross_entropy,dice,chamfer,edge,uniformity,normal,laplacian,total,seconds";
        let rows = [
            "0,a,1,2,3,4,5,6,7,28,0.5",
            "1,b,1,2,3,4,5,6,7,28,0.6",
            "2,c,1,2,3,4,5,6,7,28,0.7",
        ];
        std::fs::write(&path, format!("{old}\n{}\n", rows.join("\n"))).unwrap();
        let (kept, notes) = repair_log(&path, &train_header(), 2).unwrap();
        assert_eq!(kept, 2);
        assert!(
            notes.iter().any(|n| n.contains("header rewritten")),
            "{notes:?}"
        );
        let text = std::fs::read_to_string(&path).unwrap();
        let header = train_header();
        assert_eq!(
            text,
            format!("{header}\n0,a,1,2,3,4,5,6,7,0e0,28,0.5\n1,b,1,2,3,4,5,6,7,0e0,28,0.6\n")
        );
        // A header naming columns we do not know is not an older log: rows of another width
        // are damage.
        let newer = format!("{old},extra,more\n0,a,1,2,3,4,5,6,7,28,0.5,9,9\n");
        std::fs::write(&path, newer).unwrap();
        let (kept, notes) = repair_log(&path, &header, 5).unwrap();
        assert_eq!(kept, 0);
        assert!(
            notes.iter().any(|n| n.contains("dropped line 2")),
            "{notes:?}"
        );
    }
}
