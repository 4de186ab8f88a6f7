//! `printmesh eval`: every method on the same held-out cases, the paper's tables.

use crate::output::write_outputs;
use burn::tensor::Device;
use clap::Args;
use printmesh::evaluation::{EvalConfig, evaluate, report};
use printmesh::limits::{MAX_SPEC_FILE_BYTES, read_text_file};
use printmesh::mesh::export::ExportFile;
use std::path::PathBuf;
use std::time::Instant;

#[derive(Args)]
pub struct EvalArgs {
    /// Evaluation config (JSON: organ, dataset, models [{name, weights, localiser}], voxel_baseline,
    /// points_per_class, wall_tolerance_mm, seed, output_dir). Writes tables.md, classes.csv and cases.csv into output_dir.
    #[arg(long, value_name = "EVAL.json")]
    config: PathBuf,
    /// Replace existing tables.
    #[arg(long)]
    force: bool,
}

pub fn run(args: EvalArgs) -> Result<(), String> {
    let text = read_text_file(&args.config, MAX_SPEC_FILE_BYTES).map_err(|e| e.to_string())?;
    let config =
        EvalConfig::from_json(&text).map_err(|e| format!("{}: {e}", args.config.display()))?;
    let device = Device::flex();
    let models = config.load_models(&device).map_err(|e| e.to_string())?;
    let start = Instant::now();
    let clock = || start.elapsed().as_secs_f64();
    let evaluation = evaluate(&config, &models, &device, &clock, &mut |row| {
        let cd: Vec<f64> = row
            .metrics
            .classes
            .iter()
            .filter_map(|c| c.agreement)
            .map(|a| a.chamfer)
            .collect();
        let mean_cd = cd.iter().sum::<f64>() / cd.len().max(1) as f64;
        println!(
            "{} {:<22} mean CD×1e-3 {:>8.3}  self-intersections {:>6}  {:.1} s",
            row.case,
            row.method,
            mean_cd * 1e3,
            row.metrics.self_intersections,
            row.seconds
        );
    })
    .map_err(|e| e.to_string())?;
    let title = format!(
        "{} — {} cases (`printmesh eval --config {}`)",
        config.organ.name(),
        config.dataset().layout.name(),
        args.config.display()
    );
    for f in &evaluation.failures {
        println!("{} {:<22} not found: {}", f.case, f.method, f.message);
    }
    let tables = report::markdown(&evaluation.rows, &evaluation.failures, &title);
    println!("\n{tables}");
    let (classes, cases) = report::csv(&evaluation.rows);
    std::fs::create_dir_all(&config.output_dir)
        .map_err(|e| format!("cannot create {}: {e}", config.output_dir.display()))?;
    for (name, text) in [
        ("tables.md", tables),
        ("classes.csv", classes),
        ("cases.csv", cases),
    ] {
        write_outputs(
            &config.output_dir.join(name),
            vec![ExportFile::whole(text.into_bytes())],
            args.force,
        )?;
    }
    Ok(())
}
