//! MetaImage (ITK's .mha with `ElementDataFile = LOCAL`, and .mhd + a separate data file).
//!
//! The format is ITK's MetaIO (<https://itk.org/Wiki/ITK/MetaIO/Documentation>): `Key = Value`
//! text lines ending with `ElementDataFile`, then raw or zlib-compressed voxels; ASCII data
//! and data split over several files (`LIST`, patterns) are refused by name.
//!
//! ITK's physical space is LPS whatever `AnatomicalOrientation` says (ITK reads that field
//! as a label only), so the affine is diag(-1, -1, 1) · [TransformMatrix · diag(spacing) |
//! Offset]. `TransformMatrix` lists the direction of voxel axis 0, then of axis 1, then 2
//! (the columns of ITK's direction matrix), as ITK's MetaImageIO reads it.

use super::decode::{
    Layout, Samples, Source, VoxelValue, check_affine, check_budget, data_files_in, decode,
    decompressor, fetch_data_file, make_volume, read_file_bounded, select_frame, show_bytes,
    value_range, voxel_count,
};
use super::error::VolumeError;
use super::scan::{ByteOrder, DataFiles, Datatype, ReadOptions, ScanFile};
use super::text_header::{header_error, parse_field, parse_numbers, parse_shape};
use glam::{DMat4, DVec3};
use std::collections::BTreeMap;
use std::path::Path;

const FORMAT: &str = "MetaImage";

/// Keys that may open a MetaImage header (for format detection).
const FIRST_KEYS: &[&str] = &[
    "ObjectType",
    "NDims",
    "ObjectSubType",
    "Comment",
    "TransformType",
    "Name",
    "ID",
    "ParentID",
    "CompressedData",
    "BinaryData",
    "DimSize",
];

/// Whether `bytes` start like a MetaImage header ("ObjectType = Image", "NDims = 3", …).
pub(crate) fn looks_like_metaimage(bytes: &[u8]) -> bool {
    let head = bytes.get(..64).unwrap_or(bytes);
    let Some(eq) = head.iter().position(|&b| b == b'=') else {
        return false;
    };
    let key = String::from_utf8_lossy(head.get(..eq).unwrap_or_default())
        .trim()
        .to_string();
    FIRST_KEYS.contains(&key.as_str())
}

/// Reads an .mha (or an .mhd whose data is `LOCAL`) held in memory.
///
/// # Errors
///
/// A `VolumeError` naming the offending header field, size or voxel; `MissingSidecar` for
/// an .mhd whose data is in another file.
pub fn read_metaimage(bytes: &[u8], opts: &ReadOptions) -> Result<ScanFile, VolumeError> {
    read_metaimage_with(bytes, opts, &mut |_| Ok(None))
}

/// Reads an .mha or .mhd; `fetch` returns the bytes of the data file an .mhd names.
///
/// # Errors
///
/// As `read_metaimage`; `MissingSidecar` when `fetch` does not have the data file.
pub fn read_metaimage_with(
    bytes: &[u8],
    opts: &ReadOptions,
    fetch: &mut DataFiles,
) -> Result<ScanFile, VolumeError> {
    read_metaimage_as(bytes, opts, fetch)
}

