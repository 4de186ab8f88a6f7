//! NRRD with attached data (.nrrd) or a detached header (.nhdr) naming one data file:
//! encodings raw and gzip, the scalar types, `space`, `space directions`, `space origin`, or
//! `spacings` when there is no space.
//!
//! The format is Teem's NRRD (<http://teem.sourceforge.net/nrrd/format.html>; magic `NRRD`
//! and a four-digit version such as `NRRD0005`). Encodings text, hex and bzip2, and one
//! volume split over several data files, are refused by name.
//!
//! World coordinates are turned into RAS: an LPS space negates x and y, LAS negates x. A
//! file without `space` is taken as LPS, as ITK (and so 3D Slicer) reads it.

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

const FORMAT: &str = "NRRD";
/// The field of a detached header naming its data file, in both spellings.
const DATA_FILE_KEYS: [&str; 2] = ["data file", "datafile"];

/// Reads an .nrrd held in memory (or an .nhdr, which fails naming its data file).
///
/// # Errors
///
/// A `VolumeError` naming the offending header field, size or voxel; `MissingSidecar` for
/// a detached header.
pub fn read_nrrd(bytes: &[u8], opts: &ReadOptions) -> Result<ScanFile, VolumeError> {
    read_nrrd_with(bytes, opts, &mut |_| Ok(None))
}

/// Reads an .nrrd, or a detached header (.nhdr) whose `data file` `fetch` supplies by the name
/// the header gives.
///
/// # Errors
///
/// As `read_nrrd`; `MissingSidecar` when `fetch` does not have the data file.
pub fn read_nrrd_with(
    bytes: &[u8],
    opts: &ReadOptions,
    fetch: &mut DataFiles,
) -> Result<ScanFile, VolumeError> {
    read_nrrd_as(bytes, opts, fetch)
}

