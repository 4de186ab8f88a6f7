//! `DicomError`: why a set of DICOM files does not make a volume, as a value that names the
//! file (as the caller named it: a path relative to the folder, or the dropped file's name)
//! and the problem, so that the CLI and the page can show it as it is.

use super::DicomSeries;
use std::fmt;
use std::path::PathBuf;
use thiserror::Error;

/// The pixel data encodings this build decodes (JPEG 2000 needs libc's allocator, which the
/// browser build does not have).
#[cfg(not(target_arch = "wasm32"))]
pub const CODECS: &str =
    "uncompressed, deflated, RLE, JPEG (baseline, extended, lossless) and JPEG 2000";
/// The pixel data encodings this build decodes (JPEG 2000 needs libc's allocator, which the
/// browser build does not have).
#[cfg(target_arch = "wasm32")]
pub const CODECS: &str = "uncompressed, deflated, RLE and JPEG (baseline, extended, lossless)";

/// Why DICOM files could not be listed or read into a volume.
#[derive(Debug, Error)]
pub enum DicomError {
    /// A folder or file could not be read.
    #[error("cannot read {}: {source}", path.display())]
    Io {
        /// The folder or file.
        path: PathBuf,
        /// What the operating system said.
        #[source]
        source: std::io::Error,
    },

    /// None of the files is a DICOM image.
    #[error("no DICOM image among {files} files{}", skipped_list(skipped))]
    NoImages {
        /// Files looked at.
        files: usize,
        /// Each file and why it was skipped.
        skipped: Vec<Skipped>,
    },

