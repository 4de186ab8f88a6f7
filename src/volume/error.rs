//! `VolumeError`: everything that can be wrong with a scan file, as a value that names the
//! problem, the offending field or value, and (where there is one) what to do about it; and
//! `GridError`, why voxels and an affine do not make a `Volume`.
//!
//! `format` fields name the reader ("NIfTI", "NIfTI-1", "NIfTI-2", "NRRD", "MetaImage", or
//! "file" before the format is known), so a message says whose rules were broken.

use std::path::PathBuf;
use thiserror::Error;

/// Why a volume could not be read, converted or written.
#[derive(Debug, Error)]
pub enum VolumeError {
    /// A folder that is not one readable DICOM series (the DICOM reader says why).
    #[error("DICOM: {0}")]
    Dicom(#[from] super::dicom::DicomError),

    /// A file (the scan, or the data file its header names) could not be read or written.
    #[error("cannot read {}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What the operating system said.
        #[source]
        source: std::io::Error,
    },

    /// The file (or its decompressed stream) ends before what its header promises.
    #[error(
        "{format}: truncated {what}: the header implies {needed} bytes but only {found} are there"
    )]
    Truncated {
        /// The reader.
        format: &'static str,
        /// The part that was cut: "header", "voxel data", ...
        what: &'static str,
        /// Bytes the header implies, counted from the start of the (decompressed) stream.
        needed: u64,
        /// Bytes that are there.
        found: u64,
    },

    /// The file does not start the way its format requires.
    #[error("not a {format} file: {found}")]
    BadMagic {
        /// The reader.
        format: &'static str,
        /// What was found instead, quoted.
        found: String,
    },

    /// Neither the content nor the name says which reader a file needs.
    #[error(
        "cannot tell the format of `{name}` (starts with {first_bytes}): printmesh reads NIfTI-1/2 \
         (.nii, .nii.gz), NRRD with attached data (.nrrd) and MetaImage (.mha, .mhd)"
    )]
    UnknownFormat {
        /// The file name given.
        name: String,
        /// Its first 16 bytes, printable.
        first_bytes: String,
    },

    /// A header field holds a value the format (or printmesh) does not allow.
    #[error("{format}: header field `{field}` = {value}: {reason}")]
    BadHeader {
        /// The reader.
        format: &'static str,
        /// The field, as the format spells it.
        field: String,
        /// Its value, as stored.
        value: String,
        /// What is wrong with it.
        reason: String,
    },

    /// A field the format requires is absent.
    #[error("{format}: the header has no `{field}` field, which is required")]
    MissingField {
        /// The reader.
        format: &'static str,
        /// The field, as the format spells it.
        field: &'static str,
    },

    /// The number of dimensions or a size along one is not a 3D volume or 4D series.
    #[error("{format}: dimensions {dims}: {reason}")]
    BadDims {
        /// The reader.
        format: &'static str,
        /// The dimensions as the header gives them.
        dims: String,
        /// What is wrong with them.
        reason: String,
    },

    /// The file, or the voxel data its header implies, exceeds the byte budget; refused
    /// before anything that size is allocated or inflated.
    #[error(
        "{format}: {what} is {}, over the limit of {limit} bytes (ReadOptions::max_bytes, by \
         default printmesh::limits::MAX_SCAN_BYTES: raise it if the file is genuine)",
        describe_bytes(*needed)
    )]
    TooLarge {
        /// The reader ("file" for the file itself).
        format: &'static str,
        /// What is too large.
        what: &'static str,
        /// Bytes it needs; `None` when the size does not even fit in 64 bits.
        needed: Option<u64>,
        /// The limit (`ReadOptions::max_bytes`, plus room for headers for a whole file).
        limit: u64,
    },

    /// Voxels (after scaling) that are NaN or infinite, which no mesher can place.
    #[error(
        "{format}: {count} voxels are NaN or infinite; the first is {value} at voxel {first_index:?} \
         (i, j, k): fill or mask them before meshing"
    )]
    NonFinite {
        /// The reader.
        format: &'static str,
        /// How many voxels.
        count: usize,
        /// The first one in storage order (x fastest, as nibabel counts), as (i, j, k).
        first_index: [usize; 3],
        /// Its value.
        value: f32,
    },

    /// A voxel axis of zero, negative or non-finite length.
    #[error("{format}: voxel spacing along axis {axis} is {value} mm: it must be finite and > 0")]
    BadSpacing {
        /// The reader.
        format: &'static str,
        /// The voxel axis (0 = i, 1 = j, 2 = k).
        axis: usize,
        /// Its spacing, mm.
        value: f64,
    },

    /// Voxel axes that do not span 3D space (e.g. two parallel direction vectors).
    #[error(
        "{format}: the voxel-to-world affine is singular (normalised determinant {determinant:e}): \
         its voxel axes do not span 3D space"
    )]
    SingularAffine {
        /// The reader.
        format: &'static str,
        /// Determinant of the affine's 3×3 part divided by its column lengths (±1 for
        /// orthogonal axes), so the test does not depend on the voxel size.
        determinant: f64,
    },

    /// A stored type printmesh does not read (complex, RGB, 1-bit, 128-bit float, ...).
    #[error("{format}: unsupported voxel datatype {datatype}")]
    UnsupportedDatatype {
        /// The reader.
        format: &'static str,
        /// The type as the header names or codes it.
        datatype: String,
    },

    /// A valid file using a part of its format printmesh does not implement.
    #[error("{format}: unsupported: {feature}")]
    Unsupported {
        /// The reader.
        format: &'static str,
        /// What the file uses, and where possible how to convert it.
        feature: String,
    },

    /// Compressed voxel data that does not inflate (bad deflate data or checksum).
    #[error("{format}: corrupt {method} data: {message}")]
    Decompress {
        /// The reader.
        format: &'static str,
        /// "gzip" or "zlib".
        method: &'static str,
        /// What the decoder said.
        message: String,
    },

    /// A 4D file read without `ReadOptions::frame`: printmesh will not guess which volume.
    #[error(
        "{format}: the file holds {frames} volumes (4D); choose a frame 0..={} (printmesh: \
         --frame N)",
        frames.saturating_sub(1)
    )]
    NeedsFrame {
        /// The reader.
        format: &'static str,
        /// Volumes the file holds.
        frames: usize,
    },

    /// `ReadOptions::frame` beyond the volumes the file holds.
    #[error("{format}: frame {frame} requested but the file holds {frames} (valid: 0..={})", frames.saturating_sub(1))]
    FrameOutOfRange {
        /// The reader.
        format: &'static str,
        /// The frame requested.
        frame: usize,
        /// Volumes the file holds.
        frames: usize,
    },

    /// NIfTI scaling with a usable slope but a NaN or infinite intercept (nibabel refuses
    /// it too).
    #[error("{format}: scl_slope = {slope} is valid but scl_inter = {inter} is not finite")]
    BadScaling {
        /// The reader.
        format: &'static str,
        /// scl_slope.
        slope: f64,
        /// scl_inter.
        inter: f64,
    },

    /// `Volume::to_labels` met a voxel that is not a u16 label.
    #[error("not a label volume: voxel {index:?} (i, j, k) holds {value}, {reason}")]
    NotLabels {
        /// The first such voxel, (i, j, k).
        index: [usize; 3],
        /// Its value.
        value: f32,
        /// Why it is not a label.
        reason: &'static str,
    },

    /// A header whose voxels are in a separate file that was not supplied.
    #[error(
        "{format}: the voxel data is in the separate file `{name}`: read the header by path, or \
         pass both files (read_volume_with)"
    )]
    MissingSidecar {
        /// The reader.
        format: &'static str,
        /// The data file, as the header names it.
        name: String,
    },

    /// A data file named by a header (NRRD `data file`, MetaImage `ElementDataFile`) that
    /// printmesh will not open: the name leaves the header's folder (absolute, `..`, a
    /// symbolic link out), or it is not a regular file. Refused before anything is read.
    #[error("{format}: header field `{field}` = {name:?} is refused: {rule}")]
    DataFileRefused {
        /// The reader.
        format: &'static str,
        /// The header field, as the format spells it.
        field: &'static str,
        /// The name, as the header gives it.
        name: String,
        /// Which rule it breaks (one of the `volume::decode` rule texts).
        rule: &'static str,
    },

    /// A scan path that is a device or socket rather than a file (FIFOs and regular files
    /// are read, within the byte limit).
    #[error("cannot read {}: it is {kind}, not a regular file", path.display())]
    NotAFile {
        /// The path.
        path: PathBuf,
        /// What it is: "a character device", "a block device", "a socket".
        kind: &'static str,
    },

    /// A zip archive that cannot be read: truncated, corrupt, a CRC mismatch, an encrypted
    /// or unsupported member, or no scan among its files.
    #[error("{archive}: zip archive: {message}")]
    Archive {
        /// The archive's file name.
        archive: String,
        /// What is wrong, naming the member where there is one.
        message: String,
    },

    /// Compressed data that goes on inflating well past the end its header implies (a
    /// decompression bomb); inflating stopped there.
    #[error(
        "{format}: the {method} data inflates past the {implied} bytes its header implies \
         (stopped after {inflated}): refused as a decompression bomb"
    )]
    Overinflated {
        /// The reader.
        format: &'static str,
        /// "gzip" or "zlib".
        method: &'static str,
        /// Where the header says the stored data ends, counted in inflated bytes.
        implied: u64,
        /// Bytes inflated when the reader stopped.
        inflated: u64,
    },

    /// Memory for the voxels or the file could not be had (the machine's, or a limit such
    /// as `ulimit -v`); reported instead of aborting.
    #[error("{format}: cannot allocate {bytes} bytes for {what}: not enough memory")]
    OutOfMemory {
        /// The reader ("file" for the file itself).
        format: &'static str,
        /// What the memory was for.
        what: &'static str,
        /// The allocation that failed.
        bytes: u64,
    },

    /// A volume the NIfTI-1 writer cannot store (too large per axis, singular affine, ...).
    #[error("cannot write NIfTI: {reason}")]
    CannotWrite {
        /// Why.
        reason: String,
    },

    /// A grid that `Volume::new` refused (should not happen after the readers' own checks).
    #[error(transparent)]
    Invalid(#[from] GridError),
}

