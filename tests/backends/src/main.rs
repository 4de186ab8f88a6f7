//! burn 0.22's CPU backends (candle no longer exists in 0.22.1; `cpu` needs LLVM) on printmesh's U-Net training step (the shipped heart
//! configuration: 32³, 4 levels, 8 base channels, 5 classes): forward + CE-like loss +
//! backward + Adam, median of 5 after a warm-up. Compiles printmesh's own U-Net source.
#[path = "../../../src/model/unet.rs"]
#[allow(dead_code)]
mod unet;

use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::{Device, Distribution, Tensor};
use std::time::Instant;

fn bench(name: &str, device: Device) {
    let run = std::panic::catch_unwind(move || {
        let mut net = unet::UNet3dConfig::new(1, 5).with_levels(4).with_base_channels(8).init(&device);
        let mut opt = AdamConfig::new().init();
        let x = Tensor::<5>::random([1, 1, 32, 32, 32], Distribution::Normal(0.0, 1.0), &device);
        let mut times = Vec::new();
        for i in 0..6 {
            let t0 = Instant::now();
            let out = net.forward(x.clone());
            let loss = out.logits.powi_scalar(2).mean();
            let grads = GradientsParams::from_grads(loss.backward(), &net);
            net = opt.step(1e-4, net.clone(), grads);
            let _ = net.head.weight.val().into_data();
            if i > 0 {
                times.push(t0.elapsed().as_secs_f64());
            }
        }
        times.sort_by(f64::total_cmp);
        times[times.len() / 2]
    });
    match run {
        Ok(s) => println!("{name}: U-Net training step 32³ median {s:.3} s"),
        Err(_) => println!("{name}: failed (panicked; see above)"),
    }
}

fn main() {
    bench("flex", Device::flex().autodiff());
    bench("ndarray", Device::ndarray().autodiff());
}
