//! Training losses of PrIntMesh, as differentiable functions over burn tensors.
//!
//! Definitions follow PyTorch3D (batch of one mesh) so the numbers compare with the
//! literature: see each function's documentation for the exact formula.
//!
//! - [`chamfer`]: symmetric Chamfer distance between point clouds, and [`per_class_chamfer`],
//!   with [`SurfaceSampler`] turning a predicted mesh into differentiable surface points.
//! - [`regularise`]: edge length, edge-length uniformity, normal consistency, uniform
//!   Laplacian and the junction angle, over index tensors precomputed once per template
//!   topology ([`MeshIndex`]).
//! - [`voxel`]: cross-entropy and soft Dice on the U-Net's per-voxel class scores.
//! - [`LossWeights`]: the λ of every term and the paper's combination of them.
//!
//! Every function accepts tensors of any float dtype supported by the device (f32 in
//! training; the gradient tests run in f64 on the flex backend) and returns a one-element
//! `Tensor<1>`.

pub mod chamfer;
pub mod regularise;
pub mod voxel;

pub use chamfer::{SurfaceSampler, chamfer, per_class_chamfer, supervised_classes};
pub use regularise::{
    MeshIndex, edge_length, edge_uniformity, junction_angle, laplacian, normal_consistency,
};
pub use voxel::{cross_entropy, cross_entropy_flat, one_hot_channels, soft_dice, soft_dice_flat};

use burn::tensor::Tensor;

/// The regularised Chamfer losses of one mesh-decoder stage.
///
/// # Shapes
///
/// Every field is `[1]`.
#[derive(Clone, Debug)]
pub struct StageLosses {
    /// [`per_class_chamfer`] of the stage's mesh.
    pub chamfer: Tensor<1>,
    /// [`edge_length`].
    pub edge: Tensor<1>,
    /// [`edge_uniformity`].
    pub uniformity: Tensor<1>,
    /// [`normal_consistency`].
    pub normal: Tensor<1>,
    /// [`laplacian`].
    pub laplacian: Tensor<1>,
    /// [`junction_angle`].
    pub junction: Tensor<1>,
}

/// The voxel-stream losses.
///
/// # Shapes
///
/// Every field is `[1]`.
#[derive(Clone, Debug)]
pub struct VoxelLosses {
    /// [`cross_entropy`] of the U-Net logits.
    pub cross_entropy: Tensor<1>,
    /// [`soft_dice`] of the U-Net probabilities.
    pub dice: Tensor<1>,
}

/// The λ of every loss term.
///
/// Defaults: Voxel2Mesh's weights (Chamfer 1, CE 1, Laplacian 0.1, edge 1, normal
/// consistency 0.1), which PrIntMesh builds on; the two terms Voxel2Mesh lacks default to
/// Dice 1 and edge uniformity 1. The paper picks its λ by random search per dataset: treat
/// these as a starting point to tune, not as the paper's numbers.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LossWeights {
    /// λ of [`per_class_chamfer`]. Default 1.
    pub chamfer: f64,
    /// λ of [`edge_length`]. Default 1.
    pub edge: f64,
    /// λ of [`edge_uniformity`]. Default 1.
    pub uniformity: f64,
    /// λ of [`normal_consistency`]. Default 0.1.
    pub normal: f64,
    /// λ of [`laplacian`]. Default 0.1.
    pub laplacian: f64,
    /// λ of [`junction_angle`]. Default 0 (off: the term is ours, not the paper's); configs
    /// written before it existed read as 0.
    #[serde(default)]
    pub junction: f64,
    /// λ of [`cross_entropy`]. Default 1.
    pub cross_entropy: f64,
    /// λ of [`soft_dice`]. Default 1.
    pub dice: f64,
}

impl Default for LossWeights {
    fn default() -> Self {
        Self {
            chamfer: 1.0,
            edge: 1.0,
            uniformity: 1.0,
            normal: 0.1,
            laplacian: 0.1,
            junction: 0.0,
            cross_entropy: 1.0,
            dice: 1.0,
        }
    }
}

impl LossWeights {
    /// The weighted mesh loss of one stage:
    /// `λ_cd·chamfer + λ_e·edge + λ_u·uniformity + λ_n·normal + λ_l·laplacian + λ_j·junction`.
    ///
    /// # Shapes
    ///
    /// Output `[1]`.
    pub fn stage(&self, s: &StageLosses) -> Tensor<1> {
        s.chamfer.clone().mul_scalar(self.chamfer)
            + s.edge.clone().mul_scalar(self.edge)
            + s.uniformity.clone().mul_scalar(self.uniformity)
            + s.normal.clone().mul_scalar(self.normal)
            + s.laplacian.clone().mul_scalar(self.laplacian)
            + s.junction.clone().mul_scalar(self.junction)
    }

    /// Whether every mesh term's weight is 0: training then runs the U-Net alone (no decoder,
    /// alignment or Chamfer), as a localiser or a plain segmentation network is trained.
    pub fn voxels_only(&self) -> bool {
        [
            self.chamfer,
            self.edge,
            self.uniformity,
            self.normal,
            self.laplacian,
            self.junction,
        ]
        .iter()
        .all(|&w| w == 0.0)
    }

    /// The total training loss, as the paper combines the terms: the voxel stream's
    /// `λ_ce·CE + λ_dice·Dice` plus the mesh losses averaged over the decoder stages,
    /// `(1/S) Σ_s stage(s)` (see [`Self::stage`]). With no stages, the voxel terms alone.
    ///
    /// # Shapes
    ///
    /// Output `[1]`.
    pub fn total(&self, voxel: &VoxelLosses, stages: &[StageLosses]) -> Tensor<1> {
        let mut total = voxel.cross_entropy.clone().mul_scalar(self.cross_entropy)
            + voxel.dice.clone().mul_scalar(self.dice);
        if !stages.is_empty() {
            let mut mesh = self.stage(&stages[0]);
            for s in &stages[1..] {
                mesh = mesh + self.stage(s);
            }
            total = total + mesh.div_scalar(stages.len() as f64);
        }
        total
    }
}
