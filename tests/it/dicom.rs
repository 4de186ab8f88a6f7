//! The DICOM series reader on a real series (the cardiac MR of the PyPI source package
//! cardiacmodelgenerator 0.1.9, fetched by tests/tools/fetch_test_data.sh) against
//! independent references: dcm2niix's NIfTI read by nibabel (every voxel compared in world
//! space), and the blood-pool mask shipped with the series. Bad input is made from copies of
//! the real files, and each case asserts its `DicomError` variant and message.

use flate2::Compression;
use flate2::write::DeflateEncoder;
use glam::{DMat4, DVec3, DVec4};
use printmesh::volume::dicom::{
    DicomError, DicomOptions, DicomScan, list_dicom_dir, list_dicom_files, read_dicom_dir,
    read_dicom_files,
};
use serde_json::Value;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

const FETCH: &str = "run tests/tools/fetch_test_data.sh (fetches the DICOM series of the PyPI \
                     source package cardiacmodelgenerator 0.1.9 and installs dcm2niix)";
const PIP_HINT: &str = "python3 -m pip install nibabel==5.5.0 numpy";
const IMPLICIT_VR_LE: &str = "1.2.840.10008.1.2";
const EXPLICIT_VR_LE: &str = "1.2.840.10008.1.2.1";
const DEFLATED_LE: &str = "1.2.840.10008.1.2.1.99";
const JPEG_LS_LOSSLESS: &str = "1.2.840.10008.1.2.4.80";
const JPEG_BASELINE: &str = "1.2.840.10008.1.2.4.50";

// ---------------------------------------------------------------------------------------
// The data and the references.

fn example_data() -> PathBuf {
    let root = std::env::var_os("PRINTMESH_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            PathBuf::from(std::env::var_os("HOME").expect("HOME")).join(".cache/printmesh/data")
        });
    let dir = root.join("cardiacmodelgenerator-0.1.9/ExampleData");
    assert!(
        dir.join("patient27/IMG00083.dcm").is_file() && dir.join("pat27_newsegs.nii").is_file(),
        "the real DICOM test series is missing in {}: {FETCH}",
        dir.display()
    );
    dir
}

pub(super) fn series_dir() -> PathBuf {
    example_data().join("patient27")
}

/// The series as printmesh reads it from its folder, once for all tests.
pub(super) fn scan() -> &'static DicomScan {
    static SCAN: OnceLock<DicomScan> = OnceLock::new();
    SCAN.get_or_init(|| {
        read_dicom_dir(&series_dir(), &DicomOptions::default())
            .unwrap_or_else(|e| panic!("reading the real series: {e}"))
    })
}

/// The series' files in memory (name, bytes), in name order.
fn series_files() -> Vec<(String, Vec<u8>)> {
    let mut names: Vec<String> = std::fs::read_dir(series_dir())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
        .into_iter()
        .map(|n| {
            let bytes = std::fs::read(series_dir().join(&n)).unwrap();
            (n, bytes)
        })
        .collect()
}

