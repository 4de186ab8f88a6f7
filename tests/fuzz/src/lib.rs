//! printmesh's volume readers, compiled on their own for fuzzing (they depend only on glam,
//! flate2, serde and thiserror, so the fuzz build stays small).

#[path = "../../../src/volume/mod.rs"]
pub mod volume;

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
                frame: None,
                max_bytes: 1 << 30,
            },
        )
    {
        assert_eq!(
            back.volume.data, scan.volume.data,
            "NIfTI round trip changed the voxels"
        );
    }
}