/// As [`read_metaimage_with`], decoding into `T` (f32 intensities or u16 labels).
pub(crate) fn read_metaimage_as<T: VoxelValue>(
    bytes: &[u8],
    opts: &ReadOptions,
    fetch: &mut DataFiles,
) -> Result<ScanFile<T>, VolumeError> {
    let (fields, data_start) = parse_header(bytes)?;
    let get = |k: &str| fields.get(k).map(String::as_str);
    let get_any = |keys: &[&str]| keys.iter().find_map(|k| get(k));
    let required = |k: &'static str| {
        get(k).ok_or(VolumeError::MissingField {
            format: FORMAT,
            field: k,
        })
    };
    let mut notes = Vec::new();

    if let Some(t) = get("ObjectType")
        && !t.eq_ignore_ascii_case("image")
    {
        return Err(VolumeError::Unsupported {
            format: FORMAT,
            feature: format!("ObjectType = {t} (not an image)"),
        });
    }
    if let Some(b) = get("BinaryData")
        && !truth("BinaryData", b)?
    {
        return Err(VolumeError::Unsupported {
            format: FORMAT,
            feature: "ASCII voxel data (BinaryData = False)".into(),
        });
    }
    let sizes = parse_shape(
        FORMAT,
        ("NDims", required("NDims")?),
        ("DimSize", required("DimSize")?),
    )?;
    let ndims = sizes.len();
    let dt = datatype(required("ElementType")?)?;
    let channels = match get("ElementNumberOfChannels") {
        Some(n) => parse_one::<usize>("ElementNumberOfChannels", n)?,
        None => 1,
    };
    if channels == 0 || (channels > 1 && ndims == 4) {
        return Err(VolumeError::Unsupported {
            format: FORMAT,
            feature: format!("ElementNumberOfChannels = {channels} with NDims = {ndims}"),
        });
    }
    let msb = match get_any(&[
        "BinaryDataByteOrderMSB",
        "ElementByteOrderMSB",
        "ByteOrderMSB",
    ]) {
        Some(v) => truth("BinaryDataByteOrderMSB", v)?,
        None => false,
    };
    let order = if msb {
        ByteOrder::Big
    } else {
        ByteOrder::Little
    };
    let compressed = match get("CompressedData") {
        Some(v) => truth("CompressedData", v)?,
        None => false,
    };

    // Geometry, in ITK's LPS, then to RAS.
    let floats = |keys: &[&str], n: usize, default: Vec<f64>| -> Result<Vec<f64>, VolumeError> {
        let Some((key, text)) = keys.iter().find_map(|k| get(k).map(|t| (*k, t))) else {
            return Ok(default);
        };
        let v: Vec<f64> = parse_numbers(FORMAT, key, text)?;
        if v.len() < n {
            return Err(bad(key, text, &format!("need {n} numbers")));
        }
        if v.iter().any(|x| !x.is_finite()) && key != "ElementSpacing" {
            return Err(bad(key, text, "not finite"));
        }
        Ok(v)
    };
    let spacing = floats(&["ElementSpacing"], ndims, vec![1.0; ndims])?;
    let offset = floats(&["Offset", "Origin", "Position"], ndims, vec![0.0; ndims])?;
    let identity: Vec<f64> = (0..ndims * ndims)
        .map(|i| if i % (ndims + 1) == 0 { 1.0 } else { 0.0 })
        .collect();
    let matrix = floats(
        &["TransformMatrix", "Rotation", "Orientation"],
        ndims * ndims,
        identity,
    )?;
    let at = |v: &[f64], i: usize| v.get(i).copied().unwrap_or(0.0);
    let mut cols = [DVec3::ZERO; 3];
    for (axis, col) in cols.iter_mut().enumerate() {
        let s = at(&spacing, axis);
        if !s.is_finite() || s <= 0.0 {
            return Err(VolumeError::BadSpacing {
                format: FORMAT,
                axis,
                value: s,
            });
        }
        let d = DVec3::new(
            at(&matrix, axis * ndims),
            at(&matrix, axis * ndims + 1),
            at(&matrix, axis * ndims + 2),
        );
        *col = d * s;
    }
    let lps_to_ras = |v: DVec3| DVec3::new(-v.x, -v.y, v.z);
    let origin = DVec3::new(at(&offset, 0), at(&offset, 1), at(&offset, 2));
    let affine = DMat4::from_cols(
        lps_to_ras(cols[0]).extend(0.0),
        lps_to_ras(cols[1]).extend(0.0),
        lps_to_ras(cols[2]).extend(0.0),
        lps_to_ras(origin).extend(1.0),
    );
    let affine = check_affine(FORMAT, affine)?;
    if let Some(o) = get("AnatomicalOrientation") {
        notes.push(format!(
            "AnatomicalOrientation = {o} (a label; ITK's physical space is LPS)"
        ));
    }

    let dims = [
        sizes.first().copied().unwrap_or(1),
        sizes.get(1).copied().unwrap_or(1),
        sizes.get(2).copied().unwrap_or(1),
    ];
    let voxels = voxel_count(FORMAT, dims, opts.max_bytes)?;
    let (frames, layout_of) = if channels > 1 {
        (channels, true)
    } else {
        (sizes.get(3).copied().unwrap_or(1), false)
    };
    let frame = select_frame(FORMAT, frames, opts.frame)?;
    let layout = if layout_of {
        Layout {
            inner: 1,
            frames,
            frame,
            outer: voxels,
        }
    } else {
        Layout {
            inner: voxels,
            frames,
            frame,
            outer: 1,
        }
    };
    check_budget::<T>(
        FORMAT,
        layout.decoded_bytes(dt.size()),
        voxels,
        opts.max_bytes,
    )?;
    if compressed {
        // Earlier frames are inflated too, only to be thrown away.
        check_budget::<T>(
            FORMAT,
            layout.inflated_bytes(dt.size()),
            voxels,
            opts.max_bytes,
        )?;
    }
    let stored = layout.stored_bytes(dt.size()).unwrap_or(u64::MAX);
    let mut shape = sizes.clone();
    if channels > 1 {
        shape.insert(0, channels);
    }

    let file = required("ElementDataFile")?;
    let external;
    let (data, header_len): (&[u8], u64) = if file.eq_ignore_ascii_case("LOCAL") {
        (
            bytes.get(data_start..).unwrap_or_default(),
            data_start as u64,
        )
    } else if file.eq_ignore_ascii_case("LIST")
        || file.contains('%')
        || file.split_whitespace().count() > 1
    {
        return Err(VolumeError::Unsupported {
            format: FORMAT,
            feature: format!("ElementDataFile = {file} (one volume split over several files)"),
        });
    } else {
        external = fetch_data_file(FORMAT, "ElementDataFile", file, fetch)?;
        let skip = match get("HeaderSize") {
            Some(n) => parse_one::<i64>("HeaderSize", n)?,
            None => 0,
        };
        let len = external.len() as u64;
        let start = match skip {
            -1 if !compressed => len.saturating_sub(stored),
            n if n >= 0 => n as u64,
            _ => {
                return Err(bad(
                    "HeaderSize",
                    &skip.to_string(),
                    "must be >= 0, or -1 for raw data",
                ));
            }
        };
        (
            external.get(start.min(len) as usize..).unwrap_or_default(),
            start,
        )
    };

    let samples = Samples {
        datatype: dt,
        order,
        scaling: None,
    };
    let (values, method) = if compressed {
        let data = match get("CompressedDataSize") {
            Some(n) => {
                let n = parse_one::<u64>("CompressedDataSize", n)?;
                if n > data.len() as u64 {
                    return Err(VolumeError::Truncated {
                        format: FORMAT,
                        what: "compressed voxel data",
                        needed: header_len.saturating_add(n),
                        found: header_len + data.len() as u64,
                    });
                }
                data.get(..n as usize).unwrap_or_default()
            }
            None => data,
        };
        let (reader, method) = decompressor(data);
        let mut src = Source::new(reader, FORMAT, method);
        let values = decode(&mut src, samples, layout, dims)?;
        src.finish(stored)?;
        (values, Some(method))
    } else {
        if stored > data.len() as u64 {
            return Err(VolumeError::Truncated {
                format: FORMAT,
                what: "voxel data",
                needed: header_len.saturating_add(stored),
                found: header_len + data.len() as u64,
            });
        }
        (
            decode(&mut Source::new(data, FORMAT, "raw"), samples, layout, dims)?,
            None,
        )
    };
    let range = value_range(FORMAT, dims, &values)?;
    Ok(ScanFile {
        volume: make_volume(dims, values, affine)?,
        format: FORMAT,
        datatype: dt,
        byte_order: order,
        compression: method,
        shape,
        frame: (frames > 1).then_some(frame),
        scaling: None,
        geometry: "TransformMatrix · ElementSpacing, Offset (LPS → RAS)".into(),
        description: get("Comment").unwrap_or_default().to_string(),
        notes,
        value_range: range,
    })
}

