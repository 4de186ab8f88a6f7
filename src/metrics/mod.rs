//! The paper's evaluation metrics, computed on the CPU from meshes and label volumes.
//!
//! `overlap`: Dice per label; `nearest`: exact nearest neighbours; `distance`: per-class
//! Chamfer and normal consistency between surface samples; `evaluate`: everything for one
//! predicted mesh (or voxel segmentation) against a case's ground truth, including the
//! topology counts of the paper's Tab. 3.

pub mod distance;
pub mod evaluate;
pub mod nearest;
pub mod overlap;

pub use distance::{OrientedPoints, SurfaceAgreement, compare};
pub use evaluate::{CaseMetrics, ClassMetrics, EvalCase, evaluate_mesh};
pub use overlap::{DiceScore, dice_per_label, mask_dice};

use crate::surface::SurfaceError;

/// Why a prediction could not be measured against its ground truth.
#[derive(Debug, thiserror::Error)]
pub enum MetricsError {
    /// Two label arrays of different lengths: they are not on one voxel grid.
    #[error("the volumes have {predicted} and {truth} voxels: Dice needs one grid")]
    GridMismatch {
        /// Voxels of the prediction.
        predicted: usize,
        /// Voxels of the ground truth.
        truth: usize,
    },
    /// Filling a predicted part on the scan grid, or counting its components, failed.
    #[error(transparent)]
    Surface(#[from] SurfaceError),
}
