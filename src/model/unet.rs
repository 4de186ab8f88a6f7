//! 3D U-Net (voxel stream): per-voxel class logits plus the decoder feature maps of every
//! level, which the mesh stream samples at the vertices.
//!
//! The architecture of Çiçek et al., "3D U-Net: Learning Dense Volumetric Segmentation from
//! Sparse Annotation" (MICCAI 2016), as Voxel2Mesh and PrIntMesh use it for their voxel
//! stream, with GroupNorm instead of BatchNorm (training runs at batch 1, where batch
//! statistics are those of one scan) and strided convolutions instead of max pooling.
//!
//! Level l has `base_channels * 2^l` channels and `1 / 2^l` of the input resolution. Each
//! level is a block of two (conv 3³ → GroupNorm → LeakyReLU 0.01); going down is a strided
//! conv (k = 2, s = 2), going up a transposed conv (k = 2, s = 2) whose output is concatenated
//! with the encoder's skip features. Input sides must be divisible by `2^(levels-1)`.

use burn::config::Config;
use burn::module::Module;
use burn::nn::conv::{Conv3d, Conv3dConfig, ConvTranspose3d, ConvTranspose3dConfig};
use burn::nn::{GroupNorm, GroupNormConfig, PaddingConfig3d};
use burn::tensor::{Device, Tensor};

use super::conv3::conv3;
use super::group_norm::group_norm_leaky_relu;
use super::strided;

/// Configuration of a [`UNet3d`].
#[derive(Config, Debug)]
pub struct UNet3dConfig {
    /// Channels of the input volume (1 for a scan).
    pub in_channels: usize,
    /// Output classes: background + one per template part.
    pub classes: usize,
    /// Resolution levels including the bottleneck (>= 1). Default: 4.
    #[config(default = 4)]
    pub levels: usize,
    /// Channels at full resolution, doubling at every level down. Default: 16.
    #[config(default = 16)]
    pub base_channels: usize,
}

/// Largest of 8, 4, 2, 1 that divides `channels`.
fn groups_for(channels: usize) -> usize {
    [8, 4, 2, 1]
        .into_iter()
        .find(|g| channels.is_multiple_of(*g))
        .unwrap_or(1)
}

/// conv 3³ → GroupNorm → LeakyReLU, twice: one level of the encoder or the decoder.
#[derive(Module, Debug)]
pub struct ConvBlock {
    /// First convolution, `in_channels` → `out_channels`, padding 1.
    pub conv1: Conv3d,
    /// GroupNorm after `conv1` (8, 4, 2 or 1 groups: the largest that divides the channels).
    pub norm1: GroupNorm,
    /// Second convolution, `out_channels` → `out_channels`, padding 1.
    pub conv2: Conv3d,
    /// GroupNorm after `conv2`.
    pub norm2: GroupNorm,
}

impl ConvBlock {
    /// A freshly initialised block.
    pub fn new(in_channels: usize, out_channels: usize, device: &Device) -> Self {
        let conv = |i, o| {
            Conv3dConfig::new([i, o], [3, 3, 3])
                .with_padding(PaddingConfig3d::Explicit(1, 1, 1))
                .init(device)
        };
        let norm = |c| GroupNormConfig::new(groups_for(c), c).init(device);
        Self {
            conv1: conv(in_channels, out_channels),
            norm1: norm(out_channels),
            conv2: conv(out_channels, out_channels),
            norm2: norm(out_channels),
        }
    }

    /// The block on `x`; the resolution is kept.
    ///
    /// # Shapes
    ///
    /// - `x`: `[B, in_channels, D, H, W]`
    /// - output: `[B, out_channels, D, H, W]`
    pub fn forward(&self, x: Tensor<5>) -> Tensor<5> {
        let x = group_norm_leaky_relu(&self.norm1, conv3_of(&self.conv1, x), 0.01);
        group_norm_leaky_relu(&self.norm2, conv3_of(&self.conv2, x), 0.01)
    }
}

/// A block's 3×3×3 convolution through [`conv3`] (our CPU kernels), with the module's own
/// parameters; a module without a bias (never made by [`ConvBlock::new`]) runs burn's.
fn conv3_of(conv: &Conv3d, x: Tensor<5>) -> Tensor<5> {
    match &conv.bias {
        Some(bias) => conv3(x, conv.weight.val(), bias.val()),
        None => conv.forward(x),
    }
}

/// The 3D U-Net: encoder blocks going down, decoder blocks going up with skip connections,
/// a 1×1×1 head to class logits.
#[derive(Module, Debug)]
pub struct UNet3d {
    /// Encoder blocks, level 0 (full resolution) .. levels-1 (bottleneck).
    pub encoder: Vec<ConvBlock>,
    /// Strided convs from level l to l+1.
    pub down: Vec<Conv3d>,
    /// Transposed convs from level l+1 to l, listed coarse to fine.
    pub up: Vec<ConvTranspose3d>,
    /// Decoder blocks after each skip concatenation, listed coarse to fine.
    pub decoder: Vec<ConvBlock>,
    /// 1×1×1 conv to class logits.
    pub head: Conv3d,
}