/// As [`read_nrrd_with`], decoding into `T` (f32 intensities or u16 labels).
pub(crate) fn read_nrrd_as<T: VoxelValue>(
    bytes: &[u8],
    opts: &ReadOptions,
    fetch: &mut DataFiles,
) -> Result<ScanFile<T>, VolumeError> {
    let (fields, data_start) = parse_header(bytes)?;
    let get = |k: &str| fields.get(k).map(String::as_str);
    let required = |k: &'static str| {
        get(k).ok_or(VolumeError::MissingField {
            format: FORMAT,
            field: k,
        })
    };
    let mut notes = Vec::new();

    let data_file = DATA_FILE_KEYS
        .iter()
        .find_map(|&k| get(k).map(|v| (k, v.trim())));
    if let Some((_, file)) = data_file
        && (file.starts_with("LIST") || file.contains('%') || file.split_whitespace().count() > 1)
    {
        return Err(VolumeError::Unsupported {
            format: FORMAT,
            feature: format!("data file: {file} (one volume split over several files)"),
        });
    }
    let type_name = required("type")?;
    let dt = datatype(type_name)?;
    let sizes = parse_shape(
        FORMAT,
        ("dimension", required("dimension")?),
        ("sizes", required("sizes")?),
    )?;
    let dimension = sizes.len();

    let encoding = required("encoding")?.to_ascii_lowercase();
    let compressed = match encoding.as_str() {
        "raw" => false,
        "gzip" | "gz" => true,
        "text" | "txt" | "ascii" | "hex" | "bzip2" | "bz2" => {
            return Err(VolumeError::Unsupported {
                format: FORMAT,
                feature: format!("encoding \"{encoding}\" (printmesh reads raw and gzip)"),
            });
        }
        _ => return Err(bad("encoding", &encoding, "not a NRRD encoding")),
    };
    let order = match get("endian").map(str::to_ascii_lowercase).as_deref() {
        Some("little") => ByteOrder::Little,
        Some("big") => ByteOrder::Big,
        Some(other) => return Err(bad("endian", other, "must be little or big")),
        None if dt.size() == 1 => ByteOrder::Little,
        None => {
            return Err(VolumeError::MissingField {
                format: FORMAT,
                field: "endian",
            });
        }
    };
    if let Some(n) = get("line skip").or(get("lineskip"))
        && parse_one::<i64>("line skip", n)? != 0
    {
        return Err(VolumeError::Unsupported {
            format: FORMAT,
            feature: format!("line skip {n}"),
        });
    }
    let byte_skip = match get("byte skip").or(get("byteskip")) {
        Some(n) => parse_one::<i64>("byte skip", n)?,
        None => 0,
    };
    if byte_skip < -1 || (byte_skip == -1 && compressed) {
        return Err(bad(
            "byte skip",
            &byte_skip.to_string(),
            "must be >= 0 (or -1 with raw encoding)",
        ));
    }

    // Which axis, if any, is not spatial (vector components, DWI gradients, time).
    let geometry = Geometry::parse(&fields, dimension, &mut notes)?;
    let spatial = geometry.spatial_axes;
    let pick = |i: usize| {
        spatial
            .get(i)
            .and_then(|&a| sizes.get(a))
            .copied()
            .unwrap_or(1)
    };
    let dims = [pick(0), pick(1), pick(2)];
    let extra = (0..dimension).find(|a| !spatial.contains(a));
    let frames = extra.and_then(|a| sizes.get(a)).copied().unwrap_or(1);
    let frame = select_frame(FORMAT, frames, opts.frame)?;
    let voxels = voxel_count(FORMAT, dims, opts.max_bytes)?;
    let before: usize = match extra {
        Some(a) => sizes
            .get(..a)
            .unwrap_or_default()
            .iter()
            .try_fold(1usize, |n, &s| n.checked_mul(s))
            .unwrap_or(usize::MAX),
        None => voxels,
    };
    let layout = Layout {
        inner: before,
        frames,
        frame,
        outer: if before == 0 {
            0
        } else {
            voxels / before.max(1)
        },
    };
    check_budget::<T>(
        FORMAT,
        layout.decoded_bytes(dt.size()),
        voxels,
        opts.max_bytes,
    )?;
    if compressed {
        // The byte skip and earlier frames are inflated too, only to be thrown away.
        let inflated = layout
            .inflated_bytes(dt.size())
            .and_then(|n| n.checked_add(byte_skip as u64));
        check_budget::<T>(FORMAT, inflated, voxels, opts.max_bytes)?;
    }
    let stored = layout.stored_bytes(dt.size()).unwrap_or(u64::MAX);

    let affine = check_affine(FORMAT, geometry.affine)?;
    // Attached data follows the header; detached data is a file of its own (its offsets
    // then count from that file's start).
    let external;
    let (data, data_start) = match data_file {
        None => (bytes.get(data_start..).unwrap_or_default(), data_start),
        Some((field, file)) => {
            external = fetch_data_file(FORMAT, field, file, fetch)?;
            (&external[..], 0)
        }
    };
    let samples = Samples {
        datatype: dt,
        order,
        scaling: None,
    };
    let (values, method) = if compressed {
        let (reader, method) = decompressor(data);
        let mut src = Source::new(reader, FORMAT, method);
        src.skip(byte_skip as u64, "byte skip")?;
        let values = decode(&mut src, samples, layout, dims)?;
        src.finish((byte_skip as u64).saturating_add(stored))?;
        (values, Some(method))
    } else {
        let len = data.len() as u64;
        let start = if byte_skip == -1 {
            len.checked_sub(stored)
        } else {
            Some(byte_skip as u64)
        };
        let end = start.and_then(|s| s.checked_add(stored));
        let (Some(start), Some(end)) = (start, end) else {
            let header = data_start as u64;
            return Err(VolumeError::Truncated {
                format: FORMAT,
                what: "voxel data",
                needed: header.saturating_add(stored),
                found: header + len,
            });
        };
        if end > len {
            let header = data_start as u64;
            return Err(VolumeError::Truncated {
                format: FORMAT,
                what: "voxel data",
                needed: header.saturating_add(end),
                found: header + len,
            });
        }
        let part = data.get(start as usize..).unwrap_or_default();
        (
            decode(&mut Source::new(part, FORMAT, "raw"), samples, layout, dims)?,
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
        shape: sizes,
        frame: (frames > 1).then_some(frame),
        scaling: None,
        geometry: geometry.source,
        description: get("content").unwrap_or_default().to_string(),
        notes,
        value_range: range,
    })
}

