//! `printmesh train`: the native training loop (CPU, burn's flex backend with autodiff).

use clap::Args;
use printmesh::limits::{MAX_SPEC_FILE_BYTES, read_file};
use printmesh::train::{
    Start, StepLog, StepProgress, TrainConfig, TrainObserver, ValidationLog, checkpoint_path,
    train_on, write_learning_curve,
};
use std::path::PathBuf;
use std::time::Instant;

#[derive(Args)]
pub struct TrainArgs {
    /// Training config (JSON; see `printmesh::train::TrainConfig` for the fields). Writes
    /// train_log.csv, val_log.csv, config.json, checkpoint.pmck, model.safetensors and
    /// learning_curve.png into its `output_dir`; refuses a folder that already holds a run
    /// unless --resume or --force.
    #[arg(long, value_name = "CONFIG.json")]
    config: PathBuf,
    /// Continue the run in `output_dir` from its checkpoint.pmck (the config may change only
    /// `steps`, `validation_every` and `checkpoint_every`); safe after a kill at any moment.
    #[arg(long)]
    resume: bool,
    /// Start over: first remove the run already in `output_dir` (only the files a run
    /// writes; anything else in the folder stays).
    #[arg(long, conflicts_with_all = ["resume", "plot"])]
    force: bool,
    /// Only redraw output_dir/learning_curve.png from the run's CSV logs.
    #[arg(long, conflicts_with = "resume")]
    plot: bool,
    /// Where the network runs: the CPU (burn's flex backend) or a GPU through wgpu (Vulkan,
    /// Metal, DX12). wgpu runs are not bit-reproducible across machines.
    #[arg(long, value_enum, default_value = "cpu")]
    device: crate::DeviceArg,
}

pub fn run(args: TrainArgs) -> Result<(), String> {
    let bytes = read_file(&args.config, MAX_SPEC_FILE_BYTES).map_err(|e| e.to_string())?;
    let config =
        TrainConfig::from_bytes(&bytes).map_err(|e| format!("{}: {e}", args.config.display()))?;
    if args.plot {
        let path = write_learning_curve(&config.output_dir).map_err(|e| e.to_string())?;
        eprintln!("wrote {}", path.display());
        return Ok(());
    }
    let start = match (args.resume, args.force) {
        (true, _) => Start::Resume,
        (_, true) => Start::Force,
        _ => Start::New,
    };
    let t0 = Instant::now();
    let trainer = train_on(config, start, &mut Console, args.device.device().autodiff())
        .map_err(|e| e.to_string())?;
    println!(
        "trained to step {} in {:.1} s; checkpoint {}",
        trainer.step,
        t0.elapsed().as_secs_f64(),
        checkpoint_path(&trainer.config.output_dir).display()
    );
    Ok(())
}

/// Prints a training run's progress on stdout: a line per step (losses, time per step and the
/// ETA) and per validation. `printmesh low-data` prints its runs through it too.
pub struct Console;

impl TrainObserver for Console {
    fn step(&mut self, row: &StepLog, p: &StepProgress) {
        let l = &row.losses;
        println!(
            "step {}/{} {}: total {:.4} (ce {:.4} dice {:.4} cd {:.5} edge {:.5} \
             unif {:.5} nc {:.4} lap {:.5} junc {:.5}) {:.2}s/step ETA {}",
            p.completed,
            p.steps,
            row.case,
            l.total,
            l.cross_entropy,
            l.dice,
            l.chamfer,
            l.edge,
            l.uniformity,
            l.normal,
            l.laplacian,
            l.junction,
            p.seconds_per_step,
            hms(p.eta_seconds)
        );
    }

    fn validation(&mut self, v: &ValidationLog) {
        println!(
            "validation at step {}: total {:.4} over {} cases",
            v.step, v.losses.total, v.cases
        );
    }

    fn note(&mut self, text: &str) {
        eprintln!("note: {text}");
    }
}

/// `h:mm:ss`, rounded to the second.
fn hms(s: f64) -> String {
    let s = s.max(0.0).round() as u64;
    format!("{}:{:02}:{:02}", s / 3600, s / 60 % 60, s % 60)
}
