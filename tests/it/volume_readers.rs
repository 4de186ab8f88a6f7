//! The volume readers and the NIfTI writer against independent tools: nibabel (its bundled
//! real files and files it writes), SimpleITK and pynrrd (NRRD / MetaImage fixtures written
//! here, and MetaImage files SimpleITK writes), and nifti_tool (our written files). Every bad
//! input gets a test asserting its `VolumeError` variant. A missing tool fails the test with
//! the command that installs it.

use flate2::Compression;
use flate2::write::{GzEncoder, ZlibEncoder};
use glam::{DMat3, DMat4, DVec3, DVec4};
use printmesh::volume::metaimage::{read_metaimage, read_metaimage_path, read_metaimage_with};
use printmesh::volume::nrrd::read_nrrd;
use printmesh::volume::{
    ByteOrder, ReadOptions, ScanFile, Volume, VolumeError, WriteOptions, read_labels_path,
    read_nifti, read_volume, read_volume_path, read_volume_with, write_nifti, write_nifti_path,
};
use serde_json::Value;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;

const PIP_HINT: &str = "install the independent readers: python3 -m pip install nibabel==5.5.0 pynrrd==1.1.3 SimpleITK==2.5.8";
const NIFTI_TOOL_HINT: &str = "install nifti_tool: apt-get install -y nifti-bin";

// ---------------------------------------------------------------------------------------
// Helpers.

fn report(args: &[&str]) -> Value {
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/tools/nibabel_report.py");
    let out = Command::new("python3")
        .arg(script)
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("cannot run python3 ({e}): {PIP_HINT}"));
    assert!(
        out.status.success(),
        "nibabel_report.py {} failed:\n{}\n{PIP_HINT}",
        args.join(" "),
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "nibabel_report.py printed no JSON ({e}): {}",
            String::from_utf8_lossy(&out.stdout)
        )
    })
}

fn nibabel_data() -> PathBuf {
    let dir = PathBuf::from(report(&["datadir"])["datadir"].as_str().expect("datadir"));
    assert!(
        dir.join("anatomical.nii").is_file(),
        "nibabel's test data is missing in {}: {PIP_HINT}",
        dir.display()
    );
    dir
}

fn path_str(p: &Path) -> &str {
    p.to_str().expect("UTF-8 path")
}

fn affine_rows(v: &Value) -> DMat4 {
    let rows: Vec<Vec<f64>> = serde_json::from_value(v.clone()).expect("4x4 affine");
    let r = |i: usize| DVec4::new(rows[0][i], rows[1][i], rows[2][i], rows[3][i]);
    DMat4::from_cols(r(0), r(1), r(2), r(3))
}

fn max_diff(a: DMat4, b: DMat4) -> f64 {
    (a - b)
        .to_cols_array()
        .iter()
        .fold(0.0, |m, v| m.max(v.abs()))
}

fn weighted_sum(v: &Volume<f32>) -> (f64, f64, f64) {
    let [nx, ny, nz] = v.dims;
    let (mut sum, mut wsum, mut abs) = (0.0, 0.0, 0.0);
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                let x = f64::from(v.get(i, j, k));
                sum += x;
                abs += x.abs();
                wsum += x * ((i + 3 * j + 7 * k) % 17 + 1) as f64;
            }
        }
    }
    (sum, wsum, abs)
}

/// Corners, centre and a few scattered voxels of a grid.
fn probe_indices(dims: [usize; 3]) -> Vec<[usize; 3]> {
    let [nx, ny, nz] = dims;
    let mut out = vec![
        [0, 0, 0],
        [nx - 1, ny - 1, nz - 1],
        [nx / 2, ny / 2, nz / 2],
        [nx - 1, 0, nz / 3],
        [0, ny - 1, nz - 1],
    ];
    for s in 1..8usize {
        out.push([(s * 7919) % nx, (s * 104_729) % ny, (s * 1_299_709) % nz]);
    }
    out
}

fn index_args(indices: &[[usize; 3]]) -> Vec<String> {
    indices
        .iter()
        .flat_map(|[i, j, k]| ["--index".to_string(), format!("{i},{j},{k}")])
        .collect()
}

/// Compares the voxel statistics a tool printed (sum, wsum, min, max, values) with ours.
fn assert_same_voxels(what: &str, vol: &Volume<f32>, rep: &Value) {
    let (sum, wsum, abs) = weighted_sum(vol);
    let tol = 1e-6 * abs.max(1.0);
    let nsum = rep["sum"].as_f64().unwrap();
    let nwsum = rep["wsum"].as_f64().unwrap();
    assert!((sum - nsum).abs() <= tol, "{what}: sum {sum} vs {nsum}");
    assert!(
        (wsum - nwsum).abs() <= 17.0 * tol,
        "{what}: weighted sum {wsum} vs {nwsum}"
    );
    let (lo, hi) = vol
        .data
        .iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(l, h), &x| {
            (l.min(x), h.max(x))
        });
    assert_eq!(lo, rep["min"].as_f64().unwrap() as f32, "{what}: min");
    assert_eq!(hi, rep["max"].as_f64().unwrap() as f32, "{what}: max");
    for v in rep["values"].as_array().unwrap() {
        let idx: Vec<f64> = serde_json::from_value(v.clone()).unwrap();
        let (i, j, k) = (idx[0] as usize, idx[1] as usize, idx[2] as usize);
        assert_eq!(
            vol.get(i, j, k),
            idx[3] as f32,
            "{what}: voxel ({i}, {j}, {k})"
        );
    }
}

/// Reads a NIfTI with printmesh and with nibabel, and compares everything nibabel reports.
fn check_against_nibabel(path: &Path, frame: Option<usize>) -> ScanFile {
    let opts = ReadOptions {
        frame,
        ..ReadOptions::default()
    };
    let scan = read_volume_path(path, &opts).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut args = vec!["nifti".to_string(), path_str(path).to_string()];
    if let Some(f) = frame {
        args.extend(["--frame".to_string(), f.to_string()]);
    }
    args.extend(index_args(&probe_indices(scan.volume.dims)));
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let rep = report(&args);
    let name = path.file_name().unwrap().to_string_lossy().into_owned();
    let shape: Vec<usize> = serde_json::from_value(rep["shape"].clone()).unwrap();
    assert_eq!(scan.shape, shape, "{name}: shape");
    assert_eq!(
        scan.datatype.name(),
        rep["dtype"].as_str().unwrap(),
        "{name}: dtype"
    );
    let diff = max_diff(scan.volume.affine, affine_rows(&rep["affine"]));
    assert!(
        diff <= 1e-5,
        "{name}: affine differs by {diff}:\n{:?}\nnibabel {}",
        scan.volume.affine,
        rep["affine"]
    );
    assert_eq!(
        scan.volume.orientation_code(),
        rep["axcodes"].as_str().unwrap(),
        "{name}: aff2axcodes"
    );
    assert_same_voxels(&name, &scan.volume, &rep);
    assert_eq!(
        scan.value_range,
        (
            rep["min"].as_f64().unwrap() as f32,
            rep["max"].as_f64().unwrap() as f32
        )
    );
    let info = scan.info();
    assert_eq!(info.orientation, rep["axcodes"].as_str().unwrap());
    eprintln!(
        "{name}: matches nibabel ({}, {}, {}, {})",
        scan.format, scan.datatype, info.orientation, scan.geometry
    );
    scan
}

fn gzip(bytes: &[u8]) -> Vec<u8> {
    let mut e = GzEncoder::new(Vec::new(), Compression::default());
    e.write_all(bytes).unwrap();
    e.finish().unwrap()
}

fn zlib(bytes: &[u8]) -> Vec<u8> {
    let mut e = ZlibEncoder::new(Vec::new(), Compression::default());
    e.write_all(bytes).unwrap();
    e.finish().unwrap()
}

fn rotation(axis: DVec3, angle: f64) -> DMat3 {
    DMat3::from_axis_angle(axis.normalize(), angle)
}

fn affine_of(m: DMat3, origin: DVec3) -> DMat4 {
    DMat4::from_cols(
        m.x_axis.extend(0.0),
        m.y_axis.extend(0.0),
        m.z_axis.extend(0.0),
        origin.extend(1.0),
    )
}

/// v(i, j, k) = i + 10 j + 100 k (+ 1000 · frame): exact in every type used here.
fn ramp(dims: [usize; 3], frame: usize) -> Vec<f64> {
    let mut out = Vec::new();
    for k in 0..dims[2] {
        for j in 0..dims[1] {
            for i in 0..dims[0] {
                out.push((i + 10 * j + 100 * k + 1000 * frame) as f64);
            }
        }
    }
    out
}

/// Encodes values as a NRRD / MetaImage type name, in the given byte order.
fn encode(values: &[f64], ty: &str, big: bool) -> Vec<u8> {
    let mut out = Vec::new();
    macro_rules! put {
        ($t:ty) => {
            for &v in values {
                let x = v as $t;
                out.extend_from_slice(&if big {
                    x.to_be_bytes()
                } else {
                    x.to_le_bytes()
                });
            }
        };
    }
    match ty {
        "uchar" | "MET_UCHAR" => put!(u8),
        "signed char" | "MET_CHAR" => put!(i8),
        "short" | "MET_SHORT" => put!(i16),
        "ushort" | "MET_USHORT" => put!(u16),
        "int" | "MET_INT" => put!(i32),
        "uint" | "MET_UINT" => put!(u32),
        "float" | "MET_FLOAT" => put!(f32),
        "double" | "MET_DOUBLE" => put!(f64),
        other => panic!("no encoder for {other}"),
    }
    out
}

fn ras_from(space_flip: [f64; 2], m: DMat3, origin: DVec3) -> DMat4 {
    let f = DMat3::from_diagonal(DVec3::new(space_flip[0], space_flip[1], 1.0));
    affine_of(f * m, f * origin)
}

fn vec_text(v: DVec3) -> String {
    format!("({:.17},{:.17},{:.17})", v.x, v.y, v.z)
}

fn tempdir() -> tempfile::TempDir {
    tempfile::tempdir().expect("temporary folder")
}

/// `ramp` as the f32 voxels a reader returns.
fn ramp_f32(dims: [usize; 3], frame: usize) -> Vec<f32> {
    ramp(dims, frame).iter().map(|&v| v as f32).collect()
}

/// What a refused input must give: the variant (and, where it matters, a word of the message).
type Check<'a> = &'a dyn Fn(&VolumeError) -> bool;

/// Bad inputs, each as (what it is, what reading it gave, the refusal it must be).
fn assert_refusals(cases: &[(&str, Result<ScanFile, VolumeError>, Check)]) {
    for (what, result, is) in cases {
        match result {
            Ok(_) => panic!("{what}: a bad file must be refused"),
            Err(err) => assert!(is(err), "{what}: {err}"),
        }
    }
}

