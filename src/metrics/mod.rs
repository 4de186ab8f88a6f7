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
