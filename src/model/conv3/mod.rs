//! The U-Net's 3×3×3 convolutions (stride 1, padding 1, with bias) as one burn backend
//! extension: our own kernels ([`kernel`]) on burn's CPU backend (flex), burn's `conv3d` on
//! the GPU (cubecl), and a hand-written backward under autodiff that calls the same kernels
//! for the input and weight gradients.
//!
//! Why: these convolutions are nearly all of the U-Net's work, and flex computes them at
//! about 10 GFLOP/s, and their input gradient through a transposed convolution with a scatter
//! loop (results/profile_train_step.md); the kernels run 4–10× faster on the same cores.
//! The model keeps burn's `Conv3d` modules (so the weights files are unchanged) and calls
//! [`conv3`] with their parameters. Where the CPU has neither AVX-512 nor AVX2+FMA (nor, in the
//! browser build, WebAssembly SIMD: forward and input gradient only there), or the tensors are
//! not `f32`, flex's own convolution runs: the result is the same to float tolerance either
//! way.

pub mod kernel;

use std::sync::atomic::{AtomicBool, Ordering};

use burn::backend::TensorMetadata;
use burn::backend::ops::ConvOptions;
use burn::backend::ops::ModuleOps;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Backend, Cube, Dispatch, Flex, backend_extension};
use burn::tensor::Tensor;

use super::flex_slices::{contiguous_f32, flex_tensor, values};
use kernel::{Dims, Isa};

/// Stride 1, padding 1, no dilation, one group: the only convolution this extension runs.
fn options() -> ConvOptions<3> {
    ConvOptions::new([1; 3], [1; 3], [1; 3], 1)
}

/// Backends that run the U-Net's 3×3×3 convolution.
#[backend_extension(Flex, Cube, Autodiff: cfg(not(target_arch = "wasm32")))]
pub trait Conv3Backend: Backend {
    /// `conv3d(x, weight) + bias`, 3×3×3, stride 1, padding 1.
    ///
    /// `x`: `[N, C_in, D, H, W]`, `weight`: `[C_out, C_in, 3, 3, 3]`, `bias`: `[C_out]`.
    fn conv3(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        Self::conv3d(x, weight, Some(bias), options())
    }

    /// The gradient with respect to `x` (whose shape it returns) given the output's.
    fn conv3_input_grad(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        output_grad: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        Self::conv3d_x_backward(x, weight, output_grad, options())
    }

    /// The gradient with respect to `weight` given the output's.
    fn conv3_weight_grad(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        output_grad: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        Self::conv3d_weight_backward(x, weight, output_grad, options())
    }
}

/// The GPU keeps burn's convolution (the trait's default bodies).
impl Conv3Backend for Cube {}

/// Whether flex runs our kernels (true unless [`set_kernels`] turned them off).
static KERNELS: AtomicBool = AtomicBool::new(true);

/// Turns our kernels (this convolution, [`crate::model::group_norm`] and
/// [`crate::model::strided`]) on or off for the whole process; off, burn's own operations
/// run. For measuring one against the
/// other in the same run (`printmesh bench`).
pub fn set_kernels(enabled: bool) {
    KERNELS.store(enabled, Ordering::Relaxed);
}

/// Whether [`set_kernels`] left our CPU kernels on.
pub fn kernels_on() -> bool {
    KERNELS.load(Ordering::Relaxed)
}

/// The instruction set our convolution kernels run on in this process: [`Isa::None`] when
/// [`set_kernels`] turned them off or the CPU supports none.
pub fn kernel_isa() -> Isa {
    if kernels_on() {
        Isa::detect()
    } else {
        Isa::None
    }
}

/// `tensor` made contiguous (free when it already is) where the kernels apply to it: turned
/// on, `f32`, on a CPU with a supported ISA.
fn kernel_input(tensor: &FloatTensor<Flex>) -> Option<FloatTensor<Flex>> {
    (kernel_isa() != Isa::None)
        .then(|| contiguous_f32(tensor))
        .flatten()
}

/// The `[N, C, D, H, W]` sizes of a volume tensor.
fn dims5(tensor: &FloatTensor<Flex>) -> [usize; 5] {
    tensor.shape().dims()
}

impl Conv3Backend for Flex {
    fn conv3(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        let (Some(xs), Some(ws), Some(bs)) =
            (kernel_input(&x), kernel_input(&weight), kernel_input(&bias))
        else {
            return Self::conv3d(x, weight, Some(bias), options());
        };
        let [n, _, d, h, w] = dims5(&xs);
        let c_out = dims5(&ws)[0];
        let isa = Isa::detect();
        let out = kernel::forward(
            isa,
            values(&xs),
            Dims::new(dims5(&xs)),
            values(&ws),
            Some(values(&bs)),
            c_out,
        );
        flex_tensor(out, [n, c_out, d, h, w])
    }

