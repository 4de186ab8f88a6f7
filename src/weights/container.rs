//! The safetensors container, written and parsed by hand from bytes (no burn imports, so
//! the fuzz crate can compile this file on its own).
//!
//! Layout: `u64` little-endian header length `N`, `N` bytes of UTF-8 JSON (an object; padded
//! with spaces so the data section starts 8-byte aligned), then the data section. Each
//! header key other than `__metadata__` is a tensor `{"dtype", "shape", "data_offsets":
//! [begin, end]}` with offsets relative to the data section; `__metadata__` maps strings to
//! strings. Tensors must exactly tile the data section: no overlap, no gap, no trailing byte.

use std::collections::BTreeMap;

use serde::Deserialize;
use serde::de::{self, MapAccess, Visitor};
use serde_json::Value;

use super::error::WeightsError;

/// Largest accepted JSON header ([`crate::limits::MAX_WEIGHTS_HEADER_BYTES`]).
const MAX_HEADER_BYTES: u64 = crate::limits::MAX_WEIGHTS_HEADER_BYTES.max;
/// Largest number of tensors in one file ([`crate::limits::MAX_WEIGHTS_TENSORS`]).
const MAX_TENSORS: usize = crate::limits::MAX_WEIGHTS_TENSORS.usize();
/// Largest tensor rank ([`crate::limits::MAX_TENSOR_RANK`]).
const MAX_RANK: usize = crate::limits::MAX_TENSOR_RANK.usize();
/// The reserved header key for the string-to-string metadata map.
pub const METADATA_KEY: &str = "__metadata__";
/// Error text the header visitor uses to signal too many entries.
const TOO_MANY_MARKER: &str = "printmesh: too many tensors";

/// Element types of a tensor in the file. Tensors are `f32` in memory either way.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Dtype {
    /// IEEE binary32, 4 bytes: what training writes, bit-exact.
    F32,
    /// IEEE binary16, 2 bytes: half the file, ~3 significant digits.
    F16,
}

impl Dtype {
    /// The safetensors spelling (`"F32"`, `"F16"`).
    pub fn name(self) -> &'static str {
        match self {
            Dtype::F32 => "F32",
            Dtype::F16 => "F16",
        }
    }

    /// Bytes per element.
    pub fn size(self) -> u64 {
        match self {
            Dtype::F32 => 4,
            Dtype::F16 => 2,
        }
    }

    /// The dtype of a safetensors spelling; `None` for the ones this format does not use.
    pub fn parse(name: &str) -> Option<Self> {
        match name {
            "F32" => Some(Dtype::F32),
            "F16" => Some(Dtype::F16),
            _ => None,
        }
    }
}

/// A tensor held as `f32` values in row-major order.
#[derive(Clone, Debug, PartialEq)]
pub struct TensorF32 {
    /// Dimensions, outermost first.
    pub shape: Vec<usize>,
    /// `shape.iter().product()` values, row-major.
    pub values: Vec<f32>,
}

/// Tensors by name (sorted, unique).
pub type TensorMap = BTreeMap<String, TensorF32>;

/// One tensor of a parsed file, borrowing its bytes.
#[derive(Clone, Debug, PartialEq)]
pub struct TensorView<'a> {
    /// The tensor's name: the burn module path of the parameter.
    pub name: String,
    /// Its element type in the file.
    pub dtype: Dtype,
    /// Dimensions, outermost first.
    pub shape: Vec<usize>,
    /// Raw little-endian bytes, `numel * dtype.size()` long.
    pub data: &'a [u8],
}

impl TensorView<'_> {
    /// The values as `f32` (F16 widened exactly).
    pub fn to_f32(&self) -> Vec<f32> {
        match self.dtype {
            Dtype::F32 => self
                .data
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect(),
            Dtype::F16 => self
                .data
                .chunks_exact(2)
                .map(|c| f16_to_f32(u16::from_le_bytes([c[0], c[1]])))
                .collect(),
        }
    }
}

