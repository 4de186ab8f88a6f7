//! Reading a DICOM series (a folder of slice files, or the files dropped on the page) into a
//! `Volume<f32>` with its voxel → RAS affine, and listing the series a file set holds.
//!
//! Layers, each one concept: `file` (one file: meta group, real encoding, length check,
//! parsing) → `image` (the attributes of one image: series, size, per-frame geometry) →
//! `stack` (frames of one series → ordered slices and the affine) → this module (grouping
//! by series, choosing one, decoding the pixels into the volume); `error` is the vocabulary.
//!
//! # Crates and features
//!
//! The dicom-rs crates 0.10 (pure Rust, MIT/Apache-2.0), all with default features off so
//! that the same code builds for wasm32-unknown-unknown: `dicom-object` parses data sets,
//! `dicom-pixeldata` decodes pixel data (native and encapsulated) into frames and applies
//! the rescale, `dicom-transfer-syntax-registry` / `dicom-encoding` say which transfer
//! syntaxes decode, `dicom-core` / `dicom-dictionary-std` give tags, VRs and (for implicit
//! VR files) which elements are sequences. Codecs, all pure Rust: `jpeg` (jpeg-decoder:
//! JPEG baseline, extended and lossless), `rle` (built in), and natively `openjp2` (JPEG 2000
//! through the `openjp2` crate, a Rust port of OpenJPEG that calls libc's malloc, so not in
//! the browser build). Left out: `rayon` (threads are not there in
//! the page), and the C/C++ codecs `charls` (JPEG-LS), `openjpeg-sys` and `gdcm`: such
//! series get `UnsupportedTransferSyntax` naming the syntax. The `deflate` feature is not
//! needed: a deflated data set is inflated here with flate2 (already a dependency) so the
//! byte budget bounds it.
//!
//! # Geometry
//!
//! Voxel (i, j, k): i along a row (the first three Image Orientation (Patient) values,
//! spaced by the second Pixel Spacing value), j down the rows (the last three, the first
//! spacing), k the slice index in order of position along the slice normal row × column.
//! The k axis goes from the first slice's Image Position (Patient) to the last's over n−1:
//! its length is the slice spacing from the positions (never Slice Thickness), and for a
//! tilted gantry it leans off the normal so each slice stays where the scanner put it.
//! DICOM's patient frame is LPS: x and y are negated to give RAS, as nibabel reports for
//! the NIfTI that dcm2niix writes (which may flip or permute axes; the world positions of
//! the voxels agree). Stored values become modality values (HU for CT) through Rescale
//! Slope / Intercept; MONOCHROME1 values are not inverted (they are measurements).

pub mod error;
mod file;
mod image;
mod stack;

pub use error::{DicomError, Skipped};

use crate::volume::decode::value_range;
use crate::volume::scan::{ByteOrder, DEFAULT_MAX_BYTES, Datatype, ScanFile};
use crate::volume::{Volume, VolumeError};
use dicom_pixeldata::{ConvertOptions, ModalityLutOption, PixelDecoder, Rescale};
use file::{DicomFile, PixelData, Sniffed};
use image::Image;
use std::fmt;

/// How to read a DICOM series.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct DicomOptions {
    /// The Series Instance UID to read; `None` reads the only series there is (several
    /// without a choice is `DicomError::SeveralSeries`, which lists them). Files without a
    /// Series Instance UID form one series whose uid is "".
    pub series: Option<String>,
    /// With no `series` chosen and several present, read the one with the most slices (ties:
    /// the smaller uid) instead of refusing (`DicomScan::all_series` lists them): for the page,
    /// where a dropped folder may hold a localiser series beside the volume. Default false.
    pub largest_series: bool,
    /// Refuse a read whose files, decoded pixels or f32 volume exceed this many bytes,
    /// before allocating them. Default `DEFAULT_MAX_BYTES` (2 GiB), as for the other formats.
    pub max_bytes: u64,
}

impl Default for DicomOptions {
    fn default() -> Self {
        Self {
            series: None,
            largest_series: false,
            max_bytes: DEFAULT_MAX_BYTES,
        }
    }
}

