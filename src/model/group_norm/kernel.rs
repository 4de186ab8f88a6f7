//! GroupNorm followed by LeakyReLU on plain `f32` slices in `[N, C, …]` order, forward and
//! backward in two passes over the data each.
//!
//! Written by hand because the U-Net applies this pair after every 3×3×3 convolution, and
//! burn composes it from about ten whole-tensor operations forward and twice as many
//! backward (its LeakyReLU backward alone, a masked select, took 11 % of a 64³ training
//! step); here each group's block of memory is read twice forward and three times backward.
//! Plain loops over slices, which the compiler vectorises: sums run in 16 f32 lanes over
//! blocks of [`SUM_BLOCK`] elements, then in f64 across blocks, so a group of a 128³ volume
//! is summed as accurately as in f64 without a serial f64 chain per element.
//!
//! The formula is burn's `GroupNorm` (biased variance, `eps` inside the square root, a
//! per-channel affine) then `leaky_relu` (slope where the value is below 0).

use crate::model::parallel::for_each_chunk;

/// Sizes of the normalised tensor: batch, channels, groups and the elements per channel.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct GroupDims {
    /// Batch.
    pub n: usize,
    /// Channels (a multiple of `groups`).
    pub c: usize,
    /// Groups.
    pub groups: usize,
    /// Elements per channel (the product of the spatial sizes).
    pub spatial: usize,
}

impl GroupDims {
    fn channels_per_group(&self) -> usize {
        self.c / self.groups
    }

    /// Elements of one group of one batch item (contiguous in `[N, C, …]`).
    fn group_len(&self) -> usize {
        self.channels_per_group() * self.spatial
    }

    fn len(&self) -> usize {
        self.n * self.c * self.spatial
    }
}

/// Lanes of the f32 partial sums (one AVX-512 register, two AVX2 or four simd128 ones).
const LANES: usize = 16;
/// Elements summed in f32 lanes before the partial sums are added up in f64.
const SUM_BLOCK: usize = 2048;

/// `Σ f(a[i], b[i])` for both of `f`'s outputs, over slices of equal length.
#[inline(always)]
fn sums(a: &[f32], b: &[f32], f: impl Fn(f32, f32) -> [f32; 2]) -> [f64; 2] {
    debug_assert_eq!(a.len(), b.len());
    let mut total = [0f64; 2];
    for (a, b) in a.chunks(SUM_BLOCK).zip(b.chunks(SUM_BLOCK)) {
        let mut lanes = [[0f32; LANES]; 2];
        let (a_chunks, b_chunks) = (a.chunks_exact(LANES), b.chunks_exact(LANES));
        let tail = a_chunks.remainder().iter().zip(b_chunks.remainder());
        for (a, b) in a_chunks.zip(b_chunks) {
            let (a, b) = (lanes_of(a), lanes_of(b));
            for l in 0..LANES {
                let [p, q] = f(a[l], b[l]);
                lanes[0][l] += p;
                lanes[1][l] += q;
            }
        }
        for (l, (&a, &b)) in tail.enumerate() {
            let [p, q] = f(a, b);
            lanes[0][l] += p;
            lanes[1][l] += q;
        }
        for (total, lanes) in total.iter_mut().zip(&lanes) {
            *total += lanes.iter().map(|&v| v as f64).sum::<f64>();
        }
    }
    total
}

/// LeakyReLU's derivative at `u`: a select between two constants, which the compiler turns
/// into a vector blend (`if u < 0 { u · slope } else { u }` stayed a branch per element, 5×
/// slower on random signs).
#[inline(always)]
fn leaky_slope(u: f32, slope: f32) -> f32 {
    if u < 0.0 { slope } else { 1.0 }
}

/// A chunk of `chunks_exact(LANES)` as an array, so the lane loops have no bounds checks.
#[inline(always)]
fn lanes_of(chunk: &[f32]) -> &[f32; LANES] {
    chunk.try_into().expect("a chunk of LANES floats")
}

/// `out[i] = f(a[i], b[i])` over slices of equal length, in chunks of [`LANES`] that the
/// compiler vectorises (the plain zipped loop stayed scalar).
#[inline(always)]
fn map2(out: &mut [f32], a: &[f32], b: &[f32], f: impl Fn(f32, f32) -> f32) {
    debug_assert!(out.len() == a.len() && a.len() == b.len());
    let mut out_chunks = out.chunks_exact_mut(LANES);
    let (a_chunks, b_chunks) = (a.chunks_exact(LANES), b.chunks_exact(LANES));
    let tail = a_chunks.remainder().iter().zip(b_chunks.remainder());
    for ((out, a), b) in (&mut out_chunks).zip(a_chunks).zip(b_chunks) {
        let out: &mut [f32; LANES] = out.try_into().expect("a chunk of LANES floats");
        let (a, b) = (lanes_of(a), lanes_of(b));
        for l in 0..LANES {
            out[l] = f(a[l], b[l]);
        }
    }
    for (out, (&a, &b)) in out_chunks.into_remainder().iter_mut().zip(tail) {
        *out = f(a, b);
    }
}

