//! One case through the network and the losses: preprocessing (crop to the labels' box with a
//! margin, resample to the grid, normalise), the ground-truth multi-label surface in normalised
//! coordinates, and the loss terms of one forward pass.

use burn::tensor::activation::softmax;
use burn::tensor::{Device, Int, Tensor, TensorData};

use crate::dataset::Case;
use crate::loss::{
    MeshIndex, StageLosses, SurfaceSampler, VoxelLosses, cross_entropy, edge_length,
    edge_uniformity, junction_angle, laplacian, normal_consistency, one_hot_channels,
    per_class_chamfer, soft_dice,
};
use crate::mesh::{ClassTable, LabeledMesh};
use crate::model::DecoderTopology;
use crate::model::align::{AlignConfig, TemplateMoments, apply_affine, class_moments, fit_affine};
use crate::phantom::OrganPhantom;
use crate::surface::{LabelSpec, extract};
use crate::volume::orientation::WorldBox;
use crate::volume::physical::Resampling;
use crate::volume::preprocess::{
    Crop, GridMapping, Normalisation, VoxelBox, normalise, resample_labels,
};
use crate::volume::{ImageVolume, LabelVolume, ReadOptions};
use crate::weights::Network;
use glam::{DMat3, DVec3};
use rand::RngCore;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::{TrainConfig, TrainError};

/// A case as read from disk (or generated), with its ground-truth surface in world
/// coordinates: cached per case, it never changes.
#[derive(Clone, Debug)]
pub struct LoadedCase {
    /// The case's id.
    pub id: String,
    /// The scan as read (or generated), on its own grid.
    pub image: ImageVolume,
    /// Part labels (0 background, 1..=P in template order) on the image's grid.
    pub labels: LabelVolume,
    /// Ground-truth multi-label surface, world (RAS mm) positions.
    pub surface: LabeledMesh,
    /// For every template class id: the ground-truth class id of the same part or wall.
    pub class_map: Vec<Option<u32>>,
    /// The network grid's place in the scan before augmentation.
    pub mapping: GridMapping,
    /// The grid over the whole scan (what the first, localising pass of a reconstruction
    /// sees), for the steps that train on the full view (`TrainConfig::full_view_fraction`).
    pub full_mapping: GridMapping,
    /// Largest side (mm) of the labels' world box: the organ's size, recorded in the weights
    /// so a reconstruction can tell a found region that cannot be the organ.
    pub organ_size_mm: f64,
}

/// A case ready for the network (CPU side), possibly augmented.
#[derive(Clone, Debug)]
pub struct PreparedCase {
    /// The case's id.
    pub id: String,
    /// `[x, y, z]` of the network grid.
    pub grid: [usize; 3],
    /// Normalised image, x fastest (= `[D, H, W]` row-major with x ↔ W).
    pub image: Vec<f32>,
    /// Part labels (0 background, 1..=P) on the grid, same order.
    pub labels: Vec<i64>,
    /// Ground-truth multi-label surface, positions in normalised network coordinates.
    pub surface: LabeledMesh,
    /// For every template class id: the ground-truth class id of the same part or wall.
    pub class_map: Vec<Option<u32>>,
}

/// Loads `case`, places the network grid (the whole scan, or the labels' box with a margin)
/// and extracts its ground-truth surface.
pub fn load_case(
    case: &Case,
    config: &TrainConfig,
    template_classes: &ClassTable,
) -> Result<LoadedCase, TrainError> {
    let err = |m: String| TrainError::Case {
        case: case.id.clone(),
        message: m,
    };
    let (image, labels) = case.load(&ReadOptions::default())?;
    let labelled = VoxelBox::of_labels(&labels)
        .ok_or_else(|| err("every voxel is background: nothing to train on".into()))?;
    let labelled_world = WorldBox::of_voxels(&labels, labelled);
    let whole = VoxelBox::all(labels.dims);
    // Stretched grids keep the voxel-box mapping the first models were trained with;
    // isotropic ones are placed on world boxes, as at inference.
    let place = |region: VoxelBox, world: WorldBox| {
        match config.resampling {
            Resampling::Stretch => {
                GridMapping::new(&labels, region, config.grid).map_err(|e| e.to_string())
            }
            Resampling::Isotropic => Resampling::Isotropic
                .mapping(&labels, world, config.grid)
                .map_err(|e| e.to_string()),
        }
        .map_err(err)
    };
    let full_mapping = place(whole, WorldBox::of_voxels(&labels, whole))?;
    let mapping = match config.crop {
        Crop::Labels => place(
            labelled.with_margin(config.crop_margin, labels.dims),
            labelled_world.with_margin(config.crop_margin),
        )?,
        Crop::Full => full_mapping,
    };
    let parts = config.organ.parts();
    let max_label = parts.len() as u16;
    if let Some(v) = labels.data.iter().find(|&&v| v > max_label) {
        return Err(err(format!(
            "label value {v} is not a part of {} (1..={max_label})",
            config.organ.name()
        )));
    }
    let surface =
        extract(&labels, &LabelSpec::from_named(parts)).map_err(|e| err(e.to_string()))?;
    let class_map = template_classes.matching(&surface.classes);
    Ok(LoadedCase {
        id: case.id.clone(),
        image,
        labels,
        surface,
        class_map,
        mapping,
        full_mapping,
        organ_size_mm: labelled_world.extent().max_element(),
    })
}

