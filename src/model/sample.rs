//! Trilinear sampling of a feature volume at points in normalised coordinates, written with
//! plain tensor ops (burn 0.22 has no 3D `grid_sample`).
//!
//! Semantics follow `torch.nn.functional.grid_sample(volume, grid, mode="bilinear",
//! padding_mode="border", align_corners=True)` for a 5D input:
//! - `volume` is `[B, C, D, H, W]`, `points` is `[B, N, 3]`, the result is `[B, N, C]`;
//! - point component 0 (x) indexes W, component 1 (y) indexes H, component 2 (z) indexes D;
//! - align_corners = true: -1 is the centre of the first voxel and +1 the centre of the last,
//!   so voxel index i along an axis of size n sits at `2 i / (n - 1) - 1`;
//! - points outside [-1, 1] are clamped to the border (border padding).
//!
//! The result is differentiable w.r.t. the features (through `select`) and w.r.t. the points
//! inside the volume (through the interpolation weights; indices are computed from detached
//! coordinates). The eight corners are gathered with one `select` (see `corners`).

use burn::tensor::kind::Basic;
use burn::tensor::{Device, Int, Tensor, TensorData};

/// What sampling needs of a volume's grid, per axis x, y, z as `[1, 3]` rows: made once per
/// [`FlatVolume`], since each is an upload to the device (on WebGPU a queue write; per sample
/// call they added a submit each).
#[derive(Clone, Debug)]
struct GridRows {
    /// `(n − 1) / 2`: normalised → voxel coordinates.
    half_last: Tensor<2>,
    /// `max(n − 2, 0)`: the largest lower corner (so the upper one exists).
    lo_max: Tensor<2>,
    /// `n − 1`: the largest voxel index.
    last: Tensor<2, Int>,
    /// Row strides of a voxel step: 1, W, W·H.
    stride: Tensor<2, Int>,
}

impl GridRows {
    fn new([w, h, d]: [usize; 3], device: &Device) -> Self {
        let float =
            |v: [f32; 3]| Tensor::<2>::from_data(TensorData::new(v.to_vec(), [1, 3]), device);
        let int = |v: [usize; 3]| {
            let v: Vec<i64> = v.iter().map(|&x| x as i64).collect();
            Tensor::<2, Int>::from_data(TensorData::new(v, [1, 3]), device)
        };
        let size = [w, h, d];
        Self {
            half_last: float(size.map(|n| 0.5 * (n - 1) as f32)),
            lo_max: float(size.map(|n| n.saturating_sub(2) as f32)),
            last: int(size.map(|n| n - 1)),
            stride: int([1, w, w * h]),
        }
    }

    /// The eight corners of every point's voxel cell: their row indices into the volume's
    /// rows (`[M · 8]`, without batch offsets) and their trilinear weights (`[M, 8, 1]`).
    /// `p` is `[M, 3]`.
    ///
    /// Every axis at once, as `[M, 3]` tensors, and every corner at once by broadcasting:
    /// sampling a feature map is then a few dozen GPU dispatches instead of about 85 (one
    /// gather and one weighting per corner and axis), which is where a WebGPU reconstruction
    /// spent most of its dispatches (results/webgpu_calls.md).
    fn corners(&self, p: Tensor<2>) -> (Tensor<4, Int>, Tensor<3>) {
        let [m, _] = p.dims();
        // Continuous voxel coordinates (border padding: clamp the points to [-1, 1] first).
        let g = p.clamp(-1.0, 1.0).add_scalar(1.0) * self.half_last.clone();
        // The lower corner from detached coordinates; the fraction carries the gradient.
        let lo = g
            .clone()
            .detach()
            .floor()
            .min_pair(self.lo_max.clone().expand([m, 3]));
        let frac = g - lo.clone();
        let lo = lo.int();
        let hi = lo
            .clone()
            .add_scalar(1)
            .min_pair(self.last.clone().expand([m, 3]));
        let stride = self.stride.clone();
        let offsets = Tensor::cat(vec![lo * stride.clone(), hi * stride], 1).reshape([m, 2, 3]);
        let weights =
            Tensor::cat(vec![frac.clone().neg().add_scalar(1.0), frac], 1).reshape([m, 2, 3]);
        let index = along(offsets.clone(), 2) + along(offsets.clone(), 1) + along(offsets, 0);
        let weight = along(weights.clone(), 2) * along(weights.clone(), 1) * along(weights, 0);
        (index, weight.reshape([m, 8, 1]))
    }
}

