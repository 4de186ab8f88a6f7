//! Volumes for the page: a file the user dropped (read in memory, never uploaded) or a
//! built-in phantom with its exact labels.

use super::{ErrorKind, MAX_FILE_BYTES, MAX_VOLUME_BYTES, js_error};
use crate::limits::{MAX_WEB_FILE_BYTES, MAX_WEB_VOLUME_BYTES};
use crate::phantom::{PhantomOptions, generate};
use crate::template::Organ;
use crate::view::slices::Window;
use crate::volume::archive::{is_zip, unzip};
use crate::volume::dicom::{DicomOptions, looks_like_dicom, read_dicom_files};
use crate::volume::read::{header_file, main_file, take_by_name};
use crate::volume::{ImageVolume, LabelVolume, ReadOptions, VolumeError, read_volume_with};
use std::cell::OnceCell;
use std::rc::Rc;
use wasm_bindgen::prelude::*;

pub(crate) struct VolumeData {
    pub name: String,
    pub image: ImageVolume,
    /// Exact labels (phantoms), in the organ's part order.
    pub truth: Option<LabelVolume>,
    pub organ: Option<Organ>,
    pub description: String,
    /// The grey window of every slice shown of this scan (its own and a reconstruction's),
    /// computed once, on first use.
    window: OnceCell<Window>,
    /// For a DICOM file set: every series it holds, for the page's picker (empty otherwise).
    pub series: Vec<SeriesOption>,
    /// For a DICOM file set: the uid of the series read.
    pub series_uid: Option<String>,
}

/// One series of a dropped DICOM file set, as the page's series picker offers it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(crate) struct SeriesOption {
    /// Series Instance UID ("" for files that have none): what the page asks to read.
    pub uid: String,
    /// What the user tells it by (`DicomSeries::label`).
    pub label: String,
}

impl VolumeData {
    pub(crate) fn new(
        name: String,
        description: String,
        image: ImageVolume,
        truth: Option<LabelVolume>,
        organ: Option<Organ>,
    ) -> Self {
        Self {
            name,
            image,
            truth,
            organ,
            description,
            window: OnceCell::new(),
            series: Vec::new(),
            series_uid: None,
        }
    }

    /// The same scan, read as series `uid` of a DICOM file set holding `series`.
    pub(crate) fn with_series(mut self, series: Vec<SeriesOption>, uid: String) -> Self {
        self.series = series;
        self.series_uid = Some(uid);
        self
    }

    /// The same scan with its grey window already known (computed where it was read).
    pub(crate) fn with_window(self, window: Window) -> Self {
        let _ = self.window.set(window);
        self
    }

    /// The slices' grey window (1st–99th percentile of the scan).
    pub fn window(&self) -> Window {
        *self.window.get_or_init(|| Window::of(&self.image))
    }
}

/// A scan read in the page (a dropped file or a built-in phantom), with its ground truth when
/// it has one.
#[wasm_bindgen]
pub struct Volume {
    pub(crate) data: Rc<VolumeData>,
}

#[wasm_bindgen]
impl Volume {
    /// The file name, or the phantom's name.
    pub fn name(&self) -> String {
        self.data.name.clone()
    }

    /// `[nx, ny, nz]`.
    pub fn dims(&self) -> Vec<u32> {
        self.data.image.dims.iter().map(|&n| n as u32).collect()
    }

    /// Voxel spacing in mm.
    pub fn spacing(&self) -> Vec<f64> {
        self.data.image.spacing().to_array().to_vec()
    }

    /// A phantom's organ.
    pub fn organ(&self) -> Option<String> {
        self.data.organ.map(|o| o.name().to_string())
    }

    /// Whether exact labels came with the scan (phantoms): the page then shows Dice.
    pub fn has_truth(&self) -> bool {
        self.data.truth.is_some()
    }

    /// What the reader said about the file, for the page's scan panel.
    pub fn describe(&self) -> String {
        self.data.description.clone()
    }

    /// For a DICOM file set: every series it holds, as `[{ uid, label }]` by Series Number
    /// (the page offers them when there are several); empty for other scans.
    pub fn series(&self) -> js_sys::Array {
        super::transfer::series_to_js(&self.data.series)
    }

    /// For a DICOM file set: the uid of the series read ("" for files without one).
    pub fn series_uid(&self) -> Option<String> {
        self.data.series_uid.clone()
    }
}