/// A uniform draw in [0, 1) from the top 53 bits of one `u64` (exact in f64).
pub(super) fn unit_interval(rng: &mut impl RngCore) -> f64 {
    (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64
}

/// Random rotation, scaling and intensity change of one training step (all off by default).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Augmentation {
    /// Rotation about a uniformly random axis by an angle uniform in ±this (degrees).
    #[serde(default)]
    pub rotation_deg: f64,
    /// Isotropic scaling by a factor uniform in [1 − s, 1 + s].
    #[serde(default)]
    pub scale: f64,
    /// After normalisation, x ↦ x·(1 + a·u) + a·v with u, v uniform in [−1, 1].
    #[serde(default)]
    pub intensity: f64,
    /// Translation of the grid along every world axis by uniform in ±this × the grid box's
    /// side: at inference the box comes from a localiser, a user or the model's own first
    /// pass, never exactly centred on the organ, and a model that only ever saw centred boxes
    /// marks the box's centre whatever lies there.
    #[serde(default)]
    pub shift: f64,
}

impl Augmentation {
    /// Whether every amount is 0: the step then draws no augmentation from the RNG, so runs
    /// without augmentation keep their RNG stream.
    pub fn is_off(&self) -> bool {
        *self == Self::default()
    }

    /// Checks every amount is finite and within its bound (rotation 180°, scale 0.5,
    /// intensity 1): the error names the field, as [`TrainConfig::validate`] reports it.
    pub fn validate(&self) -> Result<(), TrainError> {
        for (name, v, max) in [
            ("rotation_deg", self.rotation_deg, 180.0),
            ("scale", self.scale, 0.5),
            ("intensity", self.intensity, 1.0),
            ("shift", self.shift, 0.5),
        ] {
            if !(v.is_finite() && (0.0..=max).contains(&v)) {
                return Err(TrainError::Config(format!(
                    "augmentation.{name} = {v} must lie in [0, {max}]"
                )));
            }
        }
        Ok(())
    }

    /// Draws one step's parameters: (world-space linear map, translation as fractions of the
    /// grid box's side, intensity gain, offset). The translation is drawn last and only when
    /// on, so runs without it keep their RNG stream.
    fn draw(&self, rng: &mut impl RngCore) -> (DMat3, DVec3, f32, f32) {
        let mut uniform = || unit_interval(rng) * 2.0 - 1.0;
        let axis = DVec3::new(uniform(), uniform(), uniform());
        let angle = (self.rotation_deg * uniform()).to_radians();
        let scale = 1.0 + self.scale * uniform();
        let gain = 1.0 + self.intensity * uniform();
        let offset = self.intensity * uniform();
        let rotation = match axis.try_normalize() {
            Some(axis) => DMat3::from_axis_angle(axis, angle),
            None => DMat3::IDENTITY,
        };
        let shift = if self.shift > 0.0 {
            DVec3::new(uniform(), uniform(), uniform()) * self.shift
        } else {
            DVec3::ZERO
        };
        (rotation * scale, shift, gain as f32, offset as f32)
    }
}

/// How one step sees its case: which grid, how it is sampled and normalised, and the
/// augmentation (drawn only when an RNG is given).
#[derive(Clone, Copy, Debug)]
pub struct View<'a> {
    /// The whole scan ([`LoadedCase::full_mapping`]) instead of the training crop.
    pub full: bool,
    /// How the scan is resampled onto the grid.
    pub resampling: Resampling,
    /// The intensity normalisation.
    pub normalisation: Normalisation,
    /// The random rotation, scaling and intensity change.
    pub augmentation: &'a Augmentation,
}

