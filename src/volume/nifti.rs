//! NIfTI-1 and NIfTI-2 single files (.nii, .nii.gz): reader, and a NIfTI-1 writer.
//!
//! The formats are those of `nifti1.h` (<https://nifti.nimh.nih.gov/nifti-1/>) and `nifti2.h`
//! (<https://nifti.nimh.nih.gov/nifti-2/>): a 348- or 540-byte header in either byte order,
//! optional extensions, then the voxels at `vox_offset`. Header/image pairs (.hdr + .img)
//! are refused.
//!
//! Geometry follows nibabel's `get_best_affine` (what the rest of the Python world sees):
//! sform when sform_code is a valid non-zero code, else qform (quaternion b, c, d, qfac =
//! -1 only when pixdim[0] is exactly -1, pixdim, qoffset) when qform_code is, else
//! nibabel's Analyze-style base affine: diag(-pixdim[1], pixdim[2], pixdim[3]) centred on
//! the grid. Codes outside 0..=5 count as 0, as nibabel's header check does.

use super::decode::{
    GzMembers, Layout, Samples, Source, VoxelValue, check_affine, check_budget, decode,
    make_volume, read_file_bounded, select_frame, value_range, voxel_count,
};
use super::error::VolumeError;
use super::scan::{ByteOrder, Datatype, ReadOptions, ScanFile};
use super::{Volume, affine_is_invertible, polar_orthogonal};
use glam::{DMat3, DMat4, DVec3, DVec4};
use std::io::{Read, Write};
use std::path::Path;

const NIFTI1_MAGIC: &[u8; 4] = b"n+1\0";
const NIFTI2_MAGIC: &[u8; 8] = b"n+2\0\r\n\x1a\n";

/// Reads a .nii or .nii.gz held in memory (gzip recognised by its magic bytes).
///
/// # Errors
///
/// A `VolumeError` naming the offending header field, size or voxel.
pub fn read_nifti(bytes: &[u8], opts: &ReadOptions) -> Result<ScanFile, VolumeError> {
    read_nifti_as(bytes, opts)
}

/// As [`read_nifti`], decoding into `T` (f32 intensities or u16 labels).
pub(crate) fn read_nifti_as<T: VoxelValue>(
    bytes: &[u8],
    opts: &ReadOptions,
) -> Result<ScanFile<T>, VolumeError> {
    if bytes.starts_with(&[0x1f, 0x8b]) {
        let src = Source::new(GzMembers::new(bytes), "NIfTI", "gzip");
        read_stream(src, Some("gzip"), None, opts)
    } else {
        read_stream(
            Source::new(bytes, "NIfTI", "raw"),
            None,
            Some(bytes.len() as u64),
            opts,
        )
    }
}

/// Reads a .nii or .nii.gz file.
///
/// # Errors
///
/// `Io` or `TooLarge` for the file itself, otherwise as `read_nifti`.
pub fn read_nifti_path(
    path: impl AsRef<Path>,
    opts: &ReadOptions,
) -> Result<ScanFile, VolumeError> {
    let bytes = read_file_bounded(path.as_ref(), opts.max_bytes)?;
    read_nifti(&bytes, opts)
}

/// The header fields the reader uses, widened to NIfTI-2's types.
struct Header {
    version: u8,
    order: ByteOrder,
    dim: [i64; 8],
    datatype: i16,
    pixdim: [f64; 8],
    vox_offset: f64,
    scl_slope: f64,
    scl_inter: f64,
    qform_code: i32,
    sform_code: i32,
    quatern: [f64; 3],
    qoffset: [f64; 3],
    srow: [[f64; 4]; 3],
    xyzt_units: i32,
    descrip: String,
}

/// Fixed-offset little/big-endian fields of a header buffer; out-of-range offsets read as 0
/// (they cannot happen: the buffer is always the full header size).
struct Fields<'a> {
    b: &'a [u8],
    order: ByteOrder,
}

