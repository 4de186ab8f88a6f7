//! One DICOM file: finding its file meta group, telling what encoding its data set really
//! uses, checking every declared length against the bytes that are there, and parsing it
//! with dicom-object.
//!
//! The meta group is read here rather than by dicom-object because real exports break its
//! rules in ways dicom-object refuses: no group length (0002,0000), or a meta group that
//! says Explicit VR Little Endian above a data set written in Implicit VR (pydicom's
//! classic mistake; the test series has both). The length check runs first because the
//! parser reserves and zero-fills whatever length an element header declares before it
//! reads the value: a few corrupt bytes would otherwise cost gigabytes.

use super::error::DicomError;
use dicom_core::dictionary::DataDictionaryEntry;
use dicom_core::{DataDictionary, Tag, VR};
use dicom_dictionary_std::StandardDataDictionary;
use dicom_encoding::transfer_syntax::{TransferSyntax, TransferSyntaxIndex};
use dicom_object::{FileDicomObject, FileMetaTableBuilder, InMemDicomObject};
use dicom_transfer_syntax_registry::TransferSyntaxRegistry;
use std::borrow::Cow;
use std::io::Read;

/// SOP class of a DICOMDIR (a media directory, not an image).
const DICOMDIR_CLASS: &str = "1.2.840.10008.1.3.10";
const IMPLICIT_VR_LE: &str = "1.2.840.10008.1.2";
const EXPLICIT_VR_LE: &str = "1.2.840.10008.1.2.1";
const EXPLICIT_VR_BE: &str = "1.2.840.10008.1.2.2";
const DEFLATED_LE: &str = "1.2.840.10008.1.2.1.99";
const PIXEL_DATA: (u16, u16) = (0x7FE0, 0x0010);
/// Deeper nesting than any real data set has: refused rather than walked.
const MAX_DEPTH: usize = 32;

/// A DICOM file split into what the rest of the reader needs.
pub(super) struct DicomFile<'a> {
    /// The file (or, when its data set was deflated, the inflated data set).
    data: Cow<'a, [u8]>,
    /// Where the data set starts in `data`.
    start: usize,
    /// Where the top-level Pixel Data element is.
    pub pixel_data: PixelData,
    /// The transfer syntax to parse `data` with (may differ from the declared one).
    pub transfer_syntax: &'static TransferSyntax,
    /// Media Storage SOP Class / Instance UIDs from the meta group.
    sop_class: String,
    sop_instance: String,
    /// What was repaired on the way, for the caller to report.
    pub note: Option<&'static str>,
}

/// Where the top-level Pixel Data element is, as far as the length check could tell.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum PixelData {
    /// Its header starts at this offset of the data.
    At(usize),
    /// The data set has none.
    Absent,
    /// The check stopped early (see `check_lengths`): ask the parsed data set.
    Unknown,
}

/// What a file is, before any image attribute is read.
pub(super) enum Sniffed<'a> {
    /// Not DICOM (no "DICM" magic), or a DICOMDIR: skipped, with the reason.
    Skip(&'static str),
    /// A DICOM file.
    Dicom(Box<DicomFile<'a>>),
}

/// Whether `bytes` start like a DICOM file (the "DICM" magic after the 128-byte preamble,
/// or at the very start); the offset just past it.
pub(super) fn magic_end(bytes: &[u8]) -> Option<usize> {
    if bytes.get(128..132) == Some(b"DICM") {
        Some(132)
    } else if bytes.get(..4) == Some(b"DICM") {
        Some(4)
    } else {
        None
    }
}

/// Reads the meta group and checks the data set's structure, without parsing values.
pub(super) fn sniff<'a>(
    name: &str,
    bytes: &'a [u8],
    max_bytes: u64,
) -> Result<Sniffed<'a>, DicomError> {
    let Some(meta_start) = magic_end(bytes) else {
        return Ok(Sniffed::Skip("not DICOM"));
    };
    let meta = read_meta(name, bytes, meta_start)?;
    if meta.sop_class == DICOMDIR_CLASS {
        return Ok(Sniffed::Skip("DICOMDIR"));
    }
    let declared = registry(&meta.transfer_syntax)
        .ok_or_else(|| unsupported_ts(name, &meta.transfer_syntax, "unknown"))?;
    let (data, start, uid, note) = if declared.uid() == DEFLATED_LE {
        let inflated = inflate(name, &bytes[meta.body..], max_bytes)?;
        (Cow::Owned(inflated), 0, EXPLICIT_VR_LE, None)
    } else if declared.uid() == EXPLICIT_VR_LE && !starts_explicit(bytes, meta.body) {
        let note = "the meta group says Explicit VR Little Endian but the data set is Implicit VR; \
                    read as Implicit VR Little Endian";
        (Cow::Borrowed(bytes), meta.body, IMPLICIT_VR_LE, Some(note))
    } else {
        (Cow::Borrowed(bytes), meta.body, declared.uid(), None)
    };
    let transfer_syntax = registry(uid).ok_or_else(|| unsupported_ts(name, uid, "unknown"))?;
    // Pixel data a codec cannot decode is refused when a series is read, not here, so
    // that such files can still be listed.
    if transfer_syntax.is_unsupported() {
        return Err(unsupported_ts(name, uid, transfer_syntax.name()));
    }
    let encoding = Encoding {
        little: uid != EXPLICIT_VR_BE,
        explicit: uid != IMPLICIT_VR_LE,
    };
    let pixel_data = check_lengths(name, &data, start, encoding)?;
    Ok(Sniffed::Dicom(Box::new(DicomFile {
        data,
        start,
        pixel_data,
        transfer_syntax,
        sop_class: meta.sop_class,
        sop_instance: meta.sop_instance,
        note,
    })))
}