/// Resamples a loaded case onto the network grid as `view` says (augmented when the view's
/// augmentation is on and an RNG is given), normalises it and maps its surface into
/// normalised network coordinates.
pub fn prepare_case(
    case: &LoadedCase,
    view: View<'_>,
    rng: Option<&mut ChaCha8Rng>,
) -> Result<PreparedCase, TrainError> {
    let err = |m: String| TrainError::Case {
        case: case.id.clone(),
        message: m,
    };
    let base = if view.full {
        case.full_mapping
    } else {
        case.mapping
    };
    let augment = view.augmentation;
    let (mapping, gain, offset) = match rng {
        Some(rng) if !augment.is_off() => {
            let (linear, shift, gain, offset) = augment.draw(rng);
            let shift = shift * base.world_box().extent();
            (base.transformed(&case.labels, linear, shift), gain, offset)
        }
        _ => (base, 1.0, 0.0),
    };
    let how = view.normalisation;
    let mut img = view
        .resampling
        .resample(&case.image, &mapping)
        .map_err(|e| err(e.to_string()))?;
    normalise(&mut img, how);
    if gain != 1.0 || offset != 0.0 {
        for x in &mut img.data {
            *x = *x * gain + offset;
        }
    }
    let lab = resample_labels(&case.labels, &mapping).map_err(|e| err(e.to_string()))?;
    let mut surface = case.surface.clone();
    for p in &mut surface.positions {
        *p = mapping.world_to_normalised(p.as_dvec3()).as_vec3();
    }
    Ok(PreparedCase {
        id: case.id.clone(),
        grid: mapping.grid,
        image: img.data,
        labels: lab.data.iter().map(|&v| v as i64).collect(),
        surface,
        class_map: case.class_map.clone(),
    })
}

/// What the network and the losses need that does not change between steps.
pub struct StaticParts {
    /// The template subdivided for every decoder stage.
    pub topology: DecoderTopology,
    /// Edge and face indices of every stage's mesh, for the regularisers.
    pub indices: Vec<MeshIndex>,
    /// The template's part moments, what the alignment maps onto the prediction.
    pub template_moments: TemplateMoments,
    /// Settings of the alignment fit.
    pub align: AlignConfig,
    /// Supervised template classes.
    pub supervised: Vec<u32>,
    /// Faces of every supervised class, per stage.
    pub class_faces: Vec<Vec<Vec<u32>>>,
    /// Voxel classes of the U-Net: background + parts.
    pub classes: usize,
}

/// The loss terms of one forward pass (tensors, for backward).
pub struct Losses {
    /// Cross-entropy and soft Dice of the U-Net's logits.
    pub voxel: VoxelLosses,
    /// Chamfer and regularisers of every decoder stage's mesh.
    pub stages: Vec<StageLosses>,
    /// The weighted sum ([`LossWeights::total`](crate::loss::LossWeights::total)), `[1]`:
    /// what backward runs on.
    pub total: Tensor<1>,
}

/// Host values of the loss terms: stage terms are the mean over stages (unweighted).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LossValues {
    /// Voxel cross-entropy of the U-Net.
    pub cross_entropy: f64,
    /// Soft Dice loss (1 − Dice) of the U-Net.
    pub dice: f64,
    /// Per-class Chamfer distance, mean over the supervised classes.
    pub chamfer: f64,
    /// Edge length regulariser.
    pub edge: f64,
    /// Edge length uniformity regulariser.
    pub uniformity: f64,
    /// Normal consistency regulariser (1 − cos between faces sharing an edge).
    pub normal: f64,
    /// Laplacian smoothing regulariser.
    pub laplacian: f64,
    /// Junction-angle regulariser (sheets closing in on each other where three faces meet).
    pub junction: f64,
    /// The weighted sum that was minimised.
    pub total: f64,
}

impl LossValues {
    /// The fields' names in [`Self::as_array`] order: the CSV logs' column names.
    pub const NAMES: [&'static str; 9] = [
        "cross_entropy",
        "dice",
        "chamfer",
        "edge",
        "uniformity",
        "normal",
        "laplacian",
        "junction",
        "total",
    ];

    /// The values in [`Self::NAMES`] order.
    pub fn as_array(&self) -> [f64; 9] {
        [
            self.cross_entropy,
            self.dice,
            self.chamfer,
            self.edge,
            self.uniformity,
            self.normal,
            self.laplacian,
            self.junction,
            self.total,
        ]
    }
}

pub(crate) fn scalar(t: &Tensor<1>) -> f64 {
    t.clone()
        .into_data()
        .iter::<f64>()
        .next()
        .unwrap_or(f64::NAN)
}

impl Losses {
    /// Reads every term back to the host (blocking); stage terms are averaged over stages.
    pub fn values(&self) -> LossValues {
        let n = self.stages.len() as f64;
        // No stages (voxels-only training): the mesh terms are 0 (an empty f64 sum is −0).
        let mean = |f: &dyn Fn(&StageLosses) -> &Tensor<1>| {
            if self.stages.is_empty() {
                return 0.0;
            }
            self.stages.iter().map(|s| scalar(f(s))).sum::<f64>() / n
        };
        LossValues {
            cross_entropy: scalar(&self.voxel.cross_entropy),
            dice: scalar(&self.voxel.dice),
            chamfer: mean(&|s| &s.chamfer),
            edge: mean(&|s| &s.edge),
            uniformity: mean(&|s| &s.uniformity),
            normal: mean(&|s| &s.normal),
            laplacian: mean(&|s| &s.laplacian),
            junction: mean(&|s| &s.junction),
            total: scalar(&self.total),
        }
    }
}

