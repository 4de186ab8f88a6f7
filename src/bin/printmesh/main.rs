//! The printmesh command line.

mod report;
mod template_cmd;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

#[derive(Parser)]
#[command(name = "printmesh", version, about = "Multi-part organ surface meshes whose parts share their walls (PrIntMesh)")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Build a unified template (heart, hippocampus, lungs or your own spec), check it and
    /// write it as GLB, OBJ, PLY, VTK or per-part STL.
    Template(template_cmd::TemplateArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Template(args) => template_cmd::run(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(message) => {
            eprintln!("error: {message}");
            ExitCode::FAILURE
        }
    }
}
