//! The decoding kit every reader shares: reading a file within the byte budget, sizing and
//! refusing before anything is allocated, streaming (and inflating) the stored samples into
//! f32 voxels, and checking what comes out.
//!
//! A leaf: it knows stored samples and `VolumeError`, never a file format, so the readers
//! (`nifti`, `nrrd`, `metaimage`) depend on it and it on none of them.

use super::error::VolumeError;
use super::scan::{ByteOrder, DataFiles, Datatype};
use super::{Volume, normalised_determinant, voxel_ijk};
use glam::{DMat3, DMat4};
use std::io::Read;
use std::path::Path;

// ---------------------------------------------------------------------------------------
// Getting the bytes.

/// Room for headers and extensions when a whole file is read into memory by path.
const FILE_SLACK: u64 = 64 << 20;

/// A whole file (the scan itself), read within the voxel limit plus `FILE_SLACK`: at most
/// that many bytes are read, whatever the file reports as its length (a pipe or a /proc file
/// reports 0). A device or socket is refused; a FIFO is read (the user named it).
pub(crate) fn read_file_bounded(path: &Path, max_bytes: u64) -> Result<Vec<u8>, VolumeError> {
    let io = |source| VolumeError::Io {
        path: path.to_path_buf(),
        source,
    };
    let meta = std::fs::metadata(path).map_err(io)?;
    if let Some(kind) = special_kind(&meta) {
        return Err(VolumeError::NotAFile {
            path: path.to_path_buf(),
            kind,
        });
    }
    let file = std::fs::File::open(path).map_err(io)?;
    read_bounded(file, path, meta.len(), max_bytes.saturating_add(FILE_SLACK))
}

/// What a non-regular, non-FIFO file is, or `None` for a regular file, FIFO or folder.
fn special_kind(meta: &std::fs::Metadata) -> Option<&'static str> {
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        let t = meta.file_type();
        if t.is_char_device() {
            return Some("a character device");
        }
        if t.is_block_device() {
            return Some("a block device");
        }
        if t.is_socket() {
            return Some("a socket");
        }
    }
    let _ = meta;
    None
}

/// Reads at most `limit` bytes and refuses the file when more arrive (so a length of 0 from
/// a /proc file, or an endless /dev/zero, costs at most `limit + 1` bytes); memory is grown
/// fallibly, so a process limit gives `OutOfMemory` rather than an abort.
fn read_bounded(
    file: impl Read,
    path: &Path,
    reported_len: u64,
    limit: u64,
) -> Result<Vec<u8>, VolumeError> {
    let too_large = |needed| VolumeError::TooLarge {
        format: "file",
        what: "the file",
        needed: Some(needed),
        limit,
    };
    if reported_len > limit {
        return Err(too_large(reported_len));
    }
    let mut reader = file.take(limit.saturating_add(1));
    let mut bytes: Vec<u8> = Vec::new();
    let mut chunk = vec![0u8; 1 << 16];
    // The reported length (+1 to see the end) first, exact for regular files; then, for
    // pipes and files that report 0, doubling, capped at the limit.
    let mut want = reported_len.saturating_add(1);
    loop {
        if bytes.capacity() == bytes.len() {
            let target = want
                .max(bytes.len() as u64 * 2)
                .max(bytes.len() as u64 + chunk.len() as u64)
                .min(limit.saturating_add(1));
            let extra = usize::try_from(target)
                .unwrap_or(usize::MAX)
                .saturating_sub(bytes.len());
            bytes
                .try_reserve_exact(extra)
                .map_err(|_| VolumeError::OutOfMemory {
                    format: "file",
                    what: "the file",
                    bytes: target,
                })?;
            want = 0;
        }
        let room = (bytes.capacity() - bytes.len()).min(chunk.len());
        let n = match reader.read(chunk.get_mut(..room).unwrap_or_default()) {
            Ok(0) => break,
            Ok(n) => n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            Err(source) => {
                return Err(VolumeError::Io {
                    path: path.to_path_buf(),
                    source,
                });
            }
        };
        bytes.extend_from_slice(chunk.get(..n).unwrap_or_default());
        if bytes.len() as u64 > limit {
            return Err(too_large(bytes.len() as u64));
        }
    }
    Ok(bytes)
}

// Why a data file named by a header is refused (`VolumeError::DataFileRefused::rule`).

/// Rule: the header names no file.
pub(crate) const RULE_EMPTY: &str = "the name is empty";
/// Rule: the name holds a NUL byte, which no file name can.
pub(crate) const RULE_NUL: &str = "the name contains a NUL byte";
/// Rule: an absolute name (`/…`, `\…`, `C:…`) could point anywhere on the machine.
pub(crate) const RULE_ABSOLUTE: &str =
    "an absolute path: a data file must be named relative to the header's folder";