macro_rules! field {
    ($name:ident, $t:ty) => {
        fn $name(&self, off: usize) -> $t {
            const N: usize = std::mem::size_of::<$t>();
            let mut a = [0u8; N];
            if let Some(s) = self.b.get(off..off + N) {
                a.copy_from_slice(s);
            }
            match self.order {
                ByteOrder::Little => <$t>::from_le_bytes(a),
                ByteOrder::Big => <$t>::from_be_bytes(a),
            }
        }
    };
}

impl Fields<'_> {
    field!(i16, i16);
    field!(i32, i32);
    field!(i64, i64);
    field!(f32, f32);
    field!(f64, f64);

    fn text(&self, start: usize, end: usize) -> String {
        let raw = self.b.get(start..end).unwrap_or_default();
        let raw = raw.split(|&c| c == 0).next().unwrap_or_default();
        String::from_utf8_lossy(raw).trim().to_string()
    }
}

fn parse_header(buf: &[u8], version: u8, order: ByteOrder) -> Header {
    let f = Fields { b: buf, order };
    if version == 1 {
        Header {
            version,
            order,
            dim: std::array::from_fn(|i| i64::from(f.i16(40 + 2 * i))),
            datatype: f.i16(70),
            pixdim: std::array::from_fn(|i| f64::from(f.f32(76 + 4 * i))),
            vox_offset: f64::from(f.f32(108)),
            scl_slope: f64::from(f.f32(112)),
            scl_inter: f64::from(f.f32(116)),
            qform_code: i32::from(f.i16(252)),
            sform_code: i32::from(f.i16(254)),
            quatern: std::array::from_fn(|i| f64::from(f.f32(256 + 4 * i))),
            qoffset: std::array::from_fn(|i| f64::from(f.f32(268 + 4 * i))),
            srow: std::array::from_fn(|r| {
                std::array::from_fn(|c| f64::from(f.f32(280 + 16 * r + 4 * c)))
            }),
            xyzt_units: i32::from(buf.get(123).copied().unwrap_or(0)),
            descrip: f.text(148, 228),
        }
    } else {
        Header {
            version,
            order,
            dim: std::array::from_fn(|i| f.i64(16 + 8 * i)),
            datatype: f.i16(12),
            pixdim: std::array::from_fn(|i| f.f64(104 + 8 * i)),
            // An i64 offset; values beyond 2^53 lose precision but are refused as too large.
            vox_offset: f.i64(168) as f64,
            scl_slope: f.f64(176),
            scl_inter: f.f64(184),
            qform_code: f.i32(344),
            sform_code: f.i32(348),
            quatern: std::array::from_fn(|i| f.f64(352 + 8 * i)),
            qoffset: std::array::from_fn(|i| f.f64(376 + 8 * i)),
            srow: std::array::from_fn(|r| std::array::from_fn(|c| f.f64(400 + 32 * r + 8 * c))),
            xyzt_units: f.i32(500),
            descrip: f.text(240, 320),
        }
    }
}

fn datatype(code: i16) -> Result<Datatype, VolumeError> {
    Ok(match code {
        2 => Datatype::U8,
        256 => Datatype::I8,
        4 => Datatype::I16,
        512 => Datatype::U16,
        8 => Datatype::I32,
        768 => Datatype::U32,
        1024 => Datatype::I64,
        1280 => Datatype::U64,
        16 => Datatype::F32,
        64 => Datatype::F64,
        other => {
            let name = match other {
                0 => "0 (DT_UNKNOWN)",
                1 => "1 (binary, 1 bit per voxel)",
                32 => "32 (complex64)",
                128 => "128 (RGB24)",
                1536 => "1536 (float128)",
                1792 => "1792 (complex128)",
                2048 => "2048 (complex256)",
                2304 => "2304 (RGBA32)",
                _ => "",
            };
            let datatype = if name.is_empty() {
                format!("code {other}")
            } else {
                format!("code {name}")
            };
            return Err(VolumeError::UnsupportedDatatype {
                format: "NIfTI",
                datatype,
            });
        }
    })
}