/// Forward pass and every loss of one case (points per class, loss weights and the Dice
/// background flag from `config`). `sample_seed` draws the surface samples (predicted
/// and ground truth) of this step.
///
/// The loss is PrIntMesh's: Voxel2Mesh's voxel terms (cross-entropy + soft Dice) plus, per
/// stage, Chamfer per supervised class (every part and every shared wall) and the mesh
/// regularisers, weighted by `config.loss_weights`.
///
/// # Shapes
///
/// - `case.image`, `case.labels`: `[1, 1, D, H, W]` / `[1, D, H, W]` once on `device`, with
///   `[W, H, D] = case.grid`
/// - every term of the result: `[1]`
pub fn forward_losses(
    net: &Network,
    st: &StaticParts,
    case: &PreparedCase,
    config: &TrainConfig,
    sample_seed: u64,
    device: &Device,
) -> Losses {
    let points = config.points_per_class;
    let [nx, ny, nz] = case.grid;
    let image: Tensor<5> = Tensor::from_data(
        TensorData::new(case.image.clone(), [1, 1, nz, ny, nx]),
        device,
    );
    let labels: Tensor<4, Int> = Tensor::from_data(
        TensorData::new(case.labels.clone(), [1, nz, ny, nx]),
        device,
    );
    let out = net.unet.forward(image);
    let voxel = VoxelLosses {
        cross_entropy: cross_entropy(out.logits.clone(), labels.clone()),
        dice: soft_dice(
            softmax(out.logits.clone(), 1),
            one_hot_channels(labels, st.classes),
            config.dice_background,
        ),
    };
    if config.loss_weights.voxels_only() {
        let total = config.loss_weights.total(&voxel, &[]);
        return Losses {
            voxel,
            stages: Vec::new(),
            total,
        };
    }
    // Alignment on detached moments: no gradient through the affine.
    let moments = class_moments(out.logits.clone().detach());
    let affine = fit_affine(&moments, &st.template_moments, &st.align);
    let v0 = apply_affine(
        affine.linear,
        affine.translation,
        st.topology.initial_vertices(device),
    );
    let mesh = net.decoder.forward(&out.features, v0, &st.topology);
    let mut stages = Vec::with_capacity(mesh.vertices.len());
    for (s, verts) in mesh.vertices.iter().enumerate() {
        let topo = &st.topology.stages[s];
        let [_, v, _] = verts.dims();
        let verts: Tensor<2> = verts.clone().reshape([v, 3]);
        let mut pairs = Vec::new();
        for (k, &c) in st.supervised.iter().enumerate() {
            let Some(g) = case.class_map[c as usize] else {
                continue;
            };
            let gt_faces = case.surface.faces_of_class(g);
            let seed = mix(sample_seed, s as u64, c as u64);
            let gt = case
                .surface
                .sample_points(&gt_faces, points, seed ^ 0x5eed)
                .points;
            if gt.is_empty() || st.class_faces[s][k].is_empty() {
                continue;
            }
            let sampler =
                SurfaceSampler::from_mesh(&topo.mesh, &st.class_faces[s][k], points, seed, device);
            if sampler.is_empty() {
                continue;
            }
            let flat: Vec<f32> = gt.iter().flat_map(|p| p.to_array()).collect();
            let target: Tensor<2> = Tensor::from_data(TensorData::new(flat, [gt.len(), 3]), device);
            pairs.push((sampler.points(&verts), target));
        }
        let chamfer = per_class_chamfer(&pairs).unwrap_or_else(|| Tensor::<1>::zeros([1], device));
        let index = &st.indices[s];
        stages.push(StageLosses {
            chamfer,
            edge: edge_length(&verts, index),
            uniformity: edge_uniformity(&verts, index),
            normal: normal_consistency(&verts, index),
            laplacian: laplacian(&verts, index),
            junction: junction_angle(&verts, index),
        });
    }
    let total = config.loss_weights.total(&voxel, &stages);
    Losses {
        voxel,
        stages,
        total,
    }
}

/// A seed per (step seed, stage, class): SplitMix64 of the combination.
fn mix(seed: u64, stage: u64, class: u64) -> u64 {
    let mut z = seed ^ stage.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ class.wrapping_mul(0xBF58_476D);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}