impl DicomFile<'_> {
    /// The attributes before the pixel data (cheap: the pixels are not copied).
    pub fn header(&self, name: &str) -> Result<InMemDicomObject, DicomError> {
        let end = match self.pixel_data {
            PixelData::At(offset) => offset,
            PixelData::Absent | PixelData::Unknown => self.data.len(),
        };
        self.parse(name, end)
    }

    /// The whole data set with its meta table, ready for dicom-pixeldata.
    pub fn full(&self, name: &str) -> Result<FileDicomObject<InMemDicomObject>, DicomError> {
        let obj = self.parse(name, self.data.len())?;
        let meta = FileMetaTableBuilder::new()
            .transfer_syntax(self.transfer_syntax.uid())
            .media_storage_sop_class_uid(self.sop_class.as_str())
            .media_storage_sop_instance_uid(self.sop_instance.as_str())
            .build()
            .map_err(|e| malformed(name, &e))?;
        Ok(obj.with_exact_meta(meta))
    }

    /// An error when no codec decodes this file's pixel data.
    pub fn check_codec(&self, name: &str) -> Result<(), DicomError> {
        let ts = self.transfer_syntax;
        if ts.is_unsupported_pixel_encapsulation() {
            return Err(unsupported_ts(name, ts.uid(), ts.name()));
        }
        Ok(())
    }

    fn parse(&self, name: &str, end: usize) -> Result<InMemDicomObject, DicomError> {
        let body = self.data.get(self.start..end).unwrap_or_default();
        InMemDicomObject::read_dataset_with_ts(body, self.transfer_syntax)
            .map_err(|e| malformed(name, &e))
    }
}

/// The transfer syntax with this UID, from dicom-rs's built-in registry.
fn registry(uid: &str) -> Option<&'static TransferSyntax> {
    static REGISTRY: TransferSyntaxRegistry = TransferSyntaxRegistry;
    REGISTRY.get(uid)
}

/// An error's message with its causes (dicom-rs errors say the useful part in the sources).
pub(super) fn chain(e: &dyn std::error::Error) -> String {
    let mut out = e.to_string();
    let mut source = e.source();
    while let Some(s) = source {
        out.push_str(": ");
        out.push_str(&s.to_string());
        source = s.source();
    }
    out
}

fn malformed(name: &str, e: &dyn std::error::Error) -> DicomError {
    DicomError::Malformed {
        file: name.to_string(),
        reason: chain(e),
    }
}

fn unsupported_ts(name: &str, uid: &str, ts_name: &str) -> DicomError {
    DicomError::UnsupportedTransferSyntax {
        file: name.to_string(),
        uid: uid.to_string(),
        name: ts_name.to_string(),
    }
}

// ---------------------------------------------------------------------------------------
// The meta group (always explicit VR little endian).

struct Meta {
    transfer_syntax: String,
    sop_class: String,
    sop_instance: String,
    /// Offset of the data set.
    body: usize,
}