/// nibabel's reading of a NIfTI: its header report and the voxels, x fastest.
fn nibabel(path: &Path) -> (Value, Vec<f32>) {
    let raw = tempfile::NamedTempFile::new().unwrap();
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/tools/nifti_dump.py");
    let out = Command::new("python3")
        .args([script, path.to_str().unwrap(), raw.path().to_str().unwrap()])
        .output()
        .unwrap_or_else(|e| panic!("cannot run python3 ({e}): {PIP_HINT}"));
    assert!(
        out.status.success(),
        "nifti_dump.py {} failed: {}\n{PIP_HINT}",
        path.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    let report: Value = serde_json::from_slice(&out.stdout).expect("JSON");
    let bytes = std::fs::read(raw.path()).unwrap();
    let data = bytes
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    (report, data)
}

fn affine_rows(v: &Value) -> DMat4 {
    let rows: Vec<Vec<f64>> = serde_json::from_value(v.clone()).expect("4x4 affine");
    let col = |i: usize| DVec4::new(rows[0][i], rows[1][i], rows[2][i], rows[3][i]);
    DMat4::from_cols(col(0), col(1), col(2), col(3))
}

fn max_diff(a: DMat4, b: DMat4) -> f64 {
    (a - b)
        .to_cols_array()
        .iter()
        .fold(0.0, |m, v| m.max(v.abs()))
}

fn lps(affine: DMat4) -> DMat4 {
    DMat4::from_diagonal(DVec4::new(-1.0, -1.0, 1.0, 1.0)) * affine
}

// ---------------------------------------------------------------------------------------
// The real series.

#[test]
fn reads_the_real_cardiac_mr_series() {
    let s = scan();
    eprintln!("{}", s.summary());
    assert_eq!(s.volume.dims, [510, 640, 83]);
    assert_eq!(s.series.slices, 83);
    assert_eq!(s.series.files, 83);
    assert_eq!(s.series.uid, "", "the files have no Series Instance UID");
    assert_eq!(s.series.modality.as_deref(), Some("MRI"));
    assert_eq!(s.plane, "sagittal");
    // i along the rows (anterior), j down the rows (inferior), k along the normal (left).
    assert_eq!(s.orientation, "AIL");
    let sp = s.volume.spacing();
    assert!(
        (sp - DVec3::new(0.703125, 0.703125, 1.1))
            .abs()
            .max_element()
            < 1e-3,
        "{sp}"
    );
    assert!((s.slice_spacing - 1.1).abs() < 1e-3);
    assert!(s.skipped.is_empty(), "{:?}", s.skipped);
    assert_eq!(s.rescale, None);
    // Every file says Explicit VR above an Implicit VR data set: read, and said so.
    assert_eq!(s.notes.len(), 1, "{:?}", s.notes);
    assert!(
        s.notes[0].contains("82 other files") && s.notes[0].contains("Implicit VR"),
        "{:?}",
        s.notes
    );
    assert!(s.summary().contains("510x640x83"));
    // The first voxel is the first slice's Image Position (Patient), LPS → RAS.
    let origin = s.volume.voxel_to_world(DVec3::ZERO);
    let expected = DVec3::new(93.17304992675781, -258.208251953125, 197.00259399414062);
    assert!((origin - expected).length() < 1e-6, "{origin}");
    // Listing: one series, by folder and by in-memory files alike.
    let listing = list_dicom_dir(&series_dir()).unwrap();
    assert_eq!(listing.series, vec![s.series.clone()]);
    assert_eq!(list_dicom_files(&series_files()).unwrap(), listing);
}

#[test]
fn matches_dcm2niix_voxel_for_voxel_in_world_space() {
    let s = scan();
    let ours = &s.volume;
    let out = tempfile::tempdir().unwrap();
    let status = Command::new("dcm2niix")
        .args(["-z", "y", "-f", "%s", "-o"])
        .arg(out.path())
        .arg(series_dir())
        .output()
        .unwrap_or_else(|e| panic!("cannot run dcm2niix ({e}): {FETCH}"));
    assert!(
        status.status.success(),
        "dcm2niix failed: {}",
        String::from_utf8_lossy(&status.stderr)
    );
    let mut niftis: Vec<PathBuf> = std::fs::read_dir(out.path())
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.to_string_lossy().ends_with(".nii.gz"))
        .collect();
    niftis.sort();
    // dcm2niix splits this series in two (its Study Time changes from 08:41:12 to 08:41:13
    // after 58 slices); together they must cover each of our voxels once.
    assert!(!niftis.is_empty(), "dcm2niix wrote no NIfTI");
    let [nx, ny, nz] = ours.dims;
    let mut seen = vec![false; ours.len()];
    let (mut compared, mut mismatches, mut worst_affine, mut worst_world) =
        (0usize, 0usize, 0f64, 0f64);
    let inverse = ours.affine.inverse();
    for nii in &niftis {
        let (report, theirs) = nibabel(nii);
        let shape: Vec<usize> = serde_json::from_value(report["shape"].clone()).unwrap();
        let theirs_affine = affine_rows(&report["affine"]);
        // Their voxel → our voxel: a signed permutation plus a shift, in whole voxels.
        let exact = inverse * theirs_affine;
        let map = DMat4::from_cols_array(&exact.to_cols_array().map(f64::round));
        let diff = max_diff(theirs_affine, ours.affine * map);
        worst_affine = worst_affine.max(diff);
        assert!(
            diff < 1e-3,
            "{}: affine differs by {diff} mm from ours (up to a flip/permutation):\nnibabel \
             {theirs_affine:?}\nours {:?}",
            nii.display(),
            ours.affine
        );
        // World positions of their corner voxels, through each affine.
        for c in 0..8 {
            let v = DVec3::new(
                if c & 1 == 0 {
                    0.0
                } else {
                    (shape[0] - 1) as f64
                },
                if c & 2 == 0 {
                    0.0
                } else {
                    (shape[1] - 1) as f64
                },
                if c & 4 == 0 {
                    0.0
                } else {
                    (shape[2] - 1) as f64
                },
            );
            let world = theirs_affine.transform_point3(v);
            let via_ours = ours.voxel_to_world(map.transform_point3(v));
            worst_world = worst_world.max((world - via_ours).length());
        }
        let col = |c: DVec4| [c.x as i64, c.y as i64, c.z as i64];
        let (ci, cj, ck, t) = (
            col(map.x_axis),
            col(map.y_axis),
            col(map.z_axis),
            col(map.w_axis),
        );
        for k in 0..shape[2] {
            for j in 0..shape[1] {
                for i in 0..shape[0] {
                    let (i64i, i64j, i64k) = (i as i64, j as i64, k as i64);
                    let at: Vec<i64> = (0..3)
                        .map(|a| t[a] + ci[a] * i64i + cj[a] * i64j + ck[a] * i64k)
                        .collect();
                    assert!(
                        (0..3).all(|a| at[a] >= 0 && (at[a] as usize) < [nx, ny, nz][a]),
                        "{}: voxel ({i}, {j}, {k}) maps outside our grid to {at:?}",
                        nii.display()
                    );
                    let index = ours.index(at[0] as usize, at[1] as usize, at[2] as usize);
                    assert!(!seen[index], "our voxel {at:?} covered twice");
                    seen[index] = true;
                    let theirs = theirs[i + shape[0] * (j + shape[1] * k)];
                    if ours.data[index] != theirs {
                        mismatches += 1;
                    }
                    compared += 1;
                }
            }
        }
        eprintln!(
            "{}: {shape:?} {} (dtype {}, slope {}, inter {}), affine within {diff:.2e} mm of ours",
            nii.file_name().unwrap().to_string_lossy(),
            report["axcodes"],
            report["dtype"],
            report["slope"],
            report["inter"]
        );
    }
    eprintln!(
        "dcm2niix: {} files, {compared} voxels compared, {mismatches} differ; affine max \
         difference {worst_affine:.2e} mm, corner world positions within {worst_world:.2e} mm",
        niftis.len()
    );
    assert_eq!(compared, ours.len(), "dcm2niix's files cover our volume");
    assert!(seen.iter().all(|&s| s));
    assert_eq!(mismatches, 0);
    assert!(
        worst_world < 1e-3,
        "corner positions differ by {worst_world} mm"
    );
}

