//! The U-Net's stride-2 convolutions (2×2×2 kernels: down, and the transposed one up) as a
//! space-to-depth shuffle and one matrix product: a 2×2×2, stride-2 convolution of
//! `[N, C, D, H, W]` is the product of its weights `[C_out, 8·C]` with the input's 2×2×2
//! blocks stacked as `[N, 8·C, D/2·H/2·W/2]`; the transposed convolution is the product of
//! the transposed weights with the input, shuffled back (depth to space).
//!
//! Why: flex ran these convolutions through its generic im2col at 6 GFLOP/s (12 ms for the
//! first down step of a 64³ U-Net), while its matrix product is fast and the shuffles are
//! two plain copies. The shuffles are a backend extension: rows copied by hand on flex (its
//! general 8-axis permute walks element by element), burn's reshape and permute elsewhere;
//! each one is the other's backward, so autodiff needs nothing more.

use burn::backend::tensor::FloatTensor;
use burn::backend::{Backend, Cube, Dispatch, Flex, TensorMetadata, backend_extension};
use burn::nn::conv::{Conv3d, ConvTranspose3d};

use super::flex_slices::{contiguous_f32, flex_tensor, values};
use super::parallel::for_each_chunk;
use burn::tensor::Tensor;

/// Backends that move 2×2×2 blocks to channels and back.
#[backend_extension(Flex, Cube, Autodiff: cfg(not(target_arch = "wasm32")))]
pub trait ShuffleBackend: Backend {
    /// `[N, C, D, H, W]` (even sides) → `[N, 8·C, D/2·H/2·W/2]`; channel `8c + 4i + 2j + k`
    /// holds voxel `(2z + i, 2y + j, 2x + k)` of channel `c` at block `(z, y, x)`.
    fn space_to_depth(x: FloatTensor<Self>) -> FloatTensor<Self> {
        permuted_to_depth::<Self>(x)
    }

    /// The inverse of [`space_to_depth`](Self::space_to_depth): `[N, 8·C, D/2·H/2·W/2]` →
    /// `[N, C, D, H, W]` for the given full-resolution sides.
    fn depth_to_space(x: FloatTensor<Self>, d: usize, h: usize, w: usize) -> FloatTensor<Self> {
        permuted_to_space::<Self>(x, d, h, w)
    }
}

/// [`ShuffleBackend::space_to_depth`] by burn's reshape and permute.
fn permuted_to_depth<B: Backend>(x: FloatTensor<B>) -> FloatTensor<B> {
    let [n, c, d, h, w]: [usize; 5] = x.shape().dims();
    let blocks = B::float_reshape(x, [n, c, d / 2, 2, h / 2, 2, w / 2, 2].into());
    let moved = B::float_permute(blocks, &[0, 1, 3, 5, 7, 2, 4, 6]);
    B::float_reshape(moved, [n, 8 * c, d / 2 * h / 2 * w / 2].into())
}

/// [`ShuffleBackend::depth_to_space`] by burn's reshape and permute.
fn permuted_to_space<B: Backend>(
    x: FloatTensor<B>,
    d: usize,
    h: usize,
    w: usize,
) -> FloatTensor<B> {
    let [n, c8, _]: [usize; 3] = x.shape().dims();
    let c = c8 / 8;
    let blocks = B::float_reshape(x, [n, c, 2, 2, 2, d / 2, h / 2, w / 2].into());
    let moved = B::float_permute(blocks, &[0, 1, 5, 2, 6, 3, 7, 4]);
    B::float_reshape(moved, [n, c, d, h, w].into())
}

/// The GPU keeps burn's reshape and permute (the default bodies).
impl ShuffleBackend for Cube {}