/// A parsed file: metadata and tensors (sorted by name).
#[derive(Clone, Debug, PartialEq)]
pub struct Container<'a> {
    /// The `__metadata__` map (empty when the file has none).
    pub metadata: BTreeMap<String, String>,
    /// Every tensor, sorted by name.
    pub tensors: Vec<TensorView<'a>>,
}

impl Container<'_> {
    /// Every tensor widened to `f32`.
    pub fn to_tensor_map(&self) -> TensorMap {
        self.tensors
            .iter()
            .map(|t| {
                (
                    t.name.clone(),
                    TensorF32 {
                        shape: t.shape.clone(),
                        values: t.to_f32(),
                    },
                )
            })
            .collect()
    }
}

/// The header as an ordered list of entries, rejecting duplicate keys (serde_json's own maps
/// would silently keep the last one, so two readers could disagree about a file).
struct HeaderEntries(Vec<(String, Value)>);

impl<'de> Deserialize<'de> for HeaderEntries {
    fn deserialize<D: de::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = HeaderEntries;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a JSON object")
            }
            fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<HeaderEntries, A::Error> {
                let mut seen = std::collections::BTreeSet::new();
                let mut entries = Vec::new();
                while let Some((k, v)) = map.next_entry::<String, Value>()? {
                    if !seen.insert(k.clone()) {
                        return Err(de::Error::custom(format!("duplicate key {k:?}")));
                    }
                    if entries.len() > MAX_TENSORS {
                        return Err(de::Error::custom(TOO_MANY_MARKER));
                    }
                    entries.push((k, v));
                }
                Ok(HeaderEntries(entries))
            }
        }
        deserializer.deserialize_map(V)
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Entry {
    dtype: String,
    shape: Vec<u64>,
    data_offsets: [u64; 2],
}

