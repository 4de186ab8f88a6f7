//! Reading any supported scan: which format a file is (by content, then by name), and the
//! entry points that hand it to its reader — from bytes in memory (a file dropped in the
//! browser), with a header's separate data file supplied by name, or from a path.
//!
//! The readers parse headers by hand rather than through a format crate so that (1) every
//! size comes from checked arithmetic and is compared with `ReadOptions::max_bytes` before
//! anything is allocated, (2) every failure is a typed `VolumeError` naming the value, and
//! (3) the same code reads bytes in memory and paths.

use super::archive;
use super::decode::{VoxelValue, data_files_in, read_file_bounded, show_bytes};
#[cfg(not(target_arch = "wasm32"))]
use super::dicom::read_dicom_dir;
use super::dicom::{DicomOptions, looks_like_dicom, read_dicom_files};
use super::error::VolumeError;
use super::scan::{DataFiles, Format, ReadOptions, ScanFile};
use super::{metaimage, nifti, nrrd};
use std::path::Path;

/// Which reader `bytes` need: by content first (gzip or a NIfTI header size, "NRRD", a
/// MetaImage key), since a name can be wrong, then by the name's extension; `None` when
/// neither tells.
pub fn detect_format(name: &str, bytes: &[u8]) -> Option<Format> {
    if bytes.starts_with(&[0x1f, 0x8b]) {
        return Some(Format::Nifti);
    }
    if let Some(head) = bytes.get(..4) {
        let le = u32::from_le_bytes([head[0], head[1], head[2], head[3]]);
        let be = u32::from_be_bytes([head[0], head[1], head[2], head[3]]);
        if [le, be].iter().any(|n| *n == 348 || *n == 540) {
            return Some(Format::Nifti);
        }
    }
    if bytes.starts_with(b"NRRD") {
        return Some(Format::Nrrd);
    }
    if metaimage::looks_like_metaimage(bytes) {
        return Some(Format::MetaImage);
    }
    let lower = name.to_ascii_lowercase();
    if lower.ends_with(".nii") || lower.ends_with(".nii.gz") {
        Some(Format::Nifti)
    } else if lower.ends_with(".nrrd") || lower.ends_with(".nhdr") {
        Some(Format::Nrrd)
    } else if lower.ends_with(".mha") || lower.ends_with(".mhd") {
        Some(Format::MetaImage)
    } else {
        None
    }
}

/// Reads a scan from bytes in memory; `name` (a file name) only breaks ties in detection.
/// A header whose voxels live in another file (MetaImage .mhd, NRRD .nhdr) needs
/// `read_volume_with`.
///
/// # Errors
///
/// `UnknownFormat` when no reader recognises the bytes; otherwise the reader's error.
pub fn read_volume(name: &str, bytes: &[u8], opts: &ReadOptions) -> Result<ScanFile, VolumeError> {
    read_volume_with(name, bytes, opts, &mut |_| Ok(None))
}

/// As `read_volume`, with `fetch` supplying the separate data file of a MetaImage .mhd or an
/// NRRD .nhdr by the name its header gives (in the browser: the other file the user dropped).
///
/// # Errors
///
/// As `read_volume`; `MissingSidecar` when `fetch` does not have the data file, and whatever
/// `fetch` itself returns. A data file name that is absolute or has a `..` component is
/// refused (`DataFileRefused`) without asking `fetch`.
pub fn read_volume_with(
    name: &str,
    bytes: &[u8],
    opts: &ReadOptions,
    fetch: &mut DataFiles,
) -> Result<ScanFile, VolumeError> {
    read_as(name, bytes, opts, fetch)
}

/// As [`read_volume_with`], decoding into `T`.
fn read_as<T: VoxelValue>(
    name: &str,
    bytes: &[u8],
    opts: &ReadOptions,
    fetch: &mut DataFiles,
) -> Result<ScanFile<T>, VolumeError> {
    match detect_format(name, bytes) {
        Some(Format::Nifti) => nifti::read_nifti_as(bytes, opts),
        Some(Format::Nrrd) => nrrd::read_nrrd_as(bytes, opts, fetch),
        Some(Format::MetaImage) => metaimage::read_metaimage_as(bytes, opts, fetch),
        None => Err(VolumeError::UnknownFormat {
            name: name.to_string(),
            first_bytes: show_bytes(bytes, 16),
        }),
    }
}

/// Reads a scan file, a folder holding a DICOM series, or a .zip of either (as
/// [`read_volume_files`]); the separate data file of a
/// MetaImage .mhd or an NRRD .nhdr is looked up beside it, by the name its header gives,
/// and must be a regular file inside the header's folder (symbolic links resolved).
///
/// # Errors
///
/// `Io` when a file cannot be read, `NotAFile` for a device, `TooLarge` when a file exceeds
/// `ReadOptions::max_bytes` (plus room for headers), `DataFileRefused` for a data file
/// outside the header's folder or not a regular file, `Dicom` for a folder that is not one readable series
/// (`ReadOptions::series` picks one of several), otherwise as `read_volume`.
pub fn read_volume_path(
    path: impl AsRef<Path>,
    opts: &ReadOptions,
) -> Result<ScanFile, VolumeError> {
    read_path_as(path.as_ref(), opts)
}