/// Axis `axis` (0 = x, 1 = y, 2 = z) of a `[M, 2, 3]` table of (lower, upper) corner values,
/// on its own dimension of a `[M, 2, 2, 2]` (z, y, x) corner block, so that summing or
/// multiplying the three axes broadcasts to all eight corners.
fn along<K: Basic>(table: Tensor<3, K>, axis: usize) -> Tensor<4, K> {
    let [m, _, _] = table.dims();
    let mut shape = [m, 1, 1, 1];
    shape[3 - axis] = 2;
    table.narrow(2, axis, 1).reshape(shape)
}

/// A feature volume laid out for sampling: rows are voxels of all batches
/// (`row = b * DHW + (z * H + y) * W + x`), columns are channels. Build it once per forward
/// pass and sample it at every decoder stage, instead of permuting the volume per call.
#[derive(Clone, Debug)]
pub struct FlatVolume {
    /// `[B * D * H * W, C]`.
    pub rows: Tensor<2>,
    /// `[B, C, D, H, W]` of the source volume.
    pub dims: [usize; 5],
    grid: GridRows,
}

impl FlatVolume {
    /// Lays `volume` out for sampling (one permute and reshape).
    ///
    /// # Shapes
    ///
    /// - `volume`: `[B, C, D, H, W]`
    /// - `rows`: `[B · D · H · W, C]`
    pub fn new(volume: Tensor<5>) -> Self {
        let dims = volume.dims();
        let [b, c, d, h, w] = dims;
        Self {
            grid: GridRows::new([w, h, d], &volume.device()),
            rows: volume.permute([0, 2, 3, 4, 1]).reshape([b * d * h * w, c]),
            dims,
        }
    }

    /// Samples at `points` (normalised, x↔W, y↔H, z↔D, align_corners = true, border
    /// padding): the sum over the eight surrounding voxels of their features times the
    /// trilinear weights.
    ///
    /// # Shapes
    ///
    /// - `points`: `[B, N, 3]`, the volume's batch `B`
    /// - output: `[B, N, C]`
    pub fn sample(&self, points: Tensor<3>) -> Tensor<3> {
        let [b, c, d, h, w] = self.dims;
        let [pb, n, three] = points.dims();
        assert_eq!(pb, b, "points batch {pb} != volume batch {b}");
        assert_eq!(three, 3, "points must be [B, N, 3]");
        let points_device = points.device();
        let m = b * n;
        let (mut index, weight) = self.grid.corners(points.reshape([m, 3]));
        if b > 1 {
            // Rows of batch k start at k · DHW; the points of batch k are rows k · N ...
            let offset: Vec<i64> = (0..m).map(|i| ((i / n) * d * h * w) as i64).collect();
            let offset = TensorData::new(offset, [m, 1, 1, 1]);
            index = index + Tensor::<4, Int>::from_data(offset, &points_device);
        }
        let gathered: Tensor<3> = self
            .rows
            .clone()
            .select(0, index.reshape([m * 8]))
            .reshape([m, 8, c]);
        (gathered * weight).sum_dim(1).reshape([b, n, c])
    }
}

/// Samples `volume` at `points` (normalised, x↔W, y↔H, z↔D, align_corners = true, border
/// padding); to sample one volume more than once, build a [`FlatVolume`] instead.
///
/// # Shapes
///
/// - `volume`: `[B, C, D, H, W]`
/// - `points`: `[B, N, 3]`
/// - output: `[B, N, C]`
pub fn trilinear_sample(volume: Tensor<5>, points: Tensor<3>) -> Tensor<3> {
    FlatVolume::new(volume).sample(points)
}
