//! `printmesh phantom`: synthetic image + label volumes with exact ground truth.

use crate::output::write_outputs;
use clap::{Args, ValueEnum};
use printmesh::mesh::export::ExportFile;
use printmesh::phantom::{Modality, OrganPhantom, PhantomOptions, generate};
use printmesh::surface::LabelSpec;
use printmesh::template::Organ;
use printmesh::volume::{WriteOptions, write_nifti};
use std::path::PathBuf;
use std::time::Instant;

#[derive(Args)]
pub struct PhantomArgs {
    #[arg(long, value_parser = |s: &str| s.parse::<Organ>())]
    organ: Organ,
    /// First seed; cases are deterministic per seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Number of cases (seeds seed, seed+1, ...).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=100_000))]
    count: u64,
    /// Output folder (created if missing). Writes <organ>_<seed>_image.nii.gz,
    /// <organ>_<seed>_label.nii.gz and <organ>_labels.json (names of the label values).
    #[arg(short, long, value_name = "DIR")]
    output: PathBuf,
    /// Grid size per axis (default: 96 heart and lungs, 48 hippocampus).
    #[arg(long)]
    grid: Option<usize>,
    /// Image modality (default: CT for heart and lungs, MRI for hippocampus).
    #[arg(long, value_enum)]
    modality: Option<ModalityArg>,
    /// Body around the organ: the field of view grows by a random factor in [1, CONTEXT] per
    /// axis, the organ lies anywhere in it, inside a torso or head with air around (1..=4;
    /// default 1: the organ fills the field of view).
    #[arg(long, default_value_t = 1.0)]
    context: f64,
    /// Probability (0..=1) that a case gets a random SynthSeg-style contrast instead of the
    /// modality's (default 0).
    #[arg(long, default_value_t = 0.0)]
    random_appearance: f64,
    /// How much wider than the default the anatomy varies between cases (1..=2.5; heart only):
    /// size, long-axis pose and chamber proportions.
    #[arg(long, default_value_t = 1.0)]
    anatomy_variation: f64,
    /// Probability (0..=1) that a case is drawn with the other modality's scanner model (CT ↔
    /// MRI; default 0).
    #[arg(long, default_value_t = 0.0)]
    other_modality: f64,
    /// Probability (0..=1) that a case gets distractors: blobs and tubes of ordinary tissue
    /// (blood, fat, liver, ...) in the body away from the organ (default 0).
    #[arg(long, default_value_t = 0.0)]
    distractors: f64,
    /// Probability (0..=1) that a case's field of view is a slab: one axis cut 1 voxel + 0–4 mm
    /// past the organ, as a slab acquisition is (default 0).
    #[arg(long, default_value_t = 0.0)]
    slab: f64,
    /// Replace existing files.
    #[arg(long)]
    force: bool,
}

#[derive(Clone, Copy, ValueEnum)]
enum ModalityArg {
    Ct,
    Mri,
}

pub fn run(args: PhantomArgs) -> Result<(), String> {
    std::fs::create_dir_all(&args.output)
        .map_err(|e| format!("cannot create {}: {e}", args.output.display()))?;
    let options = PhantomOptions {
        grid: args.grid.map(|n| [n; 3]),
        modality: args.modality.map(|m| match m {
            ModalityArg::Ct => Modality::Ct,
            ModalityArg::Mri => Modality::Mri,
        }),
        context: args.context,
        random_appearance: args.random_appearance,
        anatomy_variation: args.anatomy_variation,
        other_modality: args.other_modality,
        distractors: args.distractors,
        slab: args.slab,
        ..PhantomOptions::default()
    };
    let organ = args.organ;
    let spec = LabelSpec::from_named(organ.parts());
    let spec_path = args.output.join(format!("{}_labels.json", organ.name()));
    let spec_bytes = spec.to_json().into_bytes();
    // The names file is the same for every run of an organ: rewrite it only if it differs.
    if std::fs::read(&spec_path).ok().as_deref() != Some(&spec_bytes[..]) {
        write_outputs(
            &spec_path,
            vec![ExportFile {
                suffix: String::new(),
                bytes: spec_bytes,
            }],
            args.force,
        )?;
    }
    let started = Instant::now();
    let last = args
        .seed
        .checked_add(args.count - 1)
        .ok_or("seed + count overflows")?;
    for seed in args.seed..=last {
        let phantom = generate(organ, seed, &options).map_err(|e| e.to_string())?;
        let gz = WriteOptions { gzip: true };
        let image = write_nifti(&phantom.image, &gz).map_err(|e| e.to_string())?;
        let labels = write_nifti(&phantom.labels, &gz).map_err(|e| e.to_string())?;
        let stem = args.output.join(format!("{}_{seed}", organ.name()));
        for (suffix, bytes) in [("_image.nii.gz", image), ("_label.nii.gz", labels)] {
            let mut path = stem.clone().into_os_string();
            path.push(suffix);
            write_outputs(
                &PathBuf::from(path),
                vec![ExportFile {
                    suffix: String::new(),
                    bytes,
                }],
                args.force,
            )?;
        }
    }
    eprintln!(
        "{} {} phantom(s) in {:.1} s",
        args.count,
        organ.name(),
        started.elapsed().as_secs_f64()
    );
    Ok(())
}