/// As [`read_volume_path`], for a segmentation: the voxels are decoded straight into u16
/// labels (2 bytes a voxel instead of 4, with `ReadOptions::max_bytes` counting them so),
/// refusing the first voxel that is no label.
///
/// # Errors
///
/// As `read_volume_path`; `NotLabels` naming the first voxel that is not an integer in
/// 0..=65535.
pub fn read_labels_path(
    path: impl AsRef<Path>,
    opts: &ReadOptions,
) -> Result<ScanFile<u16>, VolumeError> {
    read_path_as(path.as_ref(), opts)
}

fn read_path_as<T: VoxelValue>(
    path: &Path,
    opts: &ReadOptions,
) -> Result<ScanFile<T>, VolumeError> {
    #[cfg(not(target_arch = "wasm32"))]
    if path.is_dir() {
        let scan = read_dicom_dir(path, &dicom_options(opts))?.into_scan_file()?;
        return scan_as(scan);
    }
    let bytes = read_file_bounded(path, opts.max_bytes)?;
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    if archive::is_zip(&bytes) {
        let files = archive::unzip(&name, &bytes, opts.max_bytes)?;
        return read_files_as(&name, files, opts);
    }
    let dir = path.parent().unwrap_or(Path::new(""));
    read_as(&name, &bytes, opts, &mut data_files_in(dir, opts.max_bytes))
}

/// Reads one scan given as several files (name, bytes), such as the members of a zip
/// archive (named `set` in messages): a DICOM series when any of them is DICOM
/// (`ReadOptions::series` picks one of several), else the MetaImage .mhd or NRRD .nhdr header
/// among them with the data file it names, or the only file there is.
///
/// # Errors
///
/// `Archive` for several files of which none is DICOM or a header; `Dicom` for files that
/// are not one readable series; otherwise as `read_volume_with`.
pub fn read_volume_files(
    set: &str,
    files: Vec<(String, Vec<u8>)>,
    opts: &ReadOptions,
) -> Result<ScanFile, VolumeError> {
    read_files_as(set, files, opts)
}

fn read_files_as<T: VoxelValue>(
    set: &str,
    mut files: Vec<(String, Vec<u8>)>,
    opts: &ReadOptions,
) -> Result<ScanFile<T>, VolumeError> {
    let count = files.len();
    let dicom = header_file(&files).is_none() && files.iter().any(|(_, b)| looks_like_dicom(b));
    let mut scan = if dicom {
        scan_as(read_dicom_files(&files, &dicom_options(opts))?.into_scan_file()?)?
    } else {
        let at = main_file(&files).map_err(|message| VolumeError::Archive {
            archive: set.to_string(),
            message,
        })?;
        let (name, bytes) = files.swap_remove(at);
        read_as(&name, &bytes, opts, &mut |wanted| {
            Ok(take_by_name(&mut files, wanted))
        })?
    };
    scan.notes.push(format!("read from {set} ({count} files)"));
    Ok(scan)
}

/// Which of several files that are not DICOM is the scan: the MetaImage .mhd or NRRD .nhdr
/// header among them (the others can only be its data), or the only file.
///
/// # Errors
///
/// What is wrong, for the user: no file, or several and no header among them.
pub fn main_file(files: &[(String, Vec<u8>)]) -> Result<usize, String> {
    match (header_file(files), files.len()) {
        (Some(at), _) => Ok(at),
        (None, 1) => Ok(0),
        (None, 0) => Err("no files".to_string()),
        (None, n) => Err(format!(
            "{n} files, none of them DICOM and no .mhd or .nhdr header among them: give one scan \
             (one file, a header with its data file, or one DICOM series)"
        )),
    }
}

/// The MetaImage .mhd or NRRD .nhdr header among `files`, by name.
pub fn header_file(files: &[(String, Vec<u8>)]) -> Option<usize> {
    files.iter().position(|(n, _)| {
        let n = n.to_ascii_lowercase();
        n.ends_with(".mhd") || n.ends_with(".nhdr")
    })
}

/// Takes (moves, not copies: a data file may be hundreds of MB) the file a header names out
/// of `files`, matching the last path component: the header may give a path, dropped files
/// have bare names, an archive's members paths.
pub fn take_by_name(files: &mut Vec<(String, Vec<u8>)>, wanted: &str) -> Option<Vec<u8>> {
    let found = files
        .iter()
        .position(|(n, _)| base_name(n) == base_name(wanted))?;
    Some(files.swap_remove(found).1)
}

/// The last component of a path (after a slash or a backslash).
fn base_name(path: &str) -> &str {
    path.rsplit(['/', '\\']).next().unwrap_or(path)
}

fn dicom_options(opts: &ReadOptions) -> DicomOptions {
    DicomOptions {
        series: opts.series.clone(),
        max_bytes: opts.max_bytes,
        ..DicomOptions::default()
    }
}

/// A DICOM series' scan (always decoded to f32, on its own bounded pixel path) as `T`.
fn scan_as<T: VoxelValue>(scan: ScanFile) -> Result<ScanFile<T>, VolumeError> {
    Ok(ScanFile {
        volume: T::from_f32(scan.volume)?,
        format: scan.format,
        datatype: scan.datatype,
        byte_order: scan.byte_order,
        compression: scan.compression,
        shape: scan.shape,
        frame: scan.frame,
        scaling: scan.scaling,
        geometry: scan.geometry,
        description: scan.description,
        notes: scan.notes,
        value_range: scan.value_range,
    })
}
