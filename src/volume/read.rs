//! Reading any supported scan: format detection, `ReadOptions`, the `ScanFile` every reader
//! returns (the volume plus what `printmesh info` shows), and the helpers the readers share.
//!
//! The readers parse headers by hand rather than through a format crate so that (1) every
//! size comes from checked arithmetic and is compared with `ReadOptions::max_bytes` before
//! anything is allocated, (2) every failure is a typed `VolumeError` naming the value, and
//! (3) the same code reads bytes in memory (a file dropped in the browser) and paths.

use super::error::VolumeError;
use super::{Volume, metaimage, nifti, nrrd};
use glam::{DMat3, DMat4};
use serde::Serialize;
use std::fmt;
use std::io::Read;
use std::path::Path;

/// 2 GiB: larger than any CT or MRI volume printmesh is meant for, small enough to fail
/// cleanly in a browser tab instead of aborting on allocation.
pub const DEFAULT_MAX_BYTES: u64 = 2 << 30;

/// Bytes read past the end of compressed voxel data, so that a stream ending there has its
/// checksum verified, while a gzip bomb (a stream far longer than its header says) is not
/// inflated any further.
const DRAIN_LIMIT: usize = 64 << 10;

/// Room for headers and extensions when a whole file is read into memory by path.
const FILE_SLACK: u64 = 64 << 20;

#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ReadOptions {
    /// Which volume of a 4D file to read; a 4D file without one is refused.
    pub frame: Option<usize>,
    /// Refuse a file whose header implies more than this many bytes, counting the larger of
    /// the stored voxel bytes to decode and the f32 volume they become.
    pub max_bytes: u64,
}

impl Default for ReadOptions {
    fn default() -> Self {
        Self {
            frame: None,
            max_bytes: DEFAULT_MAX_BYTES,
        }
    }
}

impl ReadOptions {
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
    U8,
    I8,
    I16,
    U16,
    I32,
    U32,
    I64,
    U64,
    F32,
    F64,
}

impl Datatype {
    pub fn size(self) -> usize {
        match self {
            Self::U8 | Self::I8 => 1,
            Self::I16 | Self::U16 => 2,
            Self::I32 | Self::U32 | Self::F32 => 4,
            Self::I64 | Self::U64 | Self::F64 => 8,
        }
    }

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

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ByteOrder {
    Little,
    Big,
}

/// Which reader a file needs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    Nifti,
    Nrrd,
    MetaImage,
}

