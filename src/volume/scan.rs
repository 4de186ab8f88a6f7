//! What reading a scan takes and gives: `ReadOptions` in, a `ScanFile` (the volume and what
//! its header said) out, and the vocabulary both use (`Format`, `Datatype`, `ByteOrder`).
//!
//! Shared by every reader, so that `printmesh info` and the page describe a NIfTI, an NRRD
//! and a MetaImage file in the same terms.

use super::Volume;
use super::error::VolumeError;
use serde::Serialize;
use std::fmt;

/// The default `ReadOptions::max_bytes`, 2 GiB: [`crate::limits::MAX_SCAN_BYTES`].
pub const DEFAULT_MAX_BYTES: u64 = crate::limits::MAX_SCAN_BYTES.max;

/// How to read a scan.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ReadOptions {
    /// Which volume of a 4D file to read (0-based); a 4D file without one is refused, so a
    /// series is never silently reduced to its first frame. Default `None`.
    pub frame: Option<usize>,
    /// Refuse a file whose header implies more than this many bytes, counting the larger of
    /// the stored voxel bytes to decode and the f32 volume they become. Default
    /// `DEFAULT_MAX_BYTES` (2 GiB).
    pub max_bytes: u64,
    /// Which series of a DICOM folder to read (Series Instance UID); a folder holding
    /// several is refused without one, listing them. Default `None`.
    pub series: Option<String>,
}

impl Default for ReadOptions {
    fn default() -> Self {
        Self {
            frame: None,
            max_bytes: DEFAULT_MAX_BYTES,
            series: None,
        }
    }
}

impl ReadOptions {
    /// The defaults, reading frame `frame` of a 4D file (a 3D file accepts only frame 0).
    pub fn frame(frame: usize) -> Self {
        Self {
            frame: Some(frame),
            ..Self::default()
        }
    }
}

/// Stored voxel types (names as numpy spells them, so they match nibabel's reports).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Datatype {
    /// Unsigned 8-bit integer.
    U8,
    /// Signed 8-bit integer.
    I8,
    /// Signed 16-bit integer (the usual CT type).
    I16,
    /// Unsigned 16-bit integer.
    U16,
    /// Signed 32-bit integer.
    I32,
    /// Unsigned 32-bit integer.
    U32,
    /// Signed 64-bit integer (rounded to the nearest f32 when read).
    I64,
    /// Unsigned 64-bit integer (rounded to the nearest f32 when read).
    U64,
    /// 32-bit IEEE float.
    F32,
    /// 64-bit IEEE float (rounded to the nearest f32 when read).
    F64,
}

impl Datatype {
    /// Bytes per stored sample.
    pub fn size(self) -> usize {
        match self {
            Self::U8 | Self::I8 => 1,
            Self::I16 | Self::U16 => 2,
            Self::I32 | Self::U32 | Self::F32 => 4,
            Self::I64 | Self::U64 | Self::F64 => 8,
        }
    }

    /// numpy's name of the type ("uint8", "float32", ...), as nibabel reports it.
    pub fn name(self) -> &'static str {
        match self {
            Self::U8 => "uint8",
            Self::I8 => "int8",
            Self::I16 => "int16",
            Self::U16 => "uint16",
            Self::I32 => "int32",
            Self::U32 => "uint32",
            Self::I64 => "int64",
            Self::U64 => "uint64",
            Self::F32 => "float32",
            Self::F64 => "float64",
        }
    }
}

impl fmt::Display for Datatype {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Byte order of the stored multi-byte samples.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ByteOrder {
    /// Least significant byte first (what most writers produce today).
    Little,
    /// Most significant byte first.
    Big,
}

/// Which reader a file needs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// NIfTI-1 or NIfTI-2 single file, .nii or .nii.gz (`nifti` module).
    Nifti,
    /// NRRD, attached (.nrrd) or detached (.nhdr) (`nrrd` module).
    Nrrd,
    /// MetaImage, .mha or .mhd (`metaimage` module).
    MetaImage,
}

/// Supplies the separate data file a header names (MetaImage `ElementDataFile`, NRRD `data
/// file`), by the name the header gives: `Ok(None)` when it is not at hand, and the reader
/// then fails with `MissingSidecar` naming it.
pub type DataFiles<'a> = dyn FnMut(&str) -> Result<Option<Vec<u8>>, VolumeError> + 'a;