    fn conv3_input_grad(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        output_grad: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        let (Some(ws), Some(gs)) = (kernel_input(&weight), kernel_input(&output_grad)) else {
            return Self::conv3d_x_backward(x, weight, output_grad, options());
        };
        let [n, _, d, h, w] = dims5(&gs);
        let c_in = dims5(&ws)[1];
        let out = kernel::input_grad(
            Isa::detect(),
            values(&gs),
            Dims::new(dims5(&gs)),
            values(&ws),
            c_in,
        );
        flex_tensor(out, [n, c_in, d, h, w])
    }

    fn conv3_weight_grad(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        output_grad: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        let inputs = Isa::detect()
            .has_weight_grad()
            .then(|| (kernel_input(&x), kernel_input(&output_grad)));
        let Some((Some(xs), Some(gs))) = inputs else {
            return Self::conv3d_weight_backward(x, weight, output_grad, options());
        };
        let c_in = dims5(&xs)[1];
        let c_out = dims5(&gs)[1];
        let out = kernel::weight_grad(
            Isa::detect(),
            values(&xs),
            Dims::new(dims5(&xs)),
            values(&gs),
            c_out,
        );
        flex_tensor(out, [c_out, c_in, 3, 3, 3])
    }
}

#[cfg(not(target_arch = "wasm32"))]
mod autodiff {
    //! The backward of [`Conv3Backend::conv3`] under burn's autodiff: the inner backend's
    //! gradient operations, so flex's run on our kernels.
    use super::Conv3Backend;
    use burn::backend::autodiff::checkpoint::base::Checkpointer;
    use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
    use burn::backend::autodiff::grads::Gradients;
    use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
    use burn::backend::autodiff::{Autodiff, NodeId};
    use burn::backend::tensor::FloatTensor;
    use burn::backend::{Backend, TensorMetadata};

    #[derive(Debug)]
    struct Conv3Backward;

    impl<B: Backend + Conv3Backend> Backward<B, 3> for Conv3Backward {
        type State = (NodeId, NodeId);

        fn backward(
            self,
            ops: Ops<Self::State, 3>,
            grads: &mut Gradients,
            checkpointer: &mut Checkpointer,
        ) {
            let [node_x, node_weight, node_bias] = ops.parents;
            let grad = grads.consume::<B>(&ops.node);
            let (x_state, weight_state) = ops.state;
            let x = checkpointer.retrieve_node_output::<B::FloatTensorPrimitive>(x_state);
            let weight = checkpointer.retrieve_node_output::<B::FloatTensorPrimitive>(weight_state);
            if let Some(node) = node_x {
                let dx = B::conv3_input_grad(x.clone(), weight.clone(), grad.clone());
                grads.register::<B>(node.id, dx);
            }
            if let Some(node) = node_bias {
                // Σ over batch and space: [N, C, D, H, W] → [C].
                let [n, c, d, h, w]: [usize; 5] = grad.shape().dims();
                let flat = B::float_reshape(grad.clone(), [n, c, d * h * w].into());
                let per_channel = B::float_sum_dim(B::float_sum_dim(flat, 2), 0);
                grads.register::<B>(node.id, B::float_reshape(per_channel, [c].into()));
            }
            if let Some(node) = node_weight {
                grads.register::<B>(node.id, B::conv3_weight_grad(x, weight, grad));
            }
        }
    }

    impl<B: Backend + Conv3Backend, C: CheckpointStrategy> Conv3Backend for Autodiff<B, C> {
        fn conv3(
            x: FloatTensor<Self>,
            weight: FloatTensor<Self>,
            bias: FloatTensor<Self>,
        ) -> FloatTensor<Self> {
            match Conv3Backward
                .prepare::<C>([x.node(), weight.node(), bias.node()])
                .compute_bound()
                .stateful()
            {
                OpsKind::Tracked(mut prep) => {
                    let x_state = prep.checkpoint(&x);
                    let weight_state = prep.checkpoint(&weight);
                    let out = B::conv3(
                        x.into_primitive(),
                        weight.into_primitive(),
                        bias.into_primitive(),
                    );
                    prep.finish((x_state, weight_state), out)
                }
                OpsKind::UnTracked(prep) => prep.finish(B::conv3(
                    x.into_primitive(),
                    weight.into_primitive(),
                    bias.into_primitive(),
                )),
            }
        }
    }
}

/// `conv3d(x, weight) + bias` (3×3×3, stride 1, padding 1) on whichever device the tensors
/// live, differentiable where they track gradients.
///
/// # Shapes
/// - `x`: `[N, C_in, D, H, W]`, `weight`: `[C_out, C_in, 3, 3, 3]`, `bias`: `[C_out]`
/// - output: `[N, C_out, D, H, W]`
pub fn conv3(x: Tensor<5>, weight: Tensor<5>, bias: Tensor<1>) -> Tensor<5> {
    Tensor::from_dispatch(<Dispatch as Conv3Backend>::conv3(
        x.into_dispatch(),
        weight.into_dispatch(),
        bias.into_dispatch(),
    ))
}