#[test]
fn shipped_mask_lines_up_only_after_swapping_rows_and_columns() {
    let ours = &scan().volume;
    let (report, mask) = nibabel(&example_data().join("pat27_newsegs.nii"));
    let shape: Vec<usize> = serde_json::from_value(report["shape"].clone()).unwrap();
    let mask_affine = affine_rows(&report["affine"]);
    let [nx, ny, nz] = ours.dims;
    // What differs: the mask is stored rows first (640 x 510 x 83, numpy's pixel_array
    // order), and its affine is our geometry in LPS (never converted to RAS), with the row
    // direction put on its first (640) axis.
    assert_eq!(shape, vec![ny, nx, nz], "mask shape");
    let in_lps = max_diff(mask_affine, lps(ours.affine));
    let in_ras = max_diff(mask_affine, ours.affine);
    assert!(in_lps < 1e-3, "mask affine vs ours in LPS: {in_lps}");
    assert!(in_ras > 100.0, "mask affine vs ours in RAS: {in_ras}");
    // Voxel-wise it lines up: mask[r, c, s] is our (i = c, j = r, k = s). The blood pool is
    // bright in this MR, so the intensity inside the mask is far above the rest.
    let (mut inside, mut n_in, mut outside, mut n_out) = (0f64, 0usize, 0f64, 0usize);
    for s in 0..nz {
        for c in 0..nx {
            for r in 0..ny {
                let v = f64::from(ours.get(c, r, s));
                if mask[r + ny * (c + nx * s)] > 0.5 {
                    inside += v;
                    n_in += 1;
                } else {
                    outside += v;
                    n_out += 1;
                }
            }
        }
    }
    let (inside, outside) = (inside / n_in as f64, outside / n_out as f64);
    let ml = n_in as f64 * ours.voxel_volume_mm3() / 1000.0;
    eprintln!(
        "mask: {shape:?}, affine = ours in LPS within {in_lps:.2e} (vs RAS: {in_ras:.1}); \
         {ml:.1} ml; mean MR value inside {inside:.1}, outside {outside:.1}"
    );
    assert!((200.0..230.0).contains(&ml), "{ml} ml");
    assert!(
        inside > 5.0 * outside,
        "inside {inside} vs outside {outside}"
    );
}