/// Reads an .nrrd, or an .nhdr and the data file it names (relative to the .nhdr's folder,
/// and refused when it leads out of it or is not a regular file).
///
/// # Errors
///
/// `Io` or `TooLarge` for either file, `DataFileRefused` for a data file outside the folder,
/// otherwise as `read_nrrd`.
pub fn read_nrrd_path(path: impl AsRef<Path>, opts: &ReadOptions) -> Result<ScanFile, VolumeError> {
    let path = path.as_ref();
    let bytes = read_file_bounded(path, opts.max_bytes)?;
    let dir = path.parent().unwrap_or(Path::new(""));
    read_nrrd_with(&bytes, opts, &mut data_files_in(dir, opts.max_bytes))
}

fn bad(field: &str, value: &str, reason: &str) -> VolumeError {
    header_error(FORMAT, field, value, reason)
}

fn parse_one<T: std::str::FromStr>(field: &str, value: &str) -> Result<T, VolumeError> {
    parse_field(FORMAT, field, value)
}

/// Fields by lower-case name, and where the attached data starts (after the blank line).
fn parse_header(bytes: &[u8]) -> Result<(BTreeMap<String, String>, usize), VolumeError> {
    let magic = bytes.get(..8).unwrap_or(bytes);
    let version_ok = magic.len() == 8
        && magic.starts_with(b"NRRD")
        && magic.iter().skip(4).all(u8::is_ascii_digit);
    if !version_ok {
        return Err(VolumeError::BadMagic {
            format: FORMAT,
            found: format!(
                "starts with {}, expected \"NRRD000N\"",
                show_bytes(bytes, 8)
            ),
        });
    }
    let mut fields = BTreeMap::new();
    let mut pos = 0usize;
    let mut first = true;
    loop {
        let rest = bytes.get(pos..).unwrap_or_default();
        // A detached header (.nhdr) may end without the blank line; any other file ending
        // here was cut inside its header.
        if rest.is_empty() && DATA_FILE_KEYS.iter().any(|k| fields.contains_key(*k)) {
            break;
        }
        let Some(nl) = rest.iter().position(|&b| b == b'\n') else {
            return Err(VolumeError::Truncated {
                format: FORMAT,
                what: "header (no blank line before the data)",
                needed: bytes.len() as u64 + 1,
                found: bytes.len() as u64,
            });
        };
        let raw = rest.get(..nl).unwrap_or_default();
        let raw = raw.strip_suffix(b"\r").unwrap_or(raw);
        pos += nl + 1;
        if first {
            first = false;
            continue;
        }
        if raw.is_empty() {
            break;
        }
        let line = std::str::from_utf8(raw)
            .map_err(|_| bad("header line", &raw.escape_ascii().to_string(), "not text"))?;
        if line.starts_with('#') {
            continue;
        }
        // Key/value pairs ("key:=value") carry no geometry: skip them.
        let kv = line.find(":=");
        let field = line.find(": ");
        match (field, kv) {
            (Some(f), kv) if kv.is_none_or(|k| f < k) => {
                let key = line
                    .get(..f)
                    .unwrap_or_default()
                    .trim()
                    .to_ascii_lowercase();
                let value = line.get(f + 2..).unwrap_or_default().trim().to_string();
                if fields.insert(key.clone(), value).is_some() {
                    return Err(bad(&key, line, "the field is given twice"));
                }
            }
            (_, Some(_)) => {}
            _ => {
                return Err(bad(
                    "header line",
                    line,
                    "neither `field: value` nor `key:=value`",
                ));
            }
        }
    }
    Ok((fields, pos))
}

