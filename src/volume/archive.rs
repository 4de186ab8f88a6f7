//! A .zip of scan files, as PACS viewers and hospital CD exports hand out a DICOM series:
//! its members read into memory, each checked against the sizes its headers give.
//!
//! Parsing is the `zip` crate's (stored and deflated members; its CRC-32 check runs as each
//! member is read to its end). This module bounds what an archive may cost before anything is
//! inflated: the sum of the members' declared sizes against `max_bytes`, the number of
//! members, and each member's inflated length against its declared size (a member that
//! inflates past it, a decompression bomb, is refused one byte after it). Member names are only
//! names here: nothing is ever written to disk, so a `../` in one cannot escape anywhere.

use super::error::VolumeError;
use std::io::{Cursor, Read};

/// More members than any series has slices (a thin-slice whole-body CT has a few thousand).
pub const MAX_MEMBERS: usize = 100_000;

/// Whether `bytes` start like a zip archive (a local file header, or the end record of an
/// empty one).
pub fn is_zip(bytes: &[u8]) -> bool {
    bytes.starts_with(b"PK\x03\x04") || bytes.starts_with(b"PK\x05\x06")
}

/// The files of the zip archive `bytes` (named `name` in messages), as (path inside the
/// archive, contents), in the archive's order. Folders, and the `__MACOSX/` resource forks
/// that macOS's Finder adds, are left out.
///
/// # Errors
///
/// `Archive` for bytes that are not a readable zip (truncated, corrupt, a CRC mismatch, an
/// encrypted or otherwise unsupported member, more than [`MAX_MEMBERS`], a member whose
/// length is not its declared size), `TooLarge` when the members' declared sizes exceed
/// `max_bytes`, `OutOfMemory` when a member's declared size cannot be allocated.
pub fn unzip(
    name: &str,
    bytes: &[u8],
    max_bytes: u64,
) -> Result<Vec<(String, Vec<u8>)>, VolumeError> {
    let bad = |message: String| VolumeError::Archive {
        archive: name.to_string(),
        message,
    };
    let mut zip = zip::ZipArchive::new(Cursor::new(bytes)).map_err(|e| bad(e.to_string()))?;
    if zip.len() > MAX_MEMBERS {
        return Err(bad(format!(
            "{} members, more than the {MAX_MEMBERS} a scan has files",
            zip.len()
        )));
    }
    // Declared sizes first, so that nothing is inflated for an archive over the budget.
    let mut declared = 0u64;
    for i in 0..zip.len() {
        let member = zip
            .by_index_raw(i)
            .map_err(|e| bad(format!("member {i}: {e}")))?;
        declared = declared.saturating_add(member.size());
    }
    if declared > max_bytes {
        return Err(VolumeError::TooLarge {
            format: "zip",
            what: "the archive's inflated members",
            needed: Some(declared),
            limit: max_bytes,
        });
    }
    let mut files = Vec::new();
    for i in 0..zip.len() {
        let mut member = zip
            .by_index(i)
            .map_err(|e| bad(format!("member {i}: {e}")))?;
        let path = member
            .name()
            .map_err(|e| bad(format!("member {i}: its name: {e}")))?
            .into_owned();
        if member.is_dir() || path.starts_with("__MACOSX/") {
            continue;
        }
        let size = member.size();
        // Within the budget, the size may still be more than the process can have.
        let mut data = Vec::new();
        usize::try_from(size)
            .ok()
            .and_then(|n| data.try_reserve_exact(n).ok())
            .ok_or(VolumeError::OutOfMemory {
                format: "zip",
                what: "an inflated member",
                bytes: size,
            })?;
        // One byte more than declared is enough to tell a lying header (the zip crate checks
        // this too; the bound keeps a bomb from inflating whatever it does).
        (&mut member)
            .take(size.saturating_add(1))
            .read_to_end(&mut data)
            .map_err(|e| bad(format!("{path}: {e}")))?;
        if data.len() as u64 != size {
            return Err(bad(format!(
                "{path}: {}{} bytes where its declared size is {size}",
                if data.len() as u64 > size {
                    "over "
                } else {
                    ""
                },
                data.len()
            )));
        }
        files.push((path, data));
    }
    Ok(files)
}