// ---------------------------------------------------------------------------------------
// NIfTI against nibabel.

#[test]
fn nibabel_bundled_files_match_nibabel() {
    let dir = nibabel_data();
    let cases: &[(&str, Option<usize>, &str)] = &[
        ("anatomical.nii", None, "NIfTI-1"),
        ("example4d.nii.gz", Some(0), "NIfTI-1"),
        ("example4d.nii.gz", Some(1), "NIfTI-1"),
        ("example_nifti2.nii.gz", Some(1), "NIfTI-2"),
        ("functional.nii", Some(7), "NIfTI-1"),
        ("reoriented_anat_moved.nii", None, "NIfTI-1"),
        ("standard.nii.gz", None, "NIfTI-1"),
    ];
    for &(name, frame, format) in cases {
        let scan = check_against_nibabel(&dir.join(name), frame);
        assert_eq!(scan.format, format, "{name}");
        assert_eq!(scan.frame, frame, "{name}");
        assert_eq!(scan.compression.is_some(), name.ends_with(".gz"), "{name}");
    }
    // resampled_anat_moved.nii holds NaN outside the resampled field of view: refused, with
    // nibabel's count and first voxel (x fastest).
    let path = dir.join("resampled_anat_moved.nii");
    let rep = report(&["nifti", path_str(&path)]);
    let err = read_volume_path(&path, &ReadOptions::default()).unwrap_err();
    let VolumeError::NonFinite {
        count, first_index, ..
    } = err
    else {
        panic!("{err}")
    };
    assert_eq!(count as u64, rep["nonfinite"].as_u64().unwrap());
    let first: [usize; 3] = serde_json::from_value(rep["first_nonfinite"].clone()).unwrap();
    assert_eq!(first_index, first);

    let anat = read_volume_path(dir.join("anatomical.nii"), &ReadOptions::default()).unwrap();
    assert_eq!(
        anat.byte_order,
        ByteOrder::Big,
        "anatomical.nii is big-endian"
    );
    let func = read_volume_path(dir.join("functional.nii"), &ReadOptions::frame(0)).unwrap();
    let (slope, inter) = func.scaling.expect("functional.nii is scaled");
    assert!(
        (slope - 0.075_406_968_593_597_41).abs() < 1e-12 && (inter - 3_100.761_718_75).abs() < 1e-9
    );
}

#[test]
fn nibabel_written_fixtures_match_nibabel() {
    let dir = tempdir();
    let files: Vec<String> =
        serde_json::from_value(report(&["fixtures", path_str(dir.path())])).unwrap();
    assert!(files.len() >= 20, "{files:?}");
    for file in &files {
        let path = Path::new(file);
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        let frame = name.contains("4d").then_some(1);
        let scan = check_against_nibabel(path, frame);
        match name.as_str() {
            "qform_only.nii" => {
                assert!(scan.geometry.starts_with("qform"), "{}", scan.geometry);
                assert!(scan.volume.is_mirroring(), "qfac = -1 mirrors");
            }
            "no_xform.nii" => assert!(scan.geometry.starts_with("pixdim"), "{}", scan.geometry),
            "scaled.nii" => assert_eq!(scan.scaling, Some((0.25, -12.5))),
            "slope_zero.nii" | "slope_nan.nii" => {
                assert_eq!(scan.scaling, None, "{name}: unscaled")
            }
            "big_endian_int32.nii.gz" => assert_eq!(scan.byte_order, ByteOrder::Big),
            "nifti2_big_float64.nii" => {
                assert_eq!((scan.format, scan.byte_order), ("NIfTI-2", ByteOrder::Big));
            }
            _ => {}
        }
    }
}

#[test]
fn four_d_files_need_a_frame_in_range() {
    let dir = nibabel_data();
    let bytes = std::fs::read(dir.join("example4d.nii.gz")).unwrap();
    let read = |opts: &ReadOptions| read_volume("example4d.nii.gz", &bytes, opts);
    assert_refusals(&[
        ("4D without a frame", read(&ReadOptions::default()), &|e| {
            matches!(e, VolumeError::NeedsFrame { frames: 2, .. })
                && e.to_string().contains("--frame N")
        }),
        ("frame 2 of 2", read(&ReadOptions::frame(2)), &|e| {
            matches!(
                e,
                VolumeError::FrameOutOfRange {
                    frame: 2,
                    frames: 2,
                    ..
                }
            )
        }),
        // A 3D file accepts frame 0 only.
        (
            "frame 1 of a 3D file",
            read_volume_path(dir.join("anatomical.nii"), &ReadOptions::frame(1)),
            &|e| {
                matches!(
                    e,
                    VolumeError::FrameOutOfRange {
                        frame: 1,
                        frames: 1,
                        ..
                    }
                )
            },
        ),
    ]);
    // The bytes reader and the path reader agree.
    let a = read(&ReadOptions::frame(1)).unwrap();
    let b = read_volume_path(dir.join("example4d.nii.gz"), &ReadOptions::frame(1)).unwrap();
    assert_eq!(a.volume, b.volume);
}

#[test]
fn orientation_codes_match_nibabel_aff2axcodes() {
    let mut affines = Vec::new();
    let axes = [
        DVec3::X,
        DVec3::Y,
        DVec3::Z,
        DVec3::new(1.0, 1.0, 0.0),
        DVec3::new(1.0, -2.0, 3.0),
        DVec3::new(-0.3, 0.2, 1.0),
    ];
    for (n, axis) in axes.iter().enumerate() {
        for step in 0..8 {
            let angle = step as f64 * 0.45 + 0.1 * n as f64;
            let mut m = rotation(*axis, angle) * DMat3::from_diagonal(DVec3::new(0.9, 1.3, 2.1));
            if step % 3 == 0 {
                m.y_axis = -m.y_axis;
            }
            if step % 4 == 1 {
                // A strong shear, where the raw columns and their polar factor disagree.
                m.x_axis += 0.9 * m.y_axis;
            }
            affines.push(affine_of(m, DVec3::new(1.0, 2.0, 3.0)));
        }
    }
    let mut shear = DMat4::IDENTITY;
    shear.x_axis = DVec4::new(0.6, 0.8, 0.0, 0.0);
    affines.push(shear);
    let rows: Vec<Vec<f64>> = affines
        .iter()
        .map(|a| a.transpose().to_cols_array().to_vec())
        .collect();
    let codes = report(&["axcodes", &serde_json::to_string(&rows).unwrap()]);
    let codes = codes.as_array().unwrap();
    assert_eq!(codes.len(), affines.len());
    let mut compared = 0;
    for (a, code) in affines.iter().zip(codes) {
        // Near ties are decided by rounding in either implementation: skip those.
        if code["ambiguous"].as_bool().unwrap() {
            continue;
        }
        let v = Volume::new([2, 2, 2], vec![0u8; 8], *a).unwrap();
        assert_eq!(
            v.orientation_code(),
            code["code"].as_str().unwrap(),
            "affine {a:?}"
        );
        compared += 1;
    }
    eprintln!(
        "{compared} of {} affines compared with nibabel (the rest are near ties)",
        affines.len()
    );
    assert!(
        compared * 10 >= affines.len() * 8,
        "only {compared} of {} affines unambiguous",
        affines.len()
    );
}

// ---------------------------------------------------------------------------------------
// The NIfTI writer: nibabel and nifti_tool read what it writes.

fn nifti_tool_check(path: &Path) {
    let out = Command::new("nifti_tool")
        .args(["-check_hdr", "-check_nim", "-infiles", path_str(path)])
        .output()
        .unwrap_or_else(|e| panic!("cannot run nifti_tool ({e}): {NIFTI_TOOL_HINT}"));
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        text.contains("header IS GOOD") && text.contains("nifti_image IS GOOD"),
        "nifti_tool does not accept {}:\n{text}",
        path.display()
    );
    assert!(
        !text.contains("FAILURE") && !text.contains("ERROR"),
        "nifti_tool on {}:\n{text}",
        path.display()
    );
}

/// Writes `vol` as .nii and .nii.gz and checks nibabel, nifti_tool and our reader on both.
fn round_trip<T>(name: &str, vol: &Volume<T>, dtype: &str, sheared: bool, as_f32: impl Fn(T) -> f32)
where
    T: printmesh::volume::NiftiVoxel,
{
    let dir = tempdir();
    let image = Volume::new(
        vol.dims,
        vol.data.iter().map(|&v| as_f32(v)).collect(),
        vol.affine,
    )
    .unwrap();
    for ext in ["nii", "nii.gz"] {
        let path = dir.path().join(format!("{name}.{ext}"));
        write_nifti_path(&path, vol).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(
            bytes.starts_with(&[0x1f, 0x8b]),
            ext == "nii.gz",
            "{name}.{ext}: gzip iff .gz"
        );
        nifti_tool_check(&path);

        let mut args = vec!["nifti".to_string(), path_str(&path).to_string()];
        args.extend(index_args(&probe_indices(vol.dims)));
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let rep = report(&args);
        let what = format!("{name}.{ext}");
        assert_eq!(rep["dtype"].as_str().unwrap(), dtype, "{what}");
        let diff = max_diff(vol.affine, affine_rows(&rep["affine"]));
        assert!(diff <= 1e-5, "{what}: nibabel's affine differs by {diff}");
        assert_eq!(rep["sform_code"], 1, "{what}");
        if sheared {
            assert_eq!(
                rep["qform_code"], 0,
                "{what}: a sheared affine has no qform"
            );
        } else {
            assert_eq!(rep["qform_code"], 1, "{what}");
            let qdiff = max_diff(vol.affine, affine_rows(&rep["qform"]));
            assert!(
                qdiff <= 1e-4,
                "{what}: qform differs from the affine by {qdiff}"
            );
        }
        assert_same_voxels(&what, &image, &rep);

        let back = read_volume_path(&path, &ReadOptions::default()).unwrap();
        assert_eq!(back.volume.data, image.data, "{what}: our reader");
        assert!(
            max_diff(back.volume.affine, vol.affine) <= 1e-5,
            "{what}: our reader's affine"
        );
        assert_eq!(back.datatype.name(), dtype);
    }
}