/// A scan read from a file: the volume (RAS mm) and what the header said about it.
#[derive(Clone, Debug)]
pub struct ScanFile {
    pub volume: Volume<f32>,
    /// "NIfTI-1", "NIfTI-2", "NRRD" or "MetaImage".
    pub format: &'static str,
    /// The stored type, before scaling.
    pub datatype: Datatype,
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
#[derive(Clone, Debug, Serialize)]
pub struct ScanInfo {
    pub format: &'static str,
    pub datatype: Datatype,
    pub byte_order: ByteOrder,
    pub compression: Option<&'static str>,
    pub shape: Vec<usize>,
    pub frame: Option<usize>,
    pub dims: [usize; 3],
    pub spacing_mm: [f64; 3],
    /// Rows of the voxel → RAS mm affine.
    pub affine: [[f64; 4]; 4],
    /// nibabel's `aff2axcodes`, e.g. "RAS".
    pub orientation: String,
    pub mirrored: bool,
    pub value_range: [f32; 2],
    pub scaling: Option<[f64; 2]>,
    pub geometry: String,
    pub description: String,
    pub notes: Vec<String>,
}

impl ScanFile {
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

/// Which reader `bytes` need: by content first (gzip or a NIfTI header size, "NRRD", a
/// MetaImage key), then by the name's extension.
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
pub fn read_volume(name: &str, bytes: &[u8], opts: &ReadOptions) -> Result<ScanFile, VolumeError> {
    read_volume_with(name, bytes, opts, &mut |_| Ok(None))
}

/// Supplies the separate data file a header names (MetaImage `ElementDataFile`, NRRD `data
/// file`), by the name the header gives: `Ok(None)` when it is not at hand, and the reader
/// then fails with `MissingSidecar` naming it.
pub type DataFiles<'a> = dyn FnMut(&str) -> Result<Option<Vec<u8>>, VolumeError> + 'a;

/// The data file `name` from `fetch`, or the error that names it for `format`.
pub(super) fn fetch_data_file(
    format: &'static str,
    name: &str,
    fetch: &mut DataFiles,
) -> Result<Vec<u8>, VolumeError> {
    fetch(name)?.ok_or_else(|| VolumeError::MissingSidecar {
        format,
        name: name.to_string(),
    })
}

/// As `read_volume`, with `fetch` supplying the separate data file of a MetaImage .mhd or an
/// NRRD .nhdr by the name its header gives (in the browser: the other file the user dropped).
pub fn read_volume_with(
    name: &str,
    bytes: &[u8],
    opts: &ReadOptions,
    fetch: &mut DataFiles,
) -> Result<ScanFile, VolumeError> {
    match detect_format(name, bytes) {
        Some(Format::Nifti) => nifti::read_nifti(bytes, opts),
        Some(Format::Nrrd) => nrrd::read_nrrd_with(bytes, opts, fetch),
        Some(Format::MetaImage) => metaimage::read_metaimage_with(bytes, opts, fetch),
        None => Err(VolumeError::UnknownFormat {
            name: name.to_string(),
            first_bytes: show_bytes(bytes, 16),
        }),
    }
}

/// Reads a scan file; a MetaImage .mhd's data file is looked up beside it.
pub fn read_volume_path(
    path: impl AsRef<Path>,
    opts: &ReadOptions,
) -> Result<ScanFile, VolumeError> {
    let path = path.as_ref();
    let bytes = read_file_bounded(path, opts.max_bytes)?;
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
    read_volume_with(&name, &bytes, opts, &mut |file: &str| {
        read_file_bounded(&dir.join(file), opts.max_bytes).map(Some)
    })
}

/// A whole file, refused before reading when it is larger than the voxel limit allows.
pub(crate) fn read_file_bounded(path: &Path, max_bytes: u64) -> Result<Vec<u8>, VolumeError> {
    let io = |source| VolumeError::Io {
        path: path.to_path_buf(),
        source,
    };
    let len = std::fs::metadata(path).map_err(io)?.len();
    let limit = max_bytes.saturating_add(FILE_SLACK);
    if len > limit {
        return Err(VolumeError::TooLarge {
            format: "file",
            what: "the file",
            needed: Some(len),
            limit,
        });
    }
    let mut bytes = Vec::new();
    std::fs::File::open(path)
        .map_err(io)?
        .take(limit)
        .read_to_end(&mut bytes)
        .map_err(io)?;
    Ok(bytes)
}

/// The first bytes of a file, printable, for error messages.
pub(crate) fn show_bytes(bytes: &[u8], n: usize) -> String {
    let head = bytes.get(..n).unwrap_or(bytes);
    format!("\"{}\"", head.escape_ascii())
}

impl Volume<f32> {
    /// The same grid as u16 labels, refusing (and naming) the first value that is not an
    /// integer in 0..=65535, so that a probability map or a CT is never silently truncated.
    pub fn to_labels(&self) -> Result<Volume<u16>, VolumeError> {
        let mut data = Vec::with_capacity(self.data.len());
        for (index, &value) in self.data.iter().enumerate() {
            let reason = if !value.is_finite() {
                Some("which is not a finite number")
            } else if value.fract() != 0.0 {
                Some("which is not an integer")
            } else if value < 0.0 {
                Some("which is negative")
            } else if value > f32::from(u16::MAX) {
                Some("which is above 65535, the largest u16 label")
            } else {
                None
            };
            if let Some(reason) = reason {
                return Err(VolumeError::NotLabels {
                    index: voxel_ijk(self.dims, index),
                    value,
                    reason,
                });
            }
            data.push(value as u16);
        }
        Ok(Volume {
            dims: self.dims,
            data,
            affine: self.affine,
        })
    }
}

pub(crate) fn voxel_ijk(dims: [usize; 3], index: usize) -> [usize; 3] {
    let nx = dims[0].max(1);
    let ny = dims[1].max(1);
    [index % nx, (index / nx) % ny, index / nx.saturating_mul(ny)]
}

// ---------------------------------------------------------------------------------------
// Shared by the readers.

/// nx·ny·nz, or `TooLarge` when it overflows.
pub(crate) fn voxel_count(
    format: &'static str,
    dims: [usize; 3],
    limit: u64,
) -> Result<usize, VolumeError> {
    dims.iter()
        .try_fold(1usize, |n, &d| n.checked_mul(d))
        .ok_or(VolumeError::TooLarge {
            format,
            what: "the voxel data the header implies",
            needed: None,
            limit,
        })
}

/// Refuses, before anything is allocated, a read whose decoded bytes or f32 output exceed
/// the limit; `stored_bytes` is `None` when its computation overflowed.
pub(crate) fn check_budget(
    format: &'static str,
    stored_bytes: Option<u64>,
    voxels: usize,
    limit: u64,
) -> Result<(), VolumeError> {
    let output = u64::try_from(voxels).ok().and_then(|v| v.checked_mul(4));
    let needed = match (stored_bytes, output) {
        (Some(s), Some(o)) => Some(s.max(o)),
        _ => None,
    };
    match needed {
        Some(n) if n <= limit => Ok(()),
        _ => Err(VolumeError::TooLarge {
            format,
            what: "the voxel data the header implies",
            needed,
            limit,
        }),
    }
}

/// The frame to read out of `frames`, refusing a missing or out-of-range choice.
pub(crate) fn select_frame(
    format: &'static str,
    frames: usize,
    requested: Option<usize>,
) -> Result<usize, VolumeError> {
    match requested {
        None if frames > 1 => Err(VolumeError::NeedsFrame { format, frames }),
        None => Ok(0),
        Some(frame) if frame >= frames => Err(VolumeError::FrameOutOfRange {
            format,
            frame,
            frames,
        }),
        Some(frame) => Ok(frame),
    }
}

/// A stream of stored bytes that knows its position, so running out of bytes becomes a
/// `Truncated` error that says how many were expected and found, and a corrupt compressed
/// stream a `Decompress` error.
pub(crate) struct Source<R> {
    inner: R,
    format: &'static str,
    method: &'static str,
    pos: u64,
}

impl<R: Read> Source<R> {
    pub(crate) fn new(inner: R, format: &'static str, method: &'static str) -> Self {
        Self {
            inner,
            format,
            method,
            pos: 0,
        }
    }

