//! `printmesh train`: the native training loop (CPU, burn's flex backend with autodiff).

use clap::Args;
use printmesh::train::{TrainConfig, checkpoint_path, train_on, write_learning_curve};
use std::path::PathBuf;
use std::time::Instant;

#[derive(Args)]
pub struct TrainArgs {
    /// Training config (JSON; see `printmesh::train::TrainConfig` for the fields). Writes
    /// train_log.csv, val_log.csv, config.json and checkpoint.pmck into its `output_dir`.
    #[arg(long, value_name = "CONFIG.json")]
    config: PathBuf,
    /// Continue from `output_dir/checkpoint.pmck` (the config may change only `steps`,
    /// `validation_every` and `checkpoint_every`).
    #[arg(long)]
    resume: bool,
    /// Only redraw output_dir/learning_curve.png from the run's CSV logs.
    #[arg(long, conflicts_with = "resume")]
    plot: bool,
    /// Where the network runs: the CPU (burn's flex backend) or a GPU through wgpu (Vulkan,
    /// Metal, DX12). wgpu runs are not bit-reproducible across machines.
    #[arg(long, value_enum, default_value = "cpu")]
    device: crate::DeviceArg,
}

pub fn run(args: TrainArgs) -> Result<(), String> {
    let text = std::fs::read_to_string(&args.config)
        .map_err(|e| format!("cannot read {}: {e}", args.config.display()))?;
    let config =
        TrainConfig::from_json(&text).map_err(|e| format!("{}: {e}", args.config.display()))?;
    if args.plot {
        let path = write_learning_curve(&config.output_dir).map_err(|e| e.to_string())?;
        eprintln!("wrote {}", path.display());
        return Ok(());
    }
    if args.resume && !checkpoint_path(&config.output_dir).is_file() {
        return Err(format!(
            "--resume: no checkpoint at {} (run without --resume to start)",
            checkpoint_path(&config.output_dir).display()
        ));
    }
    if std::env::var_os("BURN_DEVICE").is_none() && args.device == crate::DeviceArg::Cpu {
        // burn materialises a loaded optimiser state on the default device before moving it
        // to the parameters' device; keep it on the CPU backend the training runs on.
        // SAFETY: no other thread exists yet (nothing has touched burn or spawned threads).
        unsafe { std::env::set_var("BURN_DEVICE", "flex") };
    }
    let t0 = Instant::now();
    let trainer = train_on(config, args.resume, true, args.device.device().autodiff())
        .map_err(|e| e.to_string())?;
    println!(
        "trained to step {} in {:.1} s; checkpoint {}",
        trainer.step,
        t0.elapsed().as_secs_f64(),
        checkpoint_path(&trainer.config.output_dir).display()
    );
    Ok(())
}