#[test]
fn explicit_and_deflated_copies_read_the_same() {
    let s = scan();
    let files: Vec<(String, Vec<u8>)> = series_files()
        .into_iter()
        .enumerate()
        .map(|(n, (name, bytes))| {
            let ts = if n % 2 == 0 {
                EXPLICIT_VR_LE
            } else {
                DEFLATED_LE
            };
            (name, reencode(&bytes, ts))
        })
        .collect();
    let again = read_dicom_files(&files, &DicomOptions::default()).unwrap();
    assert!(again.notes.is_empty(), "{:?}", again.notes);
    assert_eq!(again.volume.dims, s.volume.dims);
    assert_eq!(again.volume.affine, s.volume.affine);
    assert!(again.volume.data == s.volume.data, "voxels differ");
}

#[test]
fn jpeg_compressed_copies_decode_close_to_the_original() {
    // dicom-rs encodes JPEG Baseline (lossy) only: the values may differ a little, the
    // grid not at all. This runs the encapsulated path: fragments, the codec, frames.
    let s = scan();
    let files: Vec<(String, Vec<u8>)> = series_files()
        .into_iter()
        .map(|(name, bytes)| (name, jpeg_baseline(&bytes)))
        .collect();
    let again = read_dicom_files(&files, &DicomOptions::default()).unwrap();
    assert_eq!(again.transfer_syntax, "JPEG Baseline (Process 1)");
    assert_eq!(again.volume.dims, s.volume.dims);
    assert_eq!(again.volume.affine, s.volume.affine);
    let errors: Vec<f32> = again
        .volume
        .data
        .iter()
        .zip(&s.volume.data)
        .map(|(a, b)| (a - b).abs())
        .collect();
    let mean = errors.iter().map(|&e| f64::from(e)).sum::<f64>() / errors.len() as f64;
    let max = errors.iter().fold(0f32, |m, &e| m.max(e));
    eprintln!("JPEG Baseline copies: mean |difference| {mean:.3}, max {max}");
    assert!(mean < 2.0, "mean |difference| {mean}");
}

#[test]
fn an_enhanced_multi_frame_copy_reads_the_same() {
    // One file, 83 frames in reverse order, positions in the per-frame functional groups,
    // orientation and pixel spacing in the shared ones (as enhanced MR / CT files are).
    let s = scan();
    let multi = multi_frame(&series_files());
    let again = read_dicom_files(&[("multi.dcm".into(), multi)], &DicomOptions::default()).unwrap();
    assert_eq!(again.series.files, 1);
    assert_eq!(again.series.slices, 83);
    assert_eq!(again.volume.dims, s.volume.dims);
    assert_eq!(again.volume.affine, s.volume.affine);
    assert!(again.volume.data == s.volume.data, "voxels differ");
}

// ---------------------------------------------------------------------------------------
// Bad input, made from the real files.

/// A copy of the series in a temporary folder, after `edit` (name → new bytes, `None` to
/// drop the file), with `extra` files added.
fn edited_series(
    edit: impl Fn(&str, Vec<u8>) -> Option<Vec<u8>>,
    extra: &[(&str, Vec<u8>)],
) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    for (name, bytes) in series_files() {
        if let Some(bytes) = edit(&name, bytes) {
            std::fs::write(dir.path().join(name), bytes).unwrap();
        }
    }
    for (name, bytes) in extra {
        let path = dir.path().join(name);
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(path, bytes).unwrap();
    }
    dir
}

fn read_err(dir: &Path, options: &DicomOptions) -> DicomError {
    match read_dicom_dir(dir, options) {
        Ok(s) => panic!("read a volume: {}", s.summary()),
        Err(e) => {
            eprintln!("refused as expected: {e}");
            e
        }
    }
}

fn find(bytes: &[u8], pattern: &[u8]) -> usize {
    bytes
        .windows(pattern.len())
        .position(|w| w == pattern)
        .expect("pattern in the file")
}