/// Rule: a `..` component could climb out of the header's folder.
pub(crate) const RULE_PARENT: &str =
    "a `..` component: a data file must stay inside the header's folder";
/// Rule: the name resolves (through a symbolic link) to a place outside the folder.
pub(crate) const RULE_ESCAPES: &str =
    "it resolves (through a symbolic link) to a file outside the header's folder";
/// Rule: the name is a folder.
pub(crate) const RULE_FOLDER: &str = "it is a folder, not a regular file";
/// Rule: a FIFO, device or socket: reading could block forever or never end.
pub(crate) const RULE_NOT_REGULAR: &str = "it is not a regular file (a FIFO, device or socket)";

/// The rule a data file's name breaks by its text alone, checked before any file is looked
/// up (so the page's `DataFiles` callback is never asked for such a name either). Plain
/// relative names, with sub-folders, pass.
pub(crate) fn data_file_name_rule(name: &str) -> Option<&'static str> {
    let bytes = name.as_bytes();
    if name.is_empty() {
        Some(RULE_EMPTY)
    } else if name.contains('\0') {
        Some(RULE_NUL)
    } else if name.starts_with(['/', '\\'])
        || (bytes.get(1) == Some(&b':') && bytes.first().is_some_and(u8::is_ascii_alphabetic))
        || Path::new(name).has_root()
    {
        Some(RULE_ABSOLUTE)
    } else if name.split(['/', '\\']).any(|part| part == "..") {
        Some(RULE_PARENT)
    } else {
        None
    }
}

/// The data file `name` from `fetch`, or the error that names it for `format` and `field`:
/// a name breaking a rule is refused without asking `fetch`.
pub(crate) fn fetch_data_file(
    format: &'static str,
    field: &'static str,
    name: &str,
    fetch: &mut DataFiles,
) -> Result<Vec<u8>, VolumeError> {
    if let Some(rule) = data_file_name_rule(name) {
        return Err(VolumeError::DataFileRefused {
            format,
            field,
            name: name.to_string(),
            rule,
        });
    }
    match fetch(name) {
        Ok(Some(bytes)) => Ok(bytes),
        Ok(None) => Err(VolumeError::MissingSidecar {
            format,
            name: name.to_string(),
        }),
        // `read_data_file` does not know the reader: name it here.
        Err(VolumeError::DataFileRefused { name, rule, .. }) => Err(VolumeError::DataFileRefused {
            format,
            field,
            name,
            rule,
        }),
        Err(e) => Err(e),
    }
}

/// A `DataFiles` that reads a header's data files from `folder` (`read_data_file`).
pub(crate) fn data_files_in(
    folder: &Path,
    max_bytes: u64,
) -> impl FnMut(&str) -> Result<Option<Vec<u8>>, VolumeError> + '_ {
    move |name: &str| read_data_file(folder, name, max_bytes).map(Some)
}

/// The data file `name` a header in `folder` names: resolved inside `folder` (the canonical
/// path must stay under the canonical folder, so a symbolic link out is refused), a regular
/// file (checked before opening, so a FIFO never blocks), and read within the byte limit.
/// The name has passed `data_file_name_rule` (`fetch_data_file`).
pub(crate) fn read_data_file(
    folder: &Path,
    name: &str,
    max_bytes: u64,
) -> Result<Vec<u8>, VolumeError> {
    let refused = |rule| VolumeError::DataFileRefused {
        format: "file",
        field: "data file",
        name: name.to_string(),
        rule,
    };
    if let Some(rule) = data_file_name_rule(name) {
        return Err(refused(rule));
    }
    let folder = if folder.as_os_str().is_empty() {
        Path::new(".")
    } else {
        folder
    };
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| VolumeError::Io { path, source }
    };
    let base = folder.canonicalize().map_err(io(folder))?;
    let joined = folder.join(name);
    let real = joined.canonicalize().map_err(io(&joined))?;
    if !real.starts_with(&base) {
        return Err(refused(RULE_ESCAPES));
    }
    let meta = std::fs::metadata(&real).map_err(io(&joined))?;
    if meta.is_dir() {
        return Err(refused(RULE_FOLDER));
    }
    if !meta.is_file() {
        return Err(refused(RULE_NOT_REGULAR));
    }
    let file = std::fs::File::open(&real).map_err(io(&joined))?;
    // What was opened is checked too: a file swapped for a device after the check is
    // refused here (a swap for a FIFO in that instant could still block the open).
    if !file.metadata().map_err(io(&joined))?.is_file() {
        return Err(refused(RULE_NOT_REGULAR));
    }
    read_bounded(
        file,
        &joined,
        meta.len(),
        max_bytes.saturating_add(FILE_SLACK),
    )
}