/// Why voxels, dimensions and an affine do not make a `Volume` (`Volume::new`).
#[derive(Clone, Debug, Error, PartialEq)]
pub enum GridError {
    /// nx·ny·nz does not fit in `usize`.
    #[error("dimensions {dims:?} overflow")]
    Overflow {
        /// The dimensions (nx, ny, nz).
        dims: [usize; 3],
    },

    /// An axis of size 0: a volume needs at least one voxel along each.
    #[error("dimensions {dims:?} contain a zero")]
    ZeroSize {
        /// The dimensions (nx, ny, nz).
        dims: [usize; 3],
    },

    /// The voxel count does not match the dimensions.
    #[error("{found} voxels for dimensions {dims:?} (need {needed})")]
    WrongCount {
        /// The dimensions (nx, ny, nz).
        dims: [usize; 3],
        /// Voxels given.
        found: usize,
        /// nx·ny·nz.
        needed: usize,
    },

    /// An affine with a NaN or infinite entry, or whose voxel axes do not span 3D space, so
    /// that world positions cannot be mapped back to voxels.
    #[error("the voxel-to-world affine is not finite and invertible")]
    SingularAffine,
}

fn describe_bytes(n: Option<u64>) -> String {
    match n {
        Some(n) => format!("{n} bytes"),
        None => "more than 2^64 bytes".to_string(),
    }
}
