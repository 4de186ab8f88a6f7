//! The training configuration (JSON, unknown fields refused).

use crate::dataset::{Case, DatasetConfig, Layout};
use crate::loss::LossWeights;
use crate::phantom::OrganPhantom;
use crate::template::{Organ, TemplateSpec};
use crate::volume::physical::Resampling;
use crate::volume::preprocess::{Crop, Normalisation};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

use super::TrainError;
use super::step::Augmentation;

/// Everything a training run depends on. Two runs with the same config produce the same
/// log, bit for bit (CPU `flex` backend), and a run resumed from a checkpoint continues it.
///
/// Only `organ`, `steps` and `output_dir` are required; every other field has the default
/// given in its description. The defaults make a small model that trains in minutes on a
/// CPU; `models/*.json` are the shipped models' configs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// The organ (required): selects the template preset and the U-Net's classes (background
    /// + parts).
    pub organ: Organ,
    /// The cases. Default: 16 synthetic phantoms of `organ` (seeds 0..16).
    #[serde(default)]
    pub dataset: Option<DatasetConfig>,
    /// More training cases, after `dataset`'s (whose last `validation_cases` stay the
    /// validation set; none of these is used for validation): e.g. phantoms beside cases
    /// made from a real label map, so one model learns both. Their case ids are prefixed
    /// `extraK_` (K from 1), so two datasets may share seeds or file names. Default none.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub extra_datasets: Vec<DatasetConfig>,
    /// Network input grid `[x, y, z]`, each side `>= 4` and divisible by
    /// `2^(unet_levels-1)`. Default `[32, 32, 32]`.
    #[serde(default = "default_grid")]
    pub grid: [usize; 3],
    /// The region the network sees: the labels' box (`"labels"`, default; at inference a
    /// first pass on the whole scan finds it) or the whole scan (`"full"`).
    #[serde(default)]
    pub crop: Crop,
    /// Fraction of the labels' bounding box added on every side before resampling, in
    /// `[0, 1]`: context around the organ for the U-Net. Default 0.1.
    #[serde(default = "default_margin")]
    pub crop_margin: f64,
    /// How the region becomes the network grid: `"isotropic"` (default: the region's box grown
    /// to one spacing in mm along every axis, anti-aliased, the scan's minimum outside it) or
    /// `"stretch"` (the region squeezed onto the grid axis by axis, as the first shipped
    /// models were trained).
    #[serde(default = "default_resampling")]
    pub resampling: Resampling,
    /// With `crop: "labels"`, the fraction of steps (in `[0, 1]`) that show the network the
    /// whole scan instead of the labels' box: it then also learns the coarse, localising view
    /// that the first pass of a reconstruction gives it. Default 0.
    #[serde(default)]
    pub full_view_fraction: f64,
    /// Intensity normalisation before the network. Default `{"kind": "per_instance"}`
    /// (zero mean, unit std per scan), which suits MR and phantoms alike.
    #[serde(default = "default_normalisation")]
    pub normalisation: Normalisation,
    /// The template. Default: the organ's preset. Its parts must be the organ's parts (the
    /// label values of the data); e.g. the independent-spheres baseline of `models/`.
    #[serde(default)]
    pub template: Option<TemplateSpec>,
    /// Subdivision/spherification levels of the template (stage 0's mesh). Default 0; every
    /// level quadruples the faces.
    #[serde(default)]
    pub template_level: u32,
    /// The data-based template of the ablation instead of the glued spheres: the labels of
    /// the `organ` phantom of `seed` meshed, decimated to `target_vertices` and given the
    /// template spec's classes (`template_level` is then unused). Default: none.
    #[serde(default)]
    pub data_template: Option<DataTemplate>,
    /// Mesh-decoder stages, in `1..=5` ([`crate::limits::MAX_DECODER_STAGES`]; each after the
    /// first subdivides the mesh once, and the last may work on a mesh of at most
    /// [`crate::limits::MAX_SUBDIVISION_LEVELS`]).
    /// Default 2.
    #[serde(default = "default_stages")]
    pub decoder_stages: usize,
    /// Hidden width of the decoder's graph convolutions, `>= 1`. Default 32.
    #[serde(default = "default_hidden")]
    pub decoder_hidden: usize,
    /// Graph convolutions per decoder stage, `>= 2`. Default 3.
    #[serde(default = "default_graph_convs")]
    pub graph_convs: usize,
    /// Voxel2Mesh learned neighbourhood sampling: offset points per vertex, in `0..=64`.
    /// Default 0 (off: features are sampled at the vertex only).
    #[serde(default)]
    pub neighbourhood_points: usize,
    /// U-Net resolution levels including the bottleneck, in `1..=6`. Default 3.
    #[serde(default = "default_unet_levels")]
    pub unet_levels: usize,
    /// U-Net channels at full resolution (doubling per level), `>= 1`. Default 8.
    #[serde(default = "default_base_channels")]
    pub unet_base_channels: usize,
    /// Points sampled per class on the predicted and on the ground-truth surface for the
    /// Chamfer loss, `>= 1`. Default 500.
    #[serde(default = "default_points")]
    pub points_per_class: usize,
    /// Whether the Dice loss counts the background class. Default true (the paper's CE +
    /// Dice on all labels).
    #[serde(default = "default_true")]
    pub dice_background: bool,
    /// Weights of the loss terms, each finite and `>= 0`. Default
    /// [`LossWeights::default`] (Voxel2Mesh's, plus Dice 1 and edge uniformity 1).
    #[serde(default)]
    pub loss_weights: LossWeights,
    /// Random rotation, scaling and intensity change per training step. Default: off.
    #[serde(default)]
    pub augmentation: Augmentation,
    /// Adam learning rate, `> 0`. Default 1e-4.
    #[serde(default = "default_lr")]
    pub lr: f64,
    /// Cosine decay of the learning rate from `lr` (default: none, a constant `lr`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lr_decay: Option<LrDecay>,
    /// Total optimisation steps (required, `>= 1`; one case per step).
    pub steps: usize,
    /// Validate every this many steps. Default 0: never.
    #[serde(default)]
    pub validation_every: usize,
    /// The last `validation_cases` cases of the dataset are held out for validation. Default
    /// 0; must leave at least one training case.
    #[serde(default)]
    pub validation_cases: usize,
    /// Write a checkpoint every this many steps. Default 0: only at the end.
    #[serde(default)]
    pub checkpoint_every: usize,
    /// Seeds the network's initialisation, the data order and every surface sample.
    /// Default 0.
    #[serde(default)]
    pub seed: u64,
    /// Where `train_log.csv`, `val_log.csv`, `checkpoint.pmck`, `model.safetensors` and
    /// `learning_curve.png` go (required; created if missing).
    pub output_dir: PathBuf,
}

