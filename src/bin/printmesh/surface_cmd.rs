//! `printmesh surface`: the multi-label surface of an existing segmentation — one mesh whose
//! parts share their walls, in the scan's world coordinates.

use crate::output::write_outputs;
use crate::report::{print_part_volumes, print_quality};
use clap::Args;
use printmesh::limits::{MAX_SPEC_FILE_BYTES, MAX_SURFACE_VOXELS, read_text_file};
use printmesh::mesh::export::{MeshFormat, export};
use printmesh::surface::{ExtractOptions, LabelSpec, extract_owned};
use printmesh::volume::{ReadOptions, VolumeError, read_labels_path};
use std::path::PathBuf;

#[derive(Args)]
pub struct SurfaceArgs {
    /// Label volume (NIfTI, NRRD or MetaImage) with integer labels, 0 = background.
    #[arg(value_name = "LABELS")]
    label_volume: PathBuf,
    /// Output mesh; the format follows the extension: .glb .obj .ply .vtk .stl (one file per part).
    #[arg(short, long, value_name = "FILE")]
    output: PathBuf,
    /// JSON naming the labels to mesh, e.g. {"parts": [{"label": 1, "name": "LV"}, ...]};
    /// labels not listed are background. Default: every non-zero label, named label_<v>.
    #[arg(long = "labels", value_name = "SPEC.json")]
    labels_spec: Option<PathBuf>,
    /// Smoothing iterations (0 = the raw voxel-face surface).
    #[arg(long, default_value_t = 16)]
    smoothing: u32,
    /// Frame to read from a 4D file.
    #[arg(long)]
    frame: Option<usize>,
    /// Replace existing output files.
    #[arg(long)]
    force: bool,
}

pub fn run(args: SurfaceArgs) -> Result<(), String> {
    let format = MeshFormat::from_path(&args.output).map_err(|e| e.to_string())?;
    // The voxels are read straight into u16 labels, with a budget of MAX_SURFACE_VOXELS
    // labels: the larger of the stored samples and the labels must fit it, so a u8 or u16
    // map may reach the cap, an f32 one half of it, and a header claiming more is refused
    // before its data is read or inflated (extract_owned checks the voxels again).
    let budget = MAX_SURFACE_VOXELS.max * std::mem::size_of::<u16>() as u64;
    let opts = ReadOptions {
        frame: args.frame,
        max_bytes: budget,
        ..ReadOptions::default()
    };
    let labels = read_labels_path(&args.label_volume, &opts)
        .map_err(|e| {
            let note = match &e {
                VolumeError::TooLarge { limit, .. } if *limit >= budget => format!(
                    "; `surface` reads at most {budget} bytes, {} voxels as u16 labels \
                     (printmesh::limits::MAX_SURFACE_VOXELS)",
                    MAX_SURFACE_VOXELS.max
                ),
                _ => String::new(),
            };
            format!("{}: {e}{note}", args.label_volume.display())
        })?
        .volume;
    let spec = match &args.labels_spec {
        Some(path) => {
            // Capped: a label spec is kilobytes, and a huge file must not be read into memory.
            let text = read_text_file(path, MAX_SPEC_FILE_BYTES).map_err(|e| e.to_string())?;
            LabelSpec::from_json(&text).map_err(|e| format!("{}: {e}", path.display()))?
        }
        None => LabelSpec::from_volume(&labels),
    };
    let mut options = ExtractOptions::default();
    options.smoothing.iterations = args.smoothing;
    let extraction = extract_owned(labels, &spec, &options).map_err(|e| e.to_string())?;
    let mesh = extraction.mesh;
    let report = mesh.quality();
    println!(
        "surface of {} ({} parts)",
        args.label_volume.display(),
        mesh.classes.parts().count()
    );
    print_quality(&mesh, &report);
    print_part_volumes(&report);
    for absent in &extraction.stats.absent_parts {
        println!("  note: part {absent} is listed but has no voxels");
    }
    if extraction.stats.non_manifold_vertices > 0 {
        println!(
            "  note: {} vertices where 4+ labels pinch could not be made manifold",
            extraction.stats.non_manifold_vertices
        );
    }
    let files = export(&mesh, format).map_err(|e| e.to_string())?;
    write_outputs(&args.output, files, args.force)
}