fn read_meta(name: &str, b: &[u8], start: usize) -> Result<Meta, DicomError> {
    let le = Encoding {
        little: true,
        explicit: true,
    };
    let mut pos = start;
    let (mut ts, mut sop_class, mut sop_instance) = (None, String::new(), String::new());
    // Group 2 elements, whether or not a group length (0002,0000) announces them.
    while b.len() >= pos + 8 && read_u16(b, pos, true) == 0x0002 {
        let h = read_header(name, b, pos, le)?;
        let Some(len) = h.len else {
            return Err(DicomError::Malformed {
                file: name.to_string(),
                reason: format!("meta element {} has an undefined length", h.tag()),
            });
        };
        let end = value_end(name, b, &h, len)?;
        let value = String::from_utf8_lossy(&b[h.value..end])
            .trim_end_matches(['\0', ' '])
            .to_string();
        match h.element {
            0x0002 => sop_class = value,
            0x0003 => sop_instance = value,
            0x0010 => ts = Some(value),
            _ => {}
        }
        pos = end;
    }
    let transfer_syntax = ts.ok_or_else(|| DicomError::MissingAttribute {
        file: name.to_string(),
        attribute: "Transfer Syntax UID (0002,0010) in the file meta group",
    })?;
    Ok(Meta {
        transfer_syntax,
        sop_class,
        sop_instance,
        body: pos,
    })
}

/// Whether the data set at `pos` starts with an explicit VR element header.
fn starts_explicit(b: &[u8], pos: usize) -> bool {
    b.get(pos + 4..pos + 6)
        .is_some_and(|vr| VR::from_binary([vr[0], vr[1]]).is_some())
}

/// The raw deflate stream of a Deflated Explicit VR Little Endian data set, inflated at
/// most to the byte budget (a deflate bomb stops there).
fn inflate(name: &str, compressed: &[u8], max_bytes: u64) -> Result<Vec<u8>, DicomError> {
    let mut out = Vec::new();
    flate2::read::DeflateDecoder::new(compressed)
        .take(max_bytes.saturating_add(1))
        .read_to_end(&mut out)
        .map_err(|e| DicomError::Malformed {
            file: name.to_string(),
            reason: format!("the deflated data set does not inflate: {e}"),
        })?;
    if out.len() as u64 > max_bytes {
        return Err(DicomError::TooLarge {
            what: format!("{name}: the inflated data set"),
            needed: out.len() as u64,
            limit: max_bytes,
        });
    }
    Ok(out)
}

// ---------------------------------------------------------------------------------------
// Element headers and the length check.

#[derive(Clone, Copy)]
struct Encoding {
    little: bool,
    explicit: bool,
}

struct Header {
    group: u16,
    element: u16,
    /// The VR, in explicit encodings (items and delimiters have none).
    vr: Option<VR>,
    /// The value length; `None` for undefined (0xFFFFFFFF).
    len: Option<u32>,
    /// Offset of the value.
    value: usize,
}

impl Header {
    fn tag(&self) -> String {
        format!("({:04X},{:04X})", self.group, self.element)
    }

    /// Whether the element is a sequence: its VR says so, or (implicit VR) the dictionary.
    fn is_sequence(&self) -> bool {
        match self.vr {
            Some(vr) => vr == VR::SQ,
            None => StandardDataDictionary
                .by_tag(Tag(self.group, self.element))
                .is_some_and(|e| e.vr().relaxed() == VR::SQ),
        }
    }
}

fn read_u16(b: &[u8], pos: usize, little: bool) -> u16 {
    let v = [b[pos], b[pos + 1]];
    if little {
        u16::from_le_bytes(v)
    } else {
        u16::from_be_bytes(v)
    }
}

fn read_u32(b: &[u8], pos: usize, little: bool) -> u32 {
    let v = [b[pos], b[pos + 1], b[pos + 2], b[pos + 3]];
    if little {
        u32::from_le_bytes(v)
    } else {
        u32::from_be_bytes(v)
    }
}

fn truncated(name: &str, what: String, offset: usize, needed: u64, b: &[u8]) -> DicomError {
    DicomError::Truncated {
        file: name.to_string(),
        what,
        offset,
        needed,
        found: b.len().saturating_sub(offset) as u64,
    }
}

