//! GroupNorm then LeakyReLU, the pair after every 3×3×3 convolution of the U-Net, as one
//! burn backend extension: our two-pass kernels ([`kernel`]) on burn's CPU backend (flex),
//! with a hand-written backward under autodiff; burn's own operations, composed, everywhere
//! else (the GPU, other dtypes, and whenever [`crate::model::conv3::set_kernels`] turned the
//! kernels off), which autodiff differentiates as it always did.

pub mod kernel;

use burn::backend::tensor::FloatTensor;
use burn::backend::{Backend, Cube, Dispatch, Flex, TensorMetadata, backend_extension};
use burn::nn::GroupNorm;
use burn::tensor::{DType, Shape, Tensor};

use super::flex_slices::{contiguous_f32, flex_tensor, values};
use kernel::GroupDims;

/// `leaky_relu(group_norm(x) · gamma + beta)` from burn's own operations on any backend.
fn composed<B: Backend>(
    x: FloatTensor<B>,
    gamma: FloatTensor<B>,
    beta: FloatTensor<B>,
    groups: usize,
    epsilon: f64,
    slope: f64,
) -> FloatTensor<B> {
    let shape = x.shape();
    let dims = group_dims(&shape, groups);
    let grouped = B::float_reshape(x, [dims.n, groups, dims.c / groups * dims.spatial].into());
    let mean = B::float_mean_dim(grouped.clone(), 2);
    let centred = B::float_sub(grouped, mean);
    let var = B::float_mean_dim(B::float_mul(centred.clone(), centred.clone()), 2);
    let rstd_inv = B::float_sqrt(B::float_add_scalar(var, epsilon.into()));
    let normalised = B::float_reshape(
        B::float_div(centred, rstd_inv),
        [dims.n, dims.c, dims.spatial].into(),
    );
    let per_channel = |t| B::float_reshape(t, [1, dims.c, 1].into());
    let affine = B::float_add(
        B::float_mul(normalised, per_channel(gamma)),
        per_channel(beta),
    );
    B::float_reshape(B::leaky_relu(affine, slope.into()), shape)
}

/// The kernel's sizes of an `[N, C, …]` shape.
fn group_dims(shape: &Shape, groups: usize) -> GroupDims {
    GroupDims {
        n: shape[0],
        c: shape[1],
        groups,
        spatial: shape.iter().skip(2).product(),
    }
}

/// Backends that run GroupNorm + LeakyReLU as one operation.
#[backend_extension(Flex, Cube, Autodiff: cfg(not(target_arch = "wasm32")))]
pub trait GroupNormBackend: Backend {
    /// `leaky_relu(group_norm(x, groups, epsilon) · gamma + beta, slope)`.
    ///
    /// `x`: `[N, C, …]` with `C` a multiple of `groups`; `gamma`, `beta`: `[C]`.
    fn group_norm_leaky_relu(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        groups: usize,
        epsilon: f64,
        slope: f64,
    ) -> FloatTensor<Self> {
        composed::<Self>(x, gamma, beta, groups, epsilon, slope)
    }
}

/// The GPU composes burn's operations (the trait's default body).
impl GroupNormBackend for Cube {}

/// The fused backward, where a backend has one.
pub trait GroupNormKernels: Backend {
    /// Whether the fused kernels take these tensors (burn's operations run otherwise).
    fn fused(_x: &FloatTensor<Self>) -> bool {
        false
    }

    /// `(dx, dgamma, dbeta)` of [`GroupNormBackend::group_norm_leaky_relu`] given the output
    /// gradient; only called where [`fused`](Self::fused) said yes.
    #[allow(clippy::too_many_arguments)]
    fn group_norm_leaky_relu_backward(
        _x: FloatTensor<Self>,
        _gamma: FloatTensor<Self>,
        _beta: FloatTensor<Self>,
        _groups: usize,
        _epsilon: f64,
        _slope: f64,
        _output_grad: FloatTensor<Self>,
    ) -> [FloatTensor<Self>; 3] {
        unreachable!("no fused group norm backward on this backend")
    }
}

impl GroupNormKernels for Cube {}

impl GroupNormBackend for Flex {
    fn group_norm_leaky_relu(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        groups: usize,
        epsilon: f64,
        slope: f64,
    ) -> FloatTensor<Self> {
        if !Self::fused(&x) {
            return composed::<Self>(x, gamma, beta, groups, epsilon, slope);
        }
        let (Some(xs), Some(gs), Some(bs)) = (
            contiguous_f32(&x),
            contiguous_f32(&gamma),
            contiguous_f32(&beta),
        ) else {
            return composed::<Self>(x, gamma, beta, groups, epsilon, slope);
        };
        let shape = x.shape();
        let dims = group_dims(&shape, groups);
        let out = kernel::forward(
            values(&xs),
            dims,
            values(&gs),
            values(&bs),
            epsilon,
            slope as f32,
        );
        flex_tensor(out, shape)
    }
}

impl GroupNormKernels for Flex {
    fn fused(x: &FloatTensor<Self>) -> bool {
        crate::model::conv3::kernels_on() && x.dtype() == DType::F32
    }