/// Reads an .mha, or an .mhd and the data file it names (relative to the .mhd's folder,
/// and refused when it leads out of it or is not a regular file).
///
/// # Errors
///
/// `Io` or `TooLarge` for either file, `DataFileRefused` for a data file outside the folder,
/// otherwise as `read_metaimage`.
pub fn read_metaimage_path(
    path: impl AsRef<Path>,
    opts: &ReadOptions,
) -> Result<ScanFile, VolumeError> {
    let path = path.as_ref();
    let bytes = read_file_bounded(path, opts.max_bytes)?;
    let dir = path.parent().unwrap_or(Path::new(""));
    read_metaimage_with(&bytes, opts, &mut data_files_in(dir, opts.max_bytes))
}

fn bad(field: &str, value: &str, reason: &str) -> VolumeError {
    header_error(FORMAT, field, value, reason)
}

fn parse_one<T: std::str::FromStr>(field: &str, value: &str) -> Result<T, VolumeError> {
    parse_field(FORMAT, field, value)
}

fn truth(field: &str, value: &str) -> Result<bool, VolumeError> {
    match value.trim().to_ascii_lowercase().as_str() {
        "true" | "1" | "yes" => Ok(true),
        "false" | "0" | "no" => Ok(false),
        _ => Err(bad(field, value, "must be True or False")),
    }
}