    pub(crate) fn position(&self) -> u64 {
        self.pos
    }

    /// Fills `buf`; `end` is the stream position the header says the current part ends at.
    pub(crate) fn read_exact(
        &mut self,
        buf: &mut [u8],
        what: &'static str,
        end: u64,
    ) -> Result<(), VolumeError> {
        let mut filled = 0;
        while filled < buf.len() {
            let Some(rest) = buf.get_mut(filled..) else {
                break;
            };
            match self.inner.read(rest) {
                Ok(0) => {
                    let found = self.pos;
                    return Err(VolumeError::Truncated {
                        format: self.format,
                        what,
                        needed: end.max(found + 1),
                        found,
                    });
                }
                Ok(n) => {
                    filled += n;
                    self.pos += n as u64;
                }
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(self.error(e, what, end)),
            }
        }
        Ok(())
    }

    /// Reads and discards `n` bytes (extensions, earlier frames, NRRD's byte skip).
    pub(crate) fn skip(&mut self, n: u64, what: &'static str) -> Result<(), VolumeError> {
        let end = self.pos.saturating_add(n);
        let mut buf = vec![0u8; n.min(1 << 16) as usize];
        while self.pos < end {
            let chunk = (end - self.pos).min(buf.len() as u64) as usize;
            let Some(part) = buf.get_mut(..chunk) else {
                break;
            };
            self.read_exact(part, what, end)?;
        }
        Ok(())
    }

    /// Reads at most `DRAIN_LIMIT` more bytes: a stream that ends within them has its
    /// checksum checked by the decoder; a longer one (more frames, or a bomb) is left alone.
    pub(crate) fn drain_a_little(&mut self) -> Result<(), VolumeError> {
        let mut buf = [0u8; 4096];
        let mut seen = 0;
        while seen < DRAIN_LIMIT {
            match self.inner.read(&mut buf) {
                Ok(0) => break,
                Ok(n) => seen += n,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(self.error(e, "data after the voxels", self.pos)),
            }
        }
        Ok(())
    }

