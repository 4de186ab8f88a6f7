//! The 3×3×3 convolution (stride 1, padding 1) on plain `f32` slices in `[N, C, D, H, W]`
//! order: forward, input gradient and weight gradient, with x86-64 AVX-512 and AVX2 kernels,
//! and the forward in WebAssembly's 128-bit SIMD for the page.
//!
//! Written by hand because burn's flex backend runs these convolutions at about 10 GFLOP/s
//! (tiled im2col + gemm, whose `[C_out × 27·C_in]` GEMMs are far too thin for the 8–64
//! channels of our U-Net), while a direct convolution that keeps a block of output channels
//! × 16 voxels of a row in registers reaches 70–190 GFLOP/s on the same two cores
//! (`printmesh bench`). The kernels need no crate beyond `core::arch`; [`Isa::detect`] says
//! which one this CPU runs, and [`Isa::None`] means "use burn's own convolution" (other CPUs,
//! and a wasm32 build without `simd128`).
//!
//! Layout tricks, shared by all three operations:
//! - the input is copied once into a zero-padded volume whose rows are whole 16-float chunks
//!   plus the two halo columns, so the inner loops have no bounds checks;
//! - weights are regrouped as `[C_out / 8][C_in][27][8]`, so one output-channel block's
//!   weights for one input channel and tap are 8 consecutive floats (broadcast loads);
//! - work is split over `(batch, output-channel block, depth)` rows (forward) or over depth
//!   planes with per-thread partial sums (weight gradient), through rayon natively.
// Off x86-64 only the shared scaffolding (and on wasm32 the forward) compiles, so some of the
// kernels' arguments and helpers go unused there.
#![cfg_attr(not(target_arch = "x86_64"), allow(unused_variables, dead_code))]

use crate::model::parallel::{for_each_chunk, for_each_index};

/// Voxels of a row computed together: one AVX-512 register, two AVX2 registers.
const LANES: usize = 16;
/// Output channels computed together in the forward kernel.
const BLOCK: usize = 8;
/// Chunk steps a weight-gradient accumulator takes before its horizontal sum: enough that
/// the sums cost little beside the FMAs, few enough that one output-channel block's
/// gradient rows (8 channels × the rows they span) stay in L1.
const GRAD_STEPS: usize = 32;

/// The instruction set a kernel is compiled for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Isa {
    /// AVX-512F with FMA: 16-lane registers, 8 output channels in flight.
    Avx512,
    /// AVX2 with FMA: 8-lane registers, two per row chunk.
    Avx2,
    /// WebAssembly's 128-bit SIMD (the browser build): 4-lane registers, no FMA. The forward
    /// (and so the input gradient) only: the page never trains.
    Simd128,
    /// None of the above: the caller uses burn's own convolution.
    None,
}

impl Isa {
    /// The best kernel this CPU runs (checked once per call; the check is a cached cpuid).
    pub fn detect() -> Self {
        #[cfg(all(target_arch = "wasm32", target_feature = "simd128"))]
        return Isa::Simd128;
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") {
                return Isa::Avx512;
            }
            if std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
            {
                return Isa::Avx2;
            }
        }
        #[allow(unreachable_code)]
        Isa::None
    }

    /// Whether [`weight_grad`] runs on this ISA (every one but [`Isa::Simd128`] and
    /// [`Isa::None`]).
    pub fn has_weight_grad(self) -> bool {
        matches!(self, Isa::Avx512 | Isa::Avx2)
    }
}

/// Sizes of a `[N, C, D, H, W]` volume.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Dims {
    /// Batch.
    pub n: usize,
    /// Channels.
    pub c: usize,
    /// Depth.
    pub d: usize,
    /// Height.
    pub h: usize,
    /// Width (the contiguous axis).
    pub w: usize,
}

impl Dims {
    /// From a `[N, C, D, H, W]` shape.
    pub fn new([n, c, d, h, w]: [usize; 5]) -> Self {
        Self { n, c, d, h, w }
    }

    /// Number of elements.
    pub fn len(&self) -> usize {
        self.n * self.c * self.d * self.h * self.w
    }

    /// Whether the volume holds no element.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Rows of a weight-gradient block: [`GRAD_STEPS`] chunk steps, at least 4 rows.
    fn grad_rows(&self) -> usize {
        (GRAD_STEPS / self.chunks()).clamp(4, self.h.max(4))
    }