fn read_stream<R: Read, T: VoxelValue>(
    mut src: Source<R>,
    compression: Option<&'static str>,
    total_len: Option<u64>,
    opts: &ReadOptions,
) -> Result<ScanFile<T>, VolumeError> {
    let mut head = [0u8; 540];
    let (first, rest) = head.split_at_mut(4);
    src.read_exact(first, "header", 348)?;
    let le = i32::from_le_bytes([first[0], first[1], first[2], first[3]]);
    let be = i32::from_be_bytes([first[0], first[1], first[2], first[3]]);
    let (version, order, size) = match (le, be) {
        (348, _) => (1u8, ByteOrder::Little, 348usize),
        (_, 348) => (1, ByteOrder::Big, 348),
        (540, _) => (2, ByteOrder::Little, 540),
        (_, 540) => (2, ByteOrder::Big, 540),
        _ => {
            return Err(VolumeError::BadMagic {
                format: "NIfTI",
                found: format!(
                    "sizeof_hdr is {le} (little-endian) or {be} (big-endian), not 348 or 540"
                ),
            });
        }
    };
    // Always in range: `head` holds the larger (NIfTI-2) header.
    let rest = rest.get_mut(..size - 4).unwrap_or_default();
    src.read_exact(rest, "header", size as u64)?;
    let buf = head.get(..size).unwrap_or_default();
    let format: &'static str = if version == 1 { "NIfTI-1" } else { "NIfTI-2" };
    check_magic(buf, version)?;
    let h = parse_header(buf, version, order);
    let mut notes = Vec::new();

    // Dimensions: dim[0] axes, those beyond it ignored (as the standard and nibabel say).
    let ndim = h.dim[0];
    if !(1..=7).contains(&ndim) {
        return Err(VolumeError::BadDims {
            format,
            dims: format!("{:?}", h.dim),
            reason: format!("dim[0] = {ndim}, the number of dimensions, must be 1..=7"),
        });
    }
    let ndim = ndim as usize;
    let mut shape = Vec::with_capacity(ndim);
    for axis in 1..=ndim {
        let n = h.dim.get(axis).copied().unwrap_or(1);
        let n =
            usize::try_from(n)
                .ok()
                .filter(|&n| n >= 1)
                .ok_or_else(|| VolumeError::BadDims {
                    format,
                    dims: format!("{:?}", h.dim.get(1..=ndim).unwrap_or_default()),
                    reason: format!("dim[{axis}] = {n}: every dimension must be at least 1"),
                })?;
        shape.push(n);
    }
    let extent = |axis: usize| shape.get(axis).copied().unwrap_or(1);
    if let Some(axis) = (4..ndim).find(|&a| extent(a) > 1) {
        return Err(VolumeError::Unsupported {
            format,
            feature: format!(
                "{}D data (dim[{}] = {}): printmesh reads 3D volumes and 4D series",
                ndim,
                axis + 1,
                extent(axis)
            ),
        });
    }
    let dims = [extent(0), extent(1), extent(2)];
    let frames = extent(3);
    let frame = select_frame(format, frames, opts.frame)?;
    let dt = datatype(h.datatype)?;

    let voxels = voxel_count(format, dims, opts.max_bytes)?;
    let frame_bytes = u64::try_from(voxels)
        .ok()
        .and_then(|v| v.checked_mul(dt.size() as u64));
    check_budget::<T>(format, frame_bytes, voxels, opts.max_bytes)?;
    let frame_bytes = frame_bytes.unwrap_or(u64::MAX);

    // Where the voxels start.
    let min_offset = size as u64 + 4;
    let vox_offset = h.vox_offset;
    if !vox_offset.is_finite()
        || vox_offset < 0.0
        || vox_offset.fract() != 0.0
        || vox_offset > opts.max_bytes as f64
    {
        return Err(VolumeError::BadHeader {
            format,
            field: "vox_offset".into(),
            value: vox_offset.to_string(),
            reason: "must be a whole number of bytes within the size limit".into(),
        });
    }
    let vox_offset = if vox_offset == 0.0 {
        min_offset
    } else {
        vox_offset as u64
    };
    if vox_offset < min_offset {
        return Err(VolumeError::BadHeader {
            format,
            field: "vox_offset".into(),
            value: vox_offset.to_string(),
            reason: format!(
                "the voxels of a single-file NIfTI start at byte {min_offset} or later"
            ),
        });
    }
    let start = frame_bytes
        .checked_mul(frame as u64)
        .and_then(|s| s.checked_add(vox_offset));
    let end = start.and_then(|s| s.checked_add(frame_bytes));
    let (Some(start), Some(end)) = (start, end) else {
        return Err(VolumeError::TooLarge {
            format,
            what: "the file the header implies",
            needed: None,
            limit: opts.max_bytes,
        });
    };
    if let Some(len) = total_len
        && len < end
    {
        return Err(VolumeError::Truncated {
            format,
            what: "voxel data",
            needed: end,
            found: len,
        });
    }

    if compression.is_some() {
        // Extensions and earlier frames are inflated too, only to be thrown away.
        let inflated = (start - size as u64).checked_add(frame_bytes);
        check_budget::<T>(format, inflated, voxels, opts.max_bytes)?;
    }

    let scaling = scaling(format, &h)?;
    let (affine, geometry) = affine(format, &h, &shape, &mut notes)?;
    let affine = check_affine(format, affine)?;
    match h.xyzt_units & 7 {
        0 | 2 => {}
        1 => notes.push(
            "xyzt_units says metres; coordinates are used as stored (as nibabel does)".into(),
        ),
        3 => notes.push(
            "xyzt_units says micrometres; coordinates are used as stored (as nibabel does)".into(),
        ),
        u => notes.push(format!("xyzt_units has unknown spatial unit code {u}")),
    }

    src.skip(start - size as u64, "extensions and earlier frames")?;
    let samples = Samples {
        datatype: dt,
        order: h.order,
        scaling,
    };
    let data = decode(&mut src, samples, Layout::contiguous(voxels), dims)?;
    if compression.is_some() {
        let implied = frame_bytes
            .checked_mul(frames as u64)
            .and_then(|n| n.checked_add(vox_offset))
            .unwrap_or(u64::MAX);
        src.finish(implied)?;
    }
    let range = value_range(format, dims, &data)?;
    Ok(ScanFile {
        volume: make_volume(dims, data, affine)?,
        format,
        datatype: dt,
        byte_order: h.order,
        compression,
        shape,
        frame: (frames > 1).then_some(frame),
        scaling: scaling.filter(|&s| s != (1.0, 0.0)),
        geometry,
        description: h.descrip.clone(),
        notes,
        value_range: range,
    })
}