fn default_grid() -> [usize; 3] {
    [32, 32, 32]
}
fn default_margin() -> f64 {
    0.1
}
fn default_resampling() -> Resampling {
    Resampling::Isotropic
}
fn default_normalisation() -> Normalisation {
    Normalisation::PerInstance
}
fn default_stages() -> usize {
    2
}
fn default_hidden() -> usize {
    32
}
fn default_graph_convs() -> usize {
    3
}
fn default_unet_levels() -> usize {
    3
}
fn default_base_channels() -> usize {
    8
}
fn default_points() -> usize {
    500
}
fn default_true() -> bool {
    true
}
fn default_lr() -> f64 {
    1e-4
}

/// A cosine decay of the learning rate: from `lr` at step 0 to `final_lr` at step `steps`,
/// then held there. Its own length, not the run's, so a resume that raises the run's `steps`
/// keeps the rate of every step already taken.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LrDecay {
    /// The rate at and after step `steps` (`> 0`, at most `lr`).
    pub final_lr: f64,
    /// Steps the decay takes (`>= 1`).
    pub steps: usize,
}

/// Where the data-based template comes from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DataTemplate {
    /// The phantom seed (a training case).
    pub seed: u64,
    /// Vertices the meshed labels are decimated to.
    pub target_vertices: usize,
}

impl TrainConfig {
    /// Parses and validates a JSON config.
    pub fn from_json(text: &str) -> Result<Self, TrainError> {
        let config: Self =
            serde_json::from_str(text).map_err(|e| TrainError::Config(e.to_string()))?;
        config.validate()?;
        Ok(config)
    }