/// The first bytes of a file, printable, for error messages.
pub(crate) fn show_bytes(bytes: &[u8], n: usize) -> String {
    let head = bytes.get(..n).unwrap_or(bytes);
    format!("\"{}\"", head.escape_ascii())
}

// ---------------------------------------------------------------------------------------
// Sizing, before anything is allocated.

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

/// Refuses, before anything is allocated, a read whose decoded bytes or output voxels (of
/// type `T`) exceed the limit; `stored_bytes` is `None` when its computation overflowed.
pub(crate) fn check_budget<T: VoxelValue>(
    format: &'static str,
    stored_bytes: Option<u64>,
    voxels: usize,
    limit: u64,
) -> Result<(), VolumeError> {
    let output = u64::try_from(voxels)
        .ok()
        .and_then(|v| v.checked_mul(T::BYTES));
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

// ---------------------------------------------------------------------------------------
// Streaming the stored samples into f32.

/// Bytes read past the wanted voxels whose decoding errors are still reported, so that a
/// stream ending there has its checksum verified.
const DRAIN_LIMIT: u64 = 64 << 10;

/// Bytes a compressed stream may inflate past the end of the data its header implies (all
/// frames) before it is refused as a decompression bomb: generous for padding and trailing
/// junk, and cheap to inflate (milliseconds).
const OVERRUN_LIMIT: u64 = 16 << 20;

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

    /// After the wanted voxels, `implied_end` being where the header says the stored data
    /// ends: reads on, so that a stream ending within `DRAIN_LIMIT` has its checksum checked
    /// (errors there are reported), leaves alone frames not read (more than `DRAIN_LIMIT`
    /// of them), ignores junk that cannot be inflated further out (never used), and refuses
    /// a stream still inflating `OVERRUN_LIMIT` bytes past `implied_end`.
    pub(crate) fn finish(&mut self, implied_end: u64) -> Result<(), VolumeError> {
        let checked_until = self.pos.saturating_add(DRAIN_LIMIT);
        let refuse_at = implied_end.saturating_add(OVERRUN_LIMIT);
        let mut buf = vec![0u8; 1 << 16];
        loop {
            if self.pos >= checked_until && self.pos < implied_end {
                return Ok(());
            }
            if self.pos > refuse_at {
                return Err(VolumeError::Overinflated {
                    format: self.format,
                    method: self.method,
                    implied: implied_end,
                    inflated: self.pos,
                });
            }
            match self.inner.read(&mut buf) {
                Ok(0) => return Ok(()),
                Ok(n) => self.pos += n as u64,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) if self.pos < checked_until => {
                    return Err(self.error(e, "data after the voxels", self.pos));
                }
                Err(_) => return Ok(()),
            }
        }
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

    /// Stored bytes from the data's start to the end of the wanted frame: what decoding
    /// inflates when the data is compressed (frames before the wanted one are inflated to be
    /// skipped, so they count against the byte budget too).
    pub(crate) fn inflated_bytes(&self, size: usize) -> Option<u64> {
        if self.outer == 1 && self.frames > 1 {
            self.decoded_bytes(size)?.checked_mul(self.frame as u64 + 1)
        } else {
            self.decoded_bytes(size)
        }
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

/// What the readers decode stored samples into: f32 intensities (any scan), or u16 labels (a
/// segmentation read for meshing: half the memory of f32, and a sample that is no label is
/// refused as it arrives rather than after a full-size f32 copy).
pub(crate) trait VoxelValue: Copy + 'static {
    /// Bytes per decoded voxel, counted against the byte budget.
    const BYTES: u64;
    /// The voxel for a sample (already scaled, as f32), or why the sample cannot be one.
    ///
    /// # Errors
    ///
    /// A short reason, e.g. "which is not an integer".
    fn from_sample(value: f32) -> Result<Self, &'static str>;
    /// The voxel as f32, for the value range.
    fn to_f32(self) -> f32;
    /// A volume already decoded to f32 (DICOM, read from folders natively only), as `Self`.
    ///
    /// # Errors
    ///
    /// `NotLabels` for the first voxel that is no `Self`.
    #[cfg_attr(target_arch = "wasm32", allow(dead_code))]
    fn from_f32(volume: Volume<f32>) -> Result<Volume<Self>, VolumeError>;
}

impl VoxelValue for f32 {
    const BYTES: u64 = 4;
    fn from_sample(value: f32) -> Result<Self, &'static str> {
        // Non-finite values are refused afterwards by `value_range`, which counts them.
        Ok(value)
    }
    fn to_f32(self) -> f32 {
        self
    }
    fn from_f32(volume: Volume<f32>) -> Result<Volume<Self>, VolumeError> {
        Ok(volume)
    }
}