fn check_magic(buf: &[u8], version: u8) -> Result<(), VolumeError> {
    let (format, magic, pair): (&'static str, &[u8], &[u8]) = if version == 1 {
        ("NIfTI-1", buf.get(344..348).unwrap_or_default(), b"ni1\0")
    } else {
        ("NIfTI-2", buf.get(4..12).unwrap_or_default(), b"ni2\0")
    };
    let good: &[u8] = if version == 1 {
        NIFTI1_MAGIC
    } else {
        NIFTI2_MAGIC
    };
    if magic == good {
        return Ok(());
    }
    if magic.starts_with(pair) {
        return Err(VolumeError::Unsupported {
            format,
            feature: "a header/image pair (.hdr + .img): convert it to a single .nii file".into(),
        });
    }
    Err(VolumeError::BadMagic {
        format,
        found: format!(
            "magic is \"{}\", expected \"{}\"",
            magic.escape_ascii(),
            good.escape_ascii()
        ),
    })
}

/// nibabel's `get_slope_inter`: slope 0 or non-finite means unscaled; a valid slope with a
/// non-finite intercept is an error.
fn scaling(format: &'static str, h: &Header) -> Result<Option<(f64, f64)>, VolumeError> {
    let (slope, inter) = (h.scl_slope, h.scl_inter);
    if slope == 0.0 || !slope.is_finite() {
        return Ok(None);
    }
    if !inter.is_finite() {
        return Err(VolumeError::BadScaling {
            format,
            slope,
            inter,
        });
    }
    Ok(Some((slope, inter)))
}

