//! printmesh: multi-part organ surface meshes whose parts share their walls (PrIntMesh).
//!
//! Data flows top to bottom: templates are glued and spherified (`template`), giving a
//! `LabeledMesh` (`mesh`) that is checked, subdivided, sampled and exported; scans are
//! `Volume`s (`volume`); the networks (U-Net, trilinear sampling, graph convolutions, the mesh
//! decoder) are burn modules (`model`), trained with the losses of `loss`
//! and stored in the weights format (`weights`, specified in weights_format/); `reconstruct`
//! runs a loaded model on a scan and gives the labelled mesh in the scan's world.

#[cfg(not(target_arch = "wasm32"))]
pub mod dataset;
#[cfg(not(target_arch = "wasm32"))]
pub mod evaluation;
pub mod fsutil;
pub mod limits;
pub mod loss;
pub mod mesh;
pub mod metrics;
pub mod model;
pub mod phantom;
pub mod plot;
pub mod reconstruct;
pub mod surface;
pub mod template;
#[cfg(not(target_arch = "wasm32"))]
pub mod train;
pub mod view;
pub mod volume;
#[cfg(target_arch = "wasm32")]
pub mod web;
pub mod weights;