#[test]
fn writer_round_trips_through_nibabel_and_nifti_tool() {
    let data = nibabel_data();
    let anat = read_volume_path(data.join("anatomical.nii"), &ReadOptions::default())
        .unwrap()
        .volume;
    round_trip("anatomical", &anat, "float32", false, |v| v);
    let oblique = read_volume_path(data.join("example4d.nii.gz"), &ReadOptions::frame(1))
        .unwrap()
        .volume;
    round_trip("example4d_frame1", &oblique, "float32", false, |v| v);

    let dims = [7, 6, 5];
    let n = dims.iter().product::<usize>();
    let labels: Vec<u16> = (0..n).map(|i| ((i * 7919) % 65536) as u16).collect();
    let lps = affine_of(
        DMat3::from_diagonal(DVec3::new(-1.0, -1.0, 1.0))
            * rotation(DVec3::Z, 0.5)
            * DMat3::from_diagonal(DVec3::new(0.8, 0.9, 1.2)),
        DVec3::new(-100.0, 50.0, 20.0),
    );
    round_trip(
        "labels_u16_lps",
        &Volume::new(dims, labels, lps).unwrap(),
        "uint16",
        false,
        f32::from,
    );

    let mut sheared = DMat3::from_diagonal(DVec3::new(1.0, 2.0, 3.0));
    sheared.y_axis += DVec3::new(0.5, 0.0, 0.0);
    let bytes: Vec<u8> = (0..n).map(|i| (i % 7) as u8).collect();
    round_trip(
        "labels_u8_sheared",
        &Volume::new(dims, bytes, affine_of(sheared, DVec3::ONE)).unwrap(),
        "uint8",
        true,
        f32::from,
    );

    // A half-turn (quaternion a = 0) that mirrors (qfac = -1).
    let m = rotation(DVec3::new(1.0, 1.0, 0.0), std::f64::consts::PI)
        * DMat3::from_diagonal(DVec3::new(1.1, 1.2, -1.3));
    let ramp_f32: Vec<f32> = (0..n).map(|i| i as f32 * 0.25 - 3.0).collect();
    round_trip(
        "half_turn_mirrored",
        &Volume::new(dims, ramp_f32, affine_of(m, DVec3::new(5.0, -6.0, 7.0))).unwrap(),
        "float32",
        false,
        |v| v,
    );
}

#[test]
fn writer_header_fields() {
    let vol = Volume::new(
        [2, 3, 4],
        vec![1.5f32; 24],
        DMat4::from_scale(DVec3::new(2.0, 3.0, 4.0)),
    )
    .unwrap();
    let bytes = write_nifti(&vol, &WriteOptions::default()).unwrap();
    assert_eq!(bytes.len(), 352 + 24 * 4);
    assert_eq!(&bytes[344..348], b"n+1\0");
    assert_eq!(
        f32::from_le_bytes(bytes[108..112].try_into().unwrap()),
        352.0,
        "vox_offset"
    );
    assert_eq!(bytes[123], 2, "xyzt_units = mm");
    assert_eq!(
        i16::from_le_bytes(bytes[70..72].try_into().unwrap()),
        16,
        "float32"
    );
    let gz = write_nifti(&vol, &WriteOptions { gzip: true }).unwrap();
    assert!(gz.starts_with(&[0x1f, 0x8b]));
    assert_eq!(
        read_nifti(&gz, &ReadOptions::default()).unwrap().volume,
        vol
    );
    let too_big = Volume {
        dims: [40_000, 1, 1],
        data: vec![0u8; 40_000],
        affine: DMat4::IDENTITY,
    };
    assert!(matches!(
        write_nifti(&too_big, &WriteOptions::default()),
        Err(VolumeError::CannotWrite { .. })
    ));
}

// ---------------------------------------------------------------------------------------
// NRRD: fixtures written here, affines derived here, SimpleITK and pynrrd as second readers.

fn nrrd(header: &str, payload: &[u8], gz: bool) -> Vec<u8> {
    let mut out = format!(
        "NRRD0005\n# printmesh test fixture\n{header}encoding: {}\n\n",
        if gz { "gzip" } else { "raw" }
    )
    .into_bytes();
    out.extend_from_slice(&if gz { gzip(payload) } else { payload.to_vec() });
    out
}

struct Case {
    name: &'static str,
    ty: &'static str,
    big: bool,
    gz: bool,
    space: Option<&'static str>,
    flip: [f64; 2],
    m: DMat3,
    origin: DVec3,
    directions: bool,
}

#[test]
fn nrrd_fixtures_match_derived_affines_simpleitk_and_pynrrd() {
    let dims = [5, 4, 3];
    let oblique =
        rotation(DVec3::new(1.0, 2.0, 3.0), 0.4) * DMat3::from_diagonal(DVec3::new(0.7, 0.8, 1.5));
    let diag = DMat3::from_diagonal(DVec3::new(0.5, 0.6, 0.9));
    let cases = [
        Case {
            name: "lps_short_raw",
            ty: "short",
            big: false,
            gz: false,
            space: Some("left-posterior-superior"),
            flip: [-1.0, -1.0],
            m: oblique,
            origin: DVec3::new(-10.0, 20.5, 3.25),
            directions: true,
        },
        Case {
            name: "lps_abbrev_ushort_gzip",
            ty: "ushort",
            big: true,
            gz: true,
            space: Some("LPS"),
            flip: [-1.0, -1.0],
            m: oblique,
            origin: DVec3::new(1.0, 2.0, 3.0),
            directions: true,
        },
        Case {
            name: "ras_float_gzip_big",
            ty: "float",
            big: true,
            gz: true,
            space: Some("right-anterior-superior"),
            flip: [1.0, 1.0],
            m: oblique,
            origin: DVec3::new(4.0, -5.0, 6.0),
            directions: true,
        },
        Case {
            name: "ras_double_raw",
            ty: "double",
            big: false,
            gz: false,
            space: Some("RAS"),
            flip: [1.0, 1.0],
            m: oblique.transpose(),
            origin: DVec3::ZERO,
            directions: true,
        },
        Case {
            name: "las_uchar_raw",
            ty: "uchar",
            big: false,
            gz: false,
            space: Some("left-anterior-superior"),
            flip: [-1.0, 1.0],
            m: oblique,
            origin: DVec3::new(7.0, 8.0, 9.0),
            directions: true,
        },
        Case {
            name: "lps_int_big",
            ty: "int",
            big: true,
            gz: false,
            space: Some("left-posterior-superior"),
            flip: [-1.0, -1.0],
            m: oblique,
            origin: DVec3::new(-1.0, -2.0, -3.0),
            directions: true,
        },
        Case {
            name: "nospace_spacings_uint",
            ty: "uint",
            big: false,
            gz: true,
            space: None,
            flip: [-1.0, -1.0],
            m: diag,
            origin: DVec3::ZERO,
            directions: false,
        },
    ];
    let dir = tempdir();
    let values = ramp(dims, 0);
    for c in &cases {
        let mut header = format!(
            "type: {}\ndimension: 3\nsizes: {} {} {}\n",
            c.ty, dims[0], dims[1], dims[2]
        );
        if c.ty != "uchar" {
            header += &format!("endian: {}\n", if c.big { "big" } else { "little" });
        }
        if let Some(s) = c.space {
            header += &format!("space: {s}\n");
        }
        if c.directions {
            header += &format!(
                "space directions: {} {} {}\nspace origin: {}\nkinds: domain domain domain\nsome key:=a value: with colons\n",
                vec_text(c.m.x_axis),
                vec_text(c.m.y_axis),
                vec_text(c.m.z_axis),
                vec_text(c.origin)
            );
        } else {
            header += &format!(
                "spacings: {} {} {}\n",
                c.m.x_axis.x, c.m.y_axis.y, c.m.z_axis.z
            );
        }
        let bytes = nrrd(&header, &encode(&values, c.ty, c.big), c.gz);
        let scan = read_volume(&format!("{}.nrrd", c.name), &bytes, &ReadOptions::default())
            .unwrap_or_else(|e| panic!("{}: {e}", c.name));
        assert_eq!(scan.format, "NRRD");
        assert_eq!(scan.compression, c.gz.then_some("gzip"), "{}", c.name);
        let expected = ras_from(c.flip, c.m, c.origin);
        let diff = max_diff(scan.volume.affine, expected);
        assert!(
            diff < 1e-12,
            "{}: affine differs from the derived one by {diff}",
            c.name
        );
        let want: Vec<f32> = values.iter().map(|&v| v as f32).collect();
        assert_eq!(scan.volume.data, want, "{}", c.name);
        if c.space.is_none() {
            assert!(
                scan.notes.iter().any(|n| n.contains("LPS")),
                "{:?}",
                scan.notes
            );
        }

        // SimpleITK and pynrrd read the same file.
        let path = dir.path().join(format!("{}.nrrd", c.name));
        std::fs::write(&path, &bytes).unwrap();
        let idx = index_args(&probe_indices(dims));
        let mut args = vec!["sitk", path_str(&path)];
        args.extend(idx.iter().map(String::as_str));
        let rep = report(&args);
        let diff = max_diff(scan.volume.affine, affine_rows(&rep["affine"]));
        assert!(
            diff < 1e-9,
            "{}: SimpleITK's affine (to RAS) differs by {diff}",
            c.name
        );
        assert_same_voxels(c.name, &scan.volume, &rep);
        args[0] = "pynrrd";
        let rep = report(&args);
        assert_same_voxels(c.name, &scan.volume, &rep);
        if c.directions {
            let dirs: Vec<Vec<f64>> =
                serde_json::from_value(rep["space directions"].clone()).unwrap();
            for (axis, col) in [c.m.x_axis, c.m.y_axis, c.m.z_axis].iter().enumerate() {
                assert!(
                    (DVec3::new(dirs[axis][0], dirs[axis][1], dirs[axis][2]) - *col).length()
                        < 1e-12,
                    "{}: pynrrd directions",
                    c.name
                );
            }
        }
        eprintln!(
            "{}: matches the derived affine, SimpleITK and pynrrd ({})",
            c.name,
            scan.volume.orientation_code()
        );
    }
}