impl DicomOptions {
    /// The defaults, reading the series with this uid.
    pub fn series(uid: impl Into<String>) -> Self {
        Self {
            series: Some(uid.into()),
            ..Self::default()
        }
    }
}

/// One series of a file set, as listed for the user to choose from.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct DicomSeries {
    /// Series Instance UID ("" for files that have none).
    pub uid: String,
    /// Series Description.
    pub description: Option<String>,
    /// Modality (CT, MR, ...).
    pub modality: Option<String>,
    /// Series Number.
    pub number: Option<i64>,
    /// Files of the series.
    pub files: usize,
    /// Images (frames) of the series: the slices of the volume it would make.
    pub slices: usize,
    /// (columns, rows, slices) of its first image and its slice count.
    pub dims: [usize; 3],
}

impl DicomSeries {
    /// The series as a user tells it from the others, without its uid: number, modality,
    /// description and size, e.g. `#3 MR "T1 3D": 83 slices of 510x640 in 83 files`.
    pub fn label(&self) -> String {
        let mut parts = Vec::new();
        if let Some(n) = self.number {
            parts.push(format!("#{n}"));
        }
        parts.extend(self.modality.clone());
        parts.extend(self.description.as_ref().map(|d| format!("{d:?}")));
        let [c, r, n] = self.dims;
        let size = format!("{n} slices of {c}x{r} in {} files", self.files);
        match parts.is_empty() {
            true => size,
            false => format!("{}: {size}", parts.join(" ")),
        }
    }
}

impl fmt::Display for DicomSeries {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let uid = if self.uid.is_empty() {
            "\"\" (no Series Instance UID)"
        } else {
            &self.uid
        };
        let label = self.label();
        // The label starts with its size when the series has no number, modality or name.
        let sep = if label.starts_with(|c: char| c.is_ascii_digit()) {
            ": "
        } else {
            " "
        };
        write!(f, "{uid}{sep}{label}")
    }
}

/// The series a file set holds, and the files that are not images.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct DicomListing {
    /// Each series, by Series Number then uid.
    pub series: Vec<DicomSeries>,
    /// Files that belong to no series (not DICOM, DICOMDIR, no pixel data).
    pub skipped: Vec<Skipped>,
}

/// A series read as a volume, with what the user should know about it.
#[derive(Clone, Debug)]
pub struct DicomScan {
    /// The voxels (modality values, f32) and their voxel → RAS affine.
    pub volume: Volume<f32>,
    /// The series that was read.
    pub series: DicomSeries,
    /// Acquisition plane of the slices: "axial", "coronal", "sagittal" or "oblique".
    pub plane: &'static str,
    /// Axis codes of the volume as nibabel's `aff2axcodes` gives them, e.g. "LPS".
    pub orientation: String,
    /// Distance between slices along their normal, mm (from the positions).
    pub slice_spacing: f64,
    /// (slope, intercept) applied, when not the identity (of the first slice that has one).
    pub rescale: Option<(f64, f64)>,
    /// The transfer syntax of the first file, by name.
    pub transfer_syntax: String,
    /// How the first file stores a sample (Bits Allocated, Pixel Representation).
    pub datatype: Datatype,
    /// Files not read (not DICOM, DICOMDIR, no pixel data); other series are not listed.
    pub skipped: Vec<Skipped>,
    /// Repairs made on the way (e.g. a mislabelled encoding), one line each.
    pub notes: Vec<String>,
    /// Every series the files hold, the one read included, by Series Number then uid (more
    /// than one only with a chosen `series` or `largest_series`): for a series picker.
    pub all_series: Vec<DicomSeries>,
}

