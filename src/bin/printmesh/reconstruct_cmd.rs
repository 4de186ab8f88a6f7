//! `printmesh reconstruct`: a scan (or a built-in phantom) through the network to a labelled
//! mesh in the scan's world coordinates, with timings per step.

use crate::output::write_outputs;
use crate::report::{print_part_volumes, print_quality};
use clap::Args;
use printmesh::mesh::export::{ExportFile, MeshFormat, export};
use printmesh::phantom::{PhantomOptions, generate};
use printmesh::reconstruct::scan_fit::scan_warnings;
use printmesh::reconstruct::service::{self, Request, ServiceError, Weights, load_model};
use printmesh::reconstruct::side::{Side, cut_x, midline_x, side_of};
use printmesh::reconstruct::{Model, PartDice, Region};
use printmesh::template::Organ;
use printmesh::volume::orientation::WorldBox;
use printmesh::volume::{
    ImageVolume, LabelVolume, ReadOptions, WriteOptions, read_volume_path, write_nifti,
};
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Args)]
pub struct ReconstructArgs {
    /// The scan: a NIfTI, NRRD or MetaImage file, a folder holding a DICOM series, or a .zip
    /// of either. Omit it with --phantom.
    #[arg(value_name = "SCAN", required_unless_present = "phantom")]
    scan: Option<PathBuf>,
    /// Reconstruct a built-in synthetic phantom instead of a file: ORGAN or ORGAN:SEED
    /// (default seed 1000, never used in training). Its ground truth gives Dice per part.
    #[arg(long, value_name = "ORGAN[:SEED]", conflicts_with = "scan")]
    phantom: Option<String>,
    /// Weights file (see weights_format/). Default: the shipped model of --organ.
    #[arg(long, value_name = "W.safetensors")]
    weights: Option<PathBuf>,
    /// Localiser weights: a model of the same organ trained on whole fields of view that finds
    /// the organ's box for the first pass of a model trained on boxes (`crop: labels`), when no
    /// --roi is given. Default: the shipped localiser with the shipped model, none with
    /// --weights.
    #[arg(long, value_name = "W.safetensors")]
    localiser: Option<PathBuf>,
    /// Organ of the shipped model to use when --weights is not given (default: the phantom's
    /// organ, else heart). With --weights, the weights must be a model of this organ.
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
    /// A whole-organ mask on the scan's grid (non-zero = the organ; e.g. a blood-pool or heart
    /// mask without chambers): prints the Dice of the union of the parts and how much of the
    /// mesh lies inside the organ.
    #[arg(long, value_name = "MASK")]
    organ_mask: Option<PathBuf>,
    /// Also write every stage of the teaching view next to the mesh: the template, the
    /// aligned template and each decoder stage (MESH_0_template.glb, MESH_1_aligned_template.glb, ...).
    #[arg(long)]
    stages: bool,
    /// Keep the decoder's own mesh. By default it is fitted to the U-Net's class
    /// probabilities: every vertex moves along its surface's normal to where the inside class
    /// stops being the most probable (a wall's seam across the wall, to where the parts stop
    /// touching), the connectivity (shared walls, closed parts) unchanged, and the folds this
    /// makes in thin places smoothed away. The fit is closer to the truth on the held-out
    /// phantoms (results/fit/); the decoder's own mesh is what the paper's tables report as
    /// "printmesh".
    #[arg(long)]
    no_fit: bool,
    /// The default since the release after the one that added it; still accepted so that
    /// scripts written for that release run.
    #[arg(long, hide = true, conflicts_with = "no_fit")]
    fit: bool,
    /// Smooth self-intersections away after the decoder: where faces of the deformed template
    /// cross, the vertices around them are relaxed (local Laplacian) until none cross, walls
    /// staying shared. For meshes meant for printing or simulation; off by default, as in the
    /// tables of results/, which report the network's own mesh.
    #[arg(long)]
    untangle: bool,
    /// Reconstruct only inside this box, in world millimetres (RAS, as 3D Slicer and ITK-SNAP
    /// show with RAS coordinates): x0,y0,z0,x1,y1,z1. For a scan whose field of view holds
    /// much more than the organ (a whole chest, a whole head). A box drawn around the organ is
    /// framed as the model was trained; one larger than any box of its training (drawn
    /// loosely) is searched with a box of the organ's size. Default: the whole scan.
    #[arg(long, value_name = "x0,y0,z0,x1,y1,z1", allow_hyphen_values = true,
          value_parser = |s: &str| WorldBox::parse(s).map_err(|e| e.to_string()))]
    roi: Option<WorldBox>,
    /// For an organ of a left-right pair (the hippocampus): reconstruct the one on the
    /// patient's left or right. The other side of the scan's midline (the mean x of its head
    /// or body voxels) is hidden from the network, from 10 mm past the midline on. Without it,
    /// a scan of the whole head gives the hippocampus the localiser marks more, and the output
    /// says which side of the midline it lies on.
    #[arg(long, value_name = "left|right", conflicts_with = "roi",
          value_parser = |s: &str| s.parse::<Side>().map_err(|e| e.to_string()))]
    side: Option<Side>,
    /// Where the network runs (wgpu: the default GPU adapter).
    #[arg(long, value_enum, default_value = "cpu")]
    device: crate::DeviceArg,
    /// Frame to read from a 4D file.
    #[arg(long)]
    frame: Option<usize>,
    /// Which series of a DICOM folder to read (its Series Instance UID; a folder with several
    /// lists them).
    #[arg(long, value_name = "UID")]
    series: Option<String>,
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
    let clock = || t0.elapsed().as_secs_f64();
    let (scan, truth, phantom_organ) = load_input(&args)?;
    let organ_mask = match &args.organ_mask {
        Some(path) => Some(read_labels(path, "--organ-mask")?),
        None => None,
    };
    let read_s = clock();

    let device = args.device.device();
    let organ = args.organ.or(phantom_organ);
    let weights = args.weights.as_deref().map(Weights::read).transpose();
    let mut loaded = load_model(organ, weights.map_err(|e| e.to_string())?, &device, None)
        .map_err(|e| e.to_string())?;
    if let Some(path) = &args.localiser {
        let bytes = Weights::read(path).map_err(|e| e.to_string())?.bytes;
        let localiser =
            Model::from_bytes(&bytes, &device).map_err(|e| format!("{}: {e}", path.display()))?;
        loaded.model.localiser = None;
        loaded.model = loaded
            .model
            .with_localiser(localiser)
            .map_err(|e| format!("{}: {e}", path.display()))?;
    }
    let load_s = clock() - read_s;
    let model = &loaded.model;
    let pre = &model.meta.preprocessing;
    println!(
        "model: {} ({}; grid {:?}, {} decoder stages, template level {})",
        loaded.source,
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
    for warning in scan_warnings(&scan, model.training_range()) {
        println!("warning: {warning}");
    }

    let region = Region::of(args.roi, args.side).map_err(|e| e.to_string())?;
    let request = Request {
        scan: &scan,
        region,
        truth: truth.as_ref(),
        organ_mask: organ_mask.as_ref(),
        fit: args.fit || !args.no_fit,
        untangle: args.untangle,
    };
    let outcome =
        match burn::tensor::read_sync(service::run(model, request, &device, &clock, &mut ())) {
            Ok(outcome) => outcome,
            Err(e) => return Err(failed(&e, args.segmentation.as_deref(), args.force)),
        };
    if let Some(r) = &outcome.fit {
        println!(
            "fit: {} passes, vertices moved {:.2} mm on average, {:.2} mm at most; \
             self-intersecting face pairs after it {} -> {} (smoothed)",
            r.passes, r.mean_move_mm, r.max_move_mm, r.untangle.before, r.untangle.after
        );
        if !r.kept {
            println!("fit: not kept (it left more folds than the decoder's mesh had)");
        }
    }
    if let Some(r) = &outcome.untangle {
        println!(
            "untangle: {} self-intersecting face pairs -> {} ({} passes, {} vertices moved)",
            r.before, r.after, r.passes, r.moved_vertices
        );
    }
    let rec = &outcome.reconstruction;
    let fit = &rec.alignment;
    println!(
        "alignment: {:?} from {} parts, scale {:.3} (1 = the template fills the grid)",
        fit.method,
        fit.parts_used,
        fit.linear.determinant().abs().cbrt()
    );
    let b = rec.mapping.world_box();
    println!(
        "network box: {:.1},{:.1},{:.1},{:.1},{:.1},{:.1} (world mm, RAS; the grid's voxel centres, \
         as --roi takes it)",
        b.lo.x, b.lo.y, b.lo.z, b.hi.x, b.hi.y, b.hi.z
    );
    let mesh = &rec.mesh;
    if let (Some(side), Some(midline)) = (args.side, midline_x(&scan)) {
        let beyond = if side == Side::Left { ">" } else { "<" };
        println!(
            "side: the patient's {}; midline at x = {midline:.1} mm (RAS), the scan hidden at \
             x {beyond} {:.1} mm",
            side.name(),
            cut_x(side, midline)
        );
    } else if model.one_of_a_pair()
        && let Some(midline) = midline_x(&scan)
    {
        print_side_found(mesh, midline);
    }
    print_quality(mesh, &outcome.quality);
    print_part_volumes(&outcome.quality);
    if let Some(dice) = &outcome.dice {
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

    if let Some(o) = &outcome.organ {
        println!(
            "  organ mask: union of the parts Dice {:.3}, {:.1} % of the mesh inside the organ \
             (mesh {:.1} mL, mask {:.1} mL)",
            o.dice,
            o.inside * 100.0,
            o.mesh_ml,
            o.mask_ml
        );
    }

    println!();
    println!("  {:<22} {:>9}", "step", "seconds");
    println!("  {:<22} {:>9.3}", "read scan", read_s);
    println!("  {:<22} {:>9.3}", "load model", load_s);
    for t in &outcome.timings {
        println!("  {:<22} {:>9.3}", t.step, t.seconds);
    }
    println!("  {:<22} {:>9.3}", "total", clock());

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
    if let Some(path) = &args.segmentation {
        files.push((path.clone(), vec![nifti_file(&outcome.segmentation, path)?]));
    }
    for (path, files) in files {
        write_outputs(&path, files, args.force)?;
    }
    Ok(())
}

/// The message for a failed reconstruction. When the organ was not found and `--segmentation`
/// was given, what the network marked instead is written there, so the user can overlay it on
/// the scan and see where it looked.
fn failed(e: &ServiceError, segmentation: Option<&Path>, force: bool) -> String {
    let (Some(path), ServiceError::Reconstruct(inner)) = (segmentation, e) else {
        return e.to_string();
    };
    let Some(marked) = inner.marked() else {
        return e.to_string();
    };
    let written = nifti_file(marked, path).and_then(|file| write_outputs(path, vec![file], force));
    match written {
        Ok(()) => format!(
            "{e}\nwhat the network marked instead is in {} (overlay it on the scan)",
            path.display()
        ),
        Err(w) => format!("{e}\n(what it marked could not be written: {w})"),
    }
}

/// `labels` as the NIfTI file `path` names (gzipped for .nii.gz).
fn nifti_file(labels: &LabelVolume, path: &Path) -> Result<ExportFile, String> {
    let gzip = path.to_string_lossy().ends_with(".gz");
    write_nifti(labels, &WriteOptions { gzip })
        .map(ExportFile::whole)
        .map_err(|e| e.to_string())
}

/// The scan, its ground truth if known, and the phantom's organ.
fn load_input(
    args: &ReconstructArgs,
) -> Result<(ImageVolume, Option<LabelVolume>, Option<Organ>), String> {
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
            series: args.series.clone(),
            ..ReadOptions::default()
        };
        let scan = read_volume_path(path, &opts).map_err(|e| format!("{}: {e}", path.display()))?;
        (scan.volume, None, None)
    };
    if let Some(path) = &args.truth {
        truth = Some(read_labels(path, "--truth")?);
    }
    Ok((scan, truth, organ))
}