    fn error(&self, e: std::io::Error, what: &'static str, end: u64) -> VolumeError {
        if e.kind() == std::io::ErrorKind::UnexpectedEof {
            VolumeError::Truncated {
                format: self.format,
                what,
                needed: end.max(self.pos + 1),
                found: self.pos,
            }
        } else {
            VolumeError::Decompress {
                format: self.format,
                method: self.method,
                message: e.to_string(),
            }
        }
    }
}

/// A gzip stream of one or more members (as bgzip writes), each checked against its CRC.
/// What follows the last member ends the stream: zero padding (which gzip and Python
/// accept) or any other trailing bytes (which gzip ignores with a warning).
pub(crate) struct GzMembers<'a> {
    member: flate2::bufread::GzDecoder<&'a [u8]>,
}

impl<'a> GzMembers<'a> {
    pub(crate) fn new(data: &'a [u8]) -> Self {
        Self {
            member: flate2::bufread::GzDecoder::new(data),
        }
    }
}

impl Read for GzMembers<'_> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        loop {
            let n = self.member.read(buf)?;
            if n > 0 || buf.is_empty() {
                return Ok(n);
            }
            // The bufread decoder has consumed exactly this member, trailer included.
            let rest: &[u8] = self.member.get_ref();
            if !rest.starts_with(&[0x1f, 0x8b]) {
                return Ok(0);
            }
            self.member = flate2::bufread::GzDecoder::new(rest);
        }
    }
}

/// A decoder for compressed voxel data, chosen by its magic bytes (gzip 1f 8b, else zlib),
/// since writers disagree on which of the two a "gzip"/"compressed" field means.
pub(crate) fn decompressor<'a>(data: &'a [u8]) -> (Box<dyn Read + 'a>, &'static str) {
    if data.starts_with(&[0x1f, 0x8b]) {
        (Box::new(GzMembers::new(data)), "gzip")
    } else {
        (Box::new(flate2::read::ZlibDecoder::new(data)), "zlib")
    }
}

/// How the voxels of the wanted frame sit among the stored samples: `inner` consecutive
/// samples belong to one frame, `frames` such runs alternate, `outer` times over.
/// A 3D volume is `{inner: voxels, frames: 1, frame: 0, outer: 1}`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Layout {
    pub inner: usize,
    pub frames: usize,
    pub frame: usize,
    pub outer: usize,
}

impl Layout {
    pub(crate) fn contiguous(voxels: usize) -> Self {
        Self {
            inner: voxels,
            frames: 1,
            frame: 0,
            outer: 1,
        }
    }

    /// Stored bytes that must be decoded (only the wanted frame when frames are slowest).
    pub(crate) fn decoded_bytes(&self, size: usize) -> Option<u64> {
        let samples = if self.outer == 1 {
            Some(self.inner)
        } else {
            self.inner.checked_mul(self.frames)?.checked_mul(self.outer)
        };
        u64::try_from(samples?).ok()?.checked_mul(size as u64)
    }

    /// Stored bytes of all frames, i.e. the whole data block.
    pub(crate) fn stored_bytes(&self, size: usize) -> Option<u64> {
        let samples = self
            .inner
            .checked_mul(self.frames)?
            .checked_mul(self.outer)?;
        u64::try_from(samples).ok()?.checked_mul(size as u64)
    }
}

/// How to turn stored samples into f32.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Samples {
    pub datatype: Datatype,
    pub order: ByteOrder,
    /// (slope, intercept), applied in f64 as nibabel does, then rounded to f32.
    pub scaling: Option<(f64, f64)>,
}