impl DicomScan {
    /// The scan as every other reader gives it (`read_volume_path` on a folder): format
    /// "DICOM", the series summary as the description, repairs and skipped files as notes.
    pub fn into_scan_file(self) -> Result<ScanFile, VolumeError> {
        let summary = self.summary();
        let value_range = value_range("DICOM", self.volume.dims, &self.volume.data)?;
        let mut notes = self.notes;
        if !self.skipped.is_empty() {
            let names: Vec<String> = self
                .skipped
                .iter()
                .take(5)
                .map(|s| format!("{} ({})", s.name, s.reason))
                .collect();
            notes.push(format!(
                "{} files skipped: {}{}",
                self.skipped.len(),
                names.join(", "),
                if self.skipped.len() > 5 { ", ..." } else { "" }
            ));
        }
        let big_endian = self.transfer_syntax.contains("Big Endian");
        Ok(ScanFile {
            shape: self.volume.dims.to_vec(),
            format: "DICOM",
            datatype: self.datatype,
            byte_order: if big_endian {
                ByteOrder::Big
            } else {
                ByteOrder::Little
            },
            compression: None,
            frame: None,
            scaling: self.rescale,
            geometry: format!(
                "Image Position / Orientation (Patient) of {} slices, {:.3} mm apart, {} \
                 (LPS → RAS); {}",
                self.volume.dims[2], self.slice_spacing, self.plane, self.transfer_syntax
            ),
            description: summary,
            notes,
            value_range,
            volume: self.volume,
        })
    }

    /// One line for the user: modality, series, grid, spacing, plane and orientation.
    pub fn summary(&self) -> String {
        let s = &self.series;
        let [nx, ny, nz] = self.volume.dims;
        let sp = self.volume.spacing();
        let description = s
            .description
            .as_ref()
            .map(|d| format!(" {d:?}"))
            .unwrap_or_default();
        let uid = if s.uid.is_empty() {
            "no Series Instance UID"
        } else {
            &s.uid
        };
        let skipped = match self.skipped.len() {
            0 => String::new(),
            n => format!(", {n} files skipped"),
        };
        format!(
            "DICOM {} series{description} ({uid}): {nx}x{ny}x{nz} voxels of {:.3}x{:.3}x{:.3} \
             mm, {} slices, orientation {}{skipped}",
            s.modality.as_deref().unwrap_or("?"),
            sp.x,
            sp.y,
            sp.z,
            self.plane,
            self.orientation,
        )
    }
}

/// Whether `bytes` start like a DICOM file: the "DICM" magic after the 128-byte preamble, or
/// at the very start for files written without one.
pub fn looks_like_dicom(bytes: &[u8]) -> bool {
    file::magic_end(bytes).is_some()
}

/// Lists the series among in-memory files (name, bytes), e.g. the files dropped on the page.
///
/// # Errors
///
/// A `DicomError` for a DICOM file that cannot be parsed, or `NoImages` / `NoPixelData`
/// when none of the files is an image.
pub fn list_dicom_files(files: &[(String, Vec<u8>)]) -> Result<DicomListing, DicomError> {
    let set = FileSet::scan(files, Vec::new(), DEFAULT_MAX_BYTES)?;
    Ok(DicomListing {
        series: set.series(),
        skipped: set.skipped,
    })
}

/// Reads one series of in-memory files (name, bytes) into a volume: the only series there
/// is, or `options.series`. Non-DICOM files, DICOMDIRs and files without pixel data are
/// skipped and listed in `DicomScan::skipped`.
///
/// # Errors
///
/// A `DicomError` naming the file and the problem: several series and none chosen, a
/// missing or duplicated slice, mixed sizes or orientations, an unsupported transfer
/// syntax, a truncated file, a volume over `options.max_bytes`, a single 2D image, ...
pub fn read_dicom_files(
    files: &[(String, Vec<u8>)],
    options: &DicomOptions,
) -> Result<DicomScan, DicomError> {
    read_set(
        FileSet::scan(files, Vec::new(), options.max_bytes)?,
        options,
    )
}

/// Lists the series in a folder and its subfolders.
///
/// # Errors
///
/// `Io` when the folder cannot be read, else as `list_dicom_files`.
#[cfg(not(target_arch = "wasm32"))]
pub fn list_dicom_dir(dir: &std::path::Path) -> Result<DicomListing, DicomError> {
    let (files, skipped) = folder::read(dir, DEFAULT_MAX_BYTES)?;
    let set = FileSet::scan(&files, skipped, DEFAULT_MAX_BYTES)?;
    Ok(DicomListing {
        series: set.series(),
        skipped: set.skipped,
    })
}

