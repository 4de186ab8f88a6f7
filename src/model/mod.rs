//! burn modules of the two-stream network: the voxel stream (`unet`), the template's affine
//! alignment from predicted class centroids and moments (`align`), trilinear feature sampling
//! at mesh vertices (`sample`), Voxel2Mesh graph convolutions (`graph_conv`) and the
//! mesh-deformation decoder (`decoder`).
//!
//! Everything is generic over the device: tensors name no backend in burn 0.22, so the same
//! code runs on `Device::flex()`, `Device::flex().autodiff()` and `Device::wgpu(..)`.
//! Shapes are static per decoder stage: vertex counts and neighbour indices come from the
//! template's subdivision, precomputed on the CPU (`decoder::DecoderTopology`).

pub mod align;
pub mod conv3;
pub mod decoder;
mod flex_slices;
pub mod graph_conv;
pub mod group_norm;
pub(crate) mod parallel;
pub mod sample;
pub mod strided;
pub mod unet;

pub use decoder::{
    DecoderOutput, DecoderTopology, DeformStage, DeformStageConfig, MeshDecoder, MeshDecoderConfig,
    StageTopology,
};
pub use graph_conv::{GraphConv, GraphConvConfig, Neighbourhood, gather_vertices};
pub use sample::{FlatVolume, trilinear_sample};
pub use unet::{UNet3d, UNet3dConfig, UNetOutput};
