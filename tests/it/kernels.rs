//! The U-Net's own operations against burn's, values and all gradients, on the CPU (our
//! kernels, hand-written backward) and on wgpu (burn's operations behind the same extension):
//! the 3×3×3 convolution (`printmesh::model::conv3`) against `conv3d`, and the fused
//! GroupNorm + LeakyReLU (`printmesh::model::group_norm`) against `GroupNorm` + `leaky_relu`,
//! and the stride-2 steps (`printmesh::model::strided`) against `Conv3d` / `ConvTranspose3d`.

use burn::backend::ops::ConvOptions;
use burn::module::Param;
use burn::nn::GroupNormConfig;
use burn::nn::conv::{Conv3dConfig, ConvTranspose3dConfig};
use burn::tensor::activation::leaky_relu;
use burn::tensor::module::conv3d;
use burn::tensor::{Device, DeviceKind, Tensor, TensorData};
use printmesh::model::conv3::conv3;
use printmesh::model::conv3::kernel::Isa;
use printmesh::model::group_norm::group_norm_leaky_relu;
use printmesh::model::strided;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn random<const D: usize>(shape: [usize; D], rng: &mut ChaCha8Rng, device: &Device) -> Tensor<D> {
    let len = shape.iter().product();
    let values: Vec<f32> = (0..len).map(|_| rng.random_range(-1.0f32..1.0)).collect();
    Tensor::from_data(TensorData::new(values, shape), device)
}

fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().unwrap()
}

fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f32::max)
}

/// A convolution's input, weights, bias and the output gradient `g`, on the CPU.
struct Inputs {
    x: Tensor<5>,
    w: Tensor<5>,
    b: Tensor<1>,
    g: Tensor<5>,
}

/// `(y, dL/dx, dL/dw, dL/db)` of `L = Σ g·y` for `y = conv(x, w) + b`, by `conv3` or by burn.
fn run(device: &Device, inputs: &Inputs, ours: bool) -> [Vec<f32>; 4] {
    let Inputs { x, w, b, g } = inputs;
    let x = Tensor::<5>::from_data(x.to_data(), device).require_grad();
    let w = Tensor::<5>::from_data(w.to_data(), device).require_grad();
    let b = Tensor::<1>::from_data(b.to_data(), device).require_grad();
    let y = if ours {
        conv3(x.clone(), w.clone(), b.clone())
    } else {
        let options = ConvOptions::new([1; 3], [1; 3], [1; 3], 1);
        conv3d(x.clone(), w.clone(), Some(b.clone()), options)
    };
    let g = Tensor::<5>::from_data(g.to_data(), device);
    let grads = (y.clone() * g).sum().backward();
    [
        values(y),
        values(x.grad(&grads).expect("x gradient")),
        values(w.grad(&grads).expect("weight gradient")),
        values(b.grad(&grads).expect("bias gradient")),
    ]
}

fn shapes() -> Vec<([usize; 5], usize)> {
    vec![
        ([1, 1, 8, 8, 8], 8),
        ([2, 3, 4, 5, 17], 5),
        ([1, 16, 4, 4, 4], 8),
        ([1, 8, 6, 3, 33], 16),
    ]
}

fn check(device: &Device, shapes: &[([usize; 5], usize)], tolerance: f32) {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let cpu = Device::flex();
    for &(shape, c_out) in shapes {
        let inputs = Inputs {
            x: random(shape, &mut rng, &cpu),
            w: random([c_out, shape[1], 3, 3, 3], &mut rng, &cpu),
            b: random([c_out], &mut rng, &cpu),
            g: random(
                [shape[0], c_out, shape[2], shape[3], shape[4]],
                &mut rng,
                &cpu,
            ),
        };
        let reference = run(&cpu.clone().autodiff(), &inputs, false);
        let ours = run(&device.clone().autodiff(), &inputs, true);
        for (what, (a, r)) in ["output", "x gradient", "weight gradient", "bias gradient"]
            .iter()
            .zip(ours.iter().zip(&reference))
        {
            let scale = r.iter().fold(1f32, |m, v| m.max(v.abs()));
            let diff = max_diff(a, r);
            assert!(
                diff <= tolerance * scale,
                "{what} of {shape:?} -> {c_out}: off by {diff} (scale {scale})"
            );
        }
    }
}