/// Parses a safetensors file from bytes. Never panics; every rejection is a `WeightsError`.
pub fn parse(bytes: &[u8]) -> Result<Container<'_>, WeightsError> {
    let (len_bytes, rest) = bytes
        .split_first_chunk::<8>()
        .ok_or(WeightsError::ShortFile { len: bytes.len() })?;
    let header_len = u64::from_le_bytes(*len_bytes);
    // Eight printable characters read as a length are an absurd one: say "text" instead.
    let printable = |b: &u8| b.is_ascii_graphic() || b.is_ascii_whitespace();
    if header_len as usize > rest.len() && len_bytes.iter().all(printable) {
        let start: String = String::from_utf8_lossy(&bytes[..bytes.len().min(24)]).into();
        return Err(WeightsError::TextFile { start });
    }
    if header_len > MAX_HEADER_BYTES {
        return Err(WeightsError::HeaderTooLarge {
            len: header_len,
            max: MAX_HEADER_BYTES,
        });
    }
    // header_len <= 16 MiB, so it fits in usize on every target.
    let header_size = header_len as usize;
    if header_size > rest.len() {
        return Err(WeightsError::HeaderTruncated {
            header_len,
            available: rest.len(),
        });
    }
    let (header, data) = rest.split_at(header_size);
    if header.first() != Some(&b'{') {
        return Err(WeightsError::HeaderNotJson(
            "the header must start with '{'".into(),
        ));
    }
    let entries: HeaderEntries = serde_json::from_slice(header).map_err(|e| {
        if e.to_string().starts_with(TOO_MANY_MARKER) {
            WeightsError::TooManyTensors { max: MAX_TENSORS }
        } else {
            WeightsError::HeaderNotJson(e.to_string())
        }
    })?;

    let mut metadata = BTreeMap::new();
    let mut tensors: Vec<(TensorView, u64, u64)> = Vec::new();
    for (name, value) in entries.0 {
        if name == METADATA_KEY {
            let Value::Object(map) = value else {
                return Err(WeightsError::MetadataNotStrings(
                    "__metadata__ is not an object".into(),
                ));
            };
            for (k, v) in map {
                let Value::String(s) = v else {
                    return Err(WeightsError::MetadataNotStrings(format!(
                        "the value of {k:?} is not a string"
                    )));
                };
                metadata.insert(k, s);
            }
            continue;
        }
        let entry = Entry::deserialize(value).map_err(|e| WeightsError::BadTensorEntry {
            name: name.clone(),
            reason: e.to_string(),
        })?;
        let dtype = Dtype::parse(&entry.dtype).ok_or_else(|| WeightsError::UnknownDtype {
            name: name.clone(),
            dtype: entry.dtype.clone(),
        })?;
        if entry.shape.len() > MAX_RANK {
            return Err(WeightsError::RankTooLarge {
                name,
                rank: entry.shape.len(),
                max: MAX_RANK,
            });
        }
        let overflow = || WeightsError::Overflow { name: name.clone() };
        let mut shape = Vec::with_capacity(entry.shape.len());
        let mut numel: u64 = 1;
        for &d in &entry.shape {
            shape.push(usize::try_from(d).map_err(|_| overflow())?);
            numel = numel.checked_mul(d).ok_or_else(overflow)?;
        }
        let expected = numel.checked_mul(dtype.size()).ok_or_else(overflow)?;
        let [begin, end] = entry.data_offsets;
        let data_len = data.len();
        if begin > end || end > data_len as u64 {
            return Err(WeightsError::TensorOutOfBounds {
                name,
                begin,
                end,
                data_len,
            });
        }
        if end - begin != expected {
            return Err(WeightsError::TensorSizeMismatch {
                name,
                shape,
                dtype: dtype.name(),
                expected,
                actual: end - begin,
            });
        }
        // Both fit: end <= data.len().
        let slice = &data[begin as usize..end as usize];
        tensors.push((
            TensorView {
                name,
                dtype,
                shape,
                data: slice,
            },
            begin,
            end,
        ));
    }

    // Tensors must tile the data section exactly.
    let mut order: Vec<usize> = (0..tensors.len()).collect();
    order.sort_by_key(|&i| (tensors[i].1, tensors[i].2));
    let mut cursor: u64 = 0;
    let mut last: Option<usize> = None;
    for &i in &order {
        let (ref view, begin, end) = tensors[i];
        if begin < cursor {
            let first = last.map(|j| tensors[j].0.name.clone()).unwrap_or_default();
            return Err(WeightsError::TensorsOverlap {
                first,
                second: view.name.clone(),
            });
        }
        if begin > cursor {
            return Err(WeightsError::DataNotCovered {
                begin: cursor,
                end: begin,
            });
        }
        cursor = end;
        if end > begin || last.is_none() {
            last = Some(i);
        }
    }
    if cursor != data.len() as u64 {
        return Err(WeightsError::DataNotCovered {
            begin: cursor,
            end: data.len() as u64,
        });
    }

    let mut tensors: Vec<TensorView> = tensors.into_iter().map(|t| t.0).collect();
    tensors.sort_by(|a, b| a.name.cmp(&b.name));
    Ok(Container { metadata, tensors })
}