/// nibabel's valid xform codes (unknown, scanner, aligned, talairach, mni, template).
fn valid_code(code: i32) -> bool {
    (0..=5).contains(&code)
}

fn affine(
    format: &'static str,
    h: &Header,
    shape: &[usize],
    notes: &mut Vec<String>,
) -> Result<(DMat4, String), VolumeError> {
    for (name, code) in [("sform_code", h.sform_code), ("qform_code", h.qform_code)] {
        if !valid_code(code) {
            notes.push(format!(
                "{name} {code} is not a valid code; treated as 0 (as nibabel does)"
            ));
        }
    }
    if h.sform_code != 0 && valid_code(h.sform_code) {
        for (r, name) in ["srow_x", "srow_y", "srow_z"].iter().enumerate() {
            let row = h.srow.get(r).copied().unwrap_or_default();
            if row.iter().any(|v| !v.is_finite()) {
                return Err(bad(format, name, format!("{row:?}"), "not finite"));
            }
        }
        let [x, y, z] = h.srow;
        let m = DMat4::from_cols(
            DVec4::new(x[0], y[0], z[0], 0.0),
            DVec4::new(x[1], y[1], z[1], 0.0),
            DVec4::new(x[2], y[2], z[2], 0.0),
            DVec4::new(x[3], y[3], z[3], 1.0),
        );
        return Ok((m, format!("sform (sform_code {})", h.sform_code)));
    }
    if h.qform_code != 0 && valid_code(h.qform_code) {
        return Ok((
            qform(format, h)?,
            format!("qform (qform_code {})", h.qform_code),
        ));
    }
    // nibabel's base affine (`shape_zoom_affine` with the x flip of Analyze).
    let mut diag = [1.0f64; 3];
    let mut trans = [0.0f64; 3];
    for axis in 0..3 {
        let n = shape.get(axis).copied();
        let zoom = if n.is_some() {
            h.pixdim.get(axis + 1).copied().unwrap_or(1.0)
        } else {
            1.0
        };
        if !zoom.is_finite() || zoom <= 0.0 {
            return Err(VolumeError::BadSpacing {
                format,
                axis,
                value: zoom,
            });
        }
        let signed = if axis == 0 { -zoom } else { zoom };
        let centre = (n.unwrap_or(1) as f64 - 1.0) / 2.0;
        diag[axis] = signed;
        trans[axis] = -centre * signed;
    }
    notes.push(
        "no sform or qform: nibabel's Analyze-style affine (x flipped, centred on the grid); \
         ITK and nifti_io would use diag(pixdim) at the origin instead"
            .into(),
    );
    let m = DMat4::from_cols(
        DVec4::new(diag[0], 0.0, 0.0, 0.0),
        DVec4::new(0.0, diag[1], 0.0, 0.0),
        DVec4::new(0.0, 0.0, diag[2], 0.0),
        DVec4::new(trans[0], trans[1], trans[2], 1.0),
    );
    Ok((m, "pixdim only (sform_code and qform_code are 0)".into()))
}

fn bad(format: &'static str, field: &str, value: String, reason: &str) -> VolumeError {
    VolumeError::BadHeader {
        format,
        field: field.to_string(),
        value,
        reason: reason.to_string(),
    }
}