fn datatype(name: &str) -> Result<Datatype, VolumeError> {
    Ok(match name.trim() {
        "uchar" | "unsigned char" | "uint8" | "uint8_t" => Datatype::U8,
        "signed char" | "int8" | "int8_t" => Datatype::I8,
        "short" | "short int" | "signed short" | "signed short int" | "int16" | "int16_t" => {
            Datatype::I16
        }
        "ushort" | "unsigned short" | "unsigned short int" | "uint16" | "uint16_t" => Datatype::U16,
        "int" | "signed int" | "int32" | "int32_t" => Datatype::I32,
        "uint" | "unsigned int" | "uint32" | "uint32_t" => Datatype::U32,
        "longlong"
        | "long long"
        | "long long int"
        | "signed long long"
        | "signed long long int"
        | "int64"
        | "int64_t" => Datatype::I64,
        "ulonglong" | "unsigned long long" | "unsigned long long int" | "uint64" | "uint64_t" => {
            Datatype::U64
        }
        "float" => Datatype::F32,
        "double" => Datatype::F64,
        other => {
            return Err(VolumeError::UnsupportedDatatype {
                format: FORMAT,
                datatype: format!("\"{other}\""),
            });
        }
    })
}

/// The spatial axes (three, in file order) and their RAS affine.
struct Geometry {
    spatial_axes: Vec<usize>,
    affine: DMat4,
    source: String,
}

impl Geometry {
    fn parse(
        fields: &BTreeMap<String, String>,
        dimension: usize,
        notes: &mut Vec<String>,
    ) -> Result<Self, VolumeError> {
        let get = |k: &str| fields.get(k).map(String::as_str);
        // x and y signs that turn the file's space into RAS.
        let (flip, space_name) = match get("space").map(|s| s.trim().to_ascii_lowercase()) {
            Some(s) => match s.as_str() {
                "right-anterior-superior" | "ras" => ([1.0, 1.0], "RAS"),
                "left-anterior-superior" | "las" => ([-1.0, 1.0], "LAS"),
                "left-posterior-superior" | "lps" => ([-1.0, -1.0], "LPS"),
                other => {
                    return Err(VolumeError::Unsupported {
                        format: FORMAT,
                        feature: format!(
                            "space \"{other}\": printmesh needs an anatomical 3D space (RAS, LAS or LPS)"
                        ),
                    });
                }
            },
            None => {
                notes.push(
                    "no `space` field: axes taken as LPS, as ITK and 3D Slicer read such files"
                        .into(),
                );
                ([-1.0, -1.0], "LPS (assumed)")
            }
        };
        if let Some(n) = get("space dimension")
            && parse_one::<usize>("space dimension", n)? != 3
        {
            return Err(VolumeError::Unsupported {
                format: FORMAT,
                feature: format!("space dimension {n}"),
            });
        }
        if let Some(units) = get("space units")
            && units
                .split_whitespace()
                .any(|u| u.trim_matches('"') != "mm")
        {
            notes.push(format!(
                "space units {units}: coordinates are used as stored, as millimetres"
            ));
        }

        let mut columns: Vec<DVec3> = Vec::new();
        let mut spatial_axes = Vec::new();
        let source;
        if let Some(text) = get("space directions") {
            let vectors = parse_directions(text)?;
            if vectors.len() != dimension {
                return Err(bad(
                    "space directions",
                    text,
                    &format!("need {dimension} entries, one per axis"),
                ));
            }
            for (axis, v) in vectors.into_iter().enumerate() {
                if let Some(v) = v {
                    columns.push(v);
                    spatial_axes.push(axis);
                }
            }
            source = format!("space directions ({space_name} → RAS)");
        } else {
            spatial_axes = spatial_by_kinds(get("kinds"), dimension, notes)?;
            let spacings: Vec<f64> = match get("spacings") {
                Some(text) => {
                    let s: Vec<f64> = parse_numbers(FORMAT, "spacings", text)?;
                    if s.len() != dimension {
                        return Err(bad("spacings", text, &format!("need {dimension} values")));
                    }
                    s
                }
                None => {
                    notes.push("no `space directions` or `spacings`: 1 mm voxels assumed".into());
                    vec![1.0; dimension]
                }
            };
            for (i, &axis) in spatial_axes.iter().enumerate() {
                let s = spacings.get(axis).copied().unwrap_or(1.0);
                if !s.is_finite() || s <= 0.0 {
                    return Err(VolumeError::BadSpacing {
                        format: FORMAT,
                        axis: i,
                        value: s,
                    });
                }
                let mut c = DVec3::ZERO;
                c[i] = s;
                columns.push(c);
            }
            source = format!("spacings, axis-aligned ({space_name} → RAS)");
        }
        if columns.len() != 3 {
            return Err(bad(
                "space directions",
                get("space directions").unwrap_or_default(),
                &format!("{} spatial axes; printmesh needs exactly 3", columns.len()),
            ));
        }
        let origin = match get("space origin") {
            Some(text) => {
                let v = parse_vector(text)
                    .ok_or_else(|| bad("space origin", text, "not a vector (x,y,z)"))?;
                if !v.is_finite() {
                    return Err(bad("space origin", text, "not finite"));
                }
                v
            }
            None => DVec3::ZERO,
        };
        let to_ras = |v: DVec3| DVec3::new(v.x * flip[0], v.y * flip[1], v.z);
        let affine = DMat4::from_cols(
            to_ras(columns[0]).extend(0.0),
            to_ras(columns[1]).extend(0.0),
            to_ras(columns[2]).extend(0.0),
            to_ras(origin).extend(1.0),
        );
        Ok(Self {
            spatial_axes,
            affine,
            source,
        })
    }
}