/// Reads one series of a folder (and its subfolders) into a volume, as `read_dicom_files`;
/// file names are relative to `dir`. Files that do not start like DICOM are skipped
/// without being read whole.
///
/// # Errors
///
/// `Io` when the folder or a file cannot be read, `TooLarge` when the DICOM files exceed
/// `options.max_bytes`, else as `read_dicom_files`.
#[cfg(not(target_arch = "wasm32"))]
pub fn read_dicom_dir(
    dir: &std::path::Path,
    options: &DicomOptions,
) -> Result<DicomScan, DicomError> {
    let (files, skipped) = folder::read(dir, options.max_bytes)?;
    read_set(FileSet::scan(&files, skipped, options.max_bytes)?, options)
}

// ---------------------------------------------------------------------------------------
// The file set: every image file's attributes, grouped by series.

struct Entry<'a> {
    name: &'a str,
    file: DicomFile<'a>,
    image: Image,
}

struct FileSet<'a> {
    entries: Vec<Entry<'a>>,
    skipped: Vec<Skipped>,
    /// Each repair and the files it was made for.
    notes: Vec<(&'static str, Vec<&'a str>)>,
    max_bytes: u64,
}

impl<'a> FileSet<'a> {
    fn scan(
        files: &'a [(String, Vec<u8>)],
        mut skipped: Vec<Skipped>,
        max_bytes: u64,
    ) -> Result<Self, DicomError> {
        let pre_skipped = skipped.len();
        let mut entries = Vec::new();
        let mut notes: Vec<(&'static str, Vec<&'a str>)> = Vec::new();
        let mut without_pixels = Vec::new();
        for (name, bytes) in files {
            let skip = |reason: &str| Skipped {
                name: name.clone(),
                reason: reason.to_string(),
            };
            let file = match file::sniff(name, bytes, max_bytes)? {
                Sniffed::Skip(reason) => {
                    skipped.push(skip(reason));
                    continue;
                }
                Sniffed::Dicom(file) => *file,
            };
            let header = file.header(name)?;
            let has_pixels = match file.pixel_data {
                PixelData::At(_) => true,
                PixelData::Absent => false,
                PixelData::Unknown => header.get(dicom_core::Tag(0x7FE0, 0x0010)).is_some(),
            };
            if !has_pixels {
                skipped.push(skip("no pixel data"));
                without_pixels.push(name.clone());
                continue;
            }
            if let Some(note) = file.note {
                match notes.iter_mut().find(|(n, _)| *n == note) {
                    Some((_, names)) => names.push(name),
                    None => notes.push((note, vec![name])),
                }
            }
            let image = Image::read(name, &header)?;
            entries.push(Entry { name, file, image });
        }
        if entries.is_empty() {
            return Err(if without_pixels.is_empty() {
                DicomError::NoImages {
                    files: files.len() + pre_skipped,
                    skipped,
                }
            } else {
                DicomError::NoPixelData {
                    files: without_pixels,
                }
            });
        }
        Ok(Self {
            entries,
            skipped,
            notes,
            max_bytes,
        })
    }

