//! The printmesh command line.

mod bench_cmd;
mod eval_cmd;
mod heap;
mod info_cmd;
mod low_data_cmd;
mod output;
mod phantom_cmd;
mod reconstruct_cmd;
mod report;
mod surface_cmd;
mod template_cmd;
mod train_cmd;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "printmesh",
    version,
    about = "Multi-part organ surface meshes whose parts share their walls (PrIntMesh)"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Build a unified template (heart, hippocampus, lungs or your own spec), check it and
    /// write it as GLB, OBJ, PLY, VTK or per-part STL.
    Template(template_cmd::TemplateArgs),
    /// Describe a scan: format, dimensions, datatype, spacing, the voxel→world affine (RAS mm),
    /// orientation, value range and label values.
    Info(info_cmd::InfoArgs),
    /// Mesh an existing segmentation: one surface whose parts share their walls, in the scan's
    /// world coordinates.
    Surface(surface_cmd::SurfaceArgs),
    /// Write synthetic phantoms (image + label NIfTI) with exact ground truth.
    Phantom(phantom_cmd::PhantomArgs),
    /// Reconstruct a labelled mesh from a scan (or a built-in phantom) with a trained model:
    /// U-Net, template alignment, mesh decoder; the mesh in the scan's world coordinates.
    Reconstruct(reconstruct_cmd::ReconstructArgs),
    /// Evaluate printmesh and the voxel baseline on held-out cases: the paper's tables
    /// (per-class Chamfer and normal consistency, Dice, topology) as markdown and CSV.
    Eval(eval_cmd::EvalArgs),
    /// The low-data experiment: train on fractions of the training set, evaluate each
    /// against the voxel baseline, plot Chamfer and normal consistency against training size.
    LowData(low_data_cmd::LowDataArgs),
    /// Benchmark the pipeline's parts: U-Net forward, decoder stages, a training step,
    /// Chamfer, subdivision, surface extraction, self-intersection check.
    Bench(bench_cmd::BenchArgs),
    /// Train the network on a dataset (native, CPU): logs, checkpoints, exact resume.
    Train(train_cmd::TrainArgs),
}

/// Where the networks run.
#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum DeviceArg {
    /// burn's flex backend on the CPU.
    Cpu,
    /// burn's wgpu backend on the default GPU adapter.
    Wgpu,
}

impl DeviceArg {
    /// The burn device this choice names.
    pub fn device(self) -> burn::tensor::Device {
        match self {
            DeviceArg::Cpu => burn::tensor::Device::flex(),
            DeviceArg::Wgpu => burn::tensor::Device::wgpu(burn::tensor::DeviceKind::DefaultDevice),
        }
    }
}

fn main() -> ExitCode {
    heap::retain_freed_memory();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Template(args) => template_cmd::run(args),
        Command::Info(args) => info_cmd::run(args),
        Command::Surface(args) => surface_cmd::run(args),
        Command::Phantom(args) => phantom_cmd::run(args),
        Command::Reconstruct(args) => reconstruct_cmd::run(args),
        Command::Train(args) => train_cmd::run(args),
        Command::Eval(args) => eval_cmd::run(args),
        Command::Bench(args) => bench_cmd::run(args),
        Command::LowData(args) => low_data_cmd::run(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(message) => {
            eprintln!("error: {message}");
            ExitCode::FAILURE
        }
    }
}