/// Writes a safetensors file: tensors in name order, data contiguous, header padded with
/// spaces to a multiple of 8 bytes.
pub fn write(
    tensors: &TensorMap,
    metadata: &BTreeMap<String, String>,
    dtype: Dtype,
) -> Result<Vec<u8>, WeightsError> {
    if tensors.len() > MAX_TENSORS {
        return Err(WeightsError::TooManyTensors { max: MAX_TENSORS });
    }
    let mut header = serde_json::Map::new();
    if !metadata.is_empty() {
        let meta: serde_json::Map<String, Value> = metadata
            .iter()
            .map(|(k, v)| (k.clone(), Value::String(v.clone())))
            .collect();
        header.insert(METADATA_KEY.into(), Value::Object(meta));
    }
    let mut offset: u64 = 0;
    for (name, t) in tensors {
        if name.is_empty() || name == METADATA_KEY {
            return Err(WeightsError::BadTensorName(name.clone()));
        }
        if t.shape.len() > MAX_RANK {
            return Err(WeightsError::RankTooLarge {
                name: name.clone(),
                rank: t.shape.len(),
                max: MAX_RANK,
            });
        }
        let overflow = || WeightsError::Overflow { name: name.clone() };
        let numel = t
            .shape
            .iter()
            .try_fold(1usize, |a, &d| a.checked_mul(d))
            .ok_or_else(overflow)?;
        if numel != t.values.len() {
            return Err(WeightsError::ValueCountMismatch {
                name: name.clone(),
                shape: t.shape.clone(),
                values: t.values.len(),
            });
        }
        let nbytes = (numel as u64)
            .checked_mul(dtype.size())
            .ok_or_else(overflow)?;
        let end = offset.checked_add(nbytes).ok_or_else(overflow)?;
        let mut entry = serde_json::Map::new();
        entry.insert("dtype".into(), Value::String(dtype.name().into()));
        entry.insert(
            "shape".into(),
            Value::Array(t.shape.iter().map(|&d| Value::from(d as u64)).collect()),
        );
        entry.insert(
            "data_offsets".into(),
            Value::Array(vec![Value::from(offset), Value::from(end)]),
        );
        header.insert(name.clone(), Value::Object(entry));
        offset = end;
    }
    let mut json = serde_json::to_vec(&Value::Object(header))
        .map_err(|e| WeightsError::HeaderNotJson(e.to_string()))?;
    while !json.len().is_multiple_of(8) {
        json.push(b' ');
    }
    let header_len = json.len() as u64;
    if header_len > MAX_HEADER_BYTES {
        return Err(WeightsError::HeaderTooLarge {
            len: header_len,
            max: MAX_HEADER_BYTES,
        });
    }
    let total = usize::try_from(offset)
        .ok()
        .and_then(|d| d.checked_add(8 + json.len()))
        .ok_or(WeightsError::Overflow {
            name: "<file>".into(),
        })?;
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(&header_len.to_le_bytes());
    out.extend_from_slice(&json);
    for t in tensors.values() {
        match dtype {
            Dtype::F32 => t
                .values
                .iter()
                .for_each(|v| out.extend_from_slice(&v.to_le_bytes())),
            Dtype::F16 => t
                .values
                .iter()
                .for_each(|v| out.extend_from_slice(&f32_to_f16(*v).to_le_bytes())),
        }
    }
    Ok(out)
}

/// IEEE binary16 → binary32 (exact).
pub fn f16_to_f32(h: u16) -> f32 {
    let sign = ((h as u32) & 0x8000) << 16;
    let exp = ((h >> 10) & 0x1f) as u32;
    let man = (h & 0x3ff) as u32;
    let bits = match (exp, man) {
        (0, 0) => sign,
        (0, m) => {
            // Subnormal: m * 2^-24, exact in f32.
            let v = m as f32 * (1.0 / 16_777_216.0);
            return if sign != 0 { -v } else { v };
        }
        (31, 0) => sign | 0x7f80_0000,
        (31, m) => sign | 0x7f80_0000 | (m << 13) | 0x0040_0000,
        (e, m) => sign | ((e + 112) << 23) | (m << 13),
    };
    f32::from_bits(bits)
}

/// IEEE binary32 → binary16, rounding to nearest, ties to even (overflow gives ±inf).
pub fn f32_to_f16(x: f32) -> u16 {
    let b = x.to_bits();
    let sign = ((b >> 16) & 0x8000) as u16;
    let exp = ((b >> 23) & 0xff) as i32;
    let man = b & 0x7f_ffff;
    if exp == 0xff {
        let nan = if man != 0 {
            0x200 | (man >> 13) as u16
        } else {
            0
        };
        return sign | 0x7c00 | nan;
    }
    let e = exp - 127 + 15;
    if e >= 31 {
        return sign | 0x7c00;
    }
    if e <= 0 {
        if e < -10 {
            return sign;
        }
        let m = man | 0x80_0000;
        let shift = (14 - e) as u32;
        let half = 1u32 << (shift - 1);
        let rem = m & ((1u32 << shift) - 1);
        let mut r = m >> shift;
        if rem > half || (rem == half && r & 1 == 1) {
            r += 1;
        }
        return sign | r as u16;
    }
    let mut r = ((e as u32) << 10) | (man >> 13);
    let rem = man & 0x1fff;
    if rem > 0x1000 || (rem == 0x1000 && r & 1 == 1) {
        r += 1;
    }
    sign | r as u16
}