    /// The series, by Series Number then uid, each with its entries in file order.
    fn groups(&self) -> Vec<(DicomSeries, Vec<&Entry<'a>>)> {
        let mut groups: Vec<(DicomSeries, Vec<&Entry<'a>>)> = Vec::new();
        for e in &self.entries {
            let i = &e.image;
            let at = groups.iter().position(|(s, _)| s.uid == i.series_uid);
            let (series, members) = match at {
                Some(at) => &mut groups[at],
                None => {
                    groups.push((
                        DicomSeries {
                            uid: i.series_uid.clone(),
                            description: i.description.clone(),
                            modality: i.modality.clone(),
                            number: i.series_number,
                            files: 0,
                            slices: 0,
                            dims: [i.size[0], i.size[1], 0],
                        },
                        Vec::new(),
                    ));
                    groups.last_mut().expect("just pushed")
                }
            };
            series.files += 1;
            series.slices += i.frames.len();
            series.dims[2] = series.slices;
            members.push(e);
        }
        groups.sort_by(|a, b| (a.0.number, &a.0.uid).cmp(&(b.0.number, &b.0.uid)));
        groups
    }

    fn series(&self) -> Vec<DicomSeries> {
        self.groups().into_iter().map(|(s, _)| s).collect()
    }

    fn notes(&self) -> Vec<String> {
        self.notes
            .iter()
            .map(|(note, names)| match names.len() {
                1 => format!("{}: {note}", names[0]),
                n => format!("{} and {} other files: {note}", names[0], n - 1),
            })
            .collect()
    }
}

// ---------------------------------------------------------------------------------------
// Reading one series.

fn read_set(set: FileSet<'_>, options: &DicomOptions) -> Result<DicomScan, DicomError> {
    let mut groups = set.groups();
    let at = match &options.series {
        Some(uid) => groups
            .iter()
            .position(|(s, _)| &s.uid == uid)
            .ok_or_else(|| DicomError::SeriesNotFound {
                uid: uid.clone(),
                available: set.series(),
            })?,
        None if groups.len() == 1 => 0,
        None if options.largest_series => (0..groups.len())
            .max_by(|&a, &b| {
                let (sa, sb) = (&groups[a].0, &groups[b].0);
                sa.slices.cmp(&sb.slices).then(sb.uid.cmp(&sa.uid))
            })
            .expect("several groups"),
        None => {
            return Err(DicomError::SeveralSeries {
                series: set.series(),
            });
        }
    };
    let all_series: Vec<DicomSeries> = groups.iter().map(|(s, _)| s.clone()).collect();
    let (series, members) = groups.swap_remove(at);
    let images: Vec<(&str, &Image)> = members.iter().map(|e| (e.name, &e.image)).collect();
    let stack = stack::stack(&series.uid, &images)?;
    let [nx, ny, nz] = stack.dims;
    let budget = |what: String, needed: Option<u64>| match needed {
        Some(n) if n <= set.max_bytes => Ok(()),
        _ => Err(DicomError::TooLarge {
            what,
            needed: needed.unwrap_or(u64::MAX),
            limit: set.max_bytes,
        }),
    };
    let voxels = [nx, ny, nz]
        .iter()
        .try_fold(1u64, |n, &d| n.checked_mul(d as u64));
    budget(
        format!("the f32 volume of series {:?} ({nx}x{ny}x{nz})", series.uid),
        voxels.and_then(|v| v.checked_mul(4)),
    )?;
    let per_slice = nx * ny;
    let mut data = vec![0f32; per_slice * nz];
    // Decode file by file (a multi-frame file once), each frame into its slot.
    for (file, entry) in members.iter().enumerate() {
        let name = entry.name;
        entry.file.check_codec(name)?;
        let img = &entry.image;
        let decoded_bytes = [
            img.size[0] as u64,
            img.size[1] as u64,
            img.frames.len() as u64,
            u64::from(img.bits_allocated.div_ceil(8)),
        ]
        .iter()
        .try_fold(1u64, |n, &d| n.checked_mul(d));
        budget(format!("{name}: the decoded pixel data"), decoded_bytes)?;
        let obj = entry.file.full(name)?;
        let decode_error = |e: &dyn std::error::Error| DicomError::Decode {
            file: name.to_string(),
            message: file::chain(e),
        };
        let pixels = obj.decode_pixel_data().map_err(|e| decode_error(&e))?;
        if [pixels.columns() as usize, pixels.rows() as usize] != img.size
            || (pixels.number_of_frames() as usize) < img.frames.len()
        {
            return Err(DicomError::Decode {
                file: name.to_string(),
                message: format!(
                    "decoded {}x{} x {} frames where the header says {}x{} x {}",
                    pixels.columns(),
                    pixels.rows(),
                    pixels.number_of_frames(),
                    img.size[0],
                    img.size[1],
                    img.frames.len()
                ),
            });
        }
        for (k, slice) in stack.slices.iter().enumerate() {
            if slice.file != file {
                continue;
            }
            let (slope, intercept) = slice.rescale;
            let lut = ModalityLutOption::Override(Rescale::new(slope, intercept));
            let convert = ConvertOptions::new().with_modality_lut(lut);
            let values: Vec<f32> = pixels
                .to_vec_frame_with_options(slice.frame as u32, &convert)
                .map_err(|e| decode_error(&e))?;
            let out = &mut data[k * per_slice..(k + 1) * per_slice];
            if values.len() != out.len() {
                return Err(DicomError::Decode {
                    file: name.to_string(),
                    message: format!(
                        "frame {} has {} values where {}x{} are needed",
                        slice.frame,
                        values.len(),
                        nx,
                        ny
                    ),
                });
            }
            out.copy_from_slice(&values);
        }
    }
    let volume =
        Volume::new(stack.dims, data, stack.affine).map_err(|source| DicomError::Grid {
            uid: series.uid.clone(),
            source,
        })?;
    let rescale = stack
        .slices
        .iter()
        .map(|s| s.rescale)
        .find(|&r| r != (1.0, 0.0));
    let transfer_syntax = members[0].file.transfer_syntax.name().to_string();
    let first = &members[0].image;
    let datatype = match (first.bits_allocated, first.signed) {
        (8, false) => Datatype::U8,
        (8, true) => Datatype::I8,
        (16, false) => Datatype::U16,
        (16, true) => Datatype::I16,
        (32, false) => Datatype::U32,
        (32, true) => Datatype::I32,
        // 1-bit and other packings are decoded by dicom-pixeldata; report them as read.
        _ => Datatype::F32,
    };
    Ok(DicomScan {
        datatype,
        orientation: volume.orientation_code(),
        plane: stack::plane(stack.normal),
        slice_spacing: stack.slice_spacing,
        rescale,
        transfer_syntax,
        notes: set.notes(),
        all_series,
        skipped: set.skipped.clone(),
        series,
        volume,
    })
}

// ---------------------------------------------------------------------------------------
// Folders (native only: the page gets its files from the drop).

#[cfg(not(target_arch = "wasm32"))]
mod folder {
    use super::{DicomError, Skipped};
    use std::io::Read;
    use std::path::{Path, PathBuf};

