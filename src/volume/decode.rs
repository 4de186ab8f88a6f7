//! The decoding kit every reader shares: reading a file within the byte budget, sizing and
//! refusing before anything is allocated, streaming (and inflating) the stored samples into
//! f32 voxels, and checking what comes out.
//!
//! A leaf: it knows stored samples and `VolumeError`, never a file format, so the readers
//! (`nifti`, `nrrd`, `metaimage`) depend on it and it on none of them.

use super::error::VolumeError;
use super::scan::{ByteOrder, DataFiles, Datatype};
use super::{Volume, voxel_ijk};
use glam::{DMat3, DMat4};
use std::io::Read;
use std::path::Path;

// ---------------------------------------------------------------------------------------
// Getting the bytes.

/// Room for headers and extensions when a whole file is read into memory by path.
const FILE_SLACK: u64 = 64 << 20;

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

/// The data file `name` from `fetch`, or the error that names it for `format`.
pub(crate) fn fetch_data_file(
    format: &'static str,
    name: &str,
    fetch: &mut DataFiles,
) -> Result<Vec<u8>, VolumeError> {
    fetch(name)?.ok_or_else(|| VolumeError::MissingSidecar {
        format,
        name: name.to_string(),
    })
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

// ---------------------------------------------------------------------------------------
// Streaming the stored samples into f32.

/// Bytes read past the end of compressed voxel data, so that a stream ending there has its
/// checksum verified, while a gzip bomb (a stream far longer than its header says) is not
/// inflated any further.
const DRAIN_LIMIT: usize = 64 << 10;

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

// ---------------------------------------------------------------------------------------
// Checking what comes out.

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
