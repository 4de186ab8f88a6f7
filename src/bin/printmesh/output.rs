//! Writing outputs the same way for every command: atomically, never over an existing file
//! unless --force, and telling the user what was written.

use printmesh::mesh::export::{ExportFile, write_export};
use std::path::Path;

pub fn write_outputs(path: &Path, files: Vec<ExportFile>, force: bool) -> Result<(), String> {
    let written = write_export(path, &files, force).map_err(|e| e.to_string())?;
    for path in written {
        eprintln!("wrote {}", path.display());
    }
    Ok(())
}