fn read_header(name: &str, b: &[u8], pos: usize, enc: Encoding) -> Result<Header, DicomError> {
    if b.len() < pos + 8 {
        return Err(truncated(name, "an element header".into(), pos, 8, b));
    }
    let group = read_u16(b, pos, enc.little);
    let element = read_u16(b, pos + 2, enc.little);
    let undefined = |len: u32| (len != u32::MAX).then_some(len);
    if group == 0xFFFE || !enc.explicit {
        let len = read_u32(b, pos + 4, enc.little);
        return Ok(Header {
            group,
            element,
            vr: None,
            len: undefined(len),
            value: pos + 8,
        });
    }
    let Some(vr) = VR::from_binary([b[pos + 4], b[pos + 5]]) else {
        return Err(DicomError::Malformed {
            file: name.to_string(),
            reason: format!(
                "element ({group:04X},{element:04X}) at byte {pos} has no valid VR ({})",
                b[pos + 4..pos + 6].escape_ascii()
            ),
        });
    };
    // The VRs with a 4-byte length (PS3.5 7.1.2); the others have 2 bytes.
    let long = matches!(
        vr,
        VR::OB
            | VR::OD
            | VR::OF
            | VR::OL
            | VR::OV
            | VR::OW
            | VR::SQ
            | VR::SV
            | VR::UC
            | VR::UN
            | VR::UR
            | VR::UT
            | VR::UV
    );
    if !long {
        let len = u32::from(read_u16(b, pos + 6, enc.little));
        return Ok(Header {
            group,
            element,
            vr: Some(vr),
            len: Some(len),
            value: pos + 8,
        });
    }
    if b.len() < pos + 12 {
        return Err(truncated(name, "an element header".into(), pos, 12, b));
    }
    Ok(Header {
        group,
        element,
        vr: Some(vr),
        len: undefined(read_u32(b, pos + 8, enc.little)),
        value: pos + 12,
    })
}

/// The end of a defined-length value, refusing one longer than the bytes left.
fn value_end(name: &str, b: &[u8], h: &Header, len: u32) -> Result<usize, DicomError> {
    let end = h.value as u64 + u64::from(len);
    if end > b.len() as u64 {
        return Err(truncated(
            name,
            format!("element {}", h.tag()),
            h.value,
            u64::from(len),
            b,
        ));
    }
    Ok(end as usize)
}

/// What an element or item opened: its end when its length is defined.
enum Open {
    Sequence(Option<usize>),
    Item(Option<usize>),
    Fragments,
}