/// nibabel's `get_qform`: unit quaternion from (b, c, d) with a = sqrt(1 - b² - c² - d²)
/// (a = 0 within 3 float eps), rotation · diag(pixdim[1], pixdim[2], qfac·pixdim[3]).
fn qform(format: &'static str, h: &Header) -> Result<DMat4, VolumeError> {
    let [b, c, d] = h.quatern;
    if !(b.is_finite() && c.is_finite() && d.is_finite()) {
        return Err(bad(
            format,
            "quatern_b/c/d",
            format!("({b}, {c}, {d})"),
            "not finite",
        ));
    }
    let eps = if h.version == 1 {
        f64::from(f32::EPSILON)
    } else {
        f64::EPSILON
    };
    let w2 = 1.0 - (b * b + c * c + d * d);
    let a = if w2.abs() < 3.0 * eps {
        0.0
    } else if w2 < 0.0 {
        return Err(bad(
            format,
            "quatern_b/c/d",
            format!("({b}, {c}, {d})"),
            "b² + c² + d² exceeds 1",
        ));
    } else {
        w2.sqrt()
    };
    let rot = quat_to_mat(a, b, c, d);
    let mut zooms = [0.0; 3];
    for (axis, z) in zooms.iter_mut().enumerate() {
        let v = h.pixdim.get(axis + 1).copied().unwrap_or(0.0);
        if !v.is_finite() || v <= 0.0 {
            return Err(VolumeError::BadSpacing {
                format,
                axis,
                value: v,
            });
        }
        *z = v;
    }
    let qfac = if h.pixdim[0] == -1.0 { -1.0 } else { 1.0 };
    zooms[2] *= qfac;
    let m = rot * DMat3::from_diagonal(DVec3::from_array(zooms));
    let t = DVec3::from_array(h.qoffset);
    if !t.is_finite() {
        return Err(bad(
            format,
            "qoffset_x/y/z",
            format!("{:?}", h.qoffset),
            "not finite",
        ));
    }
    Ok(DMat4::from_cols(
        m.x_axis.extend(0.0),
        m.y_axis.extend(0.0),
        m.z_axis.extend(0.0),
        t.extend(1.0),
    ))
}

/// Rotation of the quaternion (w, x, y, z), normalised first (nibabel's `quat2mat`).
fn quat_to_mat(w: f64, x: f64, y: f64, z: f64) -> DMat3 {
    let n = w * w + x * x + y * y + z * z;
    if n < f64::EPSILON {
        return DMat3::IDENTITY;
    }
    let s = 2.0 / n;
    let (xs, ys, zs) = (x * s, y * s, z * s);
    let (wx, wy, wz) = (w * xs, w * ys, w * zs);
    let (xx, xy, xz) = (x * xs, x * ys, x * zs);
    let (yy, yz, zz) = (y * ys, y * zs, z * zs);
    // Rows of the matrix, transposed into glam's columns.
    DMat3::from_cols(
        DVec3::new(1.0 - (yy + zz), xy + wz, xz - wy),
        DVec3::new(xy - wz, 1.0 - (xx + zz), yz + wx),
        DVec3::new(xz + wy, yz - wx, 1.0 - (xx + yy)),
    )
}

/// Unit quaternion (b, c, d) with a ≥ 0 of a proper rotation (Shepperd's method: divide by
/// the largest of the four candidates for stability).
fn mat_to_quat(r: DMat3) -> [f64; 3] {
    let e = |row: usize, col: usize| r.col(col)[row];
    let t = e(0, 0) + e(1, 1) + e(2, 2);
    let (w, x, y, z) = if t > 0.0 {
        let s = (t + 1.0).sqrt() * 2.0;
        (
            0.25 * s,
            (e(2, 1) - e(1, 2)) / s,
            (e(0, 2) - e(2, 0)) / s,
            (e(1, 0) - e(0, 1)) / s,
        )
    } else if e(0, 0) > e(1, 1) && e(0, 0) > e(2, 2) {
        let s = (1.0 + e(0, 0) - e(1, 1) - e(2, 2)).sqrt() * 2.0;
        (
            (e(2, 1) - e(1, 2)) / s,
            0.25 * s,
            (e(0, 1) + e(1, 0)) / s,
            (e(0, 2) + e(2, 0)) / s,
        )
    } else if e(1, 1) > e(2, 2) {
        let s = (1.0 + e(1, 1) - e(0, 0) - e(2, 2)).sqrt() * 2.0;
        (
            (e(0, 2) - e(2, 0)) / s,
            (e(0, 1) + e(1, 0)) / s,
            0.25 * s,
            (e(1, 2) + e(2, 1)) / s,
        )
    } else {
        let s = (1.0 + e(2, 2) - e(0, 0) - e(1, 1)).sqrt() * 2.0;
        (
            (e(1, 0) - e(0, 1)) / s,
            (e(0, 2) + e(2, 0)) / s,
            (e(1, 2) + e(2, 1)) / s,
            0.25 * s,
        )
    };
    let sign = if w < 0.0 { -1.0 } else { 1.0 };
    [x * sign, y * sign, z * sign]
}