    /// Parses and validates a config from the bytes of its file, as `printmesh train
    /// --config` reads it: at most [`crate::limits::MAX_SPEC_FILE_BYTES`], UTF-8, then
    /// [`Self::from_json`].
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, TrainError> {
        crate::limits::MAX_SPEC_FILE_BYTES
            .check("the size of the training config in bytes", bytes.len())
            .map_err(|e| TrainError::Config(e.to_string()))?;
        let text = std::str::from_utf8(bytes)
            .map_err(|e| TrainError::Config(format!("the config is not UTF-8 text: {e}")))?;
        Self::from_json(text)
    }

    /// Pretty JSON that [`Self::from_json`] reads back (the run's `config.json`).
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("a TrainConfig always serialises")
    }

    /// The dataset, with the default filled in.
    pub fn dataset(&self) -> DatasetConfig {
        self.dataset.clone().unwrap_or(DatasetConfig {
            layout: Layout::Synthetic {
                organ: self.organ,
                count: 16,
                first_seed: 0,
                options: Box::default(),
            },
            root: PathBuf::new(),
        })
    }

    /// The training and validation cases: `dataset`'s, its last `validation_cases` held out
    /// for validation, then every case of `extra_datasets` for training (ids prefixed
    /// `extraK_`).
    pub fn cases(&self) -> Result<(Vec<Case>, Vec<Case>), TrainError> {
        let mut train = self.dataset().cases()?;
        if self.validation_cases >= train.len() {
            return Err(TrainError::Config(format!(
                "validation_cases = {} leaves no training case (the dataset has {})",
                self.validation_cases,
                train.len()
            )));
        }
        let validation = train.split_off(train.len() - self.validation_cases);
        for (k, d) in self.extra_datasets.iter().enumerate() {
            train.extend(d.cases()?.into_iter().map(|c| Case {
                id: format!("extra{}_{}", k + 1, c.id),
                ..c
            }));
        }
        Ok((train, validation))
    }

    /// The template spec: `template`, or the organ's preset.
    pub fn template_spec(&self) -> Result<TemplateSpec, TrainError> {
        match &self.template {
            Some(spec) => Ok(spec.clone()),
            None => TemplateSpec::from_json(self.organ.spec_json())
                .map_err(|e| TrainError::Template(e.to_string())),
        }
    }

    /// The learning rate of step `step` (0-based): `lr`, or its cosine decay.
    pub fn lr_at(&self, step: usize) -> f64 {
        match self.lr_decay {
            None => self.lr,
            Some(d) => {
                let t = (step as f64 / d.steps as f64).min(1.0);
                let cosine = 0.5 * (1.0 + (std::f64::consts::PI * t).cos());
                d.final_lr + (self.lr - d.final_lr) * cosine
            }
        }
    }

    /// How a training step sees its case: the crop (or, `full`, the whole scan) with this
    /// config's resampling, normalisation and augmentation.
    pub fn view(&self, full: bool) -> super::View<'_> {
        super::View {
            full,
            resampling: self.resampling,
            normalisation: self.normalisation,
            augmentation: &self.augmentation,
        }
    }

    /// Checks the values serde cannot: every message says which field and what is allowed.
    pub fn validate(&self) -> Result<(), TrainError> {
        let bad = |m: String| Err(TrainError::Config(m));
        if self.unet_levels == 0 || self.unet_levels > 6 {
            return bad(format!(
                "unet_levels = {} must lie in 1..=6",
                self.unet_levels
            ));
        }
        let div = 1usize << (self.unet_levels - 1);
        if self.grid.iter().any(|&n| n < 4 || !n.is_multiple_of(div)) {
            return bad(format!(
                "grid {:?}: every side must be >= 4 and divisible by 2^(unet_levels-1) = {div}",
                self.grid
            ));
        }
        if self.unet_base_channels == 0 {
            return bad("unet_base_channels must be >= 1".into());
        }
        let voxels = self.grid.iter().map(|&n| n as u64).product::<u64>();
        let channels = (2 * self.unet_base_channels).max(self.organ.parts().len() + 1) as u64;
        if let Err(e) = crate::limits::MAX_GRID_VOXEL_CHANNELS.check(
            "elements of the largest network tensor (grid voxels × channels)",
            voxels.saturating_mul(channels),
        ) {
            return bad(format!(
                "grid {:?} with unet_base_channels {}: {e}",
                self.grid, self.unet_base_channels
            ));
        }
        let max_stages = crate::limits::MAX_DECODER_STAGES;
        if self.decoder_stages == 0 || self.decoder_stages > max_stages.usize() {
            return bad(format!(
                "decoder_stages = {} must lie in 1..={} (printmesh::limits::{})",
                self.decoder_stages, max_stages.max, max_stages.name
            ));
        }
        // Stage s of the decoder works on the template subdivided s more times: its last mesh
        // is the template at level template_level + decoder_stages - 1, capped as templates are.
        if let Err(e) = crate::limits::check_last_decoder_stage(
            self.template_level.into(),
            self.decoder_stages as u64,
        ) {
            return bad(e.to_string());
        }
        if self.graph_convs < 2 || self.decoder_hidden == 0 {
            return bad("graph_convs must be >= 2 and decoder_hidden >= 1".into());
        }
        if self.neighbourhood_points > 64 {
            return bad(format!(
                "neighbourhood_points = {} must lie in 0..=64",
                self.neighbourhood_points
            ));
        }
        if self.points_per_class == 0 {
            return bad("points_per_class must be >= 1".into());
        }
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return bad(format!("lr = {} must be a positive number", self.lr));
        }
        if self.steps == 0 {
            return bad("steps must be >= 1".into());
        }
        if let Some(d) = self.lr_decay
            && !(d.final_lr.is_finite()
                && d.final_lr > 0.0
                && d.final_lr <= self.lr
                && d.steps >= 1)
        {
            return bad(format!(
                "lr_decay: final_lr = {} must lie in (0, lr = {}] and steps = {} be >= 1",
                d.final_lr, self.lr, d.steps
            ));
        }
        if !(self.crop_margin.is_finite() && (0.0..=1.0).contains(&self.crop_margin)) {
            return bad(format!(
                "crop_margin = {} must lie in [0, 1]",
                self.crop_margin
            ));
        }
        if !(self.full_view_fraction.is_finite() && (0.0..=1.0).contains(&self.full_view_fraction))
        {
            return bad(format!(
                "full_view_fraction = {} must lie in [0, 1]",
                self.full_view_fraction
            ));
        }
        if let Err(e) = self.normalisation.check() {
            return bad(e.to_string());
        }
        self.augmentation.validate()?;
        if let Some(spec) = &self.template {
            // First the spec's own checks: its counts are capped before its names are listed.
            spec.validate()
                .map_err(|e| TrainError::Config(format!("template: {e}")))?;
            let names: Vec<&str> = spec.parts.iter().map(|p| p.name.as_str()).collect();
            let organ: Vec<&str> = self.organ.parts().iter().map(|p| p.1).collect();
            if names != organ {
                return bad(format!(
                    "template parts {names:?} must be the {} parts {organ:?}, in that order",
                    self.organ.name()
                ));
            }
        }
        let w = &self.loss_weights;
        for (name, v) in [
            ("chamfer", w.chamfer),
            ("edge", w.edge),
            ("uniformity", w.uniformity),
            ("normal", w.normal),
            ("laplacian", w.laplacian),
            ("junction", w.junction),
            ("cross_entropy", w.cross_entropy),
            ("dice", w.dice),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(format!("loss_weights.{name} = {v} must be finite and >= 0"));
            }
        }
        let datasets = self.dataset.iter().map(|d| ("dataset".to_string(), d));
        let extra = (self.extra_datasets.iter().enumerate())
            .map(|(k, d)| (format!("extra_datasets[{k}]"), d));
        for (name, d) in datasets.chain(extra) {
            let Layout::Synthetic { organ, count, .. } = &d.layout else {
                continue;
            };
            if *organ != self.organ {
                return bad(format!(
                    "{name} is synthetic {} but organ is {}",
                    organ.name(),
                    self.organ.name()
                ));
            }
            if *count == 0 {
                return bad(format!("{name}.layout.count must be >= 1"));
            }
            // The cases are listed before training: a count is memory.
            if let Err(e) = Layout::check_count(*count) {
                return bad(format!("{name}: {e}"));
            }
        }
        if self.output_dir.as_os_str().is_empty() {
            return bad("output_dir must name a folder".into());
        }
        Ok(())
    }
}
