//! `VolumeError`: everything that can be wrong with a scan file, as a value that names the
//! problem, the offending field or value, and (where there is one) what to do about it.

use std::path::PathBuf;
use thiserror::Error;

/// Why a volume could not be read, converted or written.
#[derive(Debug, Error)]
pub enum VolumeError {
    #[error("cannot read {}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },

    #[error(
        "{format}: truncated {what}: the header implies {needed} bytes but only {found} are there"
    )]
    Truncated {
        format: &'static str,
        what: &'static str,
        needed: u64,
        found: u64,
    },

    #[error("not a {format} file: {found}")]
    BadMagic { format: &'static str, found: String },

    #[error(
        "cannot tell the format of `{name}` (starts with {first_bytes}): printmesh reads NIfTI-1/2 \
         (.nii, .nii.gz), NRRD with attached data (.nrrd) and MetaImage (.mha, .mhd)"
    )]
    UnknownFormat { name: String, first_bytes: String },

    #[error("{format}: header field `{field}` = {value}: {reason}")]
    BadHeader {
        format: &'static str,
        field: String,
        value: String,
        reason: String,
    },

    #[error("{format}: the header has no `{field}` field, which is required")]
    MissingField {
        format: &'static str,
        field: &'static str,
    },

    #[error("{format}: dimensions {dims}: {reason}")]
    BadDims {
        format: &'static str,
        dims: String,
        reason: String,
    },

    #[error(
        "{format}: {what} is {}, over the limit of {limit} bytes (raise ReadOptions::max_bytes \
         if the file is genuine)",
        describe_bytes(*needed)
    )]
    TooLarge {
        format: &'static str,
        what: &'static str,
        /// `None` when the size does not even fit in 64 bits.
        needed: Option<u64>,
        limit: u64,
    },

    #[error(
        "{format}: {count} voxels are NaN or infinite; the first is {value} at voxel {first_index:?} \
         (i, j, k): fill or mask them before meshing"
    )]
    NonFinite {
        format: &'static str,
        count: usize,
        first_index: [usize; 3],
        value: f32,
    },

    #[error("{format}: voxel spacing along axis {axis} is {value} mm: it must be finite and > 0")]
    BadSpacing {
        format: &'static str,
        axis: usize,
        value: f64,
    },

    #[error(
        "{format}: the voxel-to-world affine is singular (normalised determinant {determinant:e}): \
         its voxel axes do not span 3D space"
    )]
    SingularAffine {
        format: &'static str,
        determinant: f64,
    },

    #[error("{format}: unsupported voxel datatype {datatype}")]
    UnsupportedDatatype {
        format: &'static str,
        datatype: String,
    },

    #[error("{format}: unsupported: {feature}")]
    Unsupported {
        format: &'static str,
        feature: String,
    },

    #[error("{format}: corrupt {method} data: {message}")]
    Decompress {
        format: &'static str,
        method: &'static str,
        message: String,
    },

    #[error(
        "{format}: the file holds {frames} volumes (4D); choose a frame 0..={} (printmesh: \
         --frame N)",
        frames.saturating_sub(1)
    )]
    NeedsFrame { format: &'static str, frames: usize },

    #[error("{format}: frame {frame} requested but the file holds {frames} (valid: 0..={})", frames.saturating_sub(1))]
    FrameOutOfRange {
        format: &'static str,
        frame: usize,
        frames: usize,
    },

    #[error("{format}: scl_slope = {slope} is valid but scl_inter = {inter} is not finite")]
    BadScaling {
        format: &'static str,
        slope: f64,
        inter: f64,
    },

    #[error("not a label volume: voxel {index:?} (i, j, k) holds {value}, {reason}")]
    NotLabels {
        index: [usize; 3],
        value: f32,
        reason: &'static str,
    },

    #[error(
        "{format}: the voxel data is in the separate file `{name}`: read the header by path, or \
         pass both files (read_volume_with)"
    )]
    MissingSidecar { format: &'static str, name: String },

    #[error("cannot write NIfTI: {reason}")]
    CannotWrite { reason: String },

    /// A grid that `Volume::new` refused (should not happen after the readers' own checks).
    #[error("{0}")]
    Invalid(String),
}

fn describe_bytes(n: Option<u64>) -> String {
    match n {
        Some(n) => format!("{n} bytes"),
        None => "more than 2^64 bytes".to_string(),
    }
}
