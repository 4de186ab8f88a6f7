//! printmesh's integration tests: one binary (burn is linked once), one module per area.
//! Each module runs real components on real files: the readers against nibabel / SimpleITK /
//! pynrrd, the exports through the Khronos validator, the CLI as a user runs it.

mod align;
mod archive;
mod cli;
mod common;
mod datasets;
mod dicom;
mod evaluation;
mod export_formats;
mod hostile;
mod kernels;
mod losses;
mod metrics;
mod model;
mod phantom;
mod phantom_surface;
mod reconstruct;
mod surface;
mod templates;
mod train;
mod volume_readers;
mod weights;
