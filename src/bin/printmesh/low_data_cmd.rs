//! `printmesh low-data`: train on fractions of the training set, evaluate each against the
//! voxel baseline, and plot Chamfer and normal consistency against the training size.

use crate::output::write_outputs;
use crate::train_cmd::Console;
use burn::tensor::Device;
use clap::Args;
use printmesh::evaluation::low_data::{
    LowDataConfig, LowDataObserver, Point, outputs, run as run_experiment,
};
use printmesh::limits::{MAX_SPEC_FILE_BYTES, read_text_file};
use printmesh::mesh::export::ExportFile;
use std::path::PathBuf;
use std::time::Instant;

#[derive(Args)]
pub struct LowDataArgs {
    /// Experiment config (JSON: train, fractions, steps, dataset, points_per_class, runs_dir,
    /// output_dir). Finished runs in runs_dir are reused, interrupted ones resumed.
    #[arg(long, value_name = "LOW_DATA.json")]
    config: PathBuf,
    /// Replace existing tables and plots.
    #[arg(long)]
    force: bool,
}

pub fn run(args: LowDataArgs) -> Result<(), String> {
    let text = read_text_file(&args.config, MAX_SPEC_FILE_BYTES).map_err(|e| e.to_string())?;
    let config =
        LowDataConfig::from_json(&text).map_err(|e| format!("{}: {e}", args.config.display()))?;
    let start = Instant::now();
    let clock = || start.elapsed().as_secs_f64();
    let points = run_experiment(&config, &Device::flex(), &clock, &mut Console)
        .map_err(|e| e.to_string())?;
    let command = format!("printmesh low-data --config {}", args.config.display());
    std::fs::create_dir_all(&config.output_dir)
        .map_err(|e| format!("cannot create {}: {e}", config.output_dir.display()))?;
    for (name, bytes) in outputs(&points, config.steps, &command) {
        write_outputs(
            &config.output_dir.join(name),
            vec![ExportFile::whole(bytes)],
            args.force,
        )?;
    }
    Ok(())
}

/// The experiment's progress on stdout: each run's training as `printmesh train` prints it,
/// announced by a line, then a line per measured point.
impl LowDataObserver for Console {
    fn training(&mut self, fraction: f64, cases: u64, steps: usize) {
        println!(
            "training on {cases} cases ({:.0}%) for {steps} steps",
            fraction * 100.0
        );
    }

    fn point(&mut self, p: &Point) {
        println!(
            "{} cases, {}: CD×1e-3 {:.3}, NC {:.3}, Dice {:.3}",
            p.cases,
            p.method,
            p.chamfer * 1e3,
            p.normal_consistency,
            p.dice
        );
    }
}
