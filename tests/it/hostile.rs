//! The hostile-input catalogue (tests/hostile/README.md): every case run through the real
//! CLI in a child process, bounded in time and address space, must fail cleanly with its
//! error fragment (or, for a positive case, read), never panic, and never print the secret
//! file a header tries to reach.
//!
//! To add a case: one line in `CASES` (and the README's table). A case is a committed file
//! under tests/hostile/files/ (copied into the case's folder), or one that `make` writes there
//! (FIFOs, symbolic links, bombs and /dev/zero references cannot be committed).

use flate2::Compression;
use flate2::write::GzEncoder;
use glam::{DMat4, DVec3};
use printmesh::reconstruct::defaults::default_weights;
use printmesh::template::Organ;
use printmesh::volume::{Volume, WriteOptions, write_nifti};
use printmesh::weights::META_KEY;
use std::io::{Read, Write};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// Each command is killed after this long: every refusal here takes well under a second.
const TIME_LIMIT: Duration = Duration::from_secs(20);

/// `ulimit -v` for each command, KiB: 1 GiB of address space. The CLI's normal start (clap,
/// the glibc heap, one thread) takes a few MB of it and `surface` on a small scan stays far
/// below, so no case needs more; a reader that allocates what a header claims hits it.
const ADDRESS_SPACE_KIB: u64 = 1 << 20;

/// What the header-named files try to reach: `root/secret.raw`, one folder above the headers.
/// 32 bytes, the size of the headers' 4×4×2 uchar volume, so reading it would succeed.
const SECRET: &[u8; 32] = b"PRINTMESH-TEST-SECRET-0123456789";

/// A CLI command a case is run through.
#[derive(Clone, Copy, Debug)]
enum Cli {
    /// `printmesh info INPUT ARGS`.
    Info,
    /// `printmesh surface INPUT -o out.glb ARGS`.
    Surface,
    /// `printmesh reconstruct INPUT -o out.glb ARGS` (reads the scan before the model).
    Reconstruct,
    /// `printmesh reconstruct --phantom heart --weights INPUT -o out.glb ARGS`: a weights file.
    Weights,
    /// `printmesh train --config INPUT ARGS`: a training config.
    Train,
    /// `printmesh template --spec INPUT -o out.glb ARGS`: a template spec.
    Template,
    /// `printmesh eval --config INPUT ARGS`: an evaluation config.
    Eval,
}