#[test]
fn nrrd_4d_frames_on_any_axis() {
    let dims = [4, 3, 2];
    let frames = 3;
    let m = rotation(DVec3::Z, 0.3) * DMat3::from_diagonal(DVec3::new(1.0, 2.0, 3.0));
    let dirs = format!(
        "{} {} {}",
        vec_text(m.x_axis),
        vec_text(m.y_axis),
        vec_text(m.z_axis)
    );
    // Frames slowest (a time series).
    let series: Vec<f64> = (0..frames).flat_map(|f| ramp(dims, f)).collect();
    let header = format!(
        "type: short\ndimension: 4\nsizes: 4 3 2 {frames}\nendian: little\nspace: RAS\nspace directions: {dirs} none\nkinds: domain domain domain list\n"
    );
    let bytes = nrrd(&header, &encode(&series, "short", false), true);
    let err = read_nrrd(&bytes, &ReadOptions::default()).unwrap_err();
    assert!(
        matches!(err, VolumeError::NeedsFrame { frames: 3, .. }),
        "{err}"
    );
    for f in 0..frames {
        let scan = read_nrrd(&bytes, &ReadOptions::frame(f)).unwrap();
        assert_eq!(scan.volume.data, ramp_f32(dims, f), "frame {f}");
        assert_eq!(scan.shape, vec![4, 3, 2, 3]);
        assert!(max_diff(scan.volume.affine, affine_of(m, DVec3::ZERO)) < 1e-12);
    }
    // Frames fastest (vector components interleaved per voxel).
    let per_frame: Vec<Vec<f64>> = (0..frames).map(|f| ramp(dims, f)).collect();
    let interleaved: Vec<f64> = (0..dims.iter().product::<usize>())
        .flat_map(|v| per_frame.iter().map(move |p| p[v]))
        .collect();
    let header = format!(
        "type: int\ndimension: 4\nsizes: {frames} 4 3 2\nendian: big\nspace: LPS\nspace directions: none {dirs}\n"
    );
    let bytes = nrrd(&header, &encode(&interleaved, "int", true), false);
    for f in 0..frames {
        let scan = read_nrrd(&bytes, &ReadOptions::frame(f)).unwrap();
        assert_eq!(scan.volume.data, ramp_f32(dims, f), "vector frame {f}");
        assert!(max_diff(scan.volume.affine, ras_from([-1.0, -1.0], m, DVec3::ZERO)) < 1e-12);
    }
}

// ---------------------------------------------------------------------------------------
// MetaImage: fixtures written here and files SimpleITK writes.

fn mha(fields: &[(&str, String)], payload: &[u8]) -> Vec<u8> {
    let mut text = String::new();
    for (k, v) in fields {
        text += &format!("{k} = {v}\n");
    }
    let mut out = text.into_bytes();
    out.extend_from_slice(payload);
    out
}

fn meta_fields(
    ty: &str,
    dims: [usize; 3],
    m: DMat3,
    origin: DVec3,
    msb: bool,
) -> Vec<(&'static str, String)> {
    let spacing = DVec3::new(m.x_axis.length(), m.y_axis.length(), m.z_axis.length());
    let d = [
        m.x_axis / spacing.x,
        m.y_axis / spacing.y,
        m.z_axis / spacing.z,
    ];
    let matrix: Vec<String> = d
        .iter()
        .flat_map(|c| c.to_array())
        .map(|v| format!("{v:.17}"))
        .collect();
    vec![
        ("ObjectType", "Image".into()),
        ("NDims", "3".into()),
        ("BinaryData", "True".into()),
        (
            "BinaryDataByteOrderMSB",
            if msb { "True" } else { "False" }.into(),
        ),
        ("TransformMatrix", matrix.join(" ")),
        (
            "Offset",
            format!("{:.17} {:.17} {:.17}", origin.x, origin.y, origin.z),
        ),
        ("CenterOfRotation", "0 0 0".into()),
        ("AnatomicalOrientation", "RAI".into()),
        (
            "ElementSpacing",
            format!("{:.17} {:.17} {:.17}", spacing.x, spacing.y, spacing.z),
        ),
        ("DimSize", format!("{} {} {}", dims[0], dims[1], dims[2])),
        ("ElementType", ty.into()),
    ]
}

#[test]
fn metaimage_fixtures_match_derived_affines_and_simpleitk() {
    let dims = [5, 4, 3];
    let values = ramp(dims, 0);
    let want: Vec<f32> = values.iter().map(|&v| v as f32).collect();
    let m = rotation(DVec3::new(-1.0, 2.0, 0.5), 0.7)
        * DMat3::from_diagonal(DVec3::new(0.6, 0.75, 1.25));
    let origin = DVec3::new(-30.0, 12.5, 80.0);
    let expected = ras_from([-1.0, -1.0], m, origin);
    let dir = tempdir();
    let check_sitk = |path: &Path, scan: &ScanFile| {
        let idx = index_args(&probe_indices(dims));
        let mut args = vec!["sitk", path_str(path)];
        args.extend(idx.iter().map(String::as_str));
        let rep = report(&args);
        let diff = max_diff(scan.volume.affine, affine_rows(&rep["affine"]));
        assert!(
            diff < 1e-9,
            "{}: SimpleITK's affine differs by {diff}",
            path.display()
        );
        assert_same_voxels(&path.display().to_string(), &scan.volume, &rep);
    };

    // .mha, raw, little-endian shorts.
    let mut f = meta_fields("MET_SHORT", dims, m, origin, false);
    f.push(("ElementDataFile", "LOCAL".into()));
    let raw_short = mha(&f, &encode(&values, "MET_SHORT", false));
    // .mha, zlib, big-endian floats, with CompressedDataSize; CRLF line ends.
    let packed = zlib(&encode(&values, "MET_FLOAT", true));
    let mut f = meta_fields("MET_FLOAT", dims, m, origin, true);
    f.push(("CompressedData", "True".into()));
    f.push(("CompressedDataSize", packed.len().to_string()));
    f.push(("ElementDataFile", "LOCAL".into()));
    let mut text = String::new();
    for (k, v) in &f {
        text += &format!("{k} = {v}\r\n");
    }
    let mut zlib_float = text.into_bytes();
    zlib_float.extend_from_slice(&packed);
    for (name, bytes, compression, order) in [
        ("raw_short.mha", &raw_short, None, ByteOrder::Little),
        ("zlib_float.mha", &zlib_float, Some("zlib"), ByteOrder::Big),
    ] {
        let scan = read_volume(name, bytes, &ReadOptions::default()).unwrap();
        let direct = read_metaimage(bytes, &ReadOptions::default()).unwrap();
        assert_eq!(
            scan.volume, direct.volume,
            "{name}: read_volume = read_metaimage"
        );
        assert_eq!(
            (scan.format, scan.compression, scan.byte_order),
            ("MetaImage", compression, order),
            "{name}"
        );
        assert_eq!(scan.volume.data, want, "{name}");
        assert!(
            max_diff(scan.volume.affine, expected) < 1e-12,
            "{name}: {:?}",
            scan.volume.affine
        );
        let path = dir.path().join(name);
        std::fs::write(&path, bytes).unwrap();
        check_sitk(&path, &scan);
    }

    // .mhd + .raw: by path, by bytes with the sidecar supplied, and without it.
    let mut f = meta_fields("MET_UCHAR", dims, m, origin, false);
    f.push(("HeaderSize", "5".into()));
    f.push(("ElementDataFile", "volume.raw".into()));
    let header = mha(&f, &[]);
    let mut raw = b"junk!".to_vec();
    raw.extend(encode(&values, "MET_UCHAR", false));
    let path = dir.path().join("volume.mhd");
    std::fs::write(&path, &header).unwrap();
    std::fs::write(dir.path().join("volume.raw"), &raw).unwrap();
    let by_path = read_volume_path(&path, &ReadOptions::default()).unwrap();
    assert_eq!(by_path.volume.data, want);
    assert!(max_diff(by_path.volume.affine, expected) < 1e-12);
    check_sitk(&path, &by_path);
    let by_bytes = read_metaimage_with(&header, &ReadOptions::default(), &mut |name| {
        assert_eq!(name, "volume.raw");
        Ok(Some(raw.clone()))
    })
    .unwrap();
    assert_eq!(by_bytes.volume, by_path.volume);
    assert_eq!(
        read_metaimage_path(&path, &ReadOptions::default())
            .unwrap()
            .volume,
        by_path.volume
    );
    let err = read_volume("volume.mhd", &header, &ReadOptions::default()).unwrap_err();
    assert!(
        matches!(&err, VolumeError::MissingSidecar { format: "MetaImage", name } if name == "volume.raw"),
        "{err}"
    );
}

#[test]
fn metaimage_and_detached_nrrd_written_by_simpleitk() {
    let dir = tempdir();
    let size = [6usize, 5, 4];
    let r = rotation(DVec3::new(0.3, -1.0, 2.0), 1.1);
    let spacing = [0.9, 1.1, 2.3];
    let origin = [12.0, -40.5, 7.25];
    // SimpleITK's direction is row-major: row r, column c = R[c][r] in glam's column terms.
    let direction: Vec<f64> = (0..3)
        .flat_map(|row| (0..3).map(move |col| r.col(col)[row]))
        .collect();
    let m = r * DMat3::from_diagonal(DVec3::from_array(spacing));
    let expected = ras_from([-1.0, -1.0], m, DVec3::from_array(origin));
    for (name, compress) in [
        ("sitk.mha", false),
        ("sitk_zlib.mha", true),
        ("sitk.mhd", false),
        ("sitk_z.mhd", true),
        // Detached NRRD headers: `data file: sitk.raw` / `sitk_gz.raw.gz`.
        ("sitk.nhdr", false),
        ("sitk_gz.nhdr", true),
    ] {
        let path = dir.path().join(name);
        let spec = serde_json::json!({"size": size, "spacing": spacing, "origin": origin, "direction": direction, "compress": compress});
        report(&["sitk-write", path_str(&path), &spec.to_string()]);
        let scan = read_volume_path(&path, &ReadOptions::default())
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(
            max_diff(scan.volume.affine, expected) < 1e-9,
            "{name}: {:?} vs {expected:?}",
            scan.volume.affine
        );
        assert_eq!(scan.volume.data, ramp_f32(size, 0), "{name}");
        assert_eq!(scan.compression.is_some(), compress, "{name}");
    }

    // A detached header in memory: its data file supplied by name, or a clear error naming it.
    let header = std::fs::read(dir.path().join("sitk_gz.nhdr")).unwrap();
    let by_path =
        read_volume_path(dir.path().join("sitk_gz.nhdr"), &ReadOptions::default()).unwrap();
    let by_bytes = read_volume_with("sitk_gz.nhdr", &header, &ReadOptions::default(), &mut |n| {
        assert_eq!(n, "sitk_gz.raw.gz");
        Ok(Some(std::fs::read(dir.path().join(n)).unwrap()))
    })
    .unwrap();
    assert_eq!(by_bytes.volume, by_path.volume);
    let err = read_volume("sitk_gz.nhdr", &header, &ReadOptions::default()).unwrap_err();
    assert!(
        matches!(&err, VolumeError::MissingSidecar { format: "NRRD", name } if name == "sitk_gz.raw.gz"),
        "{err}"
    );
    assert!(err.to_string().contains("sitk_gz.raw.gz"), "{err}");
    // One volume over several data files is refused by name.
    let text = String::from_utf8(header).unwrap();
    let listed = text.replace(
        "data file: sitk_gz.raw.gz",
        "data file: slice_%03d.raw 0 9 1",
    );
    let err = read_volume("list.nhdr", listed.as_bytes(), &ReadOptions::default()).unwrap_err();
    assert!(
        matches!(&err, VolumeError::Unsupported { feature, .. } if feature.contains("several files")),
        "{err}"
    );
}