/// On the CPU our kernels run (this x86-64 CPU has them) and match burn's convolution.
#[test]
fn conv3_matches_burns_convolution_and_its_gradients_on_the_cpu() {
    #[cfg(target_arch = "x86_64")]
    assert_ne!(
        Isa::detect(),
        Isa::None,
        "no AVX-512 or AVX2+FMA: the kernels would not run"
    );
    check(&Device::flex(), &shapes(), 1e-5);
}

/// On wgpu (burn's convolution behind the same extension) the results are the CPU's; one
/// shape, as each new shape costs lavapipe a minute of shader compilation.
#[test]
fn conv3_on_wgpu_matches_the_cpu() {
    let shape = &shapes()[1..2];
    check(&Device::wgpu(DeviceKind::DefaultDevice), shape, 1e-4);
}

/// `(y, dL/dx, dL/dgamma, dL/dbeta)` of `L = Σ g·y` for `y = leaky_relu(group_norm(x))`, by the
/// fused operation or by burn's `GroupNorm` and `leaky_relu`.
fn run_norm(device: &Device, inputs: &NormInputs, groups: usize, fused: bool) -> [Vec<f32>; 4] {
    let c = inputs.x.dims()[1];
    let mut norm = GroupNormConfig::new(groups, c).init(device);
    let gamma = Tensor::<1>::from_data(inputs.gamma.to_data(), device).require_grad();
    let beta = Tensor::<1>::from_data(inputs.beta.to_data(), device).require_grad();
    norm.gamma = Some(Param::from_tensor(gamma));
    norm.beta = Some(Param::from_tensor(beta));
    let x = Tensor::<5>::from_data(inputs.x.to_data(), device).require_grad();
    let y = if fused {
        group_norm_leaky_relu(&norm, x.clone(), 0.01)
    } else {
        leaky_relu(norm.forward(x.clone()), 0.01)
    };
    let g = Tensor::<5>::from_data(inputs.g.to_data(), device);
    let grads = (y.clone() * g).sum().backward();
    let param = |p: &Option<Param<Tensor<1>>>| {
        values(
            p.as_ref()
                .unwrap()
                .val()
                .grad(&grads)
                .expect("parameter gradient"),
        )
    };
    [
        values(y),
        values(x.grad(&grads).expect("x gradient")),
        param(&norm.gamma),
        param(&norm.beta),
    ]
}

/// A GroupNorm's input, affine parameters and the output gradient `g`, on the CPU.
struct NormInputs {
    x: Tensor<5>,
    gamma: Tensor<1>,
    beta: Tensor<1>,
    g: Tensor<5>,
}

fn check_norm(device: &Device, cases: &[([usize; 5], usize)], tolerance: f32) {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let cpu = Device::flex();
    for &(shape, groups) in cases {
        let c = shape[1];
        let inputs = NormInputs {
            // Offset and scaled, so that the normalisation has work to do.
            x: random(shape, &mut rng, &cpu) * 3.0 + 0.5,
            gamma: random([c], &mut rng, &cpu),
            beta: random([c], &mut rng, &cpu),
            g: random(shape, &mut rng, &cpu),
        };
        let reference = run_norm(&cpu.clone().autodiff(), &inputs, groups, false);
        let ours = run_norm(&device.clone().autodiff(), &inputs, groups, true);
        for (what, (a, r)) in ["output", "x gradient", "gamma gradient", "beta gradient"]
            .iter()
            .zip(ours.iter().zip(&reference))
        {
            let scale = r.iter().fold(1f32, |m, v| m.max(v.abs()));
            let diff = max_diff(a, r);
            assert!(
                diff <= tolerance * scale,
                "{what} of {shape:?} in {groups} groups: off by {diff} (scale {scale})"
            );
        }
    }
}

fn norm_cases() -> Vec<([usize; 5], usize)> {
    vec![
        ([1, 8, 4, 5, 6], 8),
        ([2, 16, 3, 3, 3], 8),
        ([1, 6, 2, 7, 5], 2),
    ]
}

/// On the CPU the fused GroupNorm + LeakyReLU matches burn's pair, values and gradients.
#[test]
fn group_norm_leaky_relu_matches_burns_pair_and_its_gradients_on_the_cpu() {
    check_norm(&Device::flex(), &norm_cases(), 1e-4);
}