/// The mean and `1 / sqrt(var + eps)` of one group's values, in one pass: the sums are of
/// the values shifted by the first one, which keeps `E[d²] − E[d]²` free of cancellation
/// when the mean is large against the spread.
fn statistics(values: &[f32], epsilon: f64) -> (f32, f32) {
    let count = values.len() as f64;
    let shift = values.first().copied().unwrap_or(0.0);
    let [sum, sum_sq] = sums(values, values, |v, _| {
        let d = v - shift;
        [d, d * d]
    });
    let mean = sum / count;
    let var = (sum_sq / count - mean * mean).max(0.0);
    (
        (shift as f64 + mean) as f32,
        (1.0 / (var + epsilon).sqrt()) as f32,
    )
}

/// `leaky_relu(group_norm(x) · gamma + beta, slope)`; `x` is `[N, C, …]` (`dims`), `gamma` and
/// `beta` `[C]`.
pub fn forward(
    x: &[f32],
    dims: GroupDims,
    gamma: &[f32],
    beta: &[f32],
    epsilon: f64,
    slope: f32,
) -> Vec<f32> {
    assert_eq!(x.len(), dims.len(), "group norm input size");
    let mut out = vec![0f32; x.len()];
    let (per_group, spatial) = (dims.group_len(), dims.spatial);
    for_each_chunk(&mut out, per_group, |index, out| {
        let input = &x[index * per_group..][..per_group];
        let (mean, rstd) = statistics(input, epsilon);
        let first = (index % dims.groups) * dims.channels_per_group();
        for (k, (out, input)) in out
            .chunks_mut(spatial)
            .zip(input.chunks(spatial))
            .enumerate()
        {
            let scale = gamma[first + k] * rstd;
            let shift = beta[first + k] - mean * scale;
            map2(out, input, input, |v, _| {
                let u = v * scale + shift;
                u * leaky_slope(u, slope)
            });
        }
    });
    out
}