fn describe(image: &ImageVolume, what: &str) -> String {
    let (lo, hi) = image
        .data
        .iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    let s = image.spacing();
    let [nx, ny, nz] = image.dims;
    format!(
        "{what}: {nx}×{ny}×{nz} voxels, spacing {:.2}×{:.2}×{:.2} mm, {}, values {lo:.4}…{hi:.4}",
        s.x,
        s.y,
        s.z,
        image.orientation_code()
    )
}

/// Reads a dropped file: NIfTI-1/2 (.nii, .nii.gz), NRRD with attached data, MetaImage .mha
/// (or an .mhd whose voxels are LOCAL), or a .zip holding a scan (as [`load_volume_files`]).
#[wasm_bindgen]
pub fn load_volume(file_name: &str, bytes: &[u8]) -> Result<Volume, JsValue> {
    if is_zip(bytes) {
        return load_zip(file_name, bytes, None);
    }
    load(file_name, bytes, Vec::new())
}

/// Reads a scan given as several files dropped together: a DICOM series (the files of a
/// folder; when they hold several series, `series` (a Series Instance UID, as
/// [`Volume::series`] lists them) or else the one with the most slices, and the description
/// says so), or a header and the data file it names — a MetaImage .mhd (`ElementDataFile`,
/// e.g. `scan.raw`, `scan.zraw`) or an NRRD .nhdr (`data file`, e.g. `scan.raw.gz`) — in any
/// order; files the header does not name are ignored. One file alone reads as
/// [`load_volume`] (a single DICOM file is one slice, which is not a volume); a .zip alone is
/// opened and its files read as if dropped together (the folder of a PACS export).
#[wasm_bindgen]
pub fn load_volume_files(
    names: Vec<String>,
    contents: Vec<js_sys::Uint8Array>,
    series: Option<String>,
) -> Result<Volume, JsValue> {
    if names.len() != contents.len() || names.is_empty() {
        return Err(js_error(
            ErrorKind::Argument,
            format!("{} names for {} files", names.len(), contents.len()),
        ));
    }
    let files: Vec<(String, Vec<u8>)> = names
        .into_iter()
        .zip(contents.iter().map(js_sys::Uint8Array::to_vec))
        .collect();
    if let Some(e) = files.iter().find_map(|(n, b)| too_large(n, b.len())) {
        return Err(e);
    }
    if let [(name, bytes)] = &files[..]
        && is_zip(bytes)
    {
        return load_zip(name, bytes, series);
    }
    load_set(files, series, false)
}

/// The files of the zip archive `bytes`, read as if dropped together.
fn load_zip(name: &str, bytes: &[u8], series: Option<String>) -> Result<Volume, JsValue> {
    if let Some(e) = too_large(name, bytes.len()) {
        return Err(e);
    }
    let files = unzip(name, bytes, MAX_VOLUME_BYTES).map_err(|e| match e {
        VolumeError::TooLarge { needed, .. } => js_error(
            ErrorKind::InputTooLarge,
            format!(
                "{name}: its files hold {} MB, more than the {} MB the page handles \
                 (printmesh::limits::{}); use the command-line printmesh",
                needed.unwrap_or(u64::MAX) >> 20,
                MAX_VOLUME_BYTES >> 20,
                MAX_WEB_VOLUME_BYTES.name
            ),
        ),
        _ => js_error(ErrorKind::Volume, e),
    })?;
    load_set(files, series, true)
}

/// One scan among `files`: a DICOM series when any is DICOM (and there are several, or they
/// came from an archive), else the header among them or the only file.
fn load_set(
    mut files: Vec<(String, Vec<u8>)>,
    series: Option<String>,
    from_archive: bool,
) -> Result<Volume, JsValue> {
    if header_file(&files).is_none()
        && (files.len() > 1 || from_archive)
        && files.iter().any(|(_, b)| looks_like_dicom(b))
    {
        return load_dicom(&files, series);
    }
    // The header is the file to read; every other file can only be its data.
    let at = main_file(&files).map_err(|e| js_error(ErrorKind::Volume, e))?;
    let (name, bytes) = files.swap_remove(at);
    load(&name, &bytes, files)
}