/// Walks every element, sequence and item header of the data set at `start`, refusing a
/// length beyond the file or beyond its enclosing sequence, so that the parser never
/// reserves more than the file holds. Returns where the top-level Pixel Data is.
///
/// An undefined-length UN element (implicit VR inside an explicit data set) ends the walk
/// early: its content is left to the parser, which then has read everything before it.
fn check_lengths(
    name: &str,
    b: &[u8],
    start: usize,
    enc: Encoding,
) -> Result<PixelData, DicomError> {
    let malformed = |reason: String| DicomError::Malformed {
        file: name.to_string(),
        reason,
    };
    let mut open: Vec<Open> = Vec::new();
    let mut pixel_data = None;
    let mut pos = start;
    loop {
        // Close the defined-length sequences and items that end here.
        while let Some(Open::Sequence(Some(end)) | Open::Item(Some(end))) = open.last() {
            if pos < *end {
                break;
            }
            open.pop();
        }
        if pos >= b.len() {
            if open.is_empty() {
                return Ok(pixel_data.map_or(PixelData::Absent, PixelData::At));
            }
            return Err(truncated(
                name,
                "the end of a sequence (the file stops inside it)".into(),
                pos,
                8,
                b,
            ));
        }
        let h = read_header(name, b, pos, enc)?;
        let end = match h.len {
            Some(len) => Some(value_end(name, b, &h, len)?),
            None => None,
        };
        let limit = open.iter().rev().find_map(|o| match o {
            Open::Sequence(e) | Open::Item(e) => *e,
            Open::Fragments => None,
        });
        if let (Some(end), Some(limit)) = (end, limit)
            && end > limit
        {
            return Err(malformed(format!(
                "element {} at byte {pos} runs past the end of its sequence (byte {limit})",
                h.tag()
            )));
        }
        pos = if h.group == 0xFFFE {
            match (h.element, open.last()) {
                (0xE000, Some(Open::Fragments)) => end
                    .ok_or_else(|| malformed(format!("undefined-length fragment at byte {pos}")))?,
                (0xE000, Some(Open::Sequence(_))) => {
                    open.push(Open::Item(end));
                    h.value
                }
                (0xE00D, Some(Open::Item(None))) | (0xE0DD, Some(Open::Sequence(None))) => {
                    open.pop();
                    h.value
                }
                (0xE0DD, Some(Open::Fragments)) => {
                    open.pop();
                    h.value
                }
                _ => {
                    return Err(malformed(format!(
                        "unexpected item tag {} at byte {pos}",
                        h.tag()
                    )));
                }
            }
        } else {
            let top = open.is_empty();
            match end {
                None if (h.group, h.element) == PIXEL_DATA => {
                    if top {
                        pixel_data = Some(pos);
                    }
                    open.push(Open::Fragments);
                    h.value
                }
                None if h.vr == Some(VR::UN) => {
                    return Ok(pixel_data.map_or(PixelData::Unknown, PixelData::At));
                }
                None => {
                    open.push(Open::Sequence(None));
                    h.value
                }
                Some(end) if h.is_sequence() => {
                    open.push(Open::Sequence(Some(end)));
                    h.value
                }
                Some(end) => {
                    if top && (h.group, h.element) == PIXEL_DATA {
                        pixel_data = Some(pos);
                    }
                    end
                }
            }
        };
        if open.len() > MAX_DEPTH {
            return Err(malformed(format!(
                "sequences nested deeper than {MAX_DEPTH} levels"
            )));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn explicit(tag: (u16, u16), vr: &[u8; 2], value: &[u8]) -> Vec<u8> {
        let mut out = Vec::new();
        out.extend(tag.0.to_le_bytes());
        out.extend(tag.1.to_le_bytes());
        out.extend(vr);
        out.extend((value.len() as u16).to_le_bytes());
        out.extend(value);
        out
    }

    const LE: Encoding = Encoding {
        little: true,
        explicit: true,
    };

    #[test]
    fn finds_pixel_data_and_refuses_lengths_past_the_end() {
        let mut b = explicit((0x0028, 0x0010), b"US", &2u16.to_le_bytes());
        let pixels_at = b.len();
        b.extend([0xE0, 0x7F, 0x10, 0x00, b'O', b'W', 0, 0]);
        b.extend(4u32.to_le_bytes());
        b.extend([1, 2, 3, 4]);
        assert_eq!(
            check_lengths("f", &b, 0, LE).unwrap(),
            PixelData::At(pixels_at)
        );
        // A header claiming 4 GiB in a small file is refused before anything is allocated.
        let n = b.len();
        b[n - 8..n - 4].copy_from_slice(&0xFFFF_FFF0u32.to_le_bytes());
        assert!(matches!(
            check_lengths("f", &b, 0, LE),
            Err(DicomError::Truncated {
                needed: 0xFFFF_FFF0,
                ..
            })
        ));
    }

    #[test]
    fn walks_into_undefined_length_sequences() {
        // (0008,1140) SQ, undefined length, one undefined-length item with one element.
        let mut b = vec![
            0x08, 0x00, 0x40, 0x11, b'S', b'Q', 0, 0, 0xFF, 0xFF, 0xFF, 0xFF,
        ];
        b.extend([0xFE, 0xFF, 0x00, 0xE0, 0xFF, 0xFF, 0xFF, 0xFF]);
        b.extend(explicit((0x0008, 0x1150), b"UI", b"1.2\0"));
        b.extend([0xFE, 0xFF, 0x0D, 0xE0, 0, 0, 0, 0]);
        b.extend([0xFE, 0xFF, 0xDD, 0xE0, 0, 0, 0, 0]);
        assert_eq!(check_lengths("f", &b, 0, LE).unwrap(), PixelData::Absent);
        // Without its delimiters the file stops inside the sequence.
        b.truncate(b.len() - 16);
        assert!(matches!(
            check_lengths("f", &b, 0, LE),
            Err(DicomError::Truncated { .. })
        ));
    }

    #[test]
    fn tells_implicit_from_explicit_data_sets() {
        let e = explicit((0x0008, 0x0020), b"DA", b"20241202");
        assert!(starts_explicit(&e, 0));
        let mut i = vec![0x08, 0x00, 0x20, 0x00, 8, 0, 0, 0];
        i.extend(b"20241202");
        assert!(!starts_explicit(&i, 0));
    }
}
