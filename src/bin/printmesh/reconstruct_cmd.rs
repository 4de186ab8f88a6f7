//! `printmesh reconstruct`: a scan (or a built-in phantom) through the network to a labelled
//! mesh in the scan's world coordinates, with timings per step.

use crate::output::write_outputs;
use crate::report::{print_part_volumes, print_quality};
use clap::Args;
use printmesh::mesh::export::{ExportFile, MeshFormat, export};
use printmesh::phantom::{PhantomOptions, generate};
use printmesh::reconstruct::{
    Model, PartDice, defaults::weights_or_default, part_dice, reconstruct,
};
use printmesh::template::Organ;
use printmesh::volume::{
    ImageVolume, LabelVolume, ReadOptions, WriteOptions, read_volume_path, write_nifti,
};
use std::path::PathBuf;
use std::time::Instant;

#[derive(Args)]
pub struct ReconstructArgs {
    /// The scan (NIfTI, NRRD or MetaImage). Omit it with --phantom.
    #[arg(value_name = "SCAN", required_unless_present = "phantom")]
    scan: Option<PathBuf>,
    /// Reconstruct a built-in synthetic phantom instead of a file: ORGAN or ORGAN:SEED
    /// (default seed 1000, never used in training). Its ground truth gives Dice per part.
    #[arg(long, value_name = "ORGAN[:SEED]", conflicts_with = "scan")]
    phantom: Option<String>,
    /// Weights file (see weights_format/). Default: the shipped model of --organ.
    #[arg(long, value_name = "W.safetensors")]
    weights: Option<PathBuf>,
    /// Organ of the shipped model to use when --weights is not given (default: the phantom's
    /// organ, else heart).
    #[arg(long, value_parser = |s: &str| s.parse::<Organ>())]
    organ: Option<Organ>,
    /// Output mesh; the format follows the extension: .glb .obj .ply .vtk .stl (one file per part).
    #[arg(short, long, value_name = "MESH")]
    output: PathBuf,
    /// Also write the predicted segmentation, on the scan's voxel grid, as NIfTI (.nii or .nii.gz).
    #[arg(long, value_name = "SEG.nii.gz")]
    segmentation: Option<PathBuf>,
    /// Ground-truth labels on the scan's grid (label values 1..=P in the model's part order):
    /// prints Dice per part.
    #[arg(long, value_name = "LABELS")]
    truth: Option<PathBuf>,
    /// Also write every stage of the teaching view next to the mesh: the template, the
    /// aligned template and each decoder stage (MESH_0_template.glb, MESH_1_aligned_template.glb, ...).
    #[arg(long)]
    stages: bool,
    /// Smooth self-intersections away after the decoder: where faces of the deformed template
    /// cross, the vertices around them are relaxed (local Laplacian) until none cross, walls
    /// staying shared. For meshes meant for printing or simulation; off by default, as in the
    /// tables of results/, which report the network's own mesh.
    #[arg(long)]
    untangle: bool,
    /// Where the network runs (wgpu: the default GPU adapter).
    #[arg(long, value_enum, default_value = "cpu")]
    device: crate::DeviceArg,
    /// Frame to read from a 4D file.
    #[arg(long)]
    frame: Option<usize>,
    /// Replace existing output files.
    #[arg(long)]
    force: bool,
}