    /// Deeper folders than DICOM exports use (PATIENT/STUDY/SERIES/...) are not entered.
    const MAX_DEPTH: usize = 8;

    /// Files read whole (name, bytes), and those skipped.
    type Files = (Vec<(String, Vec<u8>)>, Vec<Skipped>);

    /// Every file under `dir` that starts like DICOM, read whole, named by its path
    /// relative to `dir` (with '/'); the others skipped after their first 132 bytes.
    pub(super) fn read(dir: &Path, max_bytes: u64) -> Result<Files, DicomError> {
        let mut paths = Vec::new();
        walk(dir, 0, &mut paths)?;
        paths.sort();
        let (mut files, mut skipped, mut total) = (Vec::new(), Vec::new(), 0u64);
        for path in paths {
            let io = |source| DicomError::Io {
                path: path.clone(),
                source,
            };
            let name = path
                .strip_prefix(dir)
                .unwrap_or(&path)
                .components()
                .map(|c| c.as_os_str().to_string_lossy())
                .collect::<Vec<_>>()
                .join("/");
            let mut f = std::fs::File::open(&path).map_err(io)?;
            let mut head = Vec::with_capacity(132);
            (&mut f).take(132).read_to_end(&mut head).map_err(io)?;
            if super::file::magic_end(&head).is_none() {
                skipped.push(Skipped {
                    name,
                    reason: "not DICOM".into(),
                });
                continue;
            }
            total = total.saturating_add(f.metadata().map_err(io)?.len());
            if total > max_bytes {
                return Err(DicomError::TooLarge {
                    what: format!("the DICOM files of {} (up to {name})", dir.display()),
                    needed: total,
                    limit: max_bytes,
                });
            }
            let mut bytes = head;
            f.read_to_end(&mut bytes).map_err(io)?;
            files.push((name, bytes));
        }
        Ok((files, skipped))
    }

    fn walk(dir: &Path, depth: usize, out: &mut Vec<PathBuf>) -> Result<(), DicomError> {
        let io = |source| DicomError::Io {
            path: dir.to_path_buf(),
            source,
        };
        for entry in std::fs::read_dir(dir).map_err(io)? {
            let path = entry.map_err(io)?.path();
            if path.is_dir() {
                if depth < MAX_DEPTH {
                    walk(&path, depth + 1, out)?;
                }
            } else if path.is_file() {
                out.push(path);
            }
        }
        Ok(())
    }
}