impl VoxelValue for u16 {
    const BYTES: u64 = 2;
    fn from_sample(value: f32) -> Result<Self, &'static str> {
        if !value.is_finite() {
            Err("which is not a finite number")
        } else if value.fract() != 0.0 {
            Err("which is not an integer")
        } else if value < 0.0 {
            Err("which is negative")
        } else if value > f32::from(u16::MAX) {
            Err("which is above 65535, the largest u16 label")
        } else {
            Ok(value as u16)
        }
    }
    fn to_f32(self) -> f32 {
        f32::from(self)
    }
    fn from_f32(volume: Volume<f32>) -> Result<Volume<Self>, VolumeError> {
        volume.to_labels()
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

/// Decodes the wanted frame's voxels of a `dims` grid, streaming in chunks so that compressed
/// data never needs a second full-size buffer. The caller has checked the sizes against the
/// budget.
pub(crate) fn decode<R: Read, T: VoxelValue>(
    src: &mut Source<R>,
    samples: Samples,
    layout: Layout,
    dims: [usize; 3],
) -> Result<Vec<T>, VolumeError> {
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
    let mut out: Vec<T> = Vec::new();
    let mut scratch: Vec<f32> = Vec::new();
    let refused = |index: usize, (value, reason): (f32, &'static str)| VolumeError::NotLabels {
        index: voxel_ijk(dims, index),
        value,
        reason,
    };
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
            out.try_reserve_exact(target.saturating_sub(out.len()))
                .map_err(|_| VolumeError::OutOfMemory {
                    format,
                    what: "the voxels",
                    bytes: target as u64 * T::BYTES,
                })?;
        }
        if layout.frames == 1 {
            convert(part, samples, &mut out).map_err(|e| refused(out.len(), e))?;
        } else {
            scratch.clear();
            // f32 takes every sample: only the wanted frame's are checked as `T`, below.
            convert(part, samples, &mut scratch).map_err(|e| refused(out.len(), e))?;
            for &v in &scratch {
                if frame == layout.frame {
                    let voxel = T::from_sample(v).map_err(|r| refused(out.len(), (v, r)))?;
                    out.push(voxel);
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

/// Appends the samples of `bytes` to `out`; the first that is no `T` stops it, with its
/// value and why (it is then `out`'s next index).
fn convert<T: VoxelValue>(
    bytes: &[u8],
    s: Samples,
    out: &mut Vec<T>,
) -> Result<(), (f32, &'static str)> {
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
                let value = match s.scaling {
                    Some((slope, inter)) => (v as f64 * slope + inter) as f32,
                    None => v as f32,
                };
                out.push(T::from_sample(value).map_err(|reason| (value, reason))?);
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
    Ok(())
}

// ---------------------------------------------------------------------------------------
// Checking what comes out.

/// The (min, max) of the voxels, refusing NaN and infinities (counted, first one located).
pub(crate) fn value_range<T: VoxelValue>(
    format: &'static str,
    dims: [usize; 3],
    data: &[T],
) -> Result<(f32, f32), VolumeError> {
    let mut bad = 0usize;
    let mut first = None;
    let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
    for (i, v) in data.iter().enumerate() {
        let v = v.to_f32();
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
    for (axis, c) in cols.iter().enumerate() {
        let len = c.length();
        if !len.is_finite() || len <= 0.0 {
            return Err(VolumeError::BadSpacing {
                format,
                axis,
                value: len,
            });
        }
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
    let det = normalised_determinant(DMat3::from_mat4(affine));
    if !det.is_finite() || det.abs() <= 1e-6 {
        return Err(VolumeError::SingularAffine {
            format,
            determinant: det,
        });
    }
    Ok(affine)
}

/// The volume, or `Invalid` if `Volume::new` disagrees with the readers' own checks.
pub(crate) fn make_volume<T: Copy>(
    dims: [usize; 3],
    data: Vec<T>,
    affine: DMat4,
) -> Result<Volume<T>, VolumeError> {
    Volume::new(dims, data, affine).map_err(VolumeError::Invalid)
}