/// What a case must give.
#[derive(Clone, Copy, Debug)]
enum Expect {
    /// Exit with failure, stderr holding this fragment.
    Refused(&'static str),
    /// Exit with success, stdout holding this fragment (a hostile-looking but valid file).
    Reads(&'static str),
}

/// One hostile input.
struct Case {
    /// Its name in tests/hostile/README.md.
    name: &'static str,
    /// The input: a file in the case's folder (`scan/`), or an absolute path.
    input: &'static str,
    /// Writes generated files into the case's folder (committed files are always there).
    make: Option<fn(&Path)>,
    /// Arguments after the input.
    args: &'static [&'static str],
    /// The commands it is run through.
    commands: &'static [Cli],
    expect: Expect,
}

const INFO: &[Cli] = &[Cli::Info];
const ALL: &[Cli] = &[Cli::Info, Cli::Surface, Cli::Reconstruct];
const READERS: &[Cli] = &[Cli::Info, Cli::Surface];
const WEIGHTS: &[Cli] = &[Cli::Weights];
const TRAIN: &[Cli] = &[Cli::Train];
const TEMPLATE: &[Cli] = &[Cli::Template];
const SURFACE: &[Cli] = &[Cli::Surface];
const EVAL: &[Cli] = &[Cli::Eval];
const TENSOR_LIMIT: &str = "MAX_GRID_VOXEL_CHANNELS";

const PARENT: &str = "is refused: a `..` component";
const ABSOLUTE: &str = "is refused: an absolute path";
const ESCAPES: &str = "is refused: it resolves (through a symbolic link) to a file outside";
const NOT_REGULAR: &str = "is refused: it is not a regular file (a FIFO, device or socket)";
const FOLDER: &str = "is refused: it is a folder, not a regular file";
const OVER_BUDGET: &str = "over the limit of 2147483648 bytes (ReadOptions::max_bytes, by default \
    printmesh::limits::MAX_SCAN_BYTES";
const WALL_AS_PART: &str = r#"cells[0].part: "LV_RV" is a wall, not a part"#;
/// The reader's budget in `surface`: MAX_SURFACE_VOXELS voxels as u16 labels.
const SURFACE_BUDGET: &str = "over the limit of 536870912 bytes (ReadOptions::max_bytes, by \
    default printmesh::limits::MAX_SCAN_BYTES: raise it if the file is genuine); `surface` reads \
    at most 536870912 bytes, 268435456 voxels as u16 labels (printmesh::limits::MAX_SURFACE_VOXELS)";

macro_rules! case {
    ($name:literal, $input:literal, $commands:expr, $expect:expr) => {
        case!($name, $input, None, &[], $commands, $expect)
    };
    ($name:literal, $input:literal, $make:expr, $args:expr, $commands:expr, $expect:expr) => {
        Case {
            name: $name,
            input: $input,
            make: $make,
            args: $args,
            commands: $commands,
            expect: $expect,
        }
    };
}

/// The catalogue. Data-file cases come in pairs: NRRD `data file` and MetaImage
/// `ElementDataFile`.
const CASES: &[Case] = &[
    case!("nrrd-parent", "parent.nhdr", ALL, Expect::Refused(PARENT)),
    case!("mhd-parent", "parent.mhd", READERS, Expect::Refused(PARENT)),
    case!(
        "nrrd-sub-parent",
        "sub_parent.nhdr",
        INFO,
        Expect::Refused(PARENT)
    ),
    case!(
        "mhd-sub-parent",
        "sub_parent.mhd",
        INFO,
        Expect::Refused(PARENT)
    ),
    case!(
        "nrrd-etc-passwd",
        "etc_passwd.nhdr",
        INFO,
        Expect::Refused(ABSOLUTE)
    ),
    case!(
        "mhd-etc-passwd",
        "etc_passwd.mhd",
        INFO,
        Expect::Refused(ABSOLUTE)
    ),
    case!(
        "nrrd-proc-environ",
        "proc_environ.nhdr",
        INFO,
        Expect::Refused(ABSOLUTE)
    ),
    case!(
        "mhd-proc-environ",
        "proc_environ.mhd",
        INFO,
        Expect::Refused(ABSOLUTE)
    ),
    case!(
        "nrrd-dev-zero",
        "dev_zero.nhdr",
        INFO,
        Expect::Refused(ABSOLUTE)
    ),
    case!(
        "mhd-dev-zero",
        "dev_zero.mhd",
        INFO,
        Expect::Refused(ABSOLUTE)
    ),
    case!(
        "nrrd-fifo",
        "fifo.nhdr",
        READERS,
        Expect::Refused(NOT_REGULAR)
    ),
    case!(
        "mhd-fifo",
        "fifo.mhd",
        READERS,
        Expect::Refused(NOT_REGULAR)
    ),
    case!(
        "nrrd-symlink-out",
        "symlink_out.nhdr",
        ALL,
        Expect::Refused(ESCAPES)
    ),
    case!(
        "mhd-symlink-out",
        "symlink_out.mhd",
        READERS,
        Expect::Refused(ESCAPES)
    ),
    case!(
        "nrrd-symlink-dev-zero",
        "symlink_dev_zero.nhdr",
        INFO,
        Expect::Refused(ESCAPES)
    ),
    case!(
        "mhd-symlink-dev-zero",
        "symlink_dev_zero.mhd",
        INFO,
        Expect::Refused(ESCAPES)
    ),
    case!(
        "nrrd-directory",
        "directory.nhdr",
        INFO,
        Expect::Refused(FOLDER)
    ),
    case!(
        "mhd-directory",
        "directory.mhd",
        INFO,
        Expect::Refused(FOLDER)
    ),
    case!(
        "nrrd-inside",
        "inside.nhdr",
        READERS,
        Expect::Reads("format       NRRD")
    ),
    case!(
        "mhd-inside",
        "inside.mhd",
        READERS,
        Expect::Reads("format       MetaImage")
    ),
    case!(
        "nrrd-symlink-inside",
        "symlink_inside.nhdr",
        INFO,
        Expect::Reads("format       NRRD")
    ),
    case!(
        "mhd-symlink-inside",
        "symlink_inside.mhd",
        INFO,
        Expect::Reads("format       MetaImage")
    ),
    case!(
        "nrrd-gzip-huge-skip",
        "huge_skip.nrrd",
        Some(make_huge_skip_nrrd),
        &[],
        INFO,
        Expect::Refused(OVER_BUDGET)
    ),
    case!(
        "nrrd-gzip-huge-skip-surface",
        "huge_skip.nrrd",
        Some(make_huge_skip_nrrd),
        &[],
        SURFACE,
        Expect::Refused(SURFACE_BUDGET)
    ),
    case!(
        "nifti-gzip-bomb",
        "bomb.nii.gz",
        Some(make_bomb),
        &[],
        ALL,
        Expect::Refused("refused as a decompression bomb")
    ),
    case!(
        "nifti-gzip-bomb-in-budget",
        "bomb_in_budget.nii.gz",
        Some(make_bomb_in_budget),
        &[],
        INFO,
        Expect::Refused("not enough memory")
    ),
    case!(
        "zip-declared-huge",
        "declared_huge.zip",
        Some(make_zip_declared_huge),
        &[],
        INFO,
        Expect::Refused(
            "zip: the archive's inflated members is 8053063680 bytes, over the limit of 2147483648 bytes"
        )
    ),
    case!(
        "zip-lying-size",
        "lying_size.zip",
        Some(make_zip_lying_size),
        &[],
        INFO,
        Expect::Refused("File is larger than its declared uncompressed size")
    ),
    case!(
        "zip-member-in-budget",
        "member_in_budget.zip",
        Some(make_zip_member_in_budget),
        &[],
        INFO,
        Expect::Refused(
            "zip: cannot allocate 2040109465 bytes for an inflated member: not enough memory"
        )
    ),
    case!(
        "nifti-4d-late-frame",
        "late_frame.nii.gz",
        Some(make_late_frame),
        &["--frame", "2999"],
        INFO,
        Expect::Refused(OVER_BUDGET)
    ),
    case!(
        "nifti-absurd-dims",
        "absurd_dims.nii",
        Some(make_absurd_dims),
        &[],
        INFO,
        Expect::Refused(OVER_BUDGET)
    ),
    case!(
        "nifti-absurd-dims-surface",
        "absurd_dims.nii",
        Some(make_absurd_dims),
        &[],
        SURFACE,
        Expect::Refused(SURFACE_BUDGET)
    ),
    case!(
        "nifti2-overflowing-dims",
        "overflowing_dims.nii",
        Some(make_overflowing_dims),
        &[],
        INFO,
        Expect::Refused("more than 2^64 bytes")
    ),
    case!(
        "nifti-truncated",
        "truncated.nii",
        Some(make_truncated),
        &[],
        READERS,
        Expect::Refused("truncated voxel data")
    ),
    case!(
        "nifti-nan-affine",
        "nan_sform.nii",
        Some(make_nan_sform),
        &[],
        READERS,
        Expect::Refused("header field `srow_y`")
    ),
    case!(
        "nrrd-nan-direction",
        "nan_direction.nrrd",
        INFO,
        Expect::Refused("is not finite")
    ),
    case!(
        "mha-nan-matrix",
        "nan_matrix.mha",
        INFO,
        Expect::Refused("not finite")
    ),
    case!(
        "scan-dev-zero",
        "/dev/zero",
        INFO,
        Expect::Refused("it is a character device")
    ),
    case!(
        "weights-huge-tensors",
        "huge.safetensors",
        Some(make_huge_weights),
        &[],
        WEIGHTS,
        Expect::Refused(TENSOR_LIMIT)
    ),
    case!(
        "weights-deep-decoder",
        "deep_decoder.safetensors",
        Some(make_deep_decoder_weights),
        &[],
        WEIGHTS,
        Expect::Refused(
            "the \"printmesh\" metadata field model.decoder.stages: subdivision levels of the last \
             decoder stage (template_level + decoder_stages - 1) is 10, the limit is 6 \
             (printmesh::limits::MAX_SUBDIVISION_LEVELS)"
        )
    ),
    case!(
        "weights-many-stages",
        "many_stages.safetensors",
        Some(make_many_stages_weights),
        &[],
        WEIGHTS,
        Expect::Refused(
            "the \"printmesh\" metadata field model.decoder.stages: 8 is outside 1..=5 \
             (printmesh::limits::MAX_DECODER_STAGES)"
        )
    ),
    case!(
        "weights-truncated",
        "truncated.safetensors",
        Some(make_truncated_weights),
        &[],
        WEIGHTS,
        Expect::Refused("lie outside the")
    ),
    case!(
        "config-huge-grid",
        "huge.train.json",
        Some(make_huge_config),
        &[],
        TRAIN,
        Expect::Refused(TENSOR_LIMIT)
    ),
    case!(
        "json-dev-zero",
        "/dev/zero",
        &[Cli::Train, Cli::Template],
        Expect::Refused(
            "the size of /dev/zero in bytes is at least 4194305, the limit is 4194304 \
             (printmesh::limits::MAX_SPEC_FILE_BYTES)"
        )
    ),
    case!(
        "config-huge-dataset",
        "config_huge_dataset.train.json",
        TRAIN,
        Expect::Refused(
            "dataset.layout.count is 1000000000000, the limit is 65536 \
             (printmesh::limits::MAX_DATASET_CASES)"
        )
    ),
    case!(
        "eval-huge-dataset",
        "eval_huge_dataset.json",
        EVAL,
        Expect::Refused(
            "dataset.layout.count is 1000000000000, the limit is 65536 \
             (printmesh::limits::MAX_DATASET_CASES)"
        )
    ),
    case!(
        "config-data-template-deep-decoder",
        "config_data_template_deep_decoder.train.json",
        TRAIN,
        Expect::Refused(
            "training config is not valid: faces of the last decoder stage (the template's 35724 \
             × 4^4) is 9145344, the limit is 4194304 (printmesh::limits::MAX_TEMPLATE_FACES)"
        )
    ),
    case!(
        "config-deep-decoder",
        "config_deep_decoder.train.json",
        TRAIN,
        Expect::Refused(
            "subdivision levels of the last decoder stage (template_level + decoder_stages - 1) \
             is 10, the limit is 6 (printmesh::limits::MAX_SUBDIVISION_LEVELS)"
        )
    ),
    case!(
        "config-wall-as-part",
        "config_wall_as_part.train.json",
        TRAIN,
        Expect::Refused(WALL_AS_PART)
    ),
    case!(
        "spec-wall-as-part",
        "spec_wall_as_part.json",
        TEMPLATE,
        Expect::Refused(WALL_AS_PART)
    ),
    case!(
        "spec-300k-parts",
        "parts_300k.json",
        Some(make_300k_parts),
        &[],
        TEMPLATE,
        Expect::Refused("the limit is 4194304 (printmesh::limits::MAX_SPEC_FILE_BYTES)")
    ),
    case!(
        "spec-130k-parts",
        "parts_130k.json",
        Some(make_130k_parts),
        &[],
        TEMPLATE,
        Expect::Refused(
            "parts in the template spec is 130000, the limit is 255 (printmesh::limits::MAX_PARTS)"
        )
    ),
    case!(
        "spec-huge-coordinate",
        "spec_huge_coordinate.json",
        TEMPLATE,
        Expect::Refused(
            "cells[0].at: [1e300, 0.0, 0.0]: each coordinate must be finite, at most 1000 in \
             magnitude (printmesh::limits::MAX_CELL_COORDINATE)"
        )
    ),
    case!(
        "spec-huge-colour",
        "spec_huge_colour.json",
        TEMPLATE,
        Expect::Refused("parts[0].colour: [1e30, 0.0, 0.0]: components must lie in [0, 1]")
    ),
    case!(
        "spec-nan-coordinate",
        "spec_nan_coordinate.json",
        TEMPLATE,
        Expect::Refused("template spec is not valid JSON: expected value at line 1 column 601")
    ),
    case!(
        "spec-overflow-coordinate",
        "spec_overflow_coordinate.json",
        TEMPLATE,
        Expect::Refused(
            "template spec is not valid JSON: number out of range at line 1 column 605"
        )
    ),
    case!(
        "spec-truncated",
        "spec_truncated.json",
        TEMPLATE,
        Expect::Refused("template spec is not valid JSON: EOF while parsing a value at line 1")
    ),
    case!(
        "surface-many-labels",
        "labels_4096.nii.gz",
        Some(make_many_labels),
        &[],
        SURFACE,
        Expect::Refused(
            "labels to mesh is 4096, the limit is 255 (printmesh::limits::MAX_SURFACE_LABELS)"
        )
    ),
    case!(
        "surface-many-walls",
        "noise_200_labels.nii.gz",
        Some(make_many_walls),
        &[],
        SURFACE,
        Expect::Refused(
            "walls (touching pairs of labels) of the surface is 17094, the limit is 4096 \
             (printmesh::limits::MAX_WALLS)"
        )
    ),
    case!(
        "surface-checkerboard",
        "checkerboard.nii.gz",
        Some(make_checkerboard),
        &[],
        SURFACE,
        Expect::Refused(
            "faces of the surface (voxel faces between different labels) is 9336408, the \
             limit is 2097152 (printmesh::limits::MAX_SURFACE_FACES)"
        )
    ),
    case!(
        "surface-over-voxel-limit",
        "bomb_in_budget.nii.gz",
        Some(make_bomb_in_budget),
        &[],
        SURFACE,
        Expect::Refused(SURFACE_BUDGET)
    ),
    case!(
        "nifti-10um-voxels",
        "voxels_10um.nii.gz",
        Some(make_10um),
        &[],
        READERS,
        Expect::Reads("spacing      0.010000 × 0.010000 × 0.010000 mm")
    ),
    case!(
        "nifti-50nm-voxels",
        "voxels_50nm.nii",
        Some(make_50nm),
        &[],
        READERS,
        Expect::Reads("spacing      0.000050 × 0.000050 × 0.000050 mm")
    ),
];

#[test]
fn hostile_inputs_fail_cleanly_through_the_cli() {
    let mut failures = Vec::new();
    eprintln!(
        "{:<28} {:<12} {:>8} {:>10}  outcome",
        "case", "command", "wall ms", "peak KiB"
    );
    for case in CASES {
        let root = tempfile::tempdir().expect("temporary folder");
        let scan = build_folder(root.path());
        if let Some(make) = case.make {
            make(&scan);
        }
        let input = if case.input.starts_with('/') {
            PathBuf::from(case.input)
        } else {
            scan.join(case.input)
        };
        for &cli in case.commands {
            let run = run_cli(cli, &input, case.args, &scan);
            let verdict = judge(case, &run);
            eprintln!(
                "{:<28} {:<12} {:>8} {:>10}  {}",
                case.name,
                format!("{cli:?}").to_lowercase(),
                run.wall.as_millis(),
                run.peak_kib.map_or("-".into(), |k| k.to_string()),
                verdict.as_deref().unwrap_or("ok")
            );
            if let Some(why) = verdict {
                failures.push(format!(
                    "{} ({cli:?}): {why}\n  stdout: {}\n  stderr: {}",
                    case.name,
                    run.stdout.trim(),
                    run.stderr.trim()
                ));
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// Why `run` does not meet the case, or `None`.
fn judge(case: &Case, run: &Run) -> Option<String> {
    if run.timed_out {
        return Some(format!("still running after {TIME_LIMIT:?}: killed"));
    }
    if run.stderr.contains("panicked") {
        return Some("panicked".into());
    }
    let secret = String::from_utf8_lossy(SECRET);
    if run.stdout.contains(&*secret) || run.stderr.contains(&*secret) {
        return Some("printed the secret file's content".into());
    }
    match case.expect {
        Expect::Refused(fragment) => {
            if run.success {
                Some("succeeded, but must be refused".into())
            } else if !run.stderr.contains(fragment) {
                Some(format!("stderr lacks {fragment:?}"))
            } else {
                None
            }
        }
        Expect::Reads(fragment) => {
            if !run.success {
                Some("failed, but must read".into())
            } else if matches!(run.cli, Cli::Info) && !run.stdout.contains(fragment) {
                Some(format!("stdout lacks {fragment:?}"))
            } else {
                None
            }
        }
    }
}

/// `root/secret.raw` and the header folder `root/scan/` holding every committed file and what
/// the data-file cases point at: a FIFO, symbolic links out (to the secret, to /dev/zero) and
/// in, a sub-folder, and a good data file.
fn build_folder(root: &Path) -> PathBuf {
    std::fs::write(root.join("secret.raw"), SECRET).unwrap();
    let scan = root.join("scan");
    std::fs::create_dir_all(scan.join("sub")).unwrap();
    std::fs::create_dir_all(scan.join("data")).unwrap();
    let files = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/hostile/files");
    for entry in std::fs::read_dir(&files).unwrap() {
        let path = entry.unwrap().path();
        std::fs::copy(&path, scan.join(path.file_name().unwrap())).unwrap();
    }
    std::fs::write(scan.join("data/volume.raw"), [7u8; 32]).unwrap();
    let status = Command::new("mkfifo")
        .arg(scan.join("pipe.raw"))
        .status()
        .expect("mkfifo (coreutils)");
    assert!(status.success(), "mkfifo failed");
    use std::os::unix::fs::symlink;
    symlink("../secret.raw", scan.join("link.raw")).unwrap();
    symlink("/dev/zero", scan.join("zero.raw")).unwrap();
    symlink("data/volume.raw", scan.join("link_in.raw")).unwrap();
    scan
}

/// What a child run gave.
struct Run {
    cli: Cli,
    success: bool,
    timed_out: bool,
    stdout: String,
    stderr: String,
    wall: Duration,
    /// Peak resident memory: GNU time's, else VmHWM sampled while it ran (`None` when it
    /// ended before the first sample).
    peak_kib: Option<u64>,
}

/// Runs the CLI under `ulimit -v` and the time limit, output captured by threads (so a full
/// pipe never stalls it), its peak memory sampled from /proc.
fn run_cli(cli: Cli, input: &Path, args: &[&str], dir: &Path) -> Run {
    let out = dir.join("out.glb");
    let mut argv: Vec<std::ffi::OsString> = match cli {
        Cli::Info => vec!["info".into(), input.into()],
        Cli::Surface => vec!["surface".into(), input.into(), "-o".into(), out.into()],
        Cli::Reconstruct => vec!["reconstruct".into(), input.into(), "-o".into(), out.into()],
        Cli::Weights => vec![
            "reconstruct".into(),
            "--phantom".into(),
            "heart".into(),
            "--weights".into(),
            input.into(),
            "-o".into(),
            out.into(),
        ],
        Cli::Train => vec!["train".into(), "--config".into(), input.into()],
        Cli::Eval => vec!["eval".into(), "--config".into(), input.into()],
        Cli::Template => vec![
            "template".into(),
            "--spec".into(),
            input.into(),
            "-o".into(),
            out.into(),
        ],
    };
    argv.extend(args.iter().map(Into::into));
    if !matches!(cli, Cli::Info | Cli::Train) {
        argv.push("--force".into());
    }
    // GNU time reports the peak resident memory exactly; without it, /proc is sampled.
    let timer = Path::new(GNU_TIME).exists();
    let exec = if timer {
        format!("exec {GNU_TIME} -f '{PEAK_TAG}%M'")
    } else {
        "exec".to_string()
    };
    let start = Instant::now();
    let mut child = Command::new("sh")
        .arg("-c")
        .arg(format!(
            "ulimit -v {ADDRESS_SPACE_KIB} && {exec} \"$0\" \"$@\""
        ))
        .arg(env!("CARGO_BIN_EXE_printmesh"))
        .args(&argv)
        .current_dir(dir)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        // Its own process group, so a kill reaches the CLI under GNU time too (which forks).
        .process_group(0)
        .spawn()
        .expect("sh");
    let collect = |mut pipe: Box<dyn Read + Send>| {
        std::thread::spawn(move || {
            let mut text = Vec::new();
            let _ = pipe.read_to_end(&mut text);
            String::from_utf8_lossy(&text).into_owned()
        })
    };
    let stdout = collect(Box::new(child.stdout.take().unwrap()));
    let stderr = collect(Box::new(child.stderr.take().unwrap()));
    let status_file = format!("/proc/{}/status", child.id());
    let mut peak_kib = None;
    let mut timed_out = false;
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        if let Some(kib) = vm_hwm(&status_file) {
            peak_kib = Some(peak_kib.map_or(kib, |p: u64| p.max(kib)));
        }
        if start.elapsed() > TIME_LIMIT {
            timed_out = true;
            let group = format!("-{}", child.id());
            let _ = Command::new("kill").args(["-KILL", "--", &group]).status();
            break child.wait().unwrap();
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    let wall = start.elapsed();
    let mut stderr = stderr.join().unwrap();
    if let Some(at) = stderr.rfind(PEAK_TAG) {
        let tail = stderr.get(at + PEAK_TAG.len()..).unwrap_or_default();
        peak_kib = tail.trim().parse().ok().or(peak_kib);
        stderr.truncate(at);
    }
    Run {
        cli,
        success: status.success(),
        timed_out,
        stdout: stdout.join().unwrap(),
        stderr,
        wall,
        peak_kib,
    }
}

/// The shipped heart model with its metadata claiming a 1024³ grid and 256 base channels:
/// every field within its own range, but the largest tensor 1024³ × 512 f32 (2 TiB). Must be
/// refused from the metadata, before a network is built.
fn make_huge_weights(dir: &Path) {
    write_edited_heart_weights(&dir.join("huge.safetensors"), |meta| {
        meta["preprocessing"]["grid"] = serde_json::json!([1024, 1024, 1024]);
        meta["model"]["unet"]["base_channels"] = serde_json::json!(256);
    });
}

/// The shipped heart model on a level-6 template with 5 decoder stages (each within its own
/// range): the last stage a level-10 mesh, 150 · 4^10 faces. Refused from the metadata, as
/// the training config is.
fn make_deep_decoder_weights(dir: &Path) {
    write_edited_heart_weights(&dir.join("deep_decoder.safetensors"), |meta| {
        meta["template"]["subdivision_level"] = serde_json::json!(6);
        meta["model"]["decoder"]["stages"] = serde_json::json!(5);
    });
}

/// The shipped heart model on a level-6 template with 8 decoder stages (the format's old
/// cap): ~150 · 4^13 faces were subdivided once; 8 is more stages than training allows.
fn make_many_stages_weights(dir: &Path) {
    write_edited_heart_weights(&dir.join("many_stages.safetensors"), |meta| {
        meta["template"]["subdivision_level"] = serde_json::json!(6);
        meta["model"]["decoder"]["stages"] = serde_json::json!(8);
    });
}

/// The shipped heart model with its `"printmesh"` metadata edited by `edit`, written to
/// `path` (the tensors as shipped).
fn write_edited_heart_weights(path: &Path, edit: impl Fn(&mut serde_json::Value)) {
    let bytes = default_weights(Organ::Heart).unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let mut header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    let meta = header["__metadata__"][META_KEY]
        .as_str()
        .unwrap()
        .to_string();
    let mut meta: serde_json::Value = serde_json::from_str(&meta).unwrap();
    edit(&mut meta);
    header["__metadata__"][META_KEY] = serde_json::Value::String(meta.to_string());
    let header = serde_json::to_vec(&header).unwrap();
    let mut out = (header.len() as u64).to_le_bytes().to_vec();
    out.extend(header);
    out.extend(&bytes[8 + n..]);
    std::fs::write(path, out).unwrap();
}

/// The shipped heart model cut in the middle of its tensor data.
fn make_truncated_weights(dir: &Path) {
    let bytes = default_weights(Organ::Heart).unwrap();
    std::fs::write(dir.join("truncated.safetensors"), &bytes[..bytes.len() / 2]).unwrap();
}

/// A training config whose grid and channels each pass their own range but together make a
/// 1024³ × 128 tensor.
fn make_huge_config(dir: &Path) {
    let out = dir.join("run");
    let json = format!(
        r#"{{"organ": "heart", "steps": 1, "grid": [1024, 1024, 1024],
            "unet_base_channels": 64, "output_dir": {:?}}}"#,
        out.to_str().unwrap()
    );
    std::fs::write(dir.join("huge.train.json"), json).unwrap();
}

/// A template spec of `n` parts (all named "a", so the file stays small: the part count is
/// checked before the names).
fn many_parts(n: usize) -> String {
    let part = r#"{"name":"a","colour":[0,0,0]}"#;
    format!(
        r#"{{"organ":"x","description":"","parts":[{}],"cells":[],"walls":[]}}"#,
        vec![part; n].join(",")
    )
}

/// 300,000 parts: 8.7 MB, over the cap on a spec file's size.
fn make_300k_parts(dir: &Path) {
    std::fs::write(dir.join("parts_300k.json"), many_parts(300_000)).unwrap();
}

/// 130,000 parts: 3.9 MB, within the file cap, refused by the part count.
fn make_130k_parts(dir: &Path) {
    std::fs::write(dir.join("parts_130k.json"), many_parts(130_000)).unwrap();
}

/// A u16 label volume of `dims` as gzip NIfTI, 1 mm voxels.
fn write_labels(dir: &Path, name: &str, dims: [usize; 3], labels: impl Fn(usize) -> u16) {
    let data = (0..dims.iter().product()).map(labels).collect();
    let vol = Volume::new(dims, data, DMat4::IDENTITY).unwrap();
    let bytes = write_nifti(&vol, &WriteOptions { gzip: true }).unwrap();
    std::fs::write(dir.join(name), bytes).unwrap();
}

/// 16³ voxels, 4096 distinct labels (one per voxel).
fn make_many_labels(dir: &Path) {
    write_labels(dir, "labels_4096.nii.gz", [16; 3], |i| i as u16 + 1);
}

/// 24³ voxels of noise over 200 labels: nearly every pair of labels touches somewhere.
fn make_many_walls(dir: &Path) {
    write_labels(dir, "noise_200_labels.nii.gz", [24; 3], |i| {
        // splitmix64 of the index: neighbours' labels are independent.
        let mut h = (i as u64).wrapping_add(0x9E37_79B9_7F4A_7C15);
        h = (h ^ (h >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        h = (h ^ (h >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        1 + ((h ^ (h >> 31)) % 200) as u16
    });
}

/// A 146³ checkerboard of label 1 and background (a 14 KB file): each label voxel has six
/// faces, 9.3M in all.
fn make_checkerboard(dir: &Path) {
    let n = 146;
    write_labels(dir, "checkerboard.nii.gz", [n; 3], |i| {
        ((i % n + (i / n) % n + i / (n * n)) % 2) as u16
    });
}

/// GNU time, for the peak resident memory of each run.
const GNU_TIME: &str = "/usr/bin/time";
/// What GNU time's report line starts with, so it is told apart from the CLI's stderr.
const PEAK_TAG: &str = "hostile-peak-rss-kib=";

fn vm_hwm(status_file: &str) -> Option<u64> {
    let text = std::fs::read_to_string(status_file).ok()?;
    let line = text.lines().find(|l| l.starts_with("VmHWM:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

// ---------------------------------------------------------------------------------------
// Generated cases.

fn gzip(bytes: &[u8]) -> Vec<u8> {
    let mut enc = GzEncoder::new(Vec::new(), Compression::default());
    enc.write_all(bytes).unwrap();
    enc.finish().unwrap()
}

/// `n` × 64 MiB of zeros as gzip members (64 KiB each), computed once: a bomb's body.
fn zero_members(n: usize) -> Vec<u8> {
    static MEMBER: OnceLock<Vec<u8>> = OnceLock::new();
    let member = MEMBER.get_or_init(|| gzip(&vec![0u8; 64 << 20]));
    member.repeat(n)
}

/// A NIfTI-1 file of `dims` u8 voxels, 1 mm, with the header's dim[] then overwritten by
/// `dim` (so it may claim more than it holds).
fn nifti_u8(dims: [usize; 3], dim: Option<[i16; 5]>) -> Vec<u8> {
    let n = dims.iter().product();
    let vol = Volume::new(dims, vec![1u8; n], DMat4::IDENTITY).unwrap();
    let mut bytes = write_nifti(&vol, &WriteOptions::default()).unwrap();
    if let Some(dim) = dim {
        for (i, d) in dim.iter().enumerate() {
            bytes[40 + 2 * i..42 + 2 * i].copy_from_slice(&d.to_le_bytes());
        }
    }
    bytes
}

/// A zip archive written by hand, so that its headers can lie: each member (name, method
/// (0 stored, 8 deflated), the bytes stored, the uncompressed size declared), CRC 0.
fn zip_archive(members: &[(&str, u16, &[u8], u32)]) -> Vec<u8> {
    let mut out = Vec::new();
    let mut central = Vec::new();
    for &(name, method, data, declared) in members {
        let offset = out.len() as u32;
        // Version 2.0, no flags, 1980-01-01 00:00, CRC 0, stored size, declared size.
        let fields = |sig: u32, central: bool| {
            let mut h = sig.to_le_bytes().to_vec();
            if central {
                h.extend(20u16.to_le_bytes());
            }
            for v in [20u16, 0, method, 0, 0x21] {
                h.extend(v.to_le_bytes());
            }
            for v in [0u32, data.len() as u32, declared] {
                h.extend(v.to_le_bytes());
            }
            h.extend((name.len() as u16).to_le_bytes());
            h.extend(0u16.to_le_bytes());
            h
        };
        out.extend(fields(0x0403_4b50, false));
        out.extend(name.as_bytes());
        out.extend(data);
        central.extend(fields(0x0201_4b50, true));
        // Comment length, disk, internal and external attributes, local header offset.
        for v in [0u16, 0, 0] {
            central.extend(v.to_le_bytes());
        }
        central.extend(0u32.to_le_bytes());
        central.extend(offset.to_le_bytes());
        central.extend(name.as_bytes());
    }
    let at = out.len() as u32;
    out.extend(&central);
    out.extend(0x0605_4b50u32.to_le_bytes());
    for v in [0u16, 0, members.len() as u16, members.len() as u16] {
        out.extend(v.to_le_bytes());
    }
    out.extend((central.len() as u32).to_le_bytes());
    out.extend(at.to_le_bytes());
    out.extend(0u16.to_le_bytes());
    out
}

fn deflate(bytes: &[u8]) -> Vec<u8> {
    let mut enc = flate2::write::DeflateEncoder::new(Vec::new(), Compression::default());
    enc.write_all(bytes).unwrap();
    enc.finish().unwrap()
}

/// Two stored members declaring 3.75 GiB each (7.5 GiB in all) in a 200-byte archive.
fn make_zip_declared_huge(dir: &Path) {
    let zip = zip_archive(&[
        ("a.dcm", 0, b"DICM", 0xF000_0000),
        ("b.dcm", 0, b"DICM", 0xF000_0000),
    ]);
    std::fs::write(dir.join("declared_huge.zip"), zip).unwrap();
}

/// One member declaring 1 MiB whose deflated data inflates to 64 MiB.
fn make_zip_lying_size(dir: &Path) {
    let zip = zip_archive(&[("slice.dcm", 8, &deflate(&vec![0u8; 64 << 20]), 1 << 20)]);
    std::fs::write(dir.join("lying_size.zip"), zip).unwrap();
}

/// One member declaring 1.9 GiB (within the 2 GiB budget, more than the process may have).
fn make_zip_member_in_budget(dir: &Path) {
    let zip = zip_archive(&[("slice.dcm", 8, &deflate(&[0u8; 1024]), 0x7999_9999)]);
    std::fs::write(dir.join("member_in_budget.zip"), zip).unwrap();
}

/// 8³ voxels, then 4 GiB of zeros: a 4 MB file.
fn make_bomb(dir: &Path) {
    let mut bytes = gzip(&nifti_u8([8, 8, 8], None));
    bytes.extend(zero_members(64));
    std::fs::write(dir.join("bomb.nii.gz"), bytes).unwrap();
}

/// A header claiming 1024×1024×400 u8 (within the 2 GiB budget: 1.6 GiB as f32) over 4 GiB
/// of zeros: the reader inflates what the header claims and runs out of address space.
fn make_bomb_in_budget(dir: &Path) {
    let header = nifti_u8([1, 1, 1], Some([3, 1024, 1024, 400, 1]));
    let mut bytes = gzip(&header[..352]);
    bytes.extend(zero_members(64));
    std::fs::write(dir.join("bomb_in_budget.nii.gz"), bytes).unwrap();
}

/// 3000 frames of 1024×1024 u8 (1 MiB each) over 4 GiB of zeros, frame 2999 asked for:
/// inflating the 2999 frames before it, only to skip them, would exceed the budget.
fn make_late_frame(dir: &Path) {
    let header = nifti_u8([1, 1, 1], Some([4, 1024, 1024, 1, 3000]));
    let mut bytes = gzip(&header[..352]);
    bytes.extend(zero_members(64));
    std::fs::write(dir.join("late_frame.nii.gz"), bytes).unwrap();
}

/// NRRD gzip data after a byte skip of 10^15 inflated bytes (over 4 GiB of zeros).
fn make_huge_skip_nrrd(dir: &Path) {
    let mut bytes = b"NRRD0004\ntype: uchar\ndimension: 3\nsizes: 2 2 2\nencoding: gzip\n\
        byte skip: 1000000000000000\nspacings: 1 1 1\n\n"
        .to_vec();
    bytes.extend(zero_members(64));
    std::fs::write(dir.join("huge_skip.nrrd"), bytes).unwrap();
}

/// 32767³ u8 claimed by a 360-byte file.
fn make_absurd_dims(dir: &Path) {
    let bytes = nifti_u8([2, 2, 2], Some([3, 32767, 32767, 32767, 1]));
    std::fs::write(dir.join("absurd_dims.nii"), bytes).unwrap();
}

/// A NIfTI-2 header whose three dimensions of 2^40 overflow 64 bits when multiplied.
fn make_overflowing_dims(dir: &Path) {
    let mut h = vec![0u8; 544];
    h[0..4].copy_from_slice(&540i32.to_le_bytes());
    h[4..12].copy_from_slice(b"n+2\0\r\n\x1a\n");
    h[12..14].copy_from_slice(&2i16.to_le_bytes()); // uint8
    h[16..24].copy_from_slice(&3i64.to_le_bytes());
    for axis in 0..3 {
        let at = 24 + 8 * axis;
        h[at..at + 8].copy_from_slice(&(1i64 << 40).to_le_bytes());
    }
    for axis in 1..4 {
        let at = 104 + 8 * axis;
        h[at..at + 8].copy_from_slice(&1f64.to_le_bytes());
    }
    h[168..176].copy_from_slice(&544i64.to_le_bytes());
    std::fs::write(dir.join("overflowing_dims.nii"), h).unwrap();
}

/// 16³ voxels, the last half of them cut off.
fn make_truncated(dir: &Path) {
    let bytes = nifti_u8([16, 16, 16], None);
    std::fs::write(dir.join("truncated.nii"), &bytes[..bytes.len() - 2048]).unwrap();
}

/// An sform whose srow_y holds a NaN.
fn make_nan_sform(dir: &Path) {
    let mut bytes = nifti_u8([2, 2, 2], None);
    bytes[296..300].copy_from_slice(&f32::NAN.to_le_bytes());
    std::fs::write(dir.join("nan_sform.nii"), bytes).unwrap();
}

/// A labelled cube in 16³ voxels of `spacing` mm.
fn labelled_cube(spacing: f64) -> Volume<u16> {
    let n = 16;
    let data = (0..n * n * n)
        .map(|i| {
            let (x, y, z) = (i % n, (i / n) % n, i / (n * n));
            u16::from([x, y, z].iter().all(|&c| (4..12).contains(&c)))
        })
        .collect();
    let affine = DMat4::from_scale(DVec3::splat(spacing));
    Volume::new([n, n, n], data, affine).unwrap()
}

/// Micro-CT-sized voxels (10 µm): must read and mesh as any other scan.
fn make_10um(dir: &Path) {
    let bytes = write_nifti(&labelled_cube(0.01), &WriteOptions { gzip: true }).unwrap();
    std::fs::write(dir.join("voxels_10um.nii.gz"), bytes).unwrap();
}

/// 50 nm voxels (a voxel of 1.25e-13 mm³): still a valid, invertible grid.
fn make_50nm(dir: &Path) {
    let bytes = write_nifti(&labelled_cube(5e-5), &WriteOptions::default()).unwrap();
    std::fs::write(dir.join("voxels_50nm.nii"), bytes).unwrap();
}