/// A DICOM series among `files`: `series`, the only one, or the one with the most slices.
fn load_dicom(files: &[(String, Vec<u8>)], series: Option<String>) -> Result<Volume, JsValue> {
    let total: u64 = files.iter().map(|(_, b)| b.len() as u64).sum();
    if total > MAX_VOLUME_BYTES {
        return Err(js_error(
            ErrorKind::InputTooLarge,
            format!(
                "the {} files dropped hold {} MB, more than the {} MB the page handles \
                 (printmesh::limits::{}); drop one series, or use the command-line printmesh",
                files.len(),
                total >> 20,
                MAX_VOLUME_BYTES >> 20,
                MAX_WEB_VOLUME_BYTES.name
            ),
        ));
    }
    let options = DicomOptions {
        series,
        max_bytes: MAX_VOLUME_BYTES,
        largest_series: true,
    };
    let scan = read_dicom_files(files, &options)
        .map_err(|e| js_error(ErrorKind::Volume, format!("DICOM: {e}")))?;
    let choice = match (scan.all_series.len(), &options.series) {
        (1, _) => String::new(),
        (n, Some(_)) => format!("; one of {n} series dropped"),
        (n, None) => format!("; the largest of {n} series dropped (choose another above)"),
    };
    let options: Vec<SeriesOption> = scan
        .all_series
        .iter()
        .map(|s| SeriesOption {
            uid: s.uid.clone(),
            label: s.label(),
        })
        .collect();
    let uid = scan.series.uid.clone();
    let name = format!("DICOM series ({} files)", scan.series.files);
    let summary = scan.summary();
    let image = scan.volume;
    Ok(Volume {
        data: Rc::new(
            VolumeData::new(
                name,
                describe(&image, &format!("{summary}{choice}")),
                image,
                None,
                None,
            )
            .with_series(options, uid),
        ),
    })
}

fn too_large(file_name: &str, len: usize) -> Option<JsValue> {
    (len as u64 > MAX_FILE_BYTES).then(|| {
        js_error(
            ErrorKind::InputTooLarge,
            format!(
                "{file_name} is {:.0} MB; the page reads files up to {} MB \
                 (printmesh::limits::{}; use the command-line printmesh for larger scans)",
                len as f64 / 1e6,
                MAX_FILE_BYTES >> 20,
                MAX_WEB_FILE_BYTES.name
            ),
        )
    })
}

/// Reads `bytes` (named `file_name`); a header's data file is taken (moved, not copied: it may
/// be hundreds of MB) from `others` by its file name.
fn load(
    file_name: &str,
    bytes: &[u8],
    mut others: Vec<(String, Vec<u8>)>,
) -> Result<Volume, JsValue> {
    if let Some(e) = too_large(file_name, bytes.len()) {
        return Err(e);
    }
    let opts = ReadOptions {
        max_bytes: MAX_VOLUME_BYTES,
        ..ReadOptions::default()
    };
    let mut fetch = |wanted: &str| Ok(take_by_name(&mut others, wanted));
    let scan = read_volume_with(file_name, bytes, &opts, &mut fetch).map_err(|e| match e {
        // The reader's own message addresses programmers (which option to raise).
        VolumeError::TooLarge {
            format,
            what,
            needed,
            ..
        } => js_error(
            ErrorKind::InputTooLarge,
            format!(
                "{file_name} ({format}): {what} is {}, more than the {} MB the page handles \
                 (printmesh::limits::{}); downsample or crop the scan first, or use the \
                 command-line printmesh",
                // No size: the voxel count overflows wasm32's 32-bit sizes.
                needed.map_or("over 4 GiB".to_string(), |n| format!("{} MB", n >> 20)),
                MAX_VOLUME_BYTES >> 20,
                MAX_WEB_VOLUME_BYTES.name
            ),
        ),
        VolumeError::MissingSidecar { format, name } => js_error(
            ErrorKind::Volume,
            format!(
                "{file_name} is a {format} header whose voxels are in the separate file \
                 `{name}`: open or drop both files together"
            ),
        ),
        _ => js_error(ErrorKind::Volume, format!("{file_name}: {e}")),
    })?;
    let image = scan.volume;
    Ok(Volume {
        data: Rc::new(VolumeData::new(
            file_name.to_string(),
            describe(&image, &format!("{file_name} ({})", scan.format)),
            image,
            None,
            None,
        )),
    })
}

/// A synthetic phantom of `organ` (seed 1000 and above are never used in training).
#[wasm_bindgen]
pub fn phantom_volume(organ: &str, seed: u32) -> Result<Volume, JsValue> {
    let organ: Organ = organ
        .parse()
        .map_err(|e: crate::template::UnknownOrgan| js_error(ErrorKind::Argument, e))?;
    let p = generate(organ, seed as u64, &PhantomOptions::default())
        .map_err(|e| js_error(ErrorKind::Argument, e))?;
    let name = format!("{}_phantom_{seed}", organ.name());
    Ok(Volume {
        data: Rc::new(VolumeData::new(
            name,
            describe(&p.image, &format!("{} phantom, seed {seed}", organ.name())),
            p.image,
            Some(p.labels),
            Some(organ),
        )),
    })
}