/// Copies between a full-resolution channel plane and its 8 block channels, on slices.
mod rows {
    /// `x[n, c]` (`d·h·w`) into its 8 block channels (`8 · d/2·h/2·w/2`).
    pub fn to_blocks(plane: &[f32], blocks: &mut [f32], [d, h, w]: [usize; 3]) {
        let (hh, hw) = (h / 2, w / 2);
        let volume = d / 2 * hh * hw;
        for z in 0..d {
            for y in 0..h {
                let src = &plane[(z * h + y) * w..][..w];
                let at = ((z / 2) * hh + y / 2) * hw;
                let t = 4 * (z % 2) + 2 * (y % 2);
                let (even, odd) = blocks[t * volume..].split_at_mut(volume);
                let (even, odd) = (&mut even[at..at + hw], &mut odd[at..at + hw]);
                for (k, pair) in src.chunks_exact(2).enumerate() {
                    even[k] = pair[0];
                    odd[k] = pair[1];
                }
            }
        }
    }

    /// The inverse of [`to_blocks`].
    pub fn from_blocks(blocks: &[f32], plane: &mut [f32], [d, h, w]: [usize; 3]) {
        let (hh, hw) = (h / 2, w / 2);
        let volume = d / 2 * hh * hw;
        for z in 0..d {
            for y in 0..h {
                let dst = &mut plane[(z * h + y) * w..][..w];
                let at = ((z / 2) * hh + y / 2) * hw;
                let t = 4 * (z % 2) + 2 * (y % 2);
                let even = &blocks[t * volume + at..][..hw];
                let odd = &blocks[(t + 1) * volume + at..][..hw];
                for (k, pair) in dst.chunks_exact_mut(2).enumerate() {
                    pair[0] = even[k];
                    pair[1] = odd[k];
                }
            }
        }
    }
}

impl ShuffleBackend for Flex {
    fn space_to_depth(x: FloatTensor<Self>) -> FloatTensor<Self> {
        let [n, c, d, h, w]: [usize; 5] = x.shape().dims();
        let Some(x) = contiguous_f32(&x) else {
            return permuted_to_depth::<Self>(x);
        };
        let plane = d * h * w;
        let values = values(&x);
        let mut out = vec![0f32; values.len()];
        for_each_chunk(&mut out, plane, |i, blocks| {
            rows::to_blocks(&values[i * plane..][..plane], blocks, [d, h, w]);
        });
        flex_tensor(out, vec![n, 8 * c, plane / 8])
    }

    fn depth_to_space(x: FloatTensor<Self>, d: usize, h: usize, w: usize) -> FloatTensor<Self> {
        let [n, c8, _]: [usize; 3] = x.shape().dims();
        let c = c8 / 8;
        let Some(x) = contiguous_f32(&x) else {
            return permuted_to_space::<Self>(x, d, h, w);
        };
        let plane = d * h * w;
        let values = values(&x);
        let mut out = vec![0f32; values.len()];
        for_each_chunk(&mut out, plane, |i, full| {
            rows::from_blocks(&values[i * plane..][..plane], full, [d, h, w]);
        });
        flex_tensor(out, vec![n, c, d, h, w])
    }
}

#[cfg(not(target_arch = "wasm32"))]
mod autodiff {
    //! Each shuffle's backward is the other shuffle of the output gradient.
    use super::ShuffleBackend;
    use burn::backend::TensorMetadata;
    use burn::backend::autodiff::Autodiff;
    use burn::backend::autodiff::checkpoint::base::Checkpointer;
    use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
    use burn::backend::autodiff::grads::Gradients;
    use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
    use burn::backend::tensor::FloatTensor;

    #[derive(Debug)]
    struct ToDepthBackward;

    impl<B: ShuffleBackend> Backward<B, 1> for ToDepthBackward {
        /// The input's full-resolution sides.
        type State = [usize; 3];

        fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _: &mut Checkpointer) {
            let [d, h, w] = ops.state;
            let grad = grads.consume::<B>(&ops.node);
            if let [Some(node)] = ops.parents {
                grads.register::<B>(node.id, B::depth_to_space(grad, d, h, w));
            }
        }
    }

    #[derive(Debug)]
    struct ToSpaceBackward;

    impl<B: ShuffleBackend> Backward<B, 1> for ToSpaceBackward {
        type State = ();

        fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _: &mut Checkpointer) {
            let grad = grads.consume::<B>(&ops.node);
            if let [Some(node)] = ops.parents {
                grads.register::<B>(node.id, B::space_to_depth(grad));
            }
        }
    }

    impl<B: ShuffleBackend, C: CheckpointStrategy> ShuffleBackend for Autodiff<B, C> {
        fn space_to_depth(x: FloatTensor<Self>) -> FloatTensor<Self> {
            let [_, _, d, h, w]: [usize; 5] = x.primitive().shape().dims();
            match ToDepthBackward
                .prepare::<C>([x.node()])
                .compute_bound()
                .stateful()
            {
                OpsKind::Tracked(prep) => {
                    prep.finish([d, h, w], B::space_to_depth(x.into_primitive()))
                }
                OpsKind::UnTracked(prep) => prep.finish(B::space_to_depth(x.into_primitive())),
            }
        }

        fn depth_to_space(x: FloatTensor<Self>, d: usize, h: usize, w: usize) -> FloatTensor<Self> {
            let out = |x: FloatTensor<Self>| B::depth_to_space(x.into_primitive(), d, h, w);
            match ToSpaceBackward
                .prepare::<C>([x.node()])
                .compute_bound()
                .stateful()
            {
                OpsKind::Tracked(prep) => prep.finish((), out(x)),
                OpsKind::UnTracked(prep) => prep.finish(out(x)),
            }
        }
    }
}

/// The 2×2×2, stride-2 convolution `conv` (no padding or dilation, as the U-Net's down
/// steps) of `x` (`[N, C_in, D, H, W]`, even sides) → `[N, C_out, D/2, H/2, W/2]`.
/// Any other convolution, odd sides, or our kernels turned off
/// ([`crate::model::conv3::set_kernels`]) run burn's.
pub fn down(conv: &Conv3d, x: Tensor<5>) -> Tensor<5> {
    let [n, c, d, h, w] = x.dims();
    if !crate::model::conv3::kernels_on() {
        return conv.forward(x);
    }
    let plain = matches!(conv.padding, burn::nn::PaddingConfig3d::Valid)
        || matches!(conv.padding, burn::nn::PaddingConfig3d::Explicit(0, 0, 0));
    if conv.kernel_size != [2; 3]
        || conv.stride != [2; 3]
        || conv.dilation != [1; 3]
        || conv.groups != 1
        || !plain
        || [d, h, w].iter().any(|s| s % 2 != 0)
    {
        return conv.forward(x);
    }
    let weight = conv.weight.val();
    let c_out = weight.dims()[0];
    let blocks = Tensor::<3>::from_dispatch(<Dispatch as ShuffleBackend>::space_to_depth(
        x.into_dispatch(),
    ));
    let mut y = weight.reshape([1, c_out, 8 * c]).matmul(blocks);
    if let Some(bias) = &conv.bias {
        y = y + bias.val().reshape([1, c_out, 1]);
    }
    y.reshape([n, c_out, d / 2, h / 2, w / 2])
}

/// The 2×2×2, stride-2 transposed convolution `conv` (the U-Net's up steps) of `x`
/// (`[N, C_in, D, H, W]`) → `[N, C_out, 2D, 2H, 2W]`.
/// Any other transposed convolution, or our kernels turned off, run burn's.
pub fn up(conv: &ConvTranspose3d, x: Tensor<5>) -> Tensor<5> {
    let [n, c, d, h, w] = x.dims();
    if !crate::model::conv3::kernels_on() {
        return conv.forward(x);
    }
    if conv.kernel_size != [2; 3]
        || conv.stride != [2; 3]
        || conv.dilation != [1; 3]
        || conv.groups != 1
        || conv.padding != [0; 3]
        || conv.padding_out != [0; 3]
    {
        return conv.forward(x);
    }
    let weight = conv.weight.val();
    let c_out = weight.dims()[1];
    let columns = weight.reshape([1, c, 8 * c_out]).swap_dims(1, 2);
    let blocks = columns.matmul(x.reshape([n, c, d * h * w]));
    let mut y = Tensor::<5>::from_dispatch(<Dispatch as ShuffleBackend>::depth_to_space(
        blocks.into_dispatch(),
        2 * d,
        2 * h,
        2 * w,
    ));
    if let Some(bias) = &conv.bias {
        y = y + bias.val().reshape([1, c_out, 1, 1, 1]);
    }
    y
}