#[test]
fn metaimage_4d_and_channels() {
    let dims = [3, 2, 2];
    let m = DMat3::IDENTITY;
    let series: Vec<f64> = (0..2).flat_map(|f| ramp(dims, f)).collect();
    let mut f = meta_fields("MET_SHORT", dims, m, DVec3::ZERO, false);
    for (k, v) in f.iter_mut() {
        match *k {
            "NDims" => *v = "4".into(),
            "DimSize" => *v = "3 2 2 2".into(),
            "ElementSpacing" => *v = "1 1 1 1".into(),
            "Offset" => *v = "0 0 0 0".into(),
            "TransformMatrix" => *v = "1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1".into(),
            _ => {}
        }
    }
    f.push(("ElementDataFile", "LOCAL".into()));
    let bytes = mha(&f, &encode(&series, "MET_SHORT", false));
    assert!(matches!(
        read_metaimage(&bytes, &ReadOptions::default()),
        Err(VolumeError::NeedsFrame { frames: 2, .. })
    ));
    let scan = read_metaimage(&bytes, &ReadOptions::frame(1)).unwrap();
    assert_eq!(scan.volume.data, ramp_f32(dims, 1));

    let per: Vec<Vec<f64>> = (0..3).map(|c| ramp(dims, c)).collect();
    let interleaved: Vec<f64> = (0..12)
        .flat_map(|v| per.iter().map(move |p| p[v]))
        .collect();
    let mut f = meta_fields("MET_SHORT", dims, m, DVec3::ZERO, false);
    f.push(("ElementNumberOfChannels", "3".into()));
    f.push(("ElementDataFile", "LOCAL".into()));
    let bytes = mha(&f, &encode(&interleaved, "MET_SHORT", false));
    let scan = read_metaimage(&bytes, &ReadOptions::frame(2)).unwrap();
    assert_eq!(scan.volume.data, ramp_f32(dims, 2));
}

// ---------------------------------------------------------------------------------------
// Bad input: one typed error each.

fn small_volume() -> Volume<f32> {
    let m = rotation(DVec3::Y, 0.2) * DMat3::from_diagonal(DVec3::new(1.0, 1.5, 2.0));
    Volume::new(
        [4, 3, 2],
        (0..24).map(|v| v as f32).collect(),
        affine_of(m, DVec3::new(1.0, 2.0, 3.0)),
    )
    .unwrap()
}

fn small_nifti() -> Vec<u8> {
    write_nifti(&small_volume(), &WriteOptions::default()).unwrap()
}

/// `bytes` with each `(offset, value)` written over it.
fn patched(bytes: &[u8], patches: &[(usize, &[u8])]) -> Vec<u8> {
    let mut out = bytes.to_vec();
    for (off, value) in patches {
        out[*off..*off + value.len()].copy_from_slice(value);
    }
    out
}

fn nifti(bytes: &[u8]) -> Result<ScanFile, VolumeError> {
    read_nifti(bytes, &ReadOptions::default())
}

#[test]
fn nifti_truncated_header_and_data() {
    let good = small_nifti();
    let n = good.len() as u64;
    let gz = gzip(&good);
    assert_refusals(&[
        ("header cut at byte 200", nifti(&good[..200]), &|e| {
            matches!(
                e,
                VolumeError::Truncated {
                    what: "header",
                    needed: 348,
                    found: 200,
                    ..
                }
            )
        }),
        ("header cut at byte 2", nifti(&good[..2]), &|e| {
            matches!(e, VolumeError::Truncated { what: "header", .. })
        }),
        (
            "last voxel byte missing",
            nifti(&good[..good.len() - 1]),
            &|e| matches!(e, VolumeError::Truncated { what: "voxel data", needed, found, .. } if *needed == n && *found == n - 1),
        ),
        (
            "gzip of a cut file",
            nifti(&gzip(&good[..good.len() - 10])),
            &|e| {
                matches!(
                    e,
                    VolumeError::Truncated {
                        what: "voxel data",
                        ..
                    }
                )
            },
        ),
        // A cut gzip stream (no trailer) reads as truncated, too.
        (
            "gzip stream cut in half",
            nifti(&gz[..gz.len() / 2]),
            &|e| matches!(e, VolumeError::Truncated { .. }),
        ),
    ]);
}

#[test]
fn nifti_wrong_magic_and_header_size() {
    let good = small_nifti();
    let opts = ReadOptions::default();
    assert_refusals(&[
        (
            "magic xx1",
            nifti(&patched(&good, &[(344, b"xx1\0")])),
            &|e| {
                matches!(
                    e,
                    VolumeError::BadMagic {
                        format: "NIfTI-1",
                        ..
                    }
                ) && e.to_string().contains("xx1")
            },
        ),
        (
            "magic of a header/image pair",
            nifti(&patched(&good, &[(344, b"ni1\0")])),
            &|e| matches!(e, VolumeError::Unsupported { .. }),
        ),
        (
            "sizeof_hdr 349",
            read_volume(
                "scan.nii",
                &patched(&good, &[(0, &349i32.to_le_bytes())]),
                &opts,
            ),
            &|e| {
                matches!(
                    e,
                    VolumeError::BadMagic {
                        format: "NIfTI",
                        ..
                    }
                ) && e.to_string().contains("349")
            },
        ),
        (
            "a PNG",
            read_volume("photo.png", b"\x89PNG\r\n\x1a\n0000", &opts),
            &|e| matches!(e, VolumeError::UnknownFormat { .. }),
        ),
        (
            "no such file",
            read_volume_path("/nonexistent/scan.nii", &opts),
            &|e| matches!(e, VolumeError::Io { .. }),
        ),
    ]);
}

#[test]
fn nifti_bad_dimensions() {
    let good = small_nifti();
    for (dim_index, value, needle) in [
        (0usize, 0i16, "dim[0] = 0"),
        (0, 9, "dim[0] = 9"),
        (2, 0, "dim[2] = 0"),
        (1, -5, "dim[1] = -5"),
    ] {
        let bytes = patched(&good, &[(40 + 2 * dim_index, &value.to_le_bytes())]);
        assert_refusals(&[(needle, nifti(&bytes), &|e| {
            matches!(e, VolumeError::BadDims { .. }) && e.to_string().contains(needle)
        })]);
    }
    // dim[0] = 5 with dim[5] = 2: 5D data.
    let five_d = patched(
        &good,
        &[(40, &5i16.to_le_bytes()), (50, &2i16.to_le_bytes())],
    );
    assert_refusals(&[("5D", nifti(&five_d), &|e| {
        matches!(e, VolumeError::Unsupported { .. })
    })]);
}

#[test]
fn nifti_too_large_is_refused_before_allocating() {
    let max = 32767i16.to_le_bytes();
    let huge = patched(&small_nifti(), &[(42, &max), (44, &max), (46, &max)]);
    // NIfTI-2 dimensions whose product overflows 64 bits, and a negative one.
    let raw = {
        let gz = std::fs::read(nibabel_data().join("example_nifti2.nii.gz")).unwrap();
        let mut out = Vec::new();
        std::io::Read::read_to_end(&mut flate2::read::GzDecoder::new(&gz[..]), &mut out).unwrap();
        out
    };
    let big = (1i64 << 40).to_le_bytes();
    let overflowing = patched(&raw, &[(24, &big), (32, &big), (40, &big)]);
    let negative = patched(&raw, &[(24, &(-3i64).to_le_bytes())]);
    let tight = ReadOptions {
        max_bytes: 64,
        ..ReadOptions::default()
    };
    assert_refusals(&[
        (
            "32767³ voxels",
            nifti(&huge),
            &|e| matches!(e, VolumeError::TooLarge { needed: Some(n), limit, .. } if n > limit),
        ),
        // The same header, gzipped, is refused before any inflating.
        ("32767³ voxels, gzipped", nifti(&gzip(&huge)), &|e| {
            matches!(e, VolumeError::TooLarge { .. })
        }),
        (
            "a tighter limit",
            read_nifti(&small_nifti(), &tight),
            &|e| {
                matches!(
                    e,
                    VolumeError::TooLarge {
                        needed: Some(96),
                        limit: 64,
                        ..
                    }
                )
            },
        ),
        (
            "NIfTI-2 dimensions overflowing 64 bits",
            read_nifti(&overflowing, &ReadOptions::frame(0)),
            &|e| matches!(e, VolumeError::TooLarge { needed: None, .. }),
        ),
        (
            "negative NIfTI-2 dimension",
            read_nifti(&negative, &ReadOptions::frame(0)),
            &|e| matches!(e, VolumeError::BadDims { .. }),
        ),
    ]);
}

#[test]
fn nifti_non_finite_voxels_are_counted_and_located() {
    let mut vol = small_volume();
    let i = vol.index(1, 2, 1);
    vol.data[i] = f32::NAN;
    let i = vol.index(3, 2, 1);
    vol.data[i] = f32::INFINITY;
    let with_nan = write_nifti(&vol, &WriteOptions::default()).unwrap();
    let overflowing_slope = patched(&small_nifti(), &[(112, &3e38f32.to_le_bytes())]);
    assert_refusals(&[
        ("a NaN and an infinity", nifti(&with_nan), &|e| {
            matches!(
                e,
                VolumeError::NonFinite {
                    count: 2,
                    first_index: [1, 2, 1],
                    ..
                }
            )
        }),
        // Scaling that overflows f32 is caught the same way.
        ("scl_slope 3e38", nifti(&overflowing_slope), &|e| {
            matches!(
                e,
                VolumeError::NonFinite {
                    count: 22,
                    first_index: [2, 0, 0],
                    ..
                }
            )
        }),
    ]);
}

/// The small NIfTI with sform off and qform on, so pixdim is used.
fn qform_nifti() -> Vec<u8> {
    patched(&small_nifti(), &[(254, &0i16.to_le_bytes())])
}

#[test]
fn nifti_bad_spacing() {
    let good = qform_nifti();
    assert!(nifti(&good).unwrap().geometry.starts_with("qform"));
    for (axis, value) in [(1usize, 0.0f32), (0, -1.0), (2, f32::NAN)] {
        let bytes = patched(&good, &[(76 + 4 * (axis + 1), &value.to_le_bytes())]);
        assert_refusals(&[(
            &format!("pixdim[{}] = {value}", axis + 1),
            nifti(&bytes),
            &|e| {
                matches!(e, VolumeError::BadSpacing { axis: a, .. } if *a == axis)
                    && e.to_string().contains(&format!("{}", f64::from(value)))
            },
        )]);
    }
    // An sform column of zeros.
    let zero = 0f32.to_le_bytes();
    let bytes = patched(&small_nifti(), &[(284, &zero), (300, &zero), (316, &zero)]);
    assert_refusals(&[(
        "sform column 1 of zeros",
        nifti(&bytes),
        &|e| matches!(e, VolumeError::BadSpacing { axis: 1, value, .. } if *value == 0.0),
    )]);
}