/// What the U-Net returns.
#[derive(Clone, Debug)]
pub struct UNetOutput {
    /// `[B, classes, D, H, W]`.
    pub logits: Tensor<5>,
    /// Decoder features per level, coarse to fine: the bottleneck (`levels-1`), then the
    /// output of every decoder block down to full resolution (level 0). Entry `k` has
    /// `base * 2^(levels-1-k)` channels.
    pub features: Vec<Tensor<5>>,
}

impl UNet3dConfig {
    /// Channels at level l.
    pub fn channels(&self, level: usize) -> usize {
        self.base_channels << level
    }

    /// Floating-point operations of one forward pass per input voxel (a multiply-add counts
    /// 2), convolutions only (GroupNorm, activations and concatenation are a few per element).
    /// Level l holds `8^-l` of the voxels; down convs (2³, stride 2) run at level l+1,
    /// transposed convs (2³, stride 2: one tap per output voxel) at level l.
    pub fn flops_per_voxel(&self) -> f64 {
        let levels = self.levels.max(1);
        let c = |l: usize| self.channels(l) as f64;
        let frac = |l: usize| 0.125f64.powi(l as i32);
        let conv3 = |i: f64, o: f64| 2.0 * 27.0 * i * o;
        let mut f = 0.0;
        for l in 0..levels {
            let input = if l == 0 {
                self.in_channels as f64
            } else {
                c(l)
            };
            f += frac(l) * (conv3(input, c(l)) + conv3(c(l), c(l)));
            if l + 1 < levels {
                f += frac(l + 1) * 2.0 * 8.0 * c(l) * c(l + 1); // down
                f += frac(l) * 2.0 * c(l + 1) * c(l); // up
                f += frac(l) * (conv3(2.0 * c(l), c(l)) + conv3(c(l), c(l))); // decoder
            }
        }
        f + 2.0 * c(0) * self.classes as f64
    }

    /// Channels of `UNetOutput::features`, coarse to fine.
    pub fn feature_channels(&self) -> Vec<usize> {
        (0..self.levels.max(1))
            .rev()
            .map(|l| self.channels(l))
            .collect()
    }

    /// A freshly initialised network (burn's default initialisers).
    pub fn init(&self, device: &Device) -> UNet3d {
        let levels = self.levels.max(1);
        let ch = |l| self.channels(l);
        let encoder = (0..levels)
            .map(|l| {
                let input = if l == 0 { self.in_channels } else { ch(l) };
                ConvBlock::new(input, ch(l), device)
            })
            .collect();
        let down = (0..levels - 1)
            .map(|l| {
                Conv3dConfig::new([ch(l), ch(l + 1)], [2, 2, 2])
                    .with_stride([2, 2, 2])
                    .init(device)
            })
            .collect();
        let up = (0..levels - 1)
            .rev()
            .map(|l| {
                ConvTranspose3dConfig::new([ch(l + 1), ch(l)], [2, 2, 2])
                    .with_stride([2, 2, 2])
                    .init(device)
            })
            .collect();
        let decoder = (0..levels - 1)
            .rev()
            .map(|l| ConvBlock::new(2 * ch(l), ch(l), device))
            .collect();
        let head = Conv3dConfig::new([ch(0), self.classes], [1, 1, 1]).init(device);
        UNet3d {
            encoder,
            down,
            up,
            decoder,
            head,
        }
    }
}

impl UNet3d {
    /// Class logits and the decoder features of every level.
    ///
    /// # Shapes
    ///
    /// - `x`: `[B, in_channels, D, H, W]`, each side divisible by `2^(levels-1)`
    /// - `logits`: `[B, classes, D, H, W]`
    /// - `features[k]`: `[B, base · 2^(levels-1-k), D / 2^(levels-1-k), H / …, W / …]`,
    ///   coarse to fine
    pub fn forward(&self, x: Tensor<5>) -> UNetOutput {
        let levels = self.encoder.len();
        let mut skips = Vec::with_capacity(levels);
        let mut h = x;
        for l in 0..levels {
            h = self.encoder[l].forward(h);
            if l + 1 < levels {
                skips.push(h.clone());
                h = strided::down(&self.down[l], h);
            }
        }
        let mut features = Vec::with_capacity(levels);
        features.push(h.clone());
        for (k, (up, block)) in self.up.iter().zip(&self.decoder).enumerate() {
            let skip = skips[levels - 2 - k].clone();
            h = block.forward(Tensor::cat(vec![strided::up(up, h), skip], 1));
            features.push(h.clone());
        }
        UNetOutput {
            logits: self.head.forward(h),
            features,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flops_by_hand() {
        // levels 1: conv 1→4 (2·27·4) + conv 4→4 (2·27·16) + head 4→3 (2·12).
        let one = UNet3dConfig::new(1, 3).with_levels(1).with_base_channels(4);
        assert_eq!(one.flops_per_voxel(), 216.0 + 864.0 + 24.0);
        // levels 2 adds: level-1 block 8→8 twice at 1/8 (2·3456/8), down 4→8 (2·8·32/8),
        // up 8→4 (2·32), decoder 8→4 then 4→4 (1728 + 864).
        let two = one.clone().with_levels(2);
        assert_eq!(
            two.flops_per_voxel(),
            1080.0 + 864.0 + 64.0 + 64.0 + 2592.0 + 24.0
        );
    }
}