/// Decodes the wanted frame's voxels, streaming in chunks so that compressed data never
/// needs a second full-size buffer. The caller has checked the sizes against the budget.
pub(crate) fn decode<R: Read>(
    src: &mut Source<R>,
    samples: Samples,
    layout: Layout,
) -> Result<Vec<f32>, VolumeError> {
    let size = samples.datatype.size();
    let format = src.format;
    // Only reachable on 64-bit overflow: the callers checked the sizes with `check_budget`.
    let too_large = || VolumeError::TooLarge {
        format,
        what: "the voxel data the header implies",
        needed: None,
        limit: u64::MAX,
    };
    let mut layout = layout;
    if layout.outer == 1 && layout.frames > 1 {
        // Frames are the slowest axis: skip straight to the wanted one.
        let frame_bytes = layout.decoded_bytes(size).ok_or_else(too_large)?;
        let skip = frame_bytes
            .checked_mul(layout.frame as u64)
            .ok_or_else(too_large)?;
        src.skip(skip, "voxel data")?;
        layout = Layout::contiguous(layout.inner);
    }
    let total = layout.stored_bytes(size).ok_or_else(too_large)?;
    let kept = layout
        .inner
        .checked_mul(layout.outer)
        .ok_or_else(too_large)?;
    let end = src.position().saturating_add(total);
    let chunk = (1usize << 20) / size * size;
    let mut buf = vec![0u8; (total.min(chunk as u64)) as usize];
    // Grown as voxels arrive (doubling, capped at the final size), so a compressed stream
    // that claims a large volume but holds little costs only what it holds.
    let mut out: Vec<f32> = Vec::new();
    let mut scratch = Vec::new();
    let (mut within, mut frame) = (0usize, 0usize);
    let mut done = 0u64;
    while done < total {
        let n = (total - done).min(buf.len() as u64) as usize;
        let Some(part) = buf.get_mut(..n) else { break };
        src.read_exact(part, "voxel data", end)?;
        let arriving = (n / size)
            .div_ceil(layout.frames)
            .min(kept - out.len().min(kept));
        if out.capacity() - out.len() < arriving {
            let target = (out.len() * 2)
                .max(out.len() + arriving)
                .max(1 << 16)
                .min(kept);
            out.reserve_exact(target.saturating_sub(out.len()));
        }
        if layout.frames == 1 {
            convert(part, samples, &mut out);
        } else {
            scratch.clear();
            convert(part, samples, &mut scratch);
            for &v in &scratch {
                if frame == layout.frame {
                    out.push(v);
                }
                within += 1;
                if within == layout.inner {
                    within = 0;
                    frame = (frame + 1) % layout.frames;
                }
            }
        }
        done += n as u64;
    }
    Ok(out)
}

fn convert(bytes: &[u8], s: Samples, out: &mut Vec<f32>) {
    macro_rules! run {
        ($t:ty) => {{
            const N: usize = std::mem::size_of::<$t>();
            for c in bytes.chunks_exact(N) {
                let mut a = [0u8; N];
                a.copy_from_slice(c);
                let v = match s.order {
                    ByteOrder::Little => <$t>::from_le_bytes(a),
                    ByteOrder::Big => <$t>::from_be_bytes(a),
                };
                out.push(match s.scaling {
                    Some((slope, inter)) => (v as f64 * slope + inter) as f32,
                    None => v as f32,
                });
            }
        }};
    }
    match s.datatype {
        Datatype::U8 => run!(u8),
        Datatype::I8 => run!(i8),
        Datatype::I16 => run!(i16),
        Datatype::U16 => run!(u16),
        Datatype::I32 => run!(i32),
        Datatype::U32 => run!(u32),
        Datatype::I64 => run!(i64),
        Datatype::U64 => run!(u64),
        Datatype::F32 => run!(f32),
        Datatype::F64 => run!(f64),
    }
}

/// The (min, max) of the voxels, refusing NaN and infinities (counted, first one located).
pub(crate) fn value_range(
    format: &'static str,
    dims: [usize; 3],
    data: &[f32],
) -> Result<(f32, f32), VolumeError> {
    let mut bad = 0usize;
    let mut first = None;
    let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
    for (i, &v) in data.iter().enumerate() {
        if v.is_finite() {
            lo = lo.min(v);
            hi = hi.max(v);
        } else {
            bad += 1;
            first.get_or_insert((i, v));
        }
    }
    match first {
        Some((index, value)) => Err(VolumeError::NonFinite {
            format,
            count: bad,
            first_index: voxel_ijk(dims, index),
            value,
        }),
        None => Ok((lo, hi)),
    }
}