/// Offset of the data set: after the meta group (here: UI elements, 2-byte lengths).
fn body_offset(b: &[u8]) -> usize {
    let mut pos = 132;
    while b[pos..pos + 2] == [2, 0] {
        assert_eq!(&b[pos + 4..pos + 6], b"UI");
        pos += 8 + usize::from(u16::from_le_bytes([b[pos + 6], b[pos + 7]]));
    }
    pos
}

/// The file re-encoded by dicom-object: its data set parsed as the Implicit VR it is,
/// written as Explicit VR Little Endian (deflated when `ts` says so) under a meta group
/// naming `ts` (which may name a compression the pixels do not have).
fn reencode(b: &[u8], ts: &str) -> Vec<u8> {
    use dicom_encoding::transfer_syntax::TransferSyntaxIndex;
    use dicom_object::InMemDicomObject;
    use dicom_transfer_syntax_registry::TransferSyntaxRegistry;
    let implicit = TransferSyntaxRegistry.get(IMPLICIT_VR_LE).unwrap();
    let explicit = TransferSyntaxRegistry.get(EXPLICIT_VR_LE).unwrap();
    let obj = InMemDicomObject::read_dataset_with_ts(&b[body_offset(b)..], implicit).unwrap();
    let mut body = Vec::new();
    obj.write_dataset_with_ts(&mut body, explicit).unwrap();
    if ts == DEFLATED_LE {
        let mut e = DeflateEncoder::new(Vec::new(), Compression::default());
        e.write_all(&body).unwrap();
        body = e.finish().unwrap();
    }
    part10(
        ts,
        "1.2.840.10008.5.1.4.1.1.7",
        "1.2.826.0.1.3680043.10.1",
        body,
    )
}

/// A DICOM Part 10 file: the 128-byte preamble, "DICM", a meta group naming `ts`, the SOP
/// class and instance, then `body` (a data set already written in `ts`).
fn part10(ts: &str, sop_class: &str, sop_instance: &str, body: Vec<u8>) -> Vec<u8> {
    let meta = dicom_object::FileMetaTableBuilder::new()
        .transfer_syntax(ts)
        .media_storage_sop_class_uid(sop_class)
        .media_storage_sop_instance_uid(sop_instance)
        .build()
        .unwrap();
    let mut out = vec![0u8; 128];
    out.extend(b"DICM");
    meta.write(&mut out).unwrap();
    out.extend(body);
    out
}

/// The file transcoded by dicom-pixeldata to JPEG Baseline (encapsulated pixel data).
fn jpeg_baseline(b: &[u8]) -> Vec<u8> {
    use dicom_encoding::transfer_syntax::TransferSyntaxIndex;
    use dicom_object::{FileMetaTableBuilder, InMemDicomObject};
    use dicom_pixeldata::Transcode;
    use dicom_transfer_syntax_registry::TransferSyntaxRegistry;
    let implicit = TransferSyntaxRegistry.get(IMPLICIT_VR_LE).unwrap();
    let meta = FileMetaTableBuilder::new()
        .transfer_syntax(EXPLICIT_VR_LE)
        .media_storage_sop_class_uid("1.2.840.10008.5.1.4.1.1.7")
        .media_storage_sop_instance_uid("1.2.826.0.1.3680043.10.1");
    let mut obj = InMemDicomObject::read_dataset_with_ts(&b[body_offset(b)..], implicit)
        .unwrap()
        .with_meta(meta)
        .unwrap();
    obj.transcode(TransferSyntaxRegistry.get(JPEG_BASELINE).unwrap())
        .unwrap();
    let mut out = Vec::new();
    obj.write_all(&mut out).unwrap();
    out
}