/// Gradients of [`forward`]'s loss given its output gradient `dy`: `(dx, dgamma, dbeta)`.
#[allow(clippy::too_many_arguments)]
pub fn backward(
    x: &[f32],
    dims: GroupDims,
    gamma: &[f32],
    beta: &[f32],
    epsilon: f64,
    slope: f32,
    dy: &[f32],
) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    assert_eq!(x.len(), dims.len(), "group norm input size");
    assert_eq!(dy.len(), dims.len(), "group norm gradient size");
    let (per_group, spatial, cpg) = (dims.group_len(), dims.spatial, dims.channels_per_group());
    // Per group: dx, then the group's channels' Σ du·x̂ and Σ du (for dgamma, dbeta).
    let mut dx = vec![0f32; x.len()];
    let mut channel_sums = vec![[0f64; 2]; dims.n * dims.c];
    let mut work: Vec<(&mut [f32], &mut [[f64; 2]])> = dx
        .chunks_mut(per_group)
        .zip(channel_sums.chunks_mut(cpg))
        .collect();
    for_each_chunk(&mut work, 1, |index, item| {
        let (dx, channel_sums) = &mut item[0];
        let input = &x[index * per_group..][..per_group];
        let grad = &dy[index * per_group..][..per_group];
        let (mean, rstd) = statistics(input, epsilon);
        let first = (index % dims.groups) * cpg;
        // Pass 1: du = dy · leaky'(u); dx̂ = du · gamma; Σ dx̂, Σ dx̂·x̂ over the group.
        let (mut sum_dxhat, mut sum_dxhat_xhat) = (0f64, 0f64);
        for k in 0..cpg {
            let (g, b) = (gamma[first + k], beta[first + k]);
            let range = k * spatial..(k + 1) * spatial;
            let [sum_du_xhat, sum_du] = sums(&input[range.clone()], &grad[range], |v, d| {
                let xhat = (v - mean) * rstd;
                let u = xhat * g + b;
                let du = d * leaky_slope(u, slope);
                [du * xhat, du]
            });
            channel_sums[k] = [sum_du_xhat, sum_du];
            sum_dxhat += sum_du * g as f64;
            sum_dxhat_xhat += sum_du_xhat * g as f64;
        }
        let count = per_group as f64;
        let mean_dxhat = (sum_dxhat / count) as f32;
        let mean_dxhat_xhat = (sum_dxhat_xhat / count) as f32;
        // Pass 2: dx = rstd · (dx̂ − mean(dx̂) − x̂ · mean(dx̂·x̂)).
        for k in 0..cpg {
            let (g, b) = (gamma[first + k], beta[first + k]);
            let range = k * spatial..(k + 1) * spatial;
            map2(
                &mut dx[range.clone()],
                &input[range.clone()],
                &grad[range],
                |v, d| {
                    let xhat = (v - mean) * rstd;
                    let u = xhat * g + b;
                    let du = d * leaky_slope(u, slope);
                    rstd * (du * g - mean_dxhat - xhat * mean_dxhat_xhat)
                },
            );
        }
    });
    let mut dgamma = vec![0f32; dims.c];
    let mut dbeta = vec![0f32; dims.c];
    for (i, [du_xhat, du]) in channel_sums.iter().enumerate() {
        dgamma[i % dims.c] += *du_xhat as f32;
        dbeta[i % dims.c] += *du as f32;
    }
    (dx, dgamma, dbeta)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// The loss `Σ w · forward(x)` in f64, for finite differences.
    #[allow(clippy::too_many_arguments)]
    fn loss(
        x: &[f64],
        dims: GroupDims,
        gamma: &[f64],
        beta: &[f64],
        w: &[f64],
        eps: f64,
        slope: f64,
    ) -> f64 {
        let per = dims.group_len();
        let mut total = 0.0;
        for (index, group) in x.chunks(per).enumerate() {
            let mean = group.iter().sum::<f64>() / per as f64;
            let var = group.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / per as f64;
            let rstd = 1.0 / (var + eps).sqrt();
            for (j, v) in group.iter().enumerate() {
                let channel = (index % dims.groups) * dims.channels_per_group() + j / dims.spatial;
                let u = (v - mean) * rstd * gamma[channel] + beta[channel];
                let y = if u < 0.0 { u * slope } else { u };
                total += w[index * per + j] * y;
            }
        }
        total
    }

    /// Forward against the formula, backward against central finite differences of it.
    #[test]
    fn group_norm_leaky_relu_matches_its_formula_and_finite_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let dims = GroupDims {
            n: 2,
            c: 6,
            groups: 3,
            spatial: 7,
        };
        let mut random =
            |len: usize| -> Vec<f32> { (0..len).map(|_| rng.random_range(-1.0f32..1.0)).collect() };
        let (x, gamma, beta, w) = (random(dims.len()), random(6), random(6), random(dims.len()));
        let (eps, slope) = (1e-5, 0.01);
        let f64s = |v: &[f32]| v.iter().map(|&v| v as f64).collect::<Vec<f64>>();
        let (xd, gd, bd, wd) = (f64s(&x), f64s(&gamma), f64s(&beta), f64s(&w));
        let y = forward(&x, dims, &gamma, &beta, eps, slope as f32);
        for i in 0..dims.len() {
            let mut e = vec![0.0; dims.len()];
            e[i] = 1.0;
            let expected = loss(&xd, dims, &gd, &bd, &e, eps, slope);
            assert!((y[i] as f64 - expected).abs() < 1e-5, "forward {i}");
        }
        let (dx, dgamma, dbeta) = backward(&x, dims, &gamma, &beta, eps, slope as f32, &w);
        let h = 1e-6;
        let numeric = |v: &[f64], i: usize, f: &dyn Fn(&[f64]) -> f64| {
            let (mut plus, mut minus) = (v.to_vec(), v.to_vec());
            plus[i] += h;
            minus[i] -= h;
            (f(&plus) - f(&minus)) / (2.0 * h)
        };
        for (i, &got) in dx.iter().enumerate() {
            let d = numeric(&xd, i, &|x| loss(x, dims, &gd, &bd, &wd, eps, slope));
            assert!((got as f64 - d).abs() < 1e-3, "dx {i}: {got} vs {d}");
        }
        for c in 0..6 {
            let d = numeric(&gd, c, &|g| loss(&xd, dims, g, &bd, &wd, eps, slope));
            assert!((dgamma[c] as f64 - d).abs() < 1e-3, "dgamma {c}");
            let d = numeric(&bd, c, &|b| loss(&xd, dims, &gd, b, &wd, eps, slope));
            assert!((dbeta[c] as f64 - d).abs() < 1e-3, "dbeta {c}");
        }
    }

    /// A group far larger than one summing block, whose mean is large against its spread:
    /// the block-wise f32 sums must still give f64's statistics.
    #[test]
    fn statistics_of_a_large_offset_group_match_f64() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let values: Vec<f32> = (0..SUM_BLOCK * 5 + 37)
            .map(|_| 1000.0 + rng.random_range(-0.5f32..0.5))
            .collect();
        let count = values.len() as f64;
        let mean = values.iter().map(|&v| v as f64).sum::<f64>() / count;
        let var = values
            .iter()
            .map(|&v| (v as f64 - mean).powi(2))
            .sum::<f64>()
            / count;
        let (got_mean, got_rstd) = statistics(&values, 1e-5);
        assert!(
            (got_mean as f64 - mean).abs() < 1e-4,
            "{got_mean} vs {mean}"
        );
        let rstd = 1.0 / (var + 1e-5).sqrt();
        assert!(
            (got_rstd as f64 / rstd - 1.0).abs() < 1e-4,
            "{got_rstd} vs {rstd}"
        );
    }
}