/// On wgpu (burn's operations behind the same extension) the results are the CPU's.
#[test]
fn group_norm_leaky_relu_on_wgpu_matches_the_cpu() {
    check_norm(
        &Device::wgpu(DeviceKind::DefaultDevice),
        &norm_cases()[..1],
        1e-4,
    );
}

/// `(y, dL/dx, dL/dw, dL/db)` of `L = Σ g·y` for the down (2×2×2, stride 2) or up (transposed)
/// convolution of the U-Net, by `printmesh::model::strided` or by burn's modules.
fn run_strided(
    device: &Device,
    x: &Tensor<5>,
    g_seed: u64,
    upward: bool,
    ours: bool,
) -> [Vec<f32>; 4] {
    let [_, c, ..] = x.dims();
    let c_out = c + 3;
    let x = Tensor::<5>::from_data(x.to_data(), device).require_grad();
    let mut rng = ChaCha8Rng::seed_from_u64(g_seed);
    // A transposed convolution's weight is [C_in, C_out, …], a convolution's [C_out, C_in, …].
    let shape = if upward {
        [c, c_out, 2, 2, 2]
    } else {
        [c_out, c, 2, 2, 2]
    };
    let weight = random(shape, &mut rng, device).require_grad();
    let bias = random([c_out], &mut rng, device).require_grad();
    let y = if upward {
        let mut conv = ConvTranspose3dConfig::new([c, c_out], [2, 2, 2])
            .with_stride([2, 2, 2])
            .init(device);
        conv.weight = Param::from_tensor(weight.clone());
        conv.bias = Some(Param::from_tensor(bias.clone()));
        if ours {
            strided::up(&conv, x.clone())
        } else {
            conv.forward(x.clone())
        }
    } else {
        let mut conv = Conv3dConfig::new([c, c_out], [2, 2, 2])
            .with_stride([2, 2, 2])
            .init(device);
        conv.weight = Param::from_tensor(weight.clone());
        conv.bias = Some(Param::from_tensor(bias.clone()));
        if ours {
            strided::down(&conv, x.clone())
        } else {
            conv.forward(x.clone())
        }
    };
    let mut rng = ChaCha8Rng::seed_from_u64(g_seed + 1);
    let g = random(y.dims(), &mut rng, device);
    let grads = (y.clone() * g).sum().backward();
    [
        values(y),
        values(x.grad(&grads).expect("x gradient")),
        values(weight.grad(&grads).expect("weight gradient")),
        values(bias.grad(&grads).expect("bias gradient")),
    ]
}

fn check_strided(device: &Device, shapes: &[[usize; 5]]) {
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let cpu = Device::flex();
    for &shape in shapes {
        let x = random(shape, &mut rng, &cpu);
        for upward in [false, true] {
            let reference = run_strided(&cpu.clone().autodiff(), &x, 11, upward, false);
            let ours = run_strided(&device.clone().autodiff(), &x, 11, upward, true);
            for (what, (a, r)) in ["output", "x gradient", "weight gradient", "bias gradient"]
                .iter()
                .zip(ours.iter().zip(&reference))
            {
                let scale = r.iter().fold(1f32, |m, v| m.max(v.abs()));
                let diff = max_diff(a, r);
                let step = if upward { "up" } else { "down" };
                assert!(
                    diff <= 1e-5 * scale,
                    "{step} {what} of {shape:?}: off by {diff} (scale {scale})"
                );
            }
        }
    }
}

/// On the CPU the stride-2 steps as shuffles and matrix products match burn's convolutions.
#[test]
fn strided_steps_match_burns_convolutions_and_their_gradients_on_the_cpu() {
    check_strided(
        &Device::flex(),
        &[[1, 3, 4, 6, 8], [2, 8, 2, 2, 4], [1, 1, 6, 4, 2]],
    );
}

/// On wgpu (burn's reshape and permute behind the same extension) the results are the CPU's.
#[test]
fn strided_steps_on_wgpu_match_the_cpu() {
    check_strided(&Device::wgpu(DeviceKind::DefaultDevice), &[[1, 3, 4, 6, 8]]);
}