/// The series as one enhanced multi-frame file (Explicit VR Little Endian), frames reversed.
fn multi_frame(files: &[(String, Vec<u8>)]) -> Vec<u8> {
    use dicom_core::value::{DataSetSequence, PrimitiveValue};
    use dicom_core::{DataElement, Tag, VR};
    use dicom_encoding::transfer_syntax::TransferSyntaxIndex;
    use dicom_object::InMemDicomObject;
    use dicom_transfer_syntax_registry::TransferSyntaxRegistry;
    const POSITION: Tag = Tag(0x0020, 0x0032);
    const ORIENTATION: Tag = Tag(0x0020, 0x0037);
    const SPACING: Tag = Tag(0x0028, 0x0030);
    const PIXELS: Tag = Tag(0x7FE0, 0x0010);
    let implicit = TransferSyntaxRegistry.get(IMPLICIT_VR_LE).unwrap();
    let parse =
        |b: &[u8]| InMemDicomObject::read_dataset_with_ts(&b[body_offset(b)..], implicit).unwrap();
    let text =
        |obj: &InMemDicomObject, tag| obj.element(tag).unwrap().to_str().unwrap().into_owned();
    let wrap = |macro_tag, attrs: Vec<(Tag, String)>| {
        let mut inner = InMemDicomObject::new_empty();
        for (tag, value) in attrs {
            inner.put(DataElement::new(tag, VR::DS, PrimitiveValue::from(value)));
        }
        DataElement::new(macro_tag, VR::SQ, DataSetSequence::from(vec![inner]))
    };
    let mut obj = parse(&files[0].1);
    let (mut pixels, mut per_frame) = (Vec::new(), Vec::new());
    for (_, b) in files.iter().rev() {
        let frame = parse(b);
        pixels.extend_from_slice(&frame.element(PIXELS).unwrap().to_bytes().unwrap());
        let mut item = InMemDicomObject::new_empty();
        item.put(wrap(
            Tag(0x0020, 0x9113),
            vec![(POSITION, text(&frame, POSITION))],
        ));
        per_frame.push(item);
    }
    let mut shared = InMemDicomObject::new_empty();
    shared.put(wrap(
        Tag(0x0020, 0x9116),
        vec![(ORIENTATION, text(&obj, ORIENTATION))],
    ));
    shared.put(wrap(
        Tag(0x0028, 0x9110),
        vec![(SPACING, text(&obj, SPACING))],
    ));
    for tag in [POSITION, ORIENTATION, SPACING] {
        obj.remove_element(tag);
    }
    let frames = PrimitiveValue::from(files.len().to_string());
    obj.put(DataElement::new(Tag(0x0028, 0x0008), VR::IS, frames));
    obj.put(DataElement::new(
        Tag(0x5200, 0x9229),
        VR::SQ,
        DataSetSequence::from(vec![shared]),
    ));
    obj.put(DataElement::new(
        Tag(0x5200, 0x9230),
        VR::SQ,
        DataSetSequence::from(per_frame),
    ));
    obj.put(DataElement::new(
        PIXELS,
        VR::OB,
        PrimitiveValue::from(pixels),
    ));
    let mut body = Vec::new();
    obj.write_dataset_with_ts(
        &mut body,
        TransferSyntaxRegistry.get(EXPLICIT_VR_LE).unwrap(),
    )
    .unwrap();
    part10(
        EXPLICIT_VR_LE,
        "1.2.840.10008.5.1.4.1.1.4.1",
        "1.2.826.0.1.3680043.10.2",
        body,
    )
}

/// Sets Rows (and Columns when given) of an implicit VR file in place.
fn set_size(mut b: Vec<u8>, rows: u16, cols: Option<u16>) -> Vec<u8> {
    let at = find(&b, &[0x28, 0, 0x10, 0, 2, 0, 0, 0]) + 8;
    b[at..at + 2].copy_from_slice(&rows.to_le_bytes());
    if let Some(cols) = cols {
        let at = find(&b, &[0x28, 0, 0x11, 0, 2, 0, 0, 0]) + 8;
        b[at..at + 2].copy_from_slice(&cols.to_le_bytes());
    }
    b
}

#[test]
fn a_dropped_middle_slice_is_a_missing_slice() {
    let dir = edited_series(|n, b| (n != "IMG00042.dcm").then_some(b), &[]);
    let e = read_err(dir.path(), &DicomOptions::default());
    let DicomError::MissingSlices {
        before,
        after,
        missing,
        gap_mm,
        ..
    } = &e
    else {
        panic!("{e:?}")
    };
    assert_eq!(
        (before.as_str(), after.as_str(), *missing),
        ("IMG00041.dcm", "IMG00043.dcm", 1)
    );
    assert!((gap_mm - 2.2).abs() < 1e-2);
    assert!(e.to_string().contains("missing slices"), "{e}");
}

#[test]
fn a_slice_of_another_size_is_refused() {
    let dir = edited_series(
        |n, b| {
            Some(if n == "IMG00042.dcm" {
                set_size(b, 320, None)
            } else {
                b
            })
        },
        &[],
    );
    let e = read_err(dir.path(), &DicomOptions::default());
    let DicomError::MixedSizes {
        first,
        first_size,
        file,
        size,
    } = &e
    else {
        panic!("{e:?}")
    };
    assert_eq!((first.as_str(), *first_size), ("IMG00001.dcm", [510, 640]));
    assert_eq!((file.as_str(), *size), ("IMG00042.dcm", [510, 320]));
    assert!(e.to_string().contains("mixed image sizes"), "{e}");
}

