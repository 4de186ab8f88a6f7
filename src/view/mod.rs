//! What the browser viewer shows, computed without a GPU so it is tested natively: the orbit
//! camera, the GPU vertex buffers of a labelled mesh, the three orthogonal slices with the
//! segmentation and the mesh outline, the region drawn on them, and the summary of a
//! reconstruction for the page.

pub mod camera;
pub mod colour;
pub mod region;
pub mod render_mesh;
pub mod slices;
pub mod summary;