// ---------------------------------------------------------------------------------------
// Writer.

/// Voxel types the writer stores: f32 images and u8 / u16 label maps.
pub trait NiftiVoxel: Copy {
    /// The header's `datatype` code (nifti1.h `DT_*`).
    const DATATYPE: i16;
    /// The header's `bitpix`: bits per voxel.
    const BITPIX: i16;
    /// Appends the value's little-endian bytes.
    fn put_le(self, out: &mut Vec<u8>);
}

impl NiftiVoxel for f32 {
    const DATATYPE: i16 = 16;
    const BITPIX: i16 = 32;
    fn put_le(self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.to_le_bytes());
    }
}

impl NiftiVoxel for u16 {
    const DATATYPE: i16 = 512;
    const BITPIX: i16 = 16;
    fn put_le(self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.to_le_bytes());
    }
}

impl NiftiVoxel for u8 {
    const DATATYPE: i16 = 2;
    const BITPIX: i16 = 8;
    fn put_le(self, out: &mut Vec<u8>) {
        out.push(self);
    }
}

/// How to write a NIfTI file.
#[derive(Clone, Debug, Default)]
pub struct WriteOptions {
    /// Gzip the whole file (.nii.gz). Default false.
    pub gzip: bool,
}

/// Largest shear (deviation of the normalised axes from orthonormal) still written as a
/// qform; beyond it the qform cannot represent the affine and qform_code is 0.
const SHEAR_TOLERANCE: f64 = 1e-5;

/// A little-endian NIfTI-1 single file: sform and qform both from the affine (qform_code 0
/// when the affine shears), millimetres, voxels at byte 352, no scaling.
///
/// # Errors
///
/// `CannotWrite` when an axis exceeds 32767 voxels, the data does not match the dimensions,
/// or the affine is not finite and invertible.
pub fn write_nifti<T: NiftiVoxel>(
    volume: &Volume<T>,
    opts: &WriteOptions,
) -> Result<Vec<u8>, VolumeError> {
    let cannot = |reason: String| VolumeError::CannotWrite { reason };
    let mut dim = [1i16; 8];
    dim[0] = 3;
    for (axis, &n) in volume.dims.iter().enumerate() {
        dim[axis + 1] = i16::try_from(n).ok().filter(|&n| n >= 1).ok_or_else(|| {
            cannot(format!(
                "dimension {axis} is {n}; NIfTI-1 holds 1..=32767 per axis"
            ))
        })?;
    }
    let count = volume
        .dims
        .iter()
        .try_fold(1usize, |a, &n| a.checked_mul(n));
    if count != Some(volume.data.len()) {
        return Err(cannot(format!(
            "{} voxels for dimensions {:?}",
            volume.data.len(),
            volume.dims
        )));
    }
    let a = volume.affine;
    if !a.is_finite() {
        return Err(cannot("the affine is not finite".into()));
    }
    let rzs = DMat3::from_mat4(a);
    let zooms = DVec3::new(
        rzs.x_axis.length(),
        rzs.y_axis.length(),
        rzs.z_axis.length(),
    );
    if zooms.min_element() <= 0.0 || !affine_is_invertible(a) {
        return Err(cannot("the affine is singular".into()));
    }
    let qform = qform_params(rzs, zooms);

    let mut h = [0u8; 352];
    let mut put = |off: usize, bytes: &[u8]| {
        if let Some(dst) = h.get_mut(off..off + bytes.len()) {
            dst.copy_from_slice(bytes);
        }
    };
    put(0, &348i32.to_le_bytes());
    put(38, b"r");
    for (i, d) in dim.iter().enumerate() {
        put(40 + 2 * i, &d.to_le_bytes());
    }
    put(70, &T::DATATYPE.to_le_bytes());
    put(72, &T::BITPIX.to_le_bytes());
    let qfac = qform.map_or(1.0, |q| q.1);
    let pixdim = [
        qfac as f32,
        zooms.x as f32,
        zooms.y as f32,
        zooms.z as f32,
        1.0,
        1.0,
        1.0,
        1.0,
    ];
    for (i, p) in pixdim.iter().enumerate() {
        put(76 + 4 * i, &p.to_le_bytes());
    }
    put(108, &352f32.to_le_bytes());
    put(112, &1f32.to_le_bytes());
    put(116, &0f32.to_le_bytes());
    put(123, &[2]); // NIFTI_UNITS_MM, no time unit
    put(148, b"printmesh");
    let code = 1i16; // NIFTI_XFORM_SCANNER_ANAT: the scan's own RAS space
    put(252, &(if qform.is_some() { code } else { 0 }).to_le_bytes());
    put(254, &code.to_le_bytes());
    if let Some((quat, _)) = qform {
        for (i, q) in quat.iter().enumerate() {
            put(256 + 4 * i, &(*q as f32).to_le_bytes());
        }
    }
    let t = a.w_axis;
    for (i, v) in [t.x, t.y, t.z].iter().enumerate() {
        put(268 + 4 * i, &(*v as f32).to_le_bytes());
    }
    for r in 0..3 {
        let row = a.row(r);
        for (c, v) in row.to_array().iter().enumerate() {
            put(280 + 16 * r + 4 * c, &(*v as f32).to_le_bytes());
        }
    }
    put(344, NIFTI1_MAGIC);

    let mut out = Vec::with_capacity(352 + volume.data.len() * std::mem::size_of::<T>());
    out.extend_from_slice(&h);
    for &v in &volume.data {
        v.put_le(&mut out);
    }
    if !opts.gzip {
        return Ok(out);
    }
    let mut enc = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
    enc.write_all(&out).map_err(|e| cannot(e.to_string()))?;
    enc.finish().map_err(|e| cannot(e.to_string()))
}