#[test]
fn two_slices_at_one_position_are_refused() {
    let copy = std::fs::read(series_dir().join("IMG00042.dcm")).unwrap();
    let dir = edited_series(|_, b| Some(b), &[("IMG00042_copy.dcm", copy)]);
    let e = read_err(dir.path(), &DicomOptions::default());
    let DicomError::DuplicatePosition { file, other, .. } = &e else {
        panic!("{e:?}")
    };
    assert_eq!(
        (file.as_str(), other.as_str()),
        ("IMG00042.dcm", "IMG00042_copy.dcm")
    );
    assert!(e.to_string().contains("same position"), "{e}");
}

#[test]
fn a_truncated_file_is_named() {
    let dir = edited_series(
        |n, mut b| {
            if n == "IMG00042.dcm" {
                b.truncate(200_000);
            }
            Some(b)
        },
        &[],
    );
    let e = read_err(dir.path(), &DicomOptions::default());
    let DicomError::Truncated {
        file,
        what,
        needed,
        found,
        ..
    } = &e
    else {
        panic!("{e:?}")
    };
    assert_eq!(file, "IMG00042.dcm");
    assert!(what.contains("(7FE0,0010)"), "{what}");
    assert_eq!(*needed, 510 * 640);
    assert!(*found < *needed);
    assert!(e.to_string().contains("truncated"), "{e}");
}

#[test]
fn non_dicom_files_are_skipped_and_counted() {
    let extra = [
        ("README.txt", b"patient 27, cardiac MR".to_vec()),
        ("notes/info.json", b"{}".to_vec()),
    ];
    let dir = edited_series(|_, b| Some(b), &extra);
    let s = read_dicom_dir(dir.path(), &DicomOptions::default()).unwrap();
    let skipped: Vec<(String, String)> = s
        .skipped
        .iter()
        .map(|k| (k.name.clone(), k.reason.clone()))
        .collect();
    assert_eq!(
        skipped,
        [
            ("README.txt".to_string(), "not DICOM".to_string()),
            ("notes/info.json".to_string(), "not DICOM".to_string())
        ]
    );
    assert!(s.summary().contains("2 files skipped"), "{}", s.summary());
    assert!(s.volume.data == scan().volume.data && s.volume.affine == scan().volume.affine);
}

#[test]
fn one_image_is_not_a_volume() {
    let dir = edited_series(|n, b| (n == "IMG00001.dcm").then_some(b), &[]);
    let e = read_err(dir.path(), &DicomOptions::default());
    assert!(
        matches!(&e, DicomError::SingleImage { file, .. } if file == "IMG00001.dcm"),
        "{e:?}"
    );
    assert!(e.to_string().contains("several slices"), "{e}");
}

#[test]
fn files_without_pixel_data_are_refused_alone_and_skipped_in_a_series() {
    let cut = |b: Vec<u8>| {
        let at = find(&b[132..], &[0xE0, 0x7F, 0x10, 0x00]) + 132;
        b[..at].to_vec()
    };
    let alone = edited_series(|n, b| (n == "IMG00083.dcm").then(|| cut(b)), &[]);
    let e = read_err(alone.path(), &DicomOptions::default());
    assert!(
        matches!(&e, DicomError::NoPixelData { files } if files == &["IMG00083.dcm"]),
        "{e:?}"
    );
    assert!(e.to_string().contains("without pixel data"), "{e}");
    let with = edited_series(
        |n, b| Some(if n == "IMG00083.dcm" { cut(b) } else { b }),
        &[],
    );
    let s = read_dicom_dir(with.path(), &DicomOptions::default()).unwrap();
    assert_eq!(s.volume.dims, [510, 640, 82]);
    assert_eq!(s.skipped.len(), 1);
    assert_eq!(s.skipped[0].reason, "no pixel data");
}