/// A label volume given with `flag` (ground truth, an organ mask); its grid is checked
/// against the scan's by the reconstruction service.
fn read_labels(path: &PathBuf, flag: &str) -> Result<LabelVolume, String> {
    read_volume_path(path, &ReadOptions::default())
        .and_then(|s| s.volume.to_labels())
        .map_err(|e| format!("{flag} {}: {e}", path.display()))
}

/// For an organ of a pair reconstructed without `--side`: which side of the scan's midline the
/// mesh lies on (by its vertices' mean x), so that a user of a whole head knows which one came
/// out and how to ask for the other. Nothing when the mesh lies near the midline estimate, as
/// it does in a scan of one side only.
fn print_side_found(mesh: &printmesh::mesh::LabeledMesh, midline: f64) {
    if mesh.positions.is_empty() {
        return;
    }
    let n = mesh.positions.len() as f64;
    let centre_x = mesh.positions.iter().map(|p| f64::from(p.x)).sum::<f64>() / n;
    if let Some((side, mm)) = side_of(centre_x, midline) {
        println!(
            "side: the mesh lies {mm:.1} mm {} of the midline (x = {midline:.1} mm, RAS: the mean \
             x of the scan's body); in a whole head, the patient's {} one; --side {} \
             reconstructs the other",
            side.name(),
            side.name(),
            side.other().name()
        );
    }
}