/// Writes a .nii, or a .nii.gz when the name ends in ".gz".
///
/// # Errors
///
/// As `write_nifti`, and `Io` when the file cannot be written.
pub fn write_nifti_path<T: NiftiVoxel>(
    path: impl AsRef<Path>,
    volume: &Volume<T>,
) -> Result<(), VolumeError> {
    let path = path.as_ref();
    let gzip = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("gz"));
    let bytes = write_nifti(volume, &WriteOptions { gzip })?;
    std::fs::write(path, bytes).map_err(|source| VolumeError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// (quaternion b, c, d; qfac) of the affine's rotation, or `None` when it shears.
fn qform_params(rzs: DMat3, zooms: DVec3) -> Option<([f64; 3], f64)> {
    let mut r = DMat3::from_cols(
        rzs.x_axis / zooms.x,
        rzs.y_axis / zooms.y,
        rzs.z_axis / zooms.z,
    );
    let mut qfac = 1.0;
    if r.determinant() < 0.0 {
        qfac = -1.0;
        r.z_axis = -r.z_axis;
    }
    let off = (r.transpose() * r - DMat3::IDENTITY)
        .to_cols_array()
        .iter()
        .fold(0.0f64, |m, v| m.max(v.abs()));
    if off > SHEAR_TOLERANCE {
        return None;
    }
    // Remove the f32 rounding noise so the quaternion is of an exact rotation.
    let r = polar_orthogonal(r).unwrap_or(r);
    Some((mat_to_quat(r), qfac))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quaternion_round_trip() {
        for (angle, axis) in [
            (0.3, DVec3::new(1.0, 2.0, 3.0)),
            (3.1, DVec3::Z),
            (std::f64::consts::PI, DVec3::X),
            (2.0, DVec3::new(-1.0, 0.5, 0.2)),
        ] {
            let r = DMat3::from_axis_angle(axis.normalize(), angle);
            let [b, c, d] = mat_to_quat(r);
            let a = (1.0 - (b * b + c * c + d * d)).max(0.0).sqrt();
            let back = quat_to_mat(a, b, c, d);
            let err = (back - r)
                .to_cols_array()
                .iter()
                .fold(0.0f64, |m, v| m.max(v.abs()));
            assert!(err < 1e-12, "angle {angle}: {err}");
        }
    }
}