/// A scan read from a file: the volume (RAS mm) and what the header said about it. The
/// voxels are f32 intensities, or u16 labels when read by [`super::read::read_labels_path`].
#[derive(Clone, Debug)]
pub struct ScanFile<T = f32> {
    /// The voxels (after scaling) with their voxel → RAS mm affine.
    pub volume: Volume<T>,
    /// "NIfTI-1", "NIfTI-2", "NRRD", "MetaImage" or "DICOM".
    pub format: &'static str,
    /// The stored type, before scaling.
    pub datatype: Datatype,
    /// The stored byte order (irrelevant for 1-byte types).
    pub byte_order: ByteOrder,
    /// "gzip" or "zlib" when the voxel data was compressed.
    pub compression: Option<&'static str>,
    /// The stored shape, fastest axis first, frames and channels included.
    pub shape: Vec<usize>,
    /// The frame that was read, for files holding several.
    pub frame: Option<usize>,
    /// (slope, intercept) applied to the stored values, when the header asks for one.
    pub scaling: Option<(f64, f64)>,
    /// Where the affine came from, e.g. "sform (code 2)" or "space directions (LPS → RAS)".
    pub geometry: String,
    /// The header's free-text description, if any.
    pub description: String,
    /// Assumptions made and fields ignored, for the user to check.
    pub notes: Vec<String>,
    /// (min, max) of the voxel values after scaling.
    pub value_range: (f32, f32),
}

/// A serialisable summary of a `ScanFile` without its voxels (`printmesh info`, `--json`).
/// The fields are `ScanFile`'s, plus what the volume says about its grid.
#[derive(Clone, Debug, Serialize)]
pub struct ScanInfo {
    /// As `ScanFile::format`.
    pub format: &'static str,
    /// As `ScanFile::datatype`.
    pub datatype: Datatype,
    /// As `ScanFile::byte_order`.
    pub byte_order: ByteOrder,
    /// As `ScanFile::compression`.
    pub compression: Option<&'static str>,
    /// As `ScanFile::shape`.
    pub shape: Vec<usize>,
    /// As `ScanFile::frame`.
    pub frame: Option<usize>,
    /// The volume's (nx, ny, nz), voxel index order (i fastest).
    pub dims: [usize; 3],
    /// Voxel size along each voxel axis, mm.
    pub spacing_mm: [f64; 3],
    /// Rows of the voxel → RAS mm affine.
    pub affine: [[f64; 4]; 4],
    /// nibabel's `aff2axcodes`, e.g. "RAS".
    pub orientation: String,
    /// Whether the affine mirrors space (negative determinant).
    pub mirrored: bool,
    /// [min, max] of the voxel values after scaling.
    pub value_range: [f32; 2],
    /// [slope, intercept], as `ScanFile::scaling`.
    pub scaling: Option<[f64; 2]>,
    /// As `ScanFile::geometry`.
    pub geometry: String,
    /// As `ScanFile::description`.
    pub description: String,
    /// As `ScanFile::notes`.
    pub notes: Vec<String>,
}

impl ScanFile {
    /// The summary `printmesh info` prints (as text through `Display`, or as JSON).
    pub fn info(&self) -> ScanInfo {
        let v = &self.volume;
        let a = v.affine;
        let affine = [
            a.row(0).to_array(),
            a.row(1).to_array(),
            a.row(2).to_array(),
            a.row(3).to_array(),
        ];
        ScanInfo {
            format: self.format,
            datatype: self.datatype,
            byte_order: self.byte_order,
            compression: self.compression,
            shape: self.shape.clone(),
            frame: self.frame,
            dims: v.dims,
            spacing_mm: v.spacing().to_array(),
            affine,
            orientation: v.orientation_code(),
            mirrored: v.is_mirroring(),
            value_range: [self.value_range.0, self.value_range.1],
            scaling: self.scaling.map(|(s, i)| [s, i]),
            geometry: self.geometry.clone(),
            description: self.description.clone(),
            notes: self.notes.clone(),
        }
    }
}

impl fmt::Display for ScanInfo {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let shape: Vec<String> = self.shape.iter().map(|n| n.to_string()).collect();
        write!(f, "format       {}", self.format)?;
        if let Some(c) = self.compression {
            write!(f, " ({c})")?;
        }
        write!(f, "\ndatatype     {}", self.datatype)?;
        if self.datatype.size() > 1 {
            write!(f, " ({:?}-endian)", self.byte_order)?;
        }
        if let Some([s, i]) = self.scaling {
            write!(f, ", scaled by {s} then {i:+}")?;
        }
        write!(f, "\nshape        {}", shape.join(" × "))?;
        if let Some(frame) = self.frame {
            write!(f, " (frame {frame})")?;
        }
        let [sx, sy, sz] = self.spacing_mm;
        write!(f, "\nspacing      {sx:.6} × {sy:.6} × {sz:.6} mm")?;
        write!(
            f,
            "\norientation  {}{}",
            self.orientation,
            if self.mirrored { " (mirrored)" } else { "" }
        )?;
        write!(f, "\ngeometry     {}", self.geometry)?;
        for (r, row) in self.affine.iter().enumerate() {
            let head = if r == 0 {
                "affine      "
            } else {
                "            "
            };
            write!(
                f,
                "\n{head} [{:11.5} {:11.5} {:11.5} {:11.5}]",
                row[0], row[1], row[2], row[3]
            )?;
        }
        write!(
            f,
            "\nvalues       {} .. {}",
            self.value_range[0], self.value_range[1]
        )?;
        if !self.description.is_empty() {
            write!(f, "\ndescription  {}", self.description)?;
        }
        for note in &self.notes {
            write!(f, "\nnote         {note}")?;
        }
        Ok(())
    }
}