#[test]
fn nifti_singular_affine_and_bad_quaternion() {
    let good = small_nifti();
    // sform column 1 := column 0.
    let column_0: Vec<[u8; 4]> = (0..3)
        .map(|row| good[280 + 16 * row..][..4].try_into().unwrap())
        .collect();
    let singular = patched(
        &good,
        &[
            (284, &column_0[0]),
            (300, &column_0[1]),
            (316, &column_0[2]),
        ],
    );
    let b = 0.9f32.to_le_bytes();
    assert_refusals(&[
        ("sform columns 0 and 1 equal", nifti(&singular), &|e| {
            matches!(e, VolumeError::SingularAffine { .. })
        }),
        (
            "quaternion b² + c² > 1",
            nifti(&patched(&qform_nifti(), &[(256, &b), (260, &b)])),
            &|e| matches!(e, VolumeError::BadHeader { field, .. } if field == "quatern_b/c/d"),
        ),
        (
            "srow_x[3] infinite",
            nifti(&patched(&good, &[(292, &f32::INFINITY.to_le_bytes())])),
            &|e| matches!(e, VolumeError::BadHeader { field, .. } if field == "srow_x"),
        ),
    ]);
}

#[test]
fn nifti_unsupported_datatype_and_bad_scaling_and_offset() {
    let good = small_nifti();
    let scaling = [
        (112, &2f32.to_le_bytes()[..]),
        (116, &f32::NAN.to_le_bytes()),
    ];
    assert_refusals(&[
        (
            "datatype 32",
            nifti(&patched(&good, &[(70, &32i16.to_le_bytes())])),
            &|e| {
                matches!(e, VolumeError::UnsupportedDatatype { .. })
                    && e.to_string().contains("complex64")
            },
        ),
        (
            "datatype 77",
            nifti(&patched(&good, &[(70, &77i16.to_le_bytes())])),
            &|e| e.to_string().contains("code 77"),
        ),
        (
            "scl_inter NaN",
            nifti(&patched(&good, &scaling)),
            &|e| matches!(e, VolumeError::BadScaling { slope, .. } if *slope == 2.0),
        ),
    ]);
    for offset in [100f32, 352.5, -16.0, f32::NAN] {
        let bytes = patched(&good, &[(108, &offset.to_le_bytes())]);
        assert_refusals(&[(
            &format!("vox_offset {offset}"),
            nifti(&bytes),
            &|e| matches!(e, VolumeError::BadHeader { field, .. } if field == "vox_offset"),
        )]);
    }
}

#[test]
fn gzip_bombs_are_not_inflated_past_the_volume() {
    let good = small_nifti();
    // (1) Voxels, then 8 MiB of zeros whose compressed tail is cut off: a reader that
    // inflated the whole stream would hit the cut; ours stops 64 KiB after the voxels.
    let mut bomb = good.clone();
    bomb.resize(good.len() + (8 << 20), 0);
    let gz = gzip(&bomb);
    let cut = &gz[..gz.len() - gz.len() / 4];
    let read = nifti(cut);
    assert!(
        matches!(&read, Ok(s) if s.volume.data == small_volume().data),
        "{:?}",
        read.map(|s| s.volume)
    );
    let inflate_all =
        std::io::Read::read_to_end(&mut flate2::read::GzDecoder::new(cut), &mut Vec::new());
    assert!(
        inflate_all.is_err(),
        "the cut stream is corrupt when fully inflated"
    );
    let n = 2000i16.to_le_bytes();
    let huge = patched(&good, &[(42, &n), (44, &n), (46, &n)]);
    let mut bad_crc = gzip(&good);
    let len = bad_crc.len();
    bad_crc[len - 8] ^= 0xff;
    let mut garbage = gzip(&good);
    for b in garbage.iter_mut().skip(12).take(40) {
        *b = 0xff;
    }
    assert_refusals(&[
        // (2) A header claiming a huge volume: refused before inflating anything.
        ("2000³ voxels, gzipped", nifti(&gzip(&huge)), &|e| {
            matches!(e, VolumeError::TooLarge { .. })
        }),
        // (3) A complete stream is checked to its CRC: a corrupt trailer is an error.
        ("corrupt CRC", nifti(&bad_crc), &|e| {
            matches!(e, VolumeError::Decompress { method: "gzip", .. })
        }),
        // (4) Garbage deflate data.
        ("garbage deflate data", nifti(&garbage), &|e| {
            matches!(
                e,
                VolumeError::Decompress { .. } | VolumeError::Truncated { .. }
            )
        }),
    ]);

    // The same for NRRD gzip and MetaImage zlib voxel data.
    let values = ramp([4, 3, 2], 0);
    let mut payload = encode(&values, "short", false);
    payload.resize(payload.len() + (8 << 20), 0);
    let packed = gzip(&payload);
    let header = "NRRD0004\ntype: short\ndimension: 3\nsizes: 4 3 2\nendian: little\nspacings: 1 1 1\nencoding: gzip\n\n";
    let mut bytes = header.as_bytes().to_vec();
    bytes.extend_from_slice(&packed[..packed.len() - packed.len() / 4]);
    assert!(read_nrrd(&bytes, &ReadOptions::default()).is_ok());
    let packed = zlib(&payload);
    let mut f = meta_fields("MET_SHORT", [4, 3, 2], DMat3::IDENTITY, DVec3::ZERO, false);
    f.push(("CompressedData", "True".into()));
    f.push(("ElementDataFile", "LOCAL".into()));
    let bytes = mha(&f, &packed[..packed.len() - packed.len() / 4]);
    assert!(read_metaimage(&bytes, &ReadOptions::default()).is_ok());
}

#[test]
fn gzip_members_and_zero_padding_are_read() {
    let good = small_nifti();
    let want = small_volume().data;
    // Zero padding after the stream (nibabel, through Python's gzip, accepts it).
    let mut padded = gzip(&good);
    padded.extend_from_slice(&[0; 512]);
    // Several members, as bgzip writes; the header itself split across them.
    let mut members = gzip(&good[..200]);
    members.extend(gzip(&good[200..390]));
    members.extend(gzip(&good[390..]));
    for (what, bytes) in [("zero padding", &padded), ("three members", &members)] {
        assert_eq!(nifti(bytes).unwrap().volume.data, want, "{what}");
    }
    // A corrupt second member is still caught by its CRC.
    let n = members.len();
    members[n - 6] ^= 0x55;
    assert_refusals(&[("corrupt member", nifti(&members), &|e| {
        matches!(e, VolumeError::Decompress { method: "gzip", .. })
    })]);
}

fn good_nrrd_header() -> String {
    "type: short\ndimension: 3\nsizes: 4 3 2\nendian: little\nspace: LPS\nspace directions: (1,0,0) (0,1,0) (0,0,1)\n".to_string()
}

#[test]
fn nrrd_bad_input() {
    let header = good_nrrd_header();
    let payload = encode(&ramp([4, 3, 2], 0), "short", false);
    let read = |bytes: &[u8]| read_nrrd(bytes, &ReadOptions::default());
    // The good header with one edit, and the good voxels.
    let edited = |from: &str, to: &str| read(&nrrd(&header.replace(from, to), &payload, false));
    assert!(read(&nrrd(&header, &payload, false)).is_ok());
    let mut ascii = nrrd(&header, &payload, false);
    let at = ascii.windows(3).position(|w| w == b"raw").unwrap();
    ascii.splice(at..at + 3, b"ascii".iter().copied());
    let nan_floats = encode(&[f64::NAN; 24], "float", false);
    assert_refusals(&[
        (
            "voxels cut",
            read(&nrrd(&header, &payload[..40], false)),
            &|e| {
                matches!(
                    e,
                    VolumeError::Truncated {
                        what: "voxel data",
                        ..
                    }
                )
            },
        ),
        (
            "gzip voxels cut",
            read(&nrrd(&header, &payload[..40], true)),
            &|e| {
                matches!(
                    e,
                    VolumeError::Truncated {
                        what: "voxel data",
                        ..
                    }
                )
            },
        ),
        (
            "no blank line after the header",
            read(b"NRRD0004\ntype: short\ndimension: 3\n"),
            &|e| matches!(e, VolumeError::Truncated { .. }),
        ),
        ("magic NRRX", read(b"NRRX0004\n\n"), &|e| {
            matches!(e, VolumeError::BadMagic { .. })
        }),
        ("no type", edited("type: short\n", ""), &|e| {
            matches!(e, VolumeError::MissingField { field: "type", .. })
        }),
        ("no endian", edited("endian: little\n", ""), &|e| {
            matches!(
                e,
                VolumeError::MissingField {
                    field: "endian",
                    ..
                }
            )
        }),
        ("type block", edited("short", "block"), &|e| {
            matches!(e, VolumeError::UnsupportedDatatype { .. }) && e.to_string().contains("block")
        }),
        // A detached header read from memory alone names the file its voxels are in.
        (
            "data file without its file",
            read(&nrrd(
                &format!("{header}data file: x.raw\n"),
                &payload,
                false,
            )),
            &|e| matches!(e, VolumeError::MissingSidecar { format: "NRRD", name } if name == "x.raw"),
        ),
        ("encoding ascii", read(&ascii), &|e| {
            matches!(e, VolumeError::Unsupported { .. })
        }),
        ("space scanner-xyz", edited("LPS", "scanner-xyz"), &|e| {
            matches!(e, VolumeError::Unsupported { .. }) && e.to_string().contains("scanner-xyz")
        }),
        ("a size of 0", edited("4 3 2", "4 0 2"), &|e| {
            matches!(e, VolumeError::BadDims { .. })
        }),
        (
            "100000³ voxels",
            edited("4 3 2", "100000 100000 100000"),
            &|e| matches!(e, VolumeError::TooLarge { .. }),
        ),
        ("parallel directions", edited("(0,1,0)", "(2,0,0)"), &|e| {
            matches!(e, VolumeError::SingularAffine { .. })
        }),
        ("a zero direction", edited("(0,0,1)", "(0,0,0)"), &|e| {
            matches!(e, VolumeError::BadSpacing { axis: 2, .. })
        }),
        (
            "a negative spacing",
            edited(
                "space: LPS\nspace directions: (1,0,0) (0,1,0) (0,0,1)\n",
                "spacings: 1 -2 1\n",
            ),
            &|e| matches!(e, VolumeError::BadSpacing { axis: 1, value, .. } if *value == -2.0),
        ),
        ("a NaN direction", edited("(0,1,0)", "(0,nan,0)"), &|e| {
            matches!(e, VolumeError::BadHeader { .. })
        }),
        (
            "NaN voxels",
            read(&nrrd(&header.replace("short", "float"), &nan_floats, false)),
            &|e| {
                matches!(
                    e,
                    VolumeError::NonFinite {
                        count: 24,
                        first_index: [0, 0, 0],
                        ..
                    }
                )
            },
        ),
    ]);
}

