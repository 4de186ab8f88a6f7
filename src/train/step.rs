//! One case through the network and the losses: preprocessing (crop to the labels' box with a
//! margin, resample to the grid, normalise), the ground-truth multi-label surface in normalised
//! coordinates, and the loss terms of one forward pass.

use burn::tensor::activation::softmax;
use burn::tensor::{Device, Int, Tensor, TensorData};

use crate::dataset::Case;
use crate::loss::{
    MeshIndex, StageLosses, SurfaceSampler, VoxelLosses, cross_entropy, edge_length,
    edge_uniformity, laplacian, normal_consistency, one_hot_channels, per_class_chamfer, soft_dice,
};
use crate::mesh::{ClassKind, ClassTable, LabeledMesh};
use crate::model::DecoderTopology;
use crate::model::align::{AlignConfig, TemplateMoments, apply_affine, class_moments, fit_affine};
use crate::phantom::OrganPhantom;
use crate::surface::{LabelSpec, extract};
use crate::template::Organ;
use crate::volume::ReadOptions;
use crate::volume::preprocess::{
    GridMapping, Normalisation, VoxelBox, normalise, resample_image, resample_labels,
};

use super::{PrintMeshNet, TrainConfig, TrainError};

/// A case ready for the network (CPU side; cached per case, it never changes).
#[derive(Clone, Debug)]
pub struct PreparedCase {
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

/// Loads `case`, crops, resamples, normalises, and extracts its ground-truth surface.
pub fn prepare_case(
    case: &Case,
    organ: Organ,
    grid: [usize; 3],
    margin: f64,
    how: Normalisation,
    template_classes: &ClassTable,
) -> Result<PreparedCase, TrainError> {
    let err = |m: String| TrainError::Case {
        case: case.id.clone(),
        message: m,
    };
    let (image, labels) = case.load(&ReadOptions::default())?;
    let region = VoxelBox::of_labels(&labels)
        .ok_or_else(|| err("every voxel is background: nothing to train on".into()))?
        .with_margin(margin, labels.dims);
    let map = GridMapping::new(&labels, region, grid).map_err(err)?;
    let mut img = resample_image(&image, &map).map_err(err)?;
    normalise(&mut img, how);
    let lab = resample_labels(&labels, &map).map_err(err)?;
    let parts = organ.parts();
    let max_label = parts.len() as u16;
    if let Some(v) = lab.data.iter().find(|&&v| v > max_label) {
        return Err(err(format!(
            "label value {v} is not a part of {} (1..={max_label})",
            organ.name()
        )));
    }
    let spec = LabelSpec::from_named(parts);
    let mut surface = extract(&labels, &spec).map_err(|e| err(e.to_string()))?;
    for p in &mut surface.positions {
        *p = map.world_to_normalised(p.as_dvec3()).as_vec3();
    }
    let class_map = match_classes(template_classes, &surface.classes);
    Ok(PreparedCase {
        id: case.id.clone(),
        grid,
        image: img.data,
        labels: lab.data.iter().map(|&v| v as i64).collect(),
        surface,
        class_map,
    })
}

/// Template class → ground-truth class: parts by name, walls by the names of their two parts.
fn match_classes(template: &ClassTable, truth: &ClassTable) -> Vec<Option<u32>> {
    template
        .classes
        .iter()
        .enumerate()
        .map(|(i, c)| match c.kind {
            ClassKind::Part => truth.id_of(&c.name),
            ClassKind::Wall { .. } => {
                let [a, b] = template.wall_parts(i as u32)?;
                truth.wall_between(truth.id_of(a)?, truth.id_of(b)?)
            }
        })
        .collect()
}

/// What the network and the losses need that does not change between steps.
pub struct StaticParts {
    pub topology: DecoderTopology,
    pub indices: Vec<MeshIndex>,
    pub template_moments: TemplateMoments,
    pub align: AlignConfig,
    /// Supervised template classes.
    pub supervised: Vec<u32>,
    /// Faces of every supervised class, per stage.
    pub class_faces: Vec<Vec<Vec<u32>>>,
    pub classes: usize,
}

/// The loss terms of one forward pass (tensors, for backward).
pub struct Losses {
    pub voxel: VoxelLosses,
    pub stages: Vec<StageLosses>,
    pub total: Tensor<1>,
}

/// Host values of the loss terms: stage terms are the mean over stages (unweighted).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LossValues {
    pub cross_entropy: f64,
    pub dice: f64,
    pub chamfer: f64,
    pub edge: f64,
    pub uniformity: f64,
    pub normal: f64,
    pub laplacian: f64,
    pub total: f64,
}

impl LossValues {
    pub const NAMES: [&'static str; 8] = [
        "cross_entropy",
        "dice",
        "chamfer",
        "edge",
        "uniformity",
        "normal",
        "laplacian",
        "total",
    ];

    pub fn as_array(&self) -> [f64; 8] {
        [
            self.cross_entropy,
            self.dice,
            self.chamfer,
            self.edge,
            self.uniformity,
            self.normal,
            self.laplacian,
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
    pub fn values(&self) -> LossValues {
        let n = self.stages.len().max(1) as f64;
        let mean = |f: &dyn Fn(&StageLosses) -> &Tensor<1>| {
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
            total: scalar(&self.total),
        }
    }
}

/// Forward pass and every loss of one case (points per class, loss weights and the Dice
/// background flag from `config`). `sample_seed` draws the surface samples (predicted
/// and ground truth) of this step.
pub fn forward_losses(
    net: &PrintMeshNet,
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