/// Spatial axes from `kinds` (domain / space), or the first three when unspecified.
fn spatial_by_kinds(
    kinds: Option<&str>,
    dimension: usize,
    notes: &mut Vec<String>,
) -> Result<Vec<usize>, VolumeError> {
    if let Some(text) = kinds {
        let list: Vec<&str> = text.split_whitespace().collect();
        if list.len() != dimension {
            return Err(bad("kinds", text, &format!("need {dimension} entries")));
        }
        let spatial: Vec<usize> = list
            .iter()
            .enumerate()
            .filter(|(_, k)| matches!(k.to_ascii_lowercase().as_str(), "domain" | "space"))
            .map(|(i, _)| i)
            .collect();
        if spatial.len() == 3 {
            return Ok(spatial);
        }
    }
    if dimension == 4 {
        notes.push(
            "4D without `space directions` or spatial `kinds`: the last axis is taken as frames"
                .into(),
        );
    }
    Ok((0..3).collect())
}

/// `space directions`: one "(x,y,z)" or "none" per axis.
fn parse_directions(text: &str) -> Result<Vec<Option<DVec3>>, VolumeError> {
    let mut out = Vec::new();
    let mut rest = text.trim();
    while !rest.is_empty() {
        if let Some(after) = rest.strip_prefix("none") {
            out.push(None);
            rest = after.trim_start();
            continue;
        }
        let end = rest
            .find(')')
            .ok_or_else(|| bad("space directions", text, "a vector is not closed by ')'"))?;
        let vector = rest.get(..=end).unwrap_or_default();
        let v = parse_vector(vector).ok_or_else(|| {
            bad(
                "space directions",
                text,
                &format!("{vector} is not a vector (x,y,z)"),
            )
        })?;
        if !v.is_finite() {
            return Err(bad(
                "space directions",
                text,
                &format!("{vector} is not finite"),
            ));
        }
        out.push(Some(v));
        rest = rest.get(end + 1..).unwrap_or_default().trim_start();
        if out.len() > 16 {
            return Err(bad("space directions", text, "more than 16 axes"));
        }
    }
    Ok(out)
}

/// "(x,y,z)", spaces allowed.
fn parse_vector(text: &str) -> Option<DVec3> {
    let inner = text.trim().strip_prefix('(')?.strip_suffix(')')?;
    let parts: Vec<f64> = inner
        .split(',')
        .map(|p| p.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .ok()?;
    match parts.as_slice() {
        [x, y, z] => Some(DVec3::new(*x, *y, *z)),
        _ => None,
    }
}