    fn group_norm_leaky_relu_backward(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        groups: usize,
        epsilon: f64,
        slope: f64,
        output_grad: FloatTensor<Self>,
    ) -> [FloatTensor<Self>; 3] {
        let shape = x.shape();
        let dims = group_dims(&shape, groups);
        let input = |t: &FloatTensor<Self>| contiguous_f32(t).expect("fused() checked the dtype");
        let (x, gamma, beta, output_grad) =
            (input(&x), input(&gamma), input(&beta), input(&output_grad));
        let (dx, dgamma, dbeta) = kernel::backward(
            values(&x),
            dims,
            values(&gamma),
            values(&beta),
            epsilon,
            slope as f32,
            values(&output_grad),
        );
        let c = Shape::from(vec![dims.c]);
        [
            flex_tensor(dx, shape),
            flex_tensor(dgamma, c.clone()),
            flex_tensor(dbeta, c),
        ]
    }
}

#[cfg(not(target_arch = "wasm32"))]
mod autodiff {
    //! The backward of [`GroupNormBackend::group_norm_leaky_relu`] under burn's autodiff:
    //! the inner backend's fused backward where it has one, burn's composed operations (and
    //! their own backward) otherwise.
    use super::{GroupNormBackend, GroupNormKernels, composed};
    use burn::backend::Backend;
    use burn::backend::autodiff::checkpoint::base::Checkpointer;
    use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
    use burn::backend::autodiff::grads::Gradients;
    use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
    use burn::backend::autodiff::{Autodiff, NodeId};
    use burn::backend::tensor::FloatTensor;

    #[derive(Debug)]
    struct GroupNormBackward;

    impl<B: GroupNormBackend + GroupNormKernels> Backward<B, 3> for GroupNormBackward {
        /// The checkpointed input, gamma and beta; groups, epsilon, slope.
        type State = (NodeId, NodeId, NodeId, usize, f64, f64);

        fn backward(
            self,
            ops: Ops<Self::State, 3>,
            grads: &mut Gradients,
            checkpointer: &mut Checkpointer,
        ) {
            let [node_x, node_gamma, node_beta] = ops.parents;
            let grad = grads.consume::<B>(&ops.node);
            let (x, gamma, beta, groups, epsilon, slope) = ops.state;
            let x = checkpointer.retrieve_node_output::<B::FloatTensorPrimitive>(x);
            let gamma = checkpointer.retrieve_node_output::<B::FloatTensorPrimitive>(gamma);
            let beta = checkpointer.retrieve_node_output::<B::FloatTensorPrimitive>(beta);
            let [dx, dgamma, dbeta] =
                B::group_norm_leaky_relu_backward(x, gamma, beta, groups, epsilon, slope, grad);
            for (node, g) in [(node_x, dx), (node_gamma, dgamma), (node_beta, dbeta)] {
                if let Some(node) = node {
                    grads.register::<B>(node.id, g);
                }
            }
        }
    }

    impl<B, C> GroupNormBackend for Autodiff<B, C>
    where
        B: Backend + GroupNormBackend + GroupNormKernels,
        C: CheckpointStrategy,
    {
        fn group_norm_leaky_relu(
            x: FloatTensor<Self>,
            gamma: FloatTensor<Self>,
            beta: FloatTensor<Self>,
            groups: usize,
            epsilon: f64,
            slope: f64,
        ) -> FloatTensor<Self> {
            if !B::fused(x.primitive()) {
                return composed::<Self>(x, gamma, beta, groups, epsilon, slope);
            }
            match GroupNormBackward
                .prepare::<C>([x.node(), gamma.node(), beta.node()])
                .compute_bound()
                .stateful()
            {
                OpsKind::Tracked(mut prep) => {
                    let state = (
                        prep.checkpoint(&x),
                        prep.checkpoint(&gamma),
                        prep.checkpoint(&beta),
                        groups,
                        epsilon,
                        slope,
                    );
                    let out = B::group_norm_leaky_relu(
                        x.into_primitive(),
                        gamma.into_primitive(),
                        beta.into_primitive(),
                        groups,
                        epsilon,
                        slope,
                    );
                    prep.finish(state, out)
                }
                OpsKind::UnTracked(prep) => prep.finish(B::group_norm_leaky_relu(
                    x.into_primitive(),
                    gamma.into_primitive(),
                    beta.into_primitive(),
                    groups,
                    epsilon,
                    slope,
                )),
            }
        }
    }
}

/// `leaky_relu(norm(x), slope)` with the module's own parameters, as one operation where the
/// device has it. `norm` must be affine (burn's default).
///
/// # Shapes
/// - `x`: `[N, C, …]`, output the same.
pub fn group_norm_leaky_relu<const D: usize>(
    norm: &GroupNorm,
    x: Tensor<D>,
    slope: f64,
) -> Tensor<D> {
    let (Some(gamma), Some(beta)) = (&norm.gamma, &norm.beta) else {
        return burn::tensor::activation::leaky_relu(norm.forward(x), slope);
    };
    Tensor::from_dispatch(<Dispatch as GroupNormBackend>::group_norm_leaky_relu(
        x.into_dispatch(),
        gamma.val().into_dispatch(),
        beta.val().into_dispatch(),
        norm.num_groups,
        norm.epsilon,
        slope,
    ))
}
