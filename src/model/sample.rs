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
//! coordinates). Helper tensors stay at rank <= 2 apart from the input and output.

use burn::tensor::{Int, Tensor};

/// Continuous voxel coordinate along an axis of `n` voxels, the lower corner index (Int, in
/// `[0, max(n-2, 0)]`), the upper corner index and the fractional weight of the upper corner.
/// `coord` is `[M, 1]` in [-1, 1].
fn axis(coord: Tensor<2>, n: usize) -> (Tensor<2, Int>, Tensor<2, Int>, Tensor<2>) {
    let max = (n - 1) as f32;
    let g = coord.add_scalar(1.0).mul_scalar(0.5 * max).clamp(0.0, max);
    let lo_max = n.saturating_sub(2) as f32;
    let lo = g.clone().detach().floor().clamp(0.0, lo_max);
    let frac = g - lo.clone();
    let lo = lo.int();
    let hi = lo.clone().add_scalar(1).clamp(0, (n - 1) as i64);
    (lo, hi, frac)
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
        let device = points.device();
        let m = b * n;
        let voxels = d * h * w;
        let p: Tensor<2> = points.reshape([m, 3]);
        let (x0, x1, fx) = axis(p.clone().narrow(1, 0, 1), w);
        let (y0, y1, fy) = axis(p.clone().narrow(1, 1, 1), h);
        let (z0, z1, fz) = axis(p.narrow(1, 2, 1), d);
        // Row offset of each point's batch.
        let batch: Tensor<2, Int> = Tensor::<1, Int>::arange(0..b as i64, &device)
            .mul_scalar(voxels as i64)
            .reshape([b, 1])
            .expand([b, n])
            .reshape([m, 1]);
        let gx = [(x0, fx.clone().neg().add_scalar(1.0)), (x1, fx)];
        let gy = [(y0, fy.clone().neg().add_scalar(1.0)), (y1, fy)];
        let gz = [(z0, fz.clone().neg().add_scalar(1.0)), (z1, fz)];
        let mut out: Option<Tensor<2>> = None;
        for (zi, wz) in &gz {
            let zrow = batch.clone() + zi.clone().mul_scalar((h * w) as i64);
            for (yi, wy) in &gy {
                let yrow = zrow.clone() + yi.clone().mul_scalar(w as i64);
                let wzy = wz.clone() * wy.clone();
                for (xi, wx) in &gx {
                    let index = (yrow.clone() + xi.clone()).reshape([m]);
                    let corner = self.rows.clone().select(0, index) * (wzy.clone() * wx.clone());
                    out = Some(match out {
                        None => corner,
                        Some(acc) => acc + corner,
                    });
                }
            }
        }
        out.expect("eight corners").reshape([b, n, c])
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