    fn chunks(&self) -> usize {
        self.w.div_ceil(LANES)
    }
}

/// A volume copied into zero-padded rows: `halo` voxels of zeros before every axis, rows
/// of `row` floats (whole chunks plus the halos).
struct Padded {
    data: Vec<f32>,
    dims: Dims,
    channels: usize,
    row: usize,
    rows: usize,
    planes: usize,
}

impl Padded {
    /// `halo` 1: the input of a convolution (its taps reach one voxel out); 0: the output
    /// gradient of the weight gradient, only rounded up to whole chunks.
    fn new(x: &[f32], dims: Dims, halo: usize, channels: usize) -> Self {
        let row = dims.chunks() * LANES + 2 * halo;
        let rows = dims.h + 2 * halo;
        let planes = dims.d + 2 * halo;
        let volume = planes * rows * row;
        let mut data = vec![0f32; dims.n * channels * volume];
        let src_volume = dims.d * dims.h * dims.w;
        let copy = |index: usize, dst: &mut [f32]| {
            let (n, c) = (index / channels, index % channels);
            if c >= dims.c {
                return;
            }
            let src = &x[(n * dims.c + c) * src_volume..][..src_volume];
            for z in 0..dims.d {
                for y in 0..dims.h {
                    let at = ((z + halo) * rows + y + halo) * row + halo;
                    dst[at..at + dims.w]
                        .copy_from_slice(&src[(z * dims.h + y) * dims.w..][..dims.w]);
                }
            }
        };
        for_each_chunk(&mut data, volume, copy);
        Self {
            data,
            dims,
            channels,
            row,
            rows,
            planes,
        }
    }

    #[inline(always)]
    fn channel_volume(&self) -> usize {
        self.planes * self.rows * self.row
    }
}

/// Weights `[C_out, C_in, 27]` regrouped as `[ceil(C_out / 8)][C_in][27][8]` (zeros past
/// `C_out`).
fn blocked_weights(weight: &[f32], c_out: usize, c_in: usize) -> Vec<f32> {
    let blocks = c_out.div_ceil(BLOCK);
    let mut out = vec![0f32; blocks * c_in * 27 * BLOCK];
    for o in 0..c_out {
        for i in 0..c_in {
            for t in 0..27 {
                out[(((o / BLOCK) * c_in + i) * 27 + t) * BLOCK + o % BLOCK] =
                    weight[(o * c_in + i) * 27 + t];
            }
        }
    }
    out
}

/// The output pointer shared by the forward's parallel rows.
struct RowsOut(*mut f32);
// SAFETY: each parallel task writes only the rows of its own (batch, channel block, depth)
// triple, so no two tasks touch the same element.
unsafe impl Sync for RowsOut {}
unsafe impl Send for RowsOut {}

/// Arguments of one output row of the forward kernel.
struct Row<'a> {
    x: &'a Padded,
    weights: &'a [f32],
    bias: [f32; BLOCK],
    c_out: usize,
    n: usize,
    block: usize,
    z: usize,
    y: usize,
}

/// `y = conv(x, weight) + bias`, 3×3×3, stride 1, padding 1.
///
/// `x` is `[N, C_in, D, H, W]`, `weight` `[C_out, C_in, 3, 3, 3]`, `bias` `[C_out]`; returns
/// `[N, C_out, D, H, W]`. `isa` must not be [`Isa::None`].
pub fn forward(
    isa: Isa,
    x: &[f32],
    dims: Dims,
    weight: &[f32],
    bias: Option<&[f32]>,
    c_out: usize,
) -> Vec<f32> {
    assert_eq!(x.len(), dims.len(), "conv3 input size");
    assert_eq!(weight.len(), c_out * dims.c * 27, "conv3 weight size");
    let padded = Padded::new(x, dims, 1, dims.c);
    let weights = blocked_weights(weight, c_out, dims.c);
    let blocks = c_out.div_ceil(BLOCK);
    let out_dims = Dims { c: c_out, ..dims };
    let mut out = vec![0f32; out_dims.len()];
    let target = RowsOut(out.as_mut_ptr());
    let task = |index: usize| {
        let z = index % dims.d;
        let block = (index / dims.d) % blocks;
        let n = index / (dims.d * blocks);
        let mut block_bias = [0f32; BLOCK];
        for (o, b) in block_bias.iter_mut().enumerate() {
            let channel = block * BLOCK + o;
            if channel < c_out {
                *b = bias.map_or(0.0, |bias| bias[channel]);
            }
        }
        let size = dims.c * 27 * BLOCK;
        let mut row = Row {
            x: &padded,
            weights: &weights[block * size..][..size],
            bias: block_bias,
            c_out,
            n,
            block,
            z,
            y: 0,
        };
        for y in 0..dims.h {
            row.y = y;
            // SAFETY: the ISA was detected on this CPU; the row writes only its own outputs.
            unsafe { forward_row(isa, &row, &target) };
        }
    };
    for_each_index(dims.n * blocks * dims.d, task);
    out
}

