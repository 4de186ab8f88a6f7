//! `printmesh info`: what a scan file holds, as its header and voxels say.

use clap::Args;
use printmesh::volume::{ReadOptions, read_volume_path};
use std::path::PathBuf;

/// Label maps have few distinct integer values; more than this is an image.
const MAX_LABELS: usize = 256;

/// An 8-bit scan (a DICOM MR, a PNG-derived stack) also has at most 256 integer values, but
/// they fill its range: more than this many distinct values covering at least
/// [`DENSE_FRACTION`] of min..=max is an image. Label maps with many labels stay label maps
/// (TotalSegmentator's 117 structures are 118 values, under this count).
const MANY_VALUES: usize = 128;
/// See [`MANY_VALUES`].
const DENSE_FRACTION: f64 = 0.9;

/// Whether integer `values` (sorted, with voxel counts) are the intensities of an image
/// rather than labels: many of them, filling their range.
fn fills_a_range(values: &[(f32, usize)]) -> bool {
    let (Some(first), Some(last)) = (values.first(), values.last()) else {
        return false;
    };
    let span = (last.0 as f64 - first.0 as f64) + 1.0;
    values.len() > MANY_VALUES && values.len() as f64 >= DENSE_FRACTION * span
}

#[derive(Args)]
pub struct InfoArgs {
    /// NIfTI (.nii, .nii.gz), NRRD (.nrrd, .nhdr) or MetaImage (.mha, .mhd) file, a folder
    /// holding a DICOM series, or a .zip of either.
    scan: PathBuf,
    /// Frame to read from a 4D file.
    #[arg(long)]
    frame: Option<usize>,
    /// Which series of a DICOM folder to read (its Series Instance UID; a folder with several
    /// lists them).
    #[arg(long, value_name = "UID")]
    series: Option<String>,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

pub fn run(args: InfoArgs) -> Result<(), String> {
    let opts = ReadOptions {
        frame: args.frame,
        series: args.series.clone(),
        ..ReadOptions::default()
    };
    let scan =
        read_volume_path(&args.scan, &opts).map_err(|e| format!("{}: {e}", args.scan.display()))?;
    let info = scan.info();
    let labels = scan
        .volume
        .label_values(MAX_LABELS)
        .filter(|values| !fills_a_range(values));
    let voxel_ml = scan.volume.voxel_volume_mm3() / 1000.0;
    if args.json {
        let mut value = serde_json::to_value(&info).map_err(|e| e.to_string())?;
        value["labels"] = match &labels {
            Some(l) => l.iter().map(|&(v, n)| serde_json::json!({"value": v, "voxels": n, "ml": n as f64 * voxel_ml})).collect(),
            None => serde_json::Value::Null,
        };
        println!(
            "{}",
            serde_json::to_string_pretty(&value).map_err(|e| e.to_string())?
        );
        return Ok(());
    }
    println!("{}", args.scan.display());
    println!("{info}");
    match labels {
        Some(labels) => {
            println!(
                "labels       {} distinct values (a label map):",
                labels.len()
            );
            for (value, voxels) in labels {
                println!(
                    "  {value:>8}  {voxels:>10} voxels  {:>10.2} mL",
                    voxels as f64 * voxel_ml
                );
            }
        }
        None => println!(
            "labels       none (non-integer values, more than {MAX_LABELS} distinct values, or over \
             {MANY_VALUES} integers filling their range: an image)"
        ),
    }
    Ok(())
}