pub fn run(args: ReconstructArgs) -> Result<(), String> {
    let format = MeshFormat::from_path(&args.output).map_err(|e| e.to_string())?;
    if let Some(seg) = &args.segmentation {
        let name = seg.to_string_lossy();
        if !(name.ends_with(".nii") || name.ends_with(".nii.gz")) {
            return Err(format!(
                "--segmentation {name}: the segmentation is written as NIfTI; name it .nii or .nii.gz"
            ));
        }
    }
    let t0 = Instant::now();
    let (scan, truth, phantom_organ) = load_input(&args)?;
    let read_s = t0.elapsed().as_secs_f64();

    let device = args.device.device();
    let t1 = Instant::now();
    let organ = args.organ.or(phantom_organ).unwrap_or(Organ::Heart);
    let (bytes, source) = weights_or_default(args.weights.as_deref(), organ)?;
    let model = Model::from_bytes(&bytes, &device).map_err(|e| format!("{source}: {e}"))?;
    let load_s = t1.elapsed().as_secs_f64();
    if let Some(organ) = args.organ.or(phantom_organ)
        && args.weights.is_some()
        && model.name() != organ.name()
    {
        eprintln!(
            "note: {source} is a {} model, not {}",
            model.name(),
            organ.name()
        );
    }
    let pre = &model.meta.preprocessing;
    println!(
        "model: {source} ({}; grid {:?}, {} decoder stages, template level {})",
        model.name(),
        pre.grid,
        model.meta.model.decoder.stages,
        model.meta.template.subdivision_level
    );
    println!(
        "scan: {:?} voxels, spacing {:.3?} mm",
        scan.dims,
        scan.spacing()
    );

    let mut rec = reconstruct(&model, &scan, &device).map_err(|e| e.to_string())?;
    if args.untangle {
        let r = rec.untangle(&|| t0.elapsed().as_secs_f64());
        println!(
            "untangle: {} self-intersecting face pairs -> {} ({} passes, {} vertices moved)",
            r.before, r.after, r.passes, r.moved_vertices
        );
    }
    let fit = &rec.alignment;
    println!(
        "alignment: {:?} from {} parts, scale {:.3} (1 = the template fills the grid)",
        fit.method,
        fit.parts_used,
        fit.linear.determinant().abs().cbrt()
    );
    let mesh = &rec.mesh;
    let report = mesh.quality();
    print_quality(mesh, &report);
    print_part_volumes(&report);

    let seg_on_scan =
        (args.segmentation.is_some() || truth.is_some()).then(|| rec.segmentation_on_scan(&scan));
    if let (Some(truth), Some(pred)) = (&truth, &seg_on_scan) {
        let dice = part_dice(mesh, pred, truth)?;
        let cells = |of: fn(&PartDice) -> Option<f64>| -> String {
            dice.iter()
                .map(|d| match of(d) {
                    Some(v) => format!("{} {v:.3}", d.name),
                    None => format!("{} -", d.name),
                })
                .collect::<Vec<_>>()
                .join(", ")
        };
        println!(
            "  Dice per part, mesh (closed surfaces voxelised): {}",
            cells(|d| d.mesh)
        );
        println!(
            "  Dice per part, U-Net segmentation:               {}",
            cells(|d| d.segmentation)
        );
    }

    println!();
    println!("  {:<22} {:>9}", "step", "seconds");
    println!("  {:<22} {:>9.3}", "read scan", read_s);
    println!("  {:<22} {:>9.3}", "load model", load_s);
    for t in &rec.timings {
        println!("  {:<22} {:>9.3}", t.step, t.seconds);
    }
    println!("  {:<22} {:>9.3}", "total", t0.elapsed().as_secs_f64());

    let mut main = export(mesh, format).map_err(|e| e.to_string())?;
    if args.stages {
        for (k, stage) in rec.stages.iter().enumerate() {
            let tag = format!("_{k}_{}", stage.name.replace(' ', "_"));
            for mut file in export(&stage.mesh, format).map_err(|e| e.to_string())? {
                file.suffix = format!("{tag}{}", file.suffix);
                main.push(file);
            }
        }
    }
    let mut files = vec![(args.output.clone(), main)];
    if let (Some(path), Some(seg)) = (&args.segmentation, seg_on_scan) {
        let bytes = write_nifti(
            &seg,
            &WriteOptions {
                gzip: path.to_string_lossy().ends_with(".gz"),
            },
        )
        .map_err(|e| e.to_string())?;
        files.push((path.clone(), vec![ExportFile::whole(bytes)]));
    }
    for (path, files) in files {
        write_outputs(&path, files, args.force)?;
    }
    Ok(())
}

/// The scan, its ground truth if known, and the phantom's organ.
fn load_input(
    args: &ReconstructArgs,
) -> Result<(ImageVolume, Option<LabelVolume>, Option<Organ>), String> {
    let read_labels = |path: &PathBuf| -> Result<LabelVolume, String> {
        read_volume_path(path, &ReadOptions::default())
            .and_then(|s| s.volume.to_labels())
            .map_err(|e| format!("{}: {e}", path.display()))
    };
    let (scan, mut truth, organ) = if let Some(spec) = &args.phantom {
        let (name, seed) = match spec.split_once(':') {
            Some((name, seed)) => (
                name,
                seed.parse::<u64>()
                    .map_err(|e| format!("--phantom {spec}: bad seed {seed:?}: {e}"))?,
            ),
            None => (spec.as_str(), 1000),
        };
        let organ: Organ = name.parse().map_err(|e| format!("--phantom {spec}: {e}"))?;
        let p = generate(organ, seed, &PhantomOptions::default()).map_err(|e| e.to_string())?;
        println!("phantom: {} seed {seed}", organ.name());
        (p.image, Some(p.labels), Some(organ))
    } else {
        let path = args
            .scan
            .as_ref()
            .expect("clap requires SCAN without --phantom");
        let opts = ReadOptions {
            frame: args.frame,
            ..ReadOptions::default()
        };
        let scan = read_volume_path(path, &opts).map_err(|e| format!("{}: {e}", path.display()))?;
        (scan.volume, None, None)
    };
    if let Some(path) = &args.truth {
        let t = read_labels(path)?;
        if t.dims != scan.dims {
            return Err(format!(
                "--truth {}: {:?} voxels, but the scan has {:?}",
                path.display(),
                t.dims,
                scan.dims
            ));
        }
        truth = Some(t);
    }
    Ok((scan, truth, organ))
}
