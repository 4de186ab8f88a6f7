//! Scans in a .zip, as PACS viewers and CD exports give them: archives written by Python's
//! `zipfile` (an independent writer) around the real DICOM series and a NIfTI, read by
//! `read_volume_path` and compared with reading the same files unzipped; broken and hostile
//! archives get their named error.

use super::common::{path_str, run_tool};
use super::dicom::{scan, series_dir};
use glam::DMat4;
use printmesh::volume::archive::unzip;
use printmesh::volume::{
    ReadOptions, Volume, VolumeError, read_volume_files, read_volume_path, write_nifti_path,
};
use std::path::Path;

/// Zips the tree under `src` into `out` with Python's zipfile: folders as their own entries,
/// files in sorted order, deflated or stored.
const ZIP_PY: &str = r#"
import os, sys, zipfile
src, out, method = sys.argv[1:]
mode = zipfile.ZIP_DEFLATED if method == "deflate" else zipfile.ZIP_STORED
with zipfile.ZipFile(out, "w", mode) as z:
    for root, dirs, files in os.walk(src):
        dirs.sort()
        rel = os.path.relpath(root, src)
        if rel != ".":
            z.write(root, rel + "/")
        for f in sorted(files):
            p = os.path.join(root, f)
            z.write(p, os.path.relpath(p, src))
"#;

fn python_zip(src: &Path, out: &Path, method: &str) {
    run_tool(
        "python3",
        &["-c", ZIP_PY, path_str(src), path_str(out), method],
        "python3 (standard library only)",
    );
}

/// A copy of the real series inside `export/STUDY1/` of a folder, with a README beside it
/// and a macOS resource fork, as a user's export folder looks.
fn export_tree() -> tempfile::TempDir {
    let tree = tempfile::tempdir().unwrap();
    let series = tree.path().join("export/STUDY1");
    std::fs::create_dir_all(&series).unwrap();
    for entry in std::fs::read_dir(series_dir()).unwrap() {
        let entry = entry.unwrap();
        std::fs::copy(entry.path(), series.join(entry.file_name())).unwrap();
    }
    std::fs::write(
        tree.path().join("export/README.txt"),
        "exported by a viewer\n",
    )
    .unwrap();
    let fork = tree.path().join("__MACOSX/export/STUDY1");
    std::fs::create_dir_all(&fork).unwrap();
    std::fs::write(fork.join("._IMG00001.dcm"), [0u8, 5, 22, 7]).unwrap();
    tree
}

#[test]
fn a_zipped_dicom_series_reads_as_its_folder() {
    let tree = export_tree();
    let zip = tempfile::tempdir().unwrap();
    let folder = scan();
    for method in ["deflate", "store"] {
        let path = zip.path().join(format!("series_{method}.zip"));
        python_zip(tree.path(), &path, method);
        let read = read_volume_path(&path, &ReadOptions::default())
            .unwrap_or_else(|e| panic!("{method}: {e}"));
        assert_eq!(read.format, "DICOM");
        assert_eq!(read.volume.dims, folder.volume.dims, "{method}");
        assert_eq!(read.volume.affine, folder.volume.affine, "{method}");
        assert!(
            read.volume.data == folder.volume.data,
            "{method}: voxels differ"
        );
        // The README is skipped as not DICOM; the resource fork is not even listed.
        let notes = read.notes.join("\n");
        assert!(
            notes.contains("1 files skipped: export/README.txt")
                && notes.contains(&format!("read from series_{method}.zip (84 files)")),
            "{notes}"
        );
    }
}

#[test]
fn a_zipped_nifti_and_a_header_pair_read_as_the_files() {
    let dir = tempfile::tempdir().unwrap();
    let tree = dir.path().join("tree");
    std::fs::create_dir_all(tree.join("scans")).unwrap();
    let vol = Volume {
        dims: [5, 4, 3],
        data: (0..60).map(|i| i as f32 * 0.5 - 7.0).collect(),
        affine: DMat4::from_cols_array(&[
            -0.8, 0.0, 0.0, 0.0, 0.0, -0.8, 0.0, 0.0, 0.0, 0.0, 1.5, 0.0, 10.0, 20.0, -5.0, 1.0,
        ]),
    };
    let nifti = tree.join("scans/ct.nii.gz");
    write_nifti_path(&nifti, &vol).unwrap();
    let zip = dir.path().join("ct.zip");
    python_zip(&tree, &zip, "deflate");
    let direct = read_volume_path(&nifti, &ReadOptions::default()).unwrap();
    let zipped = read_volume_path(&zip, &ReadOptions::default()).unwrap();
    assert_eq!(zipped.volume, direct.volume);
    assert_eq!(zipped.format, "NIfTI-1");

    // A MetaImage header and its data file, found by name inside the archive.
    std::fs::remove_file(&nifti).unwrap();
    let raw: Vec<u8> = vol.data.iter().flat_map(|v| v.to_le_bytes()).collect();
    std::fs::write(tree.join("scans/ct.raw"), raw).unwrap();
    std::fs::write(
        tree.join("scans/ct.mhd"),
        "ObjectType = Image\nNDims = 3\nDimSize = 5 4 3\nElementType = MET_FLOAT\n\
         ElementSpacing = 0.8 0.8 1.5\nElementDataFile = ct.raw\n",
    )
    .unwrap();
    let pair = dir.path().join("pair.zip");
    python_zip(&tree, &pair, "store");
    let read = read_volume_path(&pair, &ReadOptions::default()).unwrap();
    assert_eq!(read.format, "MetaImage");
    assert_eq!(read.volume.data, vol.data);
}