    /// DICOM files were found but none holds pixel data (reports, presentation states, ...).
    #[error(
        "{}: DICOM files without pixel data (not images); a volume needs image files",
        names(files)
    )]
    NoPixelData {
        /// The DICOM files without pixel data.
        files: Vec<String>,
    },

    /// The file ends before an element it declares (or before its sequences close).
    #[error(
        "{file}: truncated: {what} at byte {offset} needs {needed} bytes but only {found} remain"
    )]
    Truncated {
        /// The file.
        file: String,
        /// What was cut, e.g. "element (7FE0,0010)".
        what: String,
        /// Byte offset of it in the file.
        offset: usize,
        /// Bytes it needs.
        needed: u64,
        /// Bytes left in the file.
        found: u64,
    },

    /// The file breaks DICOM's encoding rules (or the parser refused it).
    #[error("{file}: malformed DICOM: {reason}")]
    Malformed {
        /// The file.
        file: String,
        /// What is wrong.
        reason: String,
    },

    /// A transfer syntax whose pixel data printmesh cannot decode (no pure-Rust codec).
    #[error(
        "{file}: unsupported transfer syntax {name} ({uid}): printmesh decodes {codecs} pixel \
         data; convert the series first (e.g. `gdcmconv --raw` or `dcmdjpeg`)",
        codecs = CODECS
    )]
    UnsupportedTransferSyntax {
        /// The file.
        file: String,
        /// The transfer syntax UID.
        uid: String,
        /// Its name, or "unknown".
        name: String,
    },

    /// A valid image that printmesh does not turn into a volume (colour, ...).
    #[error("{file}: unsupported: {feature}")]
    Unsupported {
        /// The file.
        file: String,
        /// What it uses.
        feature: String,
    },

    /// An attribute a volume needs is absent.
    #[error("{file}: no {attribute}, which a volume needs")]
    MissingAttribute {
        /// The file.
        file: String,
        /// The attribute, as DICOM names it, with its tag.
        attribute: &'static str,
    },

    /// An attribute whose value cannot be used.
    #[error("{file}: {attribute} = {value}: {reason}")]
    BadAttribute {
        /// The file.
        file: String,
        /// The attribute.
        attribute: &'static str,
        /// Its value, as stored.
        value: String,
        /// What is wrong with it.
        reason: String,
    },

    /// Pixel data that the codec could not decode.
    #[error("{file}: cannot decode the pixel data: {message}")]
    Decode {
        /// The file.
        file: String,
        /// What the decoder said.
        message: String,
    },

    /// A file or the volume it implies is over `DicomOptions::max_bytes`; refused before
    /// anything that size is allocated.
    #[error(
        "{what} needs {needed} bytes, over the limit of {limit} (raise DicomOptions::max_bytes if \
         the series is genuine)"
    )]
    TooLarge {
        /// What is too large, naming the file or series.
        what: String,
        /// Bytes it needs (saturated at u64::MAX).
        needed: u64,
        /// The limit.
        limit: u64,
    },

    /// The series has one image: a volume needs a stack of slices.
    #[error(
        "{file}: the series {uid:?} has a single 2D image; a volume needs several slices (or one \
         multi-frame file)"
    )]
    SingleImage {
        /// The file.
        file: String,
        /// The series.
        uid: String,
    },

    /// Several series and none chosen.
    #[error(
        "the files hold {} series; choose one by its uid (DicomOptions::series, printmesh: \
         --series UID):{}",
        series.len(),
        series_list(series)
    )]
    SeveralSeries {
        /// The series found.
        series: Vec<DicomSeries>,
    },

    /// The chosen series is not among the files.
    #[error(
        "no series with uid {uid:?}; the files hold:{}",
        series_list(available)
    )]
    SeriesNotFound {
        /// The uid asked for.
        uid: String,
        /// The series found.
        available: Vec<DicomSeries>,
    },

    /// Images of one series with different sizes.
    #[error(
        "mixed image sizes in one series: {first} is {}x{} (columns x rows) but {file} is {}x{}",
        first_size[0],
        first_size[1],
        size[0],
        size[1]
    )]
    MixedSizes {
        /// The first image.
        first: String,
        /// Its columns, rows.
        first_size: [usize; 2],
        /// The image that differs.
        file: String,
        /// Its columns, rows.
        size: [usize; 2],
    },

    /// Images of one series with different orientations (e.g. a 3-plane localizer).
    #[error(
        "mixed orientations in one series: {first} has Image Orientation (Patient) {first_value} \
         but {file} has {value}"
    )]
    MixedOrientation {
        /// The first image.
        first: String,
        /// Its orientation.
        first_value: String,
        /// The image that differs.
        file: String,
        /// Its orientation.
        value: String,
    },

    /// Images of one series with different pixel spacings.
    #[error(
        "mixed pixel spacings in one series: {first} has Pixel Spacing {first_value} but {file} \
         has {value}"
    )]
    MixedPixelSpacing {
        /// The first image.
        first: String,
        /// Its spacing (row, column) mm.
        first_value: String,
        /// The image that differs.
        file: String,
        /// Its spacing.
        value: String,
    },

    /// Two images at the same position (repeated acquisitions, echoes, time points).
    #[error(
        "{file} and {other} are at the same position ({position_mm:.3} mm along the slice \
         normal): the series holds several images per slice (echoes, time points?), which is \
         not one volume"
    )]
    DuplicatePosition {
        /// One image.
        file: String,
        /// The other.
        other: String,
        /// Their position along the normal, mm.
        position_mm: f64,
    },

    /// A gap in the slice positions: slices are missing.
    #[error(
        "missing slices: {gap_mm:.3} mm between {before} and {after}, where slices are \
         {spacing_mm:.3} mm apart (about {missing} missing)"
    )]
    MissingSlices {
        /// The image before the gap.
        before: String,
        /// The image after it.
        after: String,
        /// The gap, mm.
        gap_mm: f64,
        /// The median spacing, mm.
        spacing_mm: f64,
        /// Slices that would fill it.
        missing: usize,
    },

    /// Slice positions that are not evenly spaced (but no slice missing).
    #[error(
        "inconsistent slice spacing: {gap_mm:.3} mm between {before} and {after}, where the \
         median spacing is {spacing_mm:.3} mm"
    )]
    InconsistentSpacing {
        /// The image before.
        before: String,
        /// The image after.
        after: String,
        /// Their distance along the normal, mm.
        gap_mm: f64,
        /// The median spacing, mm.
        spacing_mm: f64,
    },

    /// The voxels and affine do not make a `Volume` (should not happen after the checks).
    #[error("series {uid:?}: {source}")]
    Grid {
        /// The series.
        uid: String,
        /// Why.
        #[source]
        source: crate::volume::GridError,
    },
}

/// A file that was not read as part of a series, and why.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Skipped {
    /// The file's name.
    pub name: String,
    /// Why it was skipped: "not DICOM", "DICOMDIR", "no pixel data".
    pub reason: String,
}

impl fmt::Display for Skipped {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} ({})", self.name, self.reason)
    }
}

fn names(files: &[String]) -> String {
    let mut out = files.iter().take(5).cloned().collect::<Vec<_>>().join(", ");
    if files.len() > 5 {
        out.push_str(&format!(" and {} more", files.len() - 5));
    }
    out
}

fn skipped_list(skipped: &[Skipped]) -> String {
    if skipped.is_empty() {
        return String::new();
    }
    let shown: Vec<String> = skipped.iter().take(5).map(Skipped::to_string).collect();
    let more = if skipped.len() > 5 {
        format!(" and {} more", skipped.len() - 5)
    } else {
        String::new()
    };
    format!(": skipped {}{more}", shown.join(", "))
}

fn series_list(series: &[DicomSeries]) -> String {
    series.iter().map(|s| format!("\n  {s}")).collect()
}