/// Checks a voxel → RAS affine: positive finite spacing along each axis, a finite origin,
/// and axes that span 3D space (normalised determinant, so the test is scale-free).
pub(crate) fn check_affine(format: &'static str, affine: DMat4) -> Result<DMat4, VolumeError> {
    let cols = [
        affine.x_axis.truncate(),
        affine.y_axis.truncate(),
        affine.z_axis.truncate(),
    ];
    let mut norm = 1.0;
    for (axis, c) in cols.iter().enumerate() {
        let len = c.length();
        if !len.is_finite() || len <= 0.0 {
            return Err(VolumeError::BadSpacing {
                format,
                axis,
                value: len,
            });
        }
        norm *= len;
    }
    let origin = affine.w_axis.truncate();
    if !origin.is_finite() {
        return Err(VolumeError::BadHeader {
            format,
            field: "origin".into(),
            value: format!("{:?}", origin.to_array()),
            reason: "not finite".into(),
        });
    }
    let det = DMat3::from_mat4(affine).determinant() / norm;
    if det.is_nan() || det.abs() <= 1e-6 {
        return Err(VolumeError::SingularAffine {
            format,
            determinant: det,
        });
    }
    Ok(affine)
}

/// The volume, or `Invalid` if `Volume::new` disagrees with the readers' own checks.
pub(crate) fn make_volume(
    dims: [usize; 3],
    data: Vec<f32>,
    affine: DMat4,
) -> Result<Volume<f32>, VolumeError> {
    Volume::new(dims, data, affine).map_err(VolumeError::Invalid)
}

/// A malformed field of a text header (NRRD, MetaImage).
pub(crate) fn header_error(
    format: &'static str,
    field: &str,
    value: &str,
    reason: &str,
) -> VolumeError {
    VolumeError::BadHeader {
        format,
        field: field.to_string(),
        value: format!("\"{value}\""),
        reason: reason.to_string(),
    }
}

/// One number of a text header field.
pub(crate) fn parse_field<T: std::str::FromStr>(
    format: &'static str,
    field: &str,
    value: &str,
) -> Result<T, VolumeError> {
    value
        .trim()
        .parse()
        .map_err(|_| header_error(format, field, value, "not a number of the expected kind"))
}

/// The per-axis sizes of a text header (NRRD `dimension` + `sizes`, MetaImage `NDims` +
/// `DimSize`): 3D volumes or 4D series, every size at least 1.
pub(crate) fn parse_shape(
    format: &'static str,
    (ndims_field, ndims_text): (&str, &str),
    (sizes_field, sizes_text): (&str, &str),
) -> Result<Vec<usize>, VolumeError> {
    let ndims: usize = ndims_text
        .trim()
        .parse()
        .map_err(|_| VolumeError::BadHeader {
            format,
            field: ndims_field.to_string(),
            value: format!("\"{ndims_text}\""),
            reason: "not a number of the expected kind".into(),
        })?;
    if !(3..=4).contains(&ndims) {
        return Err(VolumeError::BadDims {
            format,
            dims: format!("{ndims_field} {ndims}"),
            reason: format!("printmesh reads 3D volumes and 4D series ({ndims_field} 3 or 4)"),
        });
    }
    let sizes: Vec<i64> = parse_numbers(format, sizes_field, sizes_text)?;
    if sizes.len() != ndims || sizes.iter().any(|&n| n < 1) {
        return Err(VolumeError::BadDims {
            format,
            dims: format!("{sizes_field}: {sizes_text}"),
            reason: format!("need {ndims} sizes, each at least 1"),
        });
    }
    Ok(sizes
        .iter()
        .map(|&n| usize::try_from(n).unwrap_or(usize::MAX))
        .collect())
}

/// Parses whitespace-separated numbers of a text header field (NRRD, MetaImage).
pub(crate) fn parse_numbers<T: std::str::FromStr>(
    format: &'static str,
    field: &str,
    value: &str,
) -> Result<Vec<T>, VolumeError> {
    value
        .split_whitespace()
        .map(|t| {
            t.parse::<T>().map_err(|_| VolumeError::BadHeader {
                format,
                field: field.to_string(),
                value: format!("\"{value}\""),
                reason: format!("\"{t}\" is not a number of the expected kind"),
            })
        })
        .collect()
}
