//! Voxel-stream losses: cross-entropy on the U-Net logits and soft Dice on its probabilities.
//!
//! Volumes are `[B, C, D, H, W]` (class channel second, as burn's Conv3d and PyTorch);
//! the `_flat` variants take one volume flattened to `[C, X]` (`X` voxels).

use burn::tensor::activation::log_softmax;
use burn::tensor::{Int, Tensor, s};

/// The ε in the denominator of [`soft_dice`].
pub const DICE_EPS: f64 = 1e-6;

/// `[B, C, X]` cross-entropy core.
fn cross_entropy_3(logits: Tensor<3>, labels: Tensor<2, Int>) -> Tensor<1> {
    let log_p = log_softmax(logits, 1);
    let picked = log_p.gather(1, labels.unsqueeze_dim(1)); // [B, 1, X]
    picked.mean().neg()
}

/// Mean cross-entropy over voxels, `torch.nn.functional.cross_entropy(logits, labels)` with
/// reduction "mean" and no class weights:
///
/// `−(1/(B·X)) Σ_(b,x) log softmax_c(logits[b, :, x])[labels[b, x]]`
///
/// Every voxel counts, background included; no ignore index.
///
/// # Shapes
///
/// - `logits`: `[B, C, D, H, W]` raw scores
/// - `labels`: `[B, D, H, W]` class ids in `0..C`
/// - output: `[1]`
pub fn cross_entropy(logits: Tensor<5>, labels: Tensor<4, Int>) -> Tensor<1> {
    let [b, c, d, h, w] = logits.dims();
    cross_entropy_3(
        logits.reshape([b, c, d * h * w]),
        labels.reshape([b, d * h * w]),
    )
}

/// [`cross_entropy`] of one flattened volume.
///
/// # Shapes
///
/// - `logits`: `[C, X]`
/// - `labels`: `[X]`
/// - output: `[1]`
pub fn cross_entropy_flat(logits: Tensor<2>, labels: Tensor<1, Int>) -> Tensor<1> {
    cross_entropy_3(logits.unsqueeze_dim(0), labels.unsqueeze_dim(0))
}

/// `[B, C, X]` soft Dice core.
fn soft_dice_3(
    probabilities: Tensor<3>,
    one_hot: Tensor<3>,
    include_background: bool,
) -> Tensor<1> {
    let [_, c, _] = probabilities.dims();
    let intersection: Tensor<1> = (probabilities.clone() * one_hot.clone())
        .sum_dim(2)
        .sum_dim(0)
        .reshape([c]);
    let sizes: Tensor<1> = (probabilities.sum_dim(2) + one_hot.sum_dim(2))
        .sum_dim(0)
        .reshape([c]);
    let dice = (intersection.mul_scalar(2.0) / sizes.add_scalar(DICE_EPS))
        .neg()
        .add_scalar(1.0);
    let first = usize::from(!include_background);
    if first >= c {
        return dice.sum().mul_scalar(0.0);
    }
    dice.slice(s![first..c]).mean()
}

/// Soft Dice loss, the mean over classes of one minus the soft Dice coefficient:
///
/// `(1/|K|) Σ_(c ∈ K) [1 − 2 Σ_v p_cv g_cv / (Σ_v p_cv + Σ_v g_cv + ε)]`
///
/// with `p` = `probabilities` `[B, C, D, H, W]` (softmax output), `g` = `one_hot` of the
/// labels (same shape, see [`one_hot_channels`]), sums over every voxel `v` of the whole batch
/// (one Dice per class, not per sample), ε = [`DICE_EPS`] = 1e-6 added to the denominator only.
/// `K` is every class when `include_background` (class 0 = background counts like any other;
/// the paper's CE + Dice on all labels), else classes `1..C`. A class absent from both the
/// prediction and the labels scores 1 (the numerator is 0) and gives no gradient. The
/// V-Net Dice loss (Milletari et al., 3DV 2016) with the un-squared denominator; the Dice
/// coefficient itself: Dice 1945, see [`crate::metrics::overlap`].
///
/// # Shapes
///
/// - `probabilities`: `[B, C, D, H, W]`
/// - `one_hot`: `[B, C, D, H, W]`
/// - output: `[1]`
pub fn soft_dice(
    probabilities: Tensor<5>,
    one_hot: Tensor<5>,
    include_background: bool,
) -> Tensor<1> {
    let [b, c, d, h, w] = probabilities.dims();
    soft_dice_3(
        probabilities.reshape([b, c, d * h * w]),
        one_hot.reshape([b, c, d * h * w]),
        include_background,
    )
}

/// [`soft_dice`] of one flattened volume.
///
/// # Shapes
///
/// - `probabilities`: `[C, X]`
/// - `one_hot`: `[C, X]`
/// - output: `[1]`
pub fn soft_dice_flat(
    probabilities: Tensor<2>,
    one_hot: Tensor<2>,
    include_background: bool,
) -> Tensor<1> {
    soft_dice_3(
        probabilities.unsqueeze_dim(0),
        one_hot.unsqueeze_dim(0),
        include_background,
    )
}

/// One-hot encoding of `labels` with the class channel second, 0/1 in the device's default
/// float dtype.
///
/// # Shapes
///
/// - `labels`: `[B, D, H, W]` class ids in `0..num_classes`
/// - output: `[B, C, D, H, W]`, `C` = `num_classes`
pub fn one_hot_channels(labels: Tensor<4, Int>, num_classes: usize) -> Tensor<5> {
    labels
        .one_hot::<5>(num_classes)
        .float()
        .permute([0, 4, 1, 2, 3])
}