fn good_mha_fields() -> Vec<(&'static str, String)> {
    meta_fields("MET_SHORT", [4, 3, 2], DMat3::IDENTITY, DVec3::ZERO, false)
}

fn with(fields: &[(&'static str, String)], key: &str, value: &str) -> Vec<(&'static str, String)> {
    fields
        .iter()
        .map(|(k, v)| (*k, if *k == key { value } else { v }.to_string()))
        .collect()
}

/// `fields` and then `extra`.
fn plus(
    fields: &[(&'static str, String)],
    extra: &[(&'static str, &str)],
) -> Vec<(&'static str, String)> {
    let extra = extra.iter().map(|(k, v)| (*k, v.to_string()));
    fields.iter().cloned().chain(extra).collect()
}

#[test]
fn metaimage_bad_input() {
    let payload = encode(&ramp([4, 3, 2], 0), "MET_SHORT", false);
    let good = good_mha_fields();
    let read = |bytes: &[u8]| read_metaimage(bytes, &ReadOptions::default());
    // A LOCAL file: the fields, then the voxels.
    let local = |fields: &[(&'static str, String)], payload: &[u8]| {
        read(&mha(
            &plus(fields, &[("ElementDataFile", "LOCAL")]),
            payload,
        ))
    };
    // The good fields with `key` = `value`, and the good voxels.
    let edited = |key: &str, value: &str| local(&with(&good, key, value), &payload);
    let compressed = |size: &[(&'static str, &str)], payload: &[u8]| {
        local(
            &plus(&plus(&good, &[("CompressedData", "True")]), size),
            payload,
        )
    };
    let mut floats = encode(&[1.0, f64::INFINITY, 2.0, f64::NAN], "MET_FLOAT", false);
    floats.resize(24 * 4, 0);
    assert_refusals(&[
        ("voxels cut", local(&good, &payload[..47]), &|e| {
            matches!(
                e,
                VolumeError::Truncated {
                    what: "voxel data",
                    ..
                }
            )
        }),
        ("no ElementDataFile", read(&mha(&good, &[])), &|e| {
            matches!(
                e,
                VolumeError::MissingField {
                    field: "ElementDataFile",
                    ..
                }
            )
        }),
        ("not a MetaImage key", read(b"Hello = world\n"), &|e| {
            matches!(e, VolumeError::BadMagic { .. })
        }),
        ("a size of 0", edited("DimSize", "4 0 2"), &|e| {
            matches!(e, VolumeError::BadDims { .. })
        }),
        (
            "100000³ voxels",
            edited("DimSize", "100000 100000 100000"),
            &|e| matches!(e, VolumeError::TooLarge { .. }),
        ),
        ("a spacing of 0", edited("ElementSpacing", "1 0 1"), &|e| {
            matches!(e, VolumeError::BadSpacing { axis: 1, .. })
        }),
        (
            "an infinite spacing",
            edited("ElementSpacing", "1 1 inf"),
            &|e| matches!(e, VolumeError::BadSpacing { axis: 2, .. }),
        ),
        (
            "parallel directions",
            edited("TransformMatrix", "1 0 0 1 0 0 0 0 1"),
            &|e| matches!(e, VolumeError::SingularAffine { .. }),
        ),
        (
            "ElementType MET_FLOAT_ARRAY",
            edited("ElementType", "MET_FLOAT_ARRAY"),
            &|e| {
                matches!(e, VolumeError::UnsupportedDatatype { .. })
                    && e.to_string().contains("MET_FLOAT_ARRAY")
            },
        ),
        ("ObjectType Mesh", edited("ObjectType", "Mesh"), &|e| {
            matches!(e, VolumeError::Unsupported { .. })
        }),
        ("a NaN offset", edited("Offset", "0 nan 0"), &|e| {
            matches!(e, VolumeError::BadHeader { .. })
        }),
        (
            "CompressedDataSize past the end",
            compressed(&[("CompressedDataSize", "999999")], &zlib(&payload)),
            &|e| {
                matches!(
                    e,
                    VolumeError::Truncated {
                        what: "compressed voxel data",
                        ..
                    }
                )
            },
        ),
        (
            "not zlib data",
            compressed(&[], b"definitely not zlib data at all, not at all"),
            &|e| matches!(e, VolumeError::Decompress { method: "zlib", .. }),
        ),
        (
            "an infinity and a NaN",
            local(&with(&good, "ElementType", "MET_FLOAT"), &floats),
            &|e| {
                matches!(
                    e,
                    VolumeError::NonFinite {
                        count: 2,
                        first_index: [1, 0, 0],
                        ..
                    }
                )
            },
        ),
    ]);
}

#[test]
fn to_labels_refuses_non_labels() {
    let mut vol = small_volume();
    let labels = vol.to_labels().unwrap();
    assert_eq!(labels.data, (0..24).collect::<Vec<u16>>());
    assert_eq!(labels.affine, vol.affine);
    for (value, needle) in [
        (2.5f32, "not an integer"),
        (-1.0, "negative"),
        (70000.0, "above 65535"),
        (f32::NAN, "not a finite"),
    ] {
        let i = vol.index(2, 1, 1);
        vol.data[i] = value;
        let err = vol.to_labels().unwrap_err();
        assert!(
            matches!(
                err,
                VolumeError::NotLabels {
                    index: [2, 1, 1],
                    ..
                }
            ),
            "{err}"
        );
        assert!(err.to_string().contains(needle), "{err}");
    }
}

/// `read_labels_path` against the f32 reader followed by `to_labels`: the same labels,
/// affine and header facts, or the same refusal, on every nibabel-written fixture and bundled
/// file (datatypes, byte orders, scaling, gzip, NIfTI-2, frames).
#[test]
fn labels_read_directly_equal_the_f32_read_converted() {
    let dir = tempdir();
    let files: Vec<String> =
        serde_json::from_value(report(&["fixtures", path_str(dir.path())])).unwrap();
    let bundled = nibabel_data();
    let mut paths: Vec<(PathBuf, Option<usize>)> = files
        .iter()
        .map(|f| (PathBuf::from(f), f.contains("4d").then_some(1)))
        .collect();
    for (name, frame) in [
        ("example4d.nii.gz", Some(1)),
        ("functional.nii", Some(7)),
        ("standard.nii.gz", None),
        ("anatomical.nii", None),
    ] {
        paths.push((bundled.join(name), frame));
    }
    let (mut same, mut refused) = (0, 0);
    for (path, frame) in &paths {
        let opts = ReadOptions {
            frame: *frame,
            ..ReadOptions::default()
        };
        let via_f32 = read_volume_path(path, &opts).and_then(|s| s.volume.to_labels());
        let direct = read_labels_path(path, &opts);
        match (via_f32, direct) {
            (Ok(a), Ok(b)) => {
                assert_eq!(a.data, b.volume.data, "{}", path.display());
                assert_eq!((a.dims, a.affine), (b.volume.dims, b.volume.affine));
                let scan = read_volume_path(path, &opts).unwrap();
                assert_eq!(
                    (scan.format, scan.value_range, scan.scaling),
                    (b.format, b.value_range, b.scaling)
                );
                same += 1;
            }
            (Err(a), Err(b)) => {
                assert_eq!(a.to_string(), b.to_string(), "{}", path.display());
                refused += 1;
            }
            (a, b) => panic!(
                "{}: {a:?} but {:?}",
                path.display(),
                b.map(|s| s.volume.dims)
            ),
        }
    }
    // Both kinds must have been exercised, or the comparison proves little.
    assert!(same >= 5 && refused >= 2, "{same} read, {refused} refused");
}

/// Frames: labels come from the wanted frame only (a non-label in another frame is not
/// refused), in the interleaved layout too; the refusal names the voxel of the wanted frame.
#[test]
fn labels_come_from_the_wanted_frame() {
    let dims = [4, 3, 2];
    let dir = tempdir();
    let mut frame1 = ramp(dims, 1);
    frame1[1 + 4 * (2 + 3)] += 0.5; // voxel (1, 2, 1) of frame 1 is no label
    let per_frame = [ramp(dims, 0), frame1];
    let interleaved: Vec<f64> = (0..24)
        .flat_map(|v| per_frame.iter().map(move |p| p[v]))
        .collect();
    let header = "type: float\ndimension: 4\nsizes: 2 4 3 2\nendian: little\nkinds: vector domain domain domain\n";
    let path = dir.path().join("vector.nrrd");
    std::fs::write(
        &path,
        nrrd(header, &encode(&interleaved, "float", false), false),
    )
    .unwrap();
    let labels = read_labels_path(&path, &ReadOptions::frame(0)).unwrap();
    let expected: Vec<u16> = ramp(dims, 0).iter().map(|&v| v as u16).collect();
    assert_eq!(labels.volume.data, expected);
    let err = read_labels_path(&path, &ReadOptions::frame(1)).unwrap_err();
    assert!(
        matches!(
            err,
            VolumeError::NotLabels {
                index: [1, 2, 1],
                ..
            }
        ),
        "{err}"
    );
    assert!(err.to_string().contains("not an integer"), "{err}");
}

/// The byte budget counts 2 bytes a label, not 4: a u8 label map that the f32 read refuses
/// for size is read as labels within the same budget.
#[test]
fn labels_are_budgeted_at_two_bytes_a_voxel() {
    let dir = tempdir();
    let dims = [16, 8, 4];
    let data: Vec<u8> = (0..512).map(|i| (i % 5) as u8).collect();
    let vol = Volume::new(dims, data.clone(), DMat4::IDENTITY).unwrap();
    let path = dir.path().join("labels.nii.gz");
    write_nifti_path(&path, &vol).unwrap();
    let opts = ReadOptions {
        max_bytes: 512 * 2,
        ..ReadOptions::default()
    };
    let err = read_volume_path(&path, &opts).unwrap_err();
    assert!(
        matches!(
            err,
            VolumeError::TooLarge {
                needed: Some(2048),
                ..
            }
        ),
        "{err}"
    );
    let labels = read_labels_path(&path, &opts).unwrap().volume;
    assert_eq!(
        labels.data,
        data.iter().map(|&v| u16::from(v)).collect::<Vec<_>>()
    );
    let opts = ReadOptions {
        max_bytes: 512 * 2 - 1,
        ..ReadOptions::default()
    };
    assert!(matches!(
        read_labels_path(&path, &opts),
        Err(VolumeError::TooLarge {
            needed: Some(1024),
            ..
        })
    ));
}

#[test]
fn scan_info_describes_the_file() {
    let scan = read_nifti(&small_nifti(), &ReadOptions::default()).unwrap();
    let info = scan.info();
    assert_eq!(
        (info.dims, info.format, info.value_range),
        ([4, 3, 2], "NIfTI-1", [0.0, 23.0])
    );
    let text = info.to_string();
    for needle in ["NIfTI-1", "float32", "4 × 3 × 2", "sform", "orientation"] {
        assert!(text.contains(needle), "{needle} missing from:\n{text}");
    }
    let json = serde_json::to_value(&info).unwrap();
    assert_eq!(json["orientation"], info.orientation);
}

// ---------------------------------------------------------------------------------------
// No panics: every truncation and many single-byte changes of small valid files (the fuzz
// targets in tests/fuzz go further; this runs in CI).

#[test]
fn mutated_files_never_panic() {
    let nifti = small_nifti();
    let mut f = good_mha_fields();
    f.push(("ElementDataFile", "LOCAL".into()));
    let seeds = vec![
        ("a.nii", nifti.clone()),
        ("a.nii.gz", gzip(&nifti)),
        (
            "a.nrrd",
            nrrd(
                &good_nrrd_header(),
                &encode(&ramp([4, 3, 2], 0), "short", false),
                false,
            ),
        ),
        (
            "b.nrrd",
            nrrd(
                &good_nrrd_header(),
                &encode(&ramp([4, 3, 2], 0), "short", false),
                true,
            ),
        ),
        (
            "a.mha",
            mha(&f, &encode(&ramp([4, 3, 2], 0), "MET_SHORT", false)),
        ),
    ];
    let opts = ReadOptions {
        max_bytes: 1 << 24,
        ..ReadOptions::default()
    };
    let mut outcomes = [0usize; 2];
    for (name, seed) in &seeds {
        for len in 0..seed.len() {
            outcomes[read_volume(name, &seed[..len], &opts).is_ok() as usize] += 1;
        }
        for pos in 0..seed.len() {
            for v in [0u8, 0xff, seed[pos].wrapping_add(1), b'9', b'-', b'\n'] {
                let mut m = seed.clone();
                m[pos] = v;
                outcomes[read_volume(name, &m, &opts).is_ok() as usize] += 1;
                outcomes[read_volume(
                    name,
                    &m,
                    &ReadOptions {
                        frame: Some(1),
                        ..opts.clone()
                    },
                )
                .is_ok() as usize] += 1;
            }
        }
    }
    eprintln!("mutations: {} refused, {} read", outcomes[0], outcomes[1]);
    assert!(outcomes[0] > 0 && outcomes[1] > 0);
}

// ---------------------------------------------------------------------------------------
// Hostile inputs at the library level (the CLI runs are in tests/it/hostile.rs).

/// A detached 4×4×2 uchar header naming `name` as its data file, in both formats.
fn detached_headers(name: &str) -> [(&'static str, Vec<u8>); 2] {
    let nhdr = format!(
        "NRRD0004\ntype: uchar\ndimension: 3\nsizes: 4 4 2\nencoding: raw\nspacings: 1 1 1\ndata file: {name}\n"
    );
    let mhd = mha(
        &[
            ("NDims", "3".into()),
            ("DimSize", "4 4 2".into()),
            ("ElementType", "MET_UCHAR".into()),
            ("ElementDataFile", name.into()),
        ],
        &[],
    );
    [("h.nhdr", nhdr.into_bytes()), ("h.mhd", mhd)]
}

#[test]
fn data_file_names_leaving_the_folder_are_refused_before_fetching() {
    for name in [
        "../secret.raw",
        "sub/../../secret.raw",
        "sub\\..\\x.raw",
        "/etc/passwd",
        "/dev/zero",
        "\\\\server\\share\\x.raw",
        "C:\\x.raw",
    ] {
        for (file, header) in detached_headers(name) {
            let err = read_volume_with(file, &header, &ReadOptions::default(), &mut |n| {
                panic!("{file}: the callback was asked for {n:?}")
            })
            .unwrap_err();
            assert!(
                matches!(&err, VolumeError::DataFileRefused { name: n, .. } if n == name),
                "{file} {name}: {err}"
            );
            let field = if file.ends_with(".nhdr") {
                "`data file`"
            } else {
                "`ElementDataFile`"
            };
            assert!(err.to_string().contains(field), "{err}");
        }
    }
    // Plain names, with sub-folders, still go to the callback.
    for (file, header) in detached_headers("data/./v.raw") {
        let scan = read_volume_with(file, &header, &ReadOptions::default(), &mut |n| {
            assert_eq!(n, "data/./v.raw");
            Ok(Some(vec![3u8; 32]))
        })
        .unwrap();
        assert_eq!(scan.volume.data, vec![3.0; 32], "{file}");
    }
}

#[test]
fn data_files_by_path_stay_in_the_folder_and_are_regular() {
    use std::os::unix::fs::symlink;
    let root = tempdir();
    std::fs::write(root.path().join("secret.raw"), [9u8; 32]).unwrap();
    let dir = root.path().join("scan");
    std::fs::create_dir_all(dir.join("sub")).unwrap();
    std::fs::write(dir.join("sub/v.raw"), [5u8; 32]).unwrap();
    symlink("../secret.raw", dir.join("out.raw")).unwrap();
    symlink("sub/v.raw", dir.join("in.raw")).unwrap();
    let fifo = Command::new("mkfifo")
        .arg(dir.join("pipe.raw"))
        .status()
        .unwrap();
    assert!(fifo.success());
    let read = |name: &str, header: &(&str, Vec<u8>)| {
        let path = dir.join(format!("{}_{}", name.replace(['/', '.'], "_"), header.0));
        std::fs::write(&path, &header.1).unwrap();
        read_volume_path(&path, &ReadOptions::default())
    };
    for (name, rule) in [
        ("out.raw", "through a symbolic link"),
        ("pipe.raw", "not a regular file"),
        ("sub", "is a folder"),
    ] {
        for header in detached_headers(name) {
            let err = read(name, &header).unwrap_err();
            assert!(
                matches!(&err, VolumeError::DataFileRefused { rule: r, .. } if r.contains(rule)),
                "{name} {}: {err}",
                header.0
            );
        }
    }
    for name in ["in.raw", "sub/v.raw", "./sub/v.raw"] {
        for header in detached_headers(name) {
            let scan = read(name, &header).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!(scan.volume.data, vec![5.0; 32]);
        }
    }
    // The scan itself may not be a device.
    let err = read_volume_path("/dev/zero", &ReadOptions::default()).unwrap_err();
    assert!(matches!(err, VolumeError::NotAFile { .. }), "{err}");
}

#[test]
fn inflating_counts_against_the_budget_and_bombs_are_refused() {
    let values = ramp([4, 3, 2], 0);
    let payload = encode(&values, "short", false);
    let header = "NRRD0004\ntype: short\ndimension: 3\nsizes: 4 3 2\nendian: little\nspacings: 1 1 1\nencoding: gzip\n";
    let tight = ReadOptions {
        max_bytes: 1000,
        ..ReadOptions::default()
    };
    // A byte skip is inflated too: within the budget it reads, beyond it is refused.
    let skipped = |skip: usize| {
        let mut data = vec![0u8; skip];
        data.extend_from_slice(&payload);
        let mut bytes = format!("{header}byte skip: {skip}\n\n").into_bytes();
        bytes.extend(gzip(&data));
        read_nrrd(&bytes, &tight)
    };
    assert_eq!(skipped(900).unwrap().volume.data, ramp_f32([4, 3, 2], 0));
    assert!(
        matches!(
            skipped(960),
            Err(VolumeError::TooLarge {
                needed: Some(1008),
                limit: 1000,
                ..
            })
        ),
        "{:?}",
        skipped(960).map(|s| s.volume)
    );
    // Earlier frames of a gzipped 4D NIfTI are inflated to be skipped: they count too.
    let dims = [4usize, 3, 2];
    let mut four_d = small_nifti();
    four_d[40..44].copy_from_slice(&[4, 0, 4, 0]); // dim[0] = 4, dim[1] = 4
    four_d[48..50].copy_from_slice(&40i16.to_le_bytes()); // 40 frames of 96 bytes
    four_d.resize(352 + 40 * 96, 0);
    let gz = gzip(&four_d);
    let frame = |n| {
        read_nifti(
            &gz,
            &ReadOptions {
                frame: Some(n),
                max_bytes: 1000,
                ..ReadOptions::default()
            },
        )
    };
    assert_eq!(frame(9).unwrap().volume.dims, dims);
    assert!(matches!(frame(10), Err(VolumeError::TooLarge { .. })));
    // A stream inflating far past its voxels (here 64 MiB of zeros) is refused...
    let mut bomb = small_nifti();
    bomb.resize(bomb.len() + (64 << 20), 0);
    let err = nifti(&gzip(&bomb)).unwrap_err();
    assert!(
        matches!(err, VolumeError::Overinflated { method: "gzip", .. }),
        "{err}"
    );
    // ... while a little trailing data (padding) is not.
    let mut padded = small_nifti();
    padded.resize(padded.len() + (1 << 20), 0);
    assert_eq!(
        nifti(&gzip(&padded)).unwrap().volume.data,
        small_volume().data
    );
}

#[test]
fn tiny_voxels_are_invertible_and_degenerate_affines_are_not() {
    for spacing in [1e-2, 1e-3, 5e-5] {
        let m =
            rotation(DVec3::new(1.0, 2.0, 3.0), 0.4) * DMat3::from_diagonal(DVec3::splat(spacing));
        let vol = Volume::new([4, 3, 2], vec![1.0f32; 24], affine_of(m, DVec3::ZERO))
            .unwrap_or_else(|e| panic!("{spacing} mm: {e}"));
        let back = read_nifti(
            &write_nifti(&vol, &WriteOptions::default()).unwrap(),
            &ReadOptions::default(),
        )
        .unwrap_or_else(|e| panic!("{spacing} mm: {e}"));
        let s = back.volume.spacing();
        assert!(
            (s - DVec3::splat(spacing)).abs().max_element() < spacing * 1e-5,
            "{s}"
        );
    }
    let flat = DMat3::from_cols(DVec3::X, DVec3::Y, DVec3::new(1.0, 1.0, 0.0)) * 1e-3;
    let nan = DMat3::from_cols(DVec3::X, DVec3::new(0.0, f64::NAN, 0.0), DVec3::Z);
    for m in [flat, nan, DMat3::ZERO] {
        assert!(Volume::new([1, 1, 1], vec![0u8], affine_of(m, DVec3::ZERO)).is_err());
    }
}