/// `Key = Value` lines up to and including `ElementDataFile` (always the last), and where the
/// data of a LOCAL file starts: just after that line.
fn parse_header(bytes: &[u8]) -> Result<(BTreeMap<String, String>, usize), VolumeError> {
    if !looks_like_metaimage(bytes) {
        return Err(VolumeError::BadMagic {
            format: FORMAT,
            found: format!(
                "starts with {}, expected `ObjectType = Image` or `NDims = 3`",
                show_bytes(bytes, 16)
            ),
        });
    }
    let mut fields = BTreeMap::new();
    let mut pos = 0usize;
    loop {
        let rest = bytes.get(pos..).unwrap_or_default();
        if rest.is_empty() {
            return Err(VolumeError::MissingField {
                format: FORMAT,
                field: "ElementDataFile",
            });
        }
        let nl = rest.iter().position(|&b| b == b'\n');
        let raw = rest.get(..nl.unwrap_or(rest.len())).unwrap_or_default();
        let raw = raw.strip_suffix(b"\r").unwrap_or(raw);
        pos += nl.map_or(rest.len(), |n| n + 1);
        if raw.iter().all(u8::is_ascii_whitespace) {
            continue;
        }
        let line = std::str::from_utf8(raw)
            .map_err(|_| bad("header line", &raw.escape_ascii().to_string(), "not text"))?;
        let Some((key, value)) = line.split_once('=') else {
            return Err(bad("header line", line, "not `Key = Value`"));
        };
        let key = key.trim().to_string();
        let value = value.trim().to_string();
        let last = key == "ElementDataFile";
        if fields.insert(key.clone(), value).is_some() {
            return Err(bad(&key, line, "the key is given twice"));
        }
        if last {
            return Ok((fields, pos));
        }
    }
}

fn datatype(name: &str) -> Result<Datatype, VolumeError> {
    Ok(match name.trim() {
        "MET_UCHAR" => Datatype::U8,
        "MET_CHAR" => Datatype::I8,
        "MET_SHORT" => Datatype::I16,
        "MET_USHORT" => Datatype::U16,
        "MET_INT" => Datatype::I32,
        "MET_UINT" => Datatype::U32,
        "MET_LONG_LONG" => Datatype::I64,
        "MET_ULONG_LONG" => Datatype::U64,
        "MET_FLOAT" => Datatype::F32,
        "MET_DOUBLE" => Datatype::F64,
        other => {
            return Err(VolumeError::UnsupportedDatatype {
                format: FORMAT,
                datatype: format!("ElementType {other}"),
            });
        }
    })
}