fn archive_message(e: VolumeError) -> String {
    match e {
        VolumeError::Archive { ref message, .. } => message.clone(),
        other => panic!("not an archive error: {other:?}"),
    }
}

#[test]
fn broken_and_hostile_archives_are_refused_by_name() {
    let tree = export_tree();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("series.zip");
    python_zip(tree.path(), &path, "deflate");
    let bytes = std::fs::read(&path).unwrap();

    // Cut short: the central directory at the end is gone.
    let cut = dir.path().join("cut.zip");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let e = read_volume_path(&cut, &ReadOptions::default()).unwrap_err();
    eprintln!("{e}");
    assert!(e.to_string().starts_with("cut.zip: zip archive: "), "{e}");
    archive_message(e);

    // Inflated members over the budget: refused before inflating anything.
    let small = ReadOptions {
        max_bytes: 1 << 20,
        ..ReadOptions::default()
    };
    let e = read_volume_path(&path, &small).unwrap_err();
    assert!(
        matches!(e, VolumeError::TooLarge { format: "zip", needed: Some(n), .. } if n > 20 << 20),
        "{e:?}"
    );

    // A flipped byte inside a member's deflated data: the CRC (or the inflater) says so.
    // An LCG's high bytes: deflate cannot shrink them, so the data is ~4000 bytes long.
    let noise: Vec<u8> = (0..4000u32)
        .scan(1u32, |x, _| {
            *x = x.wrapping_mul(1_103_515_245).wrapping_add(12_345);
            Some((*x >> 16) as u8)
        })
        .collect();
    let mut corrupt = python_member(&noise, "deflate");
    // Past the 30-byte local header and the name, well inside the deflated data.
    corrupt[30 + 5 + 400] ^= 0x55;
    let e = unzip("corrupt.zip", &corrupt, u64::MAX).unwrap_err();
    assert!(archive_message(e).contains("a.txt"));

    // A stored member whose header declares fewer bytes than it holds (the central directory
    // and the local header agree): refused at the declared size, naming the member.
    let mut lying = python_member(&[7u8; 1000], "store");
    for at in find_all(&lying, &1000u32.to_le_bytes()) {
        // Only the uncompressed-size fields: 4 bytes after each compressed-size field.
        if lying[at - 4..at] == 1000u32.to_le_bytes() {
            lying[at..at + 4].copy_from_slice(&100u32.to_le_bytes());
        }
    }
    let message = archive_message(unzip("lying.zip", &lying, u64::MAX).unwrap_err());
    assert!(
        message.contains("a.txt") && message.contains("declared"),
        "{message}"
    );

    // Two scans and no header: which one is meant is not guessed.
    let two = dir.path().join("two");
    std::fs::create_dir_all(&two).unwrap();
    let vol = Volume {
        dims: [2, 2, 2],
        data: vec![1.0; 8],
        affine: DMat4::IDENTITY,
    };
    write_nifti_path(two.join("a.nii.gz"), &vol).unwrap();
    write_nifti_path(two.join("b.nii.gz"), &vol).unwrap();
    let two_zip = dir.path().join("two.zip");
    python_zip(&two, &two_zip, "deflate");
    let e = read_volume_path(&two_zip, &ReadOptions::default()).unwrap_err();
    assert!(archive_message(e).contains("2 files, none of them DICOM"));
    let e = read_volume_files("nothing", Vec::new(), &ReadOptions::default()).unwrap_err();
    assert!(archive_message(e).contains("no files"));
}

/// A zip of one member `a.txt` holding `data`, written by Python.
fn python_member(data: &[u8], method: &str) -> Vec<u8> {
    let dir = tempfile::tempdir().unwrap();
    let tree = dir.path().join("tree");
    std::fs::create_dir_all(&tree).unwrap();
    std::fs::write(tree.join("a.txt"), data).unwrap();
    let out = dir.path().join("one.zip");
    python_zip(&tree, &out, method);
    std::fs::read(out).unwrap()
}

fn find_all(haystack: &[u8], needle: &[u8]) -> Vec<usize> {
    (0..=haystack.len() - needle.len())
        .filter(|&i| &haystack[i..i + needle.len()] == needle)
        .collect()
}