/// One output row of the forward on the detected ISA.
///
/// # Safety
/// `isa` must be supported by this CPU; `out` must point at `[N, C_out, D, H, W]` floats.
unsafe fn forward_row(isa: Isa, row: &Row, out: &RowsOut) {
    match isa {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: forwarded from the caller.
        Isa::Avx512 => unsafe { x86::forward_row_avx512(row, out) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: forwarded from the caller.
        Isa::Avx2 => unsafe { x86::forward_row_avx2(row, out) },
        #[cfg(all(target_arch = "wasm32", target_feature = "simd128"))]
        // SAFETY: forwarded from the caller.
        Isa::Simd128 => unsafe { wasm::forward_row_simd128(row, out) },
        _ => unreachable!("conv3 kernel called without a supported ISA"),
    }
}

/// The gradient of [`forward`]'s loss with respect to `x`: the same convolution of the output
/// gradient with the weights flipped in space and transposed in channels.
///
/// `output_grad` is `[N, C_out, D, H, W]` (its `dims`), `weight` `[C_out, C_in, 3, 3, 3]`;
/// returns `[N, C_in, D, H, W]`.
pub fn input_grad(
    isa: Isa,
    output_grad: &[f32],
    dims: Dims,
    weight: &[f32],
    c_in: usize,
) -> Vec<f32> {
    let c_out = dims.c;
    assert_eq!(weight.len(), c_out * c_in * 27, "conv3 weight size");
    let mut flipped = vec![0f32; weight.len()];
    for o in 0..c_out {
        for i in 0..c_in {
            for t in 0..27 {
                flipped[(i * c_out + o) * 27 + 26 - t] = weight[(o * c_in + i) * 27 + t];
            }
        }
    }
    forward(isa, output_grad, dims, &flipped, None, c_in)
}

/// The gradient of [`forward`]'s loss with respect to `weight`: `[C_out, C_in, 3, 3, 3]`,
/// `dW[o, i, t] = Σ_{n, voxel} dy[n, o, voxel] · x[n, i, voxel + offset(t)]`.
///
/// `x` is `[N, C_in, D, H, W]` (its `dims`), `output_grad` `[N, C_out, D, H, W]`.
pub fn weight_grad(isa: Isa, x: &[f32], dims: Dims, output_grad: &[f32], c_out: usize) -> Vec<f32> {
    let grad_dims = Dims { c: c_out, ..dims };
    assert_eq!(x.len(), dims.len(), "conv3 input size");
    assert_eq!(
        output_grad.len(),
        grad_dims.len(),
        "conv3 output gradient size"
    );
    let padded = Padded::new(x, dims, 1, dims.c);
    let grad = Padded::new(output_grad, grad_dims, 0, c_out.div_ceil(BLOCK) * BLOCK);
    let len = c_out * dims.c * 27;
    let plane = |index: usize, sums: &mut [f32]| {
        let (n, z) = (index / dims.d, index % dims.d);
        // SAFETY: the ISA was detected on this CPU.
        unsafe { weight_grad_plane(isa, &padded, &grad, c_out, n, z, sums) };
    };
    #[cfg(not(target_arch = "wasm32"))]
    {
        use rayon::prelude::*;
        (0..dims.n * dims.d)
            .into_par_iter()
            .fold(
                || vec![0f32; len],
                |mut sums, index| {
                    plane(index, &mut sums);
                    sums
                },
            )
            .reduce(
                || vec![0f32; len],
                |mut a, b| {
                    a.iter_mut().zip(&b).for_each(|(a, b)| *a += b);
                    a
                },
            )
    }
    #[cfg(target_arch = "wasm32")]
    {
        let mut sums = vec![0f32; len];
        (0..dims.n * dims.d).for_each(|index| plane(index, &mut sums));
        sums
    }
}

/// Adds one depth plane's share of the weight gradient to `sums` (`[C_out, C_in, 27]`).
///
/// # Safety
/// `isa` must be supported by this CPU.
unsafe fn weight_grad_plane(
    isa: Isa,
    x: &Padded,
    grad: &Padded,
    c_out: usize,
    n: usize,
    z: usize,
    sums: &mut [f32],
) {
    match isa {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: forwarded from the caller.
        Isa::Avx512 => unsafe { x86::weight_grad_plane_avx512(x, grad, c_out, n, z, sums) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: forwarded from the caller.
        Isa::Avx2 => unsafe { x86::weight_grad_plane_avx2(x, grad, c_out, n, z, sums) },
        _ => unreachable!("conv3 kernel called without a supported ISA"),
    }
}

/// Where the padded input row of channel `c`, plane `z`, row `y` starts.
#[inline(always)]
fn row_start(x: &Padded, n: usize, c: usize, z: usize, y: usize) -> usize {
    (n * x.channels + c) * x.channel_volume() + (z * x.rows + y) * x.row
}

/// Writes `len` lanes of `values` to the output row of channel `o` of the block.
///
/// # Safety
/// `out` points at the `[N, C_out, D, H, W]` output; `o` is a real channel.
unsafe fn store(row: &Row, out: &RowsOut, channel: usize, x0: usize, values: &[f32]) {
    let d = row.x.dims;
    let at = (((row.n * row.c_out + channel) * d.d + row.z) * d.h + row.y) * d.w + x0;
    let len = LANES.min(d.w - x0);
    // SAFETY: `at + len` stays inside the row of this channel (`x0 + len <= W`).
    unsafe { std::ptr::copy_nonoverlapping(values.as_ptr(), out.0.add(at), len) };
}

/// `T` read from `p` whatever its alignment, as one plain load in every profile.
///
/// core's `_mm*_loadu_ps` copy through `copy_nonoverlapping`, and `ptr::add` checks for
/// overflow, whose debug-build UB checks put branches and a stack round trip on every
/// load of these kernels (the dev profile, which tests and `printmesh bench` run, was
/// 4× slower); the kernels therefore read through this and step with `wrapping_add`.
///
/// # Safety
/// `p` points at a readable `T` (alignment not required).
#[inline(always)]
unsafe fn read<T: Copy>(p: *const T) -> T {
    #[repr(C, packed)]
    #[derive(Clone, Copy)]
    struct Unaligned<U: Copy>(U);
    // SAFETY: forwarded from the caller; a packed struct has alignment 1.
    unsafe { (*p.cast::<Unaligned<T>>()).0 }
}

/// Offsets from a padded row start to the rows of the 9 (kz, ky) taps, in weight order.
/// Every index the kernels form is computed outside their inner loops, which only step
/// pointers: in the (overflow-checked) dev profile an index expression per FMA cost 4×.
#[inline(always)]
fn tap_rows(x: &Padded) -> [usize; 9] {
    let plane = x.rows * x.row;
    let mut taps = [0; 9];
    for (t, tap) in taps.iter_mut().enumerate() {
        *tap = (t / 3) * plane + (t % 3) * x.row;
    }
    taps
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    //! The kernels proper. Pointer arithmetic stays inside the padded buffers: every row
    //! read is `LANES + 2` floats from a chunk start, and rows hold whole chunks + 2 halos.
    use super::{BLOCK, LANES, Padded, Row, RowsOut, read, row_start, store, tap_rows};
    use std::arch::x86_64::*;

    /// # Safety
    /// The CPU has AVX-512F; see [`super::forward_row`].
    #[target_feature(enable = "avx512f,fma")]
    pub(super) unsafe fn forward_row_avx512(row: &Row, out: &RowsOut) {
        let x = row.x;
        let taps = tap_rows(x);
        let channels = (row.c_out - row.block * BLOCK).min(BLOCK);
        let mut lanes = [0f32; LANES];
        for chunk in 0..x.dims.chunks() {
            let mut acc = [_mm512_setzero_ps(); BLOCK];
            for (o, a) in acc.iter_mut().enumerate() {
                *a = _mm512_set1_ps(row.bias[o]);
            }
            let mut w = row.weights.as_ptr();
            for c in 0..x.dims.c {
                let start = row_start(x, row.n, c, row.z, row.y) + chunk * LANES;
                for &tap in &taps {
                    // The tap's row lies inside the padded volume (its halo).
                    let p = x.data.as_ptr().wrapping_add(start + tap);
                    for kx in 0..3 {
                        // SAFETY: `kx + 16 <= LANES + 2`, inside the row.
                        let v = unsafe { read(p.wrapping_add(kx).cast::<__m512>()) };
                        for (o, a) in acc.iter_mut().enumerate() {
                            // SAFETY: `w` walks the block's C_in·27·8 weights in order.
                            let b = _mm512_set1_ps(unsafe { read(w.wrapping_add(o)) });
                            *a = _mm512_fmadd_ps(b, v, *a);
                        }
                        w = w.wrapping_add(BLOCK);
                    }
                }
            }
            for (o, a) in acc.iter().enumerate().take(channels) {
                // SAFETY: `lanes` holds 16 floats.
                unsafe { _mm512_storeu_ps(lanes.as_mut_ptr(), *a) };
                // SAFETY: `o < channels`, a real output channel.
                unsafe { store(row, out, row.block * BLOCK + o, chunk * LANES, &lanes) };
            }
        }
    }

    /// # Safety
    /// The CPU has AVX2 and FMA; see [`super::forward_row`].
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn forward_row_avx2(row: &Row, out: &RowsOut) {
        let x = row.x;
        let taps = tap_rows(x);
        let channels = (row.c_out - row.block * BLOCK).min(BLOCK);
        let mut lanes = [0f32; LANES];
        // Two passes of 4 channels × 2 registers: 8 accumulators of the 16 ymm registers.
        for first in [0, 4] {
            if first >= channels {
                break;
            }
            for chunk in 0..x.dims.chunks() {
                let mut acc = [[_mm256_setzero_ps(); 2]; 4];
                for (o, a) in acc.iter_mut().enumerate() {
                    *a = [_mm256_set1_ps(row.bias[first + o]); 2];
                }
                let mut w = row.weights.as_ptr().wrapping_add(first);
                for c in 0..x.dims.c {
                    let start = row_start(x, row.n, c, row.z, row.y) + chunk * LANES;
                    for &tap in &taps {
                        // The tap's row lies inside the padded volume (its halo).
                        let p = x.data.as_ptr().wrapping_add(start + tap);
                        for kx in 0..3 {
                            // SAFETY: both loads end by `kx + 16`, inside the row.
                            let v = unsafe {
                                [
                                    read(p.wrapping_add(kx).cast::<__m256>()),
                                    read(p.wrapping_add(kx + 8).cast::<__m256>()),
                                ]
                            };
                            for (o, a) in acc.iter_mut().enumerate() {
                                // SAFETY: `w` walks the block's C_in·27·8 weights in order.
                                let b = _mm256_set1_ps(unsafe { read(w.wrapping_add(o)) });
                                a[0] = _mm256_fmadd_ps(b, v[0], a[0]);
                                a[1] = _mm256_fmadd_ps(b, v[1], a[1]);
                            }
                            w = w.wrapping_add(BLOCK);
                        }
                    }
                }
                for (o, a) in acc.iter().enumerate().take(channels - first) {
                    // SAFETY: `lanes` holds 16 floats.
                    unsafe {
                        _mm256_storeu_ps(lanes.as_mut_ptr(), a[0]);
                        _mm256_storeu_ps(lanes.as_mut_ptr().wrapping_add(8), a[1]);
                    }
                    let channel = row.block * BLOCK + first + o;
                    // SAFETY: `first + o < channels`, a real output channel.
                    unsafe { store(row, out, channel, chunk * LANES, &lanes) };
                }
            }
        }
    }

    /// Horizontal sum of 16 lanes.
    #[target_feature(enable = "avx512f")]
    fn sum512(v: __m512) -> f32 {
        _mm512_reduce_add_ps(v)
    }

    /// # Safety
    /// The CPU has AVX-512F; see [`super::weight_grad_plane`].
    ///
    /// 8 output channels × 3 taps along x = 24 accumulators, summed over blocks of rows
    /// ([`super::Dims::grad_rows`]); the output-channel block is the outer loop so its
    /// gradient rows stay in L1 while every input channel and tap passes over them.
    #[target_feature(enable = "avx512f,fma")]
    pub(super) unsafe fn weight_grad_plane_avx512(
        x: &Padded,
        grad: &Padded,
        c_out: usize,
        n: usize,
        z: usize,
        sums: &mut [f32],
    ) {
        let d = x.dims;
        let taps = tap_rows(x);
        let g_channel = grad.channel_volume();
        let mut g_offsets = [0; BLOCK];
        for (o, offset) in g_offsets.iter_mut().enumerate() {
            *offset = o * g_channel;
        }
        let rows = d.grad_rows();
        for y0 in (0..d.h).step_by(rows) {
            let y1 = (y0 + rows).min(d.h);
            for first in (0..c_out).step_by(BLOCK) {
                for c in 0..d.c {
                    for (t, &tap) in taps.iter().enumerate() {
                        let mut acc = [[_mm512_setzero_ps(); 3]; BLOCK];
                        for y in y0..y1 {
                            // Both row starts lie inside their padded volumes.
                            let mut xp =
                                x.data.as_ptr().wrapping_add(row_start(x, n, c, z, y) + tap);
                            let mut gp = grad
                                .data
                                .as_ptr()
                                .wrapping_add(row_start(grad, n, first, z, y));
                            for _ in 0..d.chunks() {
                                // SAFETY: inside the padded rows (see the module doc).
                                let v = unsafe {
                                    [
                                        read(xp.cast::<__m512>()),
                                        read(xp.wrapping_add(1).cast::<__m512>()),
                                        read(xp.wrapping_add(2).cast::<__m512>()),
                                    ]
                                };
                                for (a, &offset) in acc.iter_mut().zip(&g_offsets) {
                                    // SAFETY: the gradient's channels are padded to 8.
                                    let g =
                                        unsafe { read(gp.wrapping_add(offset).cast::<__m512>()) };
                                    a[0] = _mm512_fmadd_ps(g, v[0], a[0]);
                                    a[1] = _mm512_fmadd_ps(g, v[1], a[1]);
                                    a[2] = _mm512_fmadd_ps(g, v[2], a[2]);
                                }
                                xp = xp.wrapping_add(LANES);
                                gp = gp.wrapping_add(LANES);
                            }
                        }
                        for (o, a) in acc.iter().enumerate().take(c_out - first) {
                            let base = ((first + o) * d.c + c) * 27 + t * 3;
                            for (kx, v) in a.iter().enumerate() {
                                sums[base + kx] += sum512(*v);
                            }
                        }
                    }
                }
            }
        }
    }

    /// Horizontal sum of 8 lanes.
    #[target_feature(enable = "avx2")]
    fn sum256(v: __m256) -> f32 {
        let mut lanes = [0f32; 8];
        // SAFETY: `lanes` holds 8 floats.
        unsafe { _mm256_storeu_ps(lanes.as_mut_ptr(), v) };
        lanes.iter().sum()
    }

    /// # Safety
    /// The CPU has AVX2 and FMA; see [`super::weight_grad_plane`].
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn weight_grad_plane_avx2(
        x: &Padded,
        grad: &Padded,
        c_out: usize,
        n: usize,
        z: usize,
        sums: &mut [f32],
    ) {
        let d = x.dims;
        let taps = tap_rows(x);
        let g_channel = grad.channel_volume();
        let g_offsets = [0, g_channel, 2 * g_channel, 3 * g_channel];
        let steps = d.chunks() * LANES / 8;
        let rows = d.grad_rows();
        for y0 in (0..d.h).step_by(rows) {
            let y1 = (y0 + rows).min(d.h);
            // 4 channels × 3 taps = 12 of the 16 ymm registers.
            for first in (0..c_out).step_by(4) {
                for c in 0..d.c {
                    for (t, &tap) in taps.iter().enumerate() {
                        let mut acc = [[_mm256_setzero_ps(); 3]; 4];
                        for y in y0..y1 {
                            // Both row starts lie inside their padded volumes.
                            let mut xp =
                                x.data.as_ptr().wrapping_add(row_start(x, n, c, z, y) + tap);
                            let mut gp = grad
                                .data
                                .as_ptr()
                                .wrapping_add(row_start(grad, n, first, z, y));
                            for _ in 0..steps {
                                // SAFETY: inside the padded rows (see the module doc).
                                let v = unsafe {
                                    [
                                        read(xp.cast::<__m256>()),
                                        read(xp.wrapping_add(1).cast::<__m256>()),
                                        read(xp.wrapping_add(2).cast::<__m256>()),
                                    ]
                                };
                                for (a, &offset) in acc.iter_mut().zip(&g_offsets) {
                                    // SAFETY: the gradient's channels are padded to 8.
                                    let g =
                                        unsafe { read(gp.wrapping_add(offset).cast::<__m256>()) };
                                    a[0] = _mm256_fmadd_ps(g, v[0], a[0]);
                                    a[1] = _mm256_fmadd_ps(g, v[1], a[1]);
                                    a[2] = _mm256_fmadd_ps(g, v[2], a[2]);
                                }
                                xp = xp.wrapping_add(8);
                                gp = gp.wrapping_add(8);
                            }
                        }
                        for (o, a) in acc.iter().enumerate().take(c_out.saturating_sub(first)) {
                            let base = ((first + o) * d.c + c) * 27 + t * 3;
                            for (kx, v) in a.iter().enumerate() {
                                sums[base + kx] += sum256(*v);
                            }
                        }
                    }
                }
            }
        }
    }
}

#[cfg(all(target_arch = "wasm32", target_feature = "simd128"))]
mod wasm {
    //! The forward kernel in WebAssembly's 128-bit SIMD, as [`super::x86`]'s AVX2 one but with
    //! 4-lane registers and a multiply and an add for each FMA. One 16-voxel chunk is done in
    //! two halves of 8 voxels, so 4 channels × 2 registers of accumulators, the two input
    //! registers and the broadcast weight fit in the 16 vector registers that V8 and
    //! SpiderMonkey give it on x86-64 and ARM64.
    use super::{BLOCK, LANES, Row, RowsOut, read, row_start, store, tap_rows};
    use std::arch::wasm32::*;

    /// # Safety
    /// See [`super::forward_row`].
    pub(super) unsafe fn forward_row_simd128(row: &Row, out: &RowsOut) {
        let x = row.x;
        let taps = tap_rows(x);
        let channels = (row.c_out - row.block * BLOCK).min(BLOCK);
        let mut lanes = [[0f32; LANES]; 4];
        for first in [0, 4] {
            if first >= channels {
                break;
            }
            for chunk in 0..x.dims.chunks() {
                for half in [0, LANES / 2] {
                    let mut acc = [[f32x4_splat(0.0); 2]; 4];
                    for (o, a) in acc.iter_mut().enumerate() {
                        *a = [f32x4_splat(row.bias[first + o]); 2];
                    }
                    let mut w = row.weights.as_ptr().wrapping_add(first);
                    for c in 0..x.dims.c {
                        let start = row_start(x, row.n, c, row.z, row.y) + chunk * LANES + half;
                        for &tap in &taps {
                            // The tap's row lies inside the padded volume (its halo).
                            let p = x.data.as_ptr().wrapping_add(start + tap);
                            for kx in 0..3 {
                                // SAFETY: both loads end by `half + kx + 8 <= LANES + 2`.
                                let v = unsafe {
                                    [
                                        read(p.wrapping_add(kx).cast::<v128>()),
                                        read(p.wrapping_add(kx + 4).cast::<v128>()),
                                    ]
                                };
                                for (o, a) in acc.iter_mut().enumerate() {
                                    // SAFETY: `w` walks the block's C_in·27·8 weights in order.
                                    let b = f32x4_splat(unsafe { read(w.wrapping_add(o)) });
                                    a[0] = f32x4_add(a[0], f32x4_mul(b, v[0]));
                                    a[1] = f32x4_add(a[1], f32x4_mul(b, v[1]));
                                }
                                w = w.wrapping_add(BLOCK);
                            }
                        }
                    }
                    for (a, lanes) in acc.iter().zip(lanes.iter_mut()) {
                        for (k, v) in a.iter().enumerate() {
                            let to = lanes[half + 4 * k..][..4].as_mut_ptr().cast::<v128>();
                            // SAFETY: `to` points at 4 floats of `lanes`.
                            unsafe { std::ptr::write_unaligned(to, *v) };
                        }
                    }
                }
                for (o, lanes) in lanes.iter().enumerate().take(channels - first) {
                    let channel = row.block * BLOCK + first + o;
                    // SAFETY: `first + o < channels`, a real output channel.
                    unsafe { store(row, out, channel, chunk * LANES, lanes) };
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random(len: usize, rng: &mut ChaCha8Rng) -> Vec<f32> {
        (0..len).map(|_| rng.random_range(-1.0f32..1.0)).collect()
    }

    /// Index of (n, c, z, y, x) in `dims`, or `None` outside the volume (the zero padding).
    fn at(dims: Dims, n: usize, c: usize, z: isize, y: isize, x: isize) -> Option<usize> {
        let inside = |v: isize, len: usize| v >= 0 && (v as usize) < len;
        (inside(z, dims.d) && inside(y, dims.h) && inside(x, dims.w)).then(|| {
            (((n * dims.c + c) * dims.d + z as usize) * dims.h + y as usize) * dims.w + x as usize
        })
    }

    /// The convolution and both gradients of `L = Σ g·y` by their definitions, in f64.
    fn reference(
        x: &[f32],
        dims: Dims,
        weight: &[f32],
        bias: &[f32],
        g: &[f32],
        c_out: usize,
    ) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let out_dims = Dims { c: c_out, ..dims };
        let mut y = vec![0f64; out_dims.len()];
        let mut dx = vec![0f64; dims.len()];
        let mut dw = vec![0f64; weight.len()];
        for n in 0..dims.n {
            for o in 0..c_out {
                for z in 0..dims.d {
                    for r in 0..dims.h {
                        for col in 0..dims.w {
                            let out = at(out_dims, n, o, z as isize, r as isize, col as isize);
                            let out = out.unwrap();
                            let mut sum = bias[o] as f64;
                            for i in 0..dims.c {
                                for t in 0..27 {
                                    let (kz, ky, kx) = (t / 9, t / 3 % 3, t % 3);
                                    let Some(j) = at(
                                        dims,
                                        n,
                                        i,
                                        (z + kz) as isize - 1,
                                        (r + ky) as isize - 1,
                                        (col + kx) as isize - 1,
                                    ) else {
                                        continue;
                                    };
                                    let w = weight[(o * dims.c + i) * 27 + t] as f64;
                                    sum += x[j] as f64 * w;
                                    dx[j] += g[out] as f64 * w;
                                    dw[(o * dims.c + i) * 27 + t] += g[out] as f64 * x[j] as f64;
                                }
                            }
                            y[out] = sum;
                        }
                    }
                }
            }
        }
        (y, dx, dw)
    }

    fn max_error(a: &[f32], b: &[f64]) -> f64 {
        assert_eq!(a.len(), b.len());
        a.iter()
            .zip(b)
            .map(|(a, b)| (*a as f64 - b).abs())
            .fold(0.0, f64::max)
    }

    /// Every kernel this CPU runs matches the definitions: channel counts off the blocks of 8
    /// and 4, widths off the 16-voxel chunks, batches of 2, a single voxel.
    #[test]
    fn kernels_match_the_definition_of_the_convolution_and_its_gradients() {
        let isas: Vec<Isa> = [Isa::Avx512, Isa::Avx2]
            .into_iter()
            .filter(|isa| {
                matches!(
                    (isa, Isa::detect()),
                    (Isa::Avx512, Isa::Avx512) | (Isa::Avx2, Isa::Avx512 | Isa::Avx2)
                )
            })
            .collect();
        #[cfg(target_arch = "x86_64")]
        assert!(
            !isas.is_empty(),
            "this x86-64 CPU has neither AVX-512 nor AVX2+FMA"
        );
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let cases = [
            ([1, 1, 5, 6, 7], 8),
            ([2, 3, 4, 3, 17], 5),
            ([1, 16, 3, 4, 33], 9),
            ([1, 8, 6, 6, 16], 8),
            ([1, 2, 1, 1, 1], 3),
        ];
        for isa in isas {
            for (shape, c_out) in cases {
                let dims = Dims::new(shape);
                let x = random(dims.len(), &mut rng);
                let weight = random(c_out * dims.c * 27, &mut rng);
                let bias = random(c_out, &mut rng);
                let g = random(dims.n * c_out * dims.d * dims.h * dims.w, &mut rng);
                let (y, dx, dw) = reference(&x, dims, &weight, &bias, &g, c_out);
                let out_dims = Dims { c: c_out, ..dims };
                let what = format!("{isa:?} {shape:?} -> {c_out}");
                let got = forward(isa, &x, dims, &weight, Some(&bias), c_out);
                assert!(max_error(&got, &y) < 1e-4, "forward {what}");
                let got = input_grad(isa, &g, out_dims, &weight, dims.c);
                assert!(max_error(&got, &dx) < 1e-4, "input gradient {what}");
                let got = weight_grad(isa, &x, dims, &g, c_out);
                assert!(max_error(&got, &dw) < 1e-3, "weight gradient {what}");
            }
        }
    }
}