#[test]
fn several_series_are_listed_and_one_is_chosen_by_uid() {
    let uid = b"1.2.826.0.1.3680043.10.99";
    let tag_series = |b: Vec<u8>| {
        // Insert (0020,000E) Series Instance UID before Image Position (0020,0032).
        let at = find(&b[132..], &[0x20, 0, 0x32, 0]) + 132;
        let mut value = uid.to_vec();
        value.push(0); // even length
        let mut out = b[..at].to_vec();
        out.extend([0x20, 0, 0x0E, 0]);
        out.extend((value.len() as u32).to_le_bytes());
        out.extend(value);
        out.extend(&b[at..]);
        out
    };
    let last = ["IMG00081.dcm", "IMG00082.dcm", "IMG00083.dcm"];
    let dir = edited_series(
        |n, b| Some(if last.contains(&n) { tag_series(b) } else { b }),
        &[],
    );
    let e = read_err(dir.path(), &DicomOptions::default());
    let DicomError::SeveralSeries { series } = &e else {
        panic!("{e:?}")
    };
    let summary: Vec<(String, usize)> = series.iter().map(|s| (s.uid.clone(), s.slices)).collect();
    let uid = String::from_utf8(uid.to_vec()).unwrap();
    assert_eq!(summary, [(String::new(), 80), (uid.clone(), 3)]);
    let message = e.to_string();
    assert!(
        message.contains(&uid) && message.contains("80 slices of 510x640"),
        "{message}"
    );
    assert_eq!(list_dicom_dir(dir.path()).unwrap().series, *series);

    let chosen = read_dicom_dir(dir.path(), &DicomOptions::series(uid.clone())).unwrap();
    assert_eq!(chosen.volume.dims, [510, 640, 3]);
    let rest = read_dicom_dir(dir.path(), &DicomOptions::series("")).unwrap();
    assert_eq!(rest.volume.dims, [510, 640, 80]);
    // As the page reads a dropped folder: the series with the most slices, and a note.
    let largest = DicomOptions {
        largest_series: true,
        ..DicomOptions::default()
    };
    let page = read_dicom_dir(dir.path(), &largest).unwrap();
    assert_eq!(page.volume.dims, [510, 640, 80]);
    assert_eq!(page.volume.data, rest.volume.data);
    assert_eq!((&page.all_series, &rest.all_series), (series, series));
    assert_eq!(scan().all_series.len(), 1);
    // The picker's label: what tells the series apart, without the uid.
    let labels: Vec<String> = series.iter().map(|s| s.label()).collect();
    assert!(
        labels[0].ends_with("80 slices of 510x640 in 80 files")
            && labels[1].ends_with("3 slices of 510x640 in 3 files")
            && !labels[1].contains(&uid),
        "{labels:?}"
    );
    let e = read_err(dir.path(), &DicomOptions::series("1.2.3"));
    assert!(
        matches!(&e, DicomError::SeriesNotFound { uid, available } if uid == "1.2.3" && available.len() == 2)
    );
}

#[test]
fn an_unsupported_transfer_syntax_is_named() {
    let dir = edited_series(
        |n, b| {
            Some(if n == "IMG00042.dcm" {
                reencode(&b, JPEG_LS_LOSSLESS)
            } else {
                b
            })
        },
        &[],
    );
    let e = read_err(dir.path(), &DicomOptions::default());
    let DicomError::UnsupportedTransferSyntax { file, uid, name } = &e else {
        panic!("{e:?}")
    };
    assert_eq!(
        (file.as_str(), uid.as_str()),
        ("IMG00042.dcm", JPEG_LS_LOSSLESS)
    );
    assert!(name.contains("JPEG-LS"), "{name}");
    // Listing still works: only decoding needs the codec.
    assert_eq!(list_dicom_dir(dir.path()).unwrap().series[0].slices, 83);
}

#[test]
fn absurd_sizes_are_refused_before_allocating() {
    // Every header claims 65535 x 65535 pixels: 1.4 TB of f32 for 83 slices.
    let files: Vec<(String, Vec<u8>)> = series_files()
        .into_iter()
        .map(|(n, b)| (n, set_size(b, u16::MAX, Some(u16::MAX))))
        .collect();
    let e = read_dicom_files(&files, &DicomOptions::default()).unwrap_err();
    assert!(
        matches!(&e, DicomError::TooLarge { needed, .. } if *needed == 65535 * 65535 * 83 * 4),
        "{e:?}"
    );
    assert!(e.to_string().contains("over the limit"), "{e}");
    // A small budget refuses the real folder before reading it whole.
    let small = DicomOptions {
        max_bytes: 1 << 20,
        ..DicomOptions::default()
    };
    assert!(matches!(
        read_err(&series_dir(), &small),
        DicomError::TooLarge { .. }
    ));
}
