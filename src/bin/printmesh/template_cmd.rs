//! `printmesh template`: build, check and export a unified template.

use crate::output::write_outputs;
use crate::report::print_quality;
use clap::Args;
use printmesh::limits::{MAX_SPEC_FILE_BYTES, read_text_file};
use printmesh::mesh::export::{MeshFormat, export};
use printmesh::template::{MAX_LEVELS, Organ, Template, TemplateSpec};
use std::path::PathBuf;

#[derive(Args)]
pub struct TemplateArgs {
    /// Built-in organ.
    #[arg(long, value_parser = parse_organ, required_unless_present = "spec", conflicts_with = "spec")]
    organ: Option<Organ>,
    /// Your own template spec (JSON, same schema as the presets in src/template/presets/).
    #[arg(long, value_name = "SPEC.json")]
    spec: Option<PathBuf>,
    /// Levels of 1→4 subdivision (each multiplies the face count by 4).
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u32).range(0..=MAX_LEVELS as i64))]
    subdivisions: u32,
    /// Output mesh; the format follows the extension: .glb .obj .ply .vtk .stl (one file per part).
    #[arg(short, long, value_name = "FILE")]
    output: PathBuf,
    /// Replace existing output files.
    #[arg(long)]
    force: bool,
    /// Print the quality report as JSON instead of a table.
    #[arg(long)]
    json: bool,
}

fn parse_organ(s: &str) -> Result<Organ, printmesh::template::UnknownOrgan> {
    s.parse()
}

pub fn run(args: TemplateArgs) -> Result<(), String> {
    let format = MeshFormat::from_path(&args.output).map_err(|e| e.to_string())?;
    let template = match (&args.organ, &args.spec) {
        (Some(organ), _) => Template::preset(*organ, args.subdivisions),
        (None, Some(path)) => {
            // Capped: a spec is kilobytes, and a huge file must not be read into memory.
            let text = read_text_file(path, MAX_SPEC_FILE_BYTES).map_err(|e| e.to_string())?;
            TemplateSpec::from_json(&text).and_then(|spec| Template::build(spec, args.subdivisions))
        }
        (None, None) => unreachable!("clap requires --organ or --spec"),
    }
    .map_err(|e| e.to_string())?;
    let report = template.mesh.quality();
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&report).map_err(|e| e.to_string())?
        );
    } else {
        println!(
            "template {} at {} subdivision level(s)",
            template.spec.organ, template.levels
        );
        print_quality(&template.mesh, &report);
    }
    if !report.is_valid() {
        return Err(format!(
            "the template fails its checks ({}); nothing was written",
            report.problems().join("; ")
        ));
    }
    let files = export(&template.mesh, format).map_err(|e| e.to_string())?;
    write_outputs(&args.output, files, args.force)
}
