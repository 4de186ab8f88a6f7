//! printmesh's volume readers, compiled on their own for fuzzing (they depend only on glam,
//! flate2, serde, thiserror and, for the DICOM module they share `VolumeError` with,
//! dicom-rs; so the fuzz build stays small and never builds burn).

#[path = "../../../src/volume/mod.rs"]
pub mod volume;
// The caps the readers use (`crate::limits`).
#[allow(dead_code)]
#[path = "../../../src/limits.rs"]
pub mod limits;

use volume::ReadOptions;

/// Options derived from the input so the frame paths of 4D files get exercised too; a small
/// byte limit keeps each run fast and within libFuzzer's memory limit.
pub fn options(data: &[u8]) -> ReadOptions {
    let frame = match data.len() % 3 {
        0 => None,
        1 => Some(0),
        _ => Some(1),
    };
    ReadOptions {
        frame,
        max_bytes: 64 << 20,
        ..ReadOptions::default()
    }
}

/// The data-file callback of the detached-header targets: serves the input itself for any
/// name, after checking that no name leaving the header's folder (absolute, a drive, `..`)
/// ever gets this far — the readers must refuse those without asking.
pub fn served(
    data: &[u8],
) -> impl FnMut(&str) -> Result<Option<Vec<u8>>, volume::VolumeError> + '_ {
    move |name: &str| {
        let b = name.as_bytes();
        let drive = b.get(1) == Some(&b':') && b.first().is_some_and(u8::is_ascii_alphabetic);
        let up = name.split(['/', '\\']).any(|part| part == "..");
        assert!(
            !name.is_empty() && !name.starts_with(['/', '\\']) && !drive && !up,
            "the reader asked the callback for {name:?}"
        );
        Ok(Some(data.to_vec()))
    }
}

/// What every successful read must allow: a summary, a label conversion attempt, and a
/// NIfTI write that reads back to the same voxels.
pub fn exercise(scan: &volume::ScanFile) {
    let _ = scan.info().to_string();
    let _ = scan.volume.to_labels();
    if let Ok(bytes) = volume::write_nifti(&scan.volume, &volume::WriteOptions::default())
        && let Ok(back) = volume::read_nifti(
            &bytes,
            &ReadOptions {
                max_bytes: 1 << 30,
                ..ReadOptions::default()
            },
        )
    {
        assert_eq!(
            back.volume.data, scan.volume.data,
            "NIfTI round trip changed the voxels"
        );
    }
}
