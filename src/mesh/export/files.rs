//! Putting an export on disk (native only). Each file is written to a temporary file in the
//! target's own directory and renamed into place, so a crash or a full disk never leaves a
//! half-written mesh under the final name, and nothing is overwritten unless asked.

use super::{ExportError, ExportFile};
use crate::fsutil::{directory_of, temp_builder};
use std::ffi::OsString;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Writes `files` next to `path`, each named `<stem><suffix>.<ext>` after `path` (so
/// `heart.stl` with suffix `_LV` becomes `heart_LV.stl`). Unless `overwrite`, it refuses before
/// writing anything if ANY target exists. All files are fully written to temporary files before
/// the first is renamed into place. Returns the written paths, in the order of `files`.
pub fn write_export(
    path: &Path,
    files: &[ExportFile],
    overwrite: bool,
) -> Result<Vec<PathBuf>, ExportError> {
    let targets = target_paths(path, files)?;
    if !overwrite {
        // symlink_metadata: a dangling link is still a name we would clobber.
        if let Some(existing) = targets.iter().find(|t| t.symlink_metadata().is_ok()) {
            return Err(ExportError::Exists {
                path: existing.clone(),
            });
        }
    }
    let mut temps = Vec::with_capacity(files.len());
    for (file, target) in files.iter().zip(&targets) {
        let io_error = |source| ExportError::Io {
            path: target.clone(),
            source,
        };
        // Hidden temporary names, beside the target so the rename stays on one filesystem.
        let mut temp = temp_builder(std::ffi::OsStr::new(".printmesh-"))
            .tempfile_in(directory_of(target))
            .map_err(io_error)?;
        temp.write_all(&file.bytes)
            .and_then(|()| temp.as_file().sync_all())
            .map_err(io_error)?;
        temps.push(temp);
    }
    for (temp, target) in temps.into_iter().zip(&targets) {
        // persist_noclobber also closes the race with a file created since the check above.
        let persisted = if overwrite {
            temp.persist(target)
        } else {
            temp.persist_noclobber(target)
        };
        persisted.map_err(|e| match e.error.kind() {
            std::io::ErrorKind::AlreadyExists if !overwrite => ExportError::Exists {
                path: target.clone(),
            },
            _ => ExportError::Io {
                path: target.clone(),
                source: e.error,
            },
        })?;
    }
    Ok(targets)
}

/// `<dir>/<stem><suffix>.<ext>` for every file, keeping the extension exactly as the user typed it.
fn target_paths(path: &Path, files: &[ExportFile]) -> Result<Vec<PathBuf>, ExportError> {
    let stem = path.file_stem().ok_or_else(|| ExportError::NoFileName {
        path: path.to_path_buf(),
    })?;
    let mut targets: Vec<PathBuf> = Vec::with_capacity(files.len());
    for (i, file) in files.iter().enumerate() {
        if files[..i].iter().any(|f| f.suffix == file.suffix) {
            return Err(ExportError::DuplicateSuffix {
                suffix: file.suffix.clone(),
            });
        }
        let mut name = OsString::from(stem);
        name.push(&file.suffix);
        if let Some(ext) = path.extension() {
            name.push(".");
            name.push(ext);
        }
        targets.push(path.with_file_name(name));
    }
    Ok(targets)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn file(suffix: &str, bytes: &[u8]) -> ExportFile {
        ExportFile {
            suffix: suffix.into(),
            bytes: bytes.to_vec(),
        }
    }

    fn entries(dir: &Path) -> Vec<String> {
        let mut names: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        names
    }

    #[test]
    fn writes_each_file_under_stem_plus_suffix() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("heart.STL");
        let written = write_export(&out, &[file("_LV", b"lv"), file("_RV", b"rv")], false).unwrap();
        assert_eq!(
            written,
            [
                dir.path().join("heart_LV.STL"),
                dir.path().join("heart_RV.STL")
            ]
        );
        assert_eq!(std::fs::read(&written[0]).unwrap(), b"lv");
        assert_eq!(std::fs::read(&written[1]).unwrap(), b"rv");
        assert_eq!(entries(dir.path()), ["heart_LV.STL", "heart_RV.STL"]);
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let mode = std::fs::metadata(&written[0]).unwrap().permissions().mode();
            assert_eq!(mode & 0o600, 0o600);
        }
    }

    #[test]
    fn refuses_to_overwrite_and_leaves_the_existing_file_intact() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("mesh.obj");
        std::fs::write(&out, b"precious").unwrap();
        let err = write_export(&out, &[file("", b"new")], false).unwrap_err();
        assert!(matches!(&err, ExportError::Exists { path } if *path == out));
        let msg = err.to_string();
        assert!(msg.contains("mesh.obj") && msg.contains("--force"), "{msg}");
        assert_eq!(std::fs::read(&out).unwrap(), b"precious");
        assert_eq!(
            entries(dir.path()),
            ["mesh.obj"],
            "no temporary file is left behind"
        );
    }

    #[test]
    fn writes_nothing_if_any_target_exists() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("m.stl");
        std::fs::write(dir.path().join("m_B.stl"), b"old").unwrap();
        let err = write_export(
            &out,
            &[file("_A", b"a"), file("_B", b"b"), file("_C", b"c")],
            false,
        )
        .unwrap_err();
        assert!(
            matches!(&err, ExportError::Exists { path } if path.ends_with("m_B.stl")),
            "{err}"
        );
        assert_eq!(entries(dir.path()), ["m_B.stl"]);
        assert_eq!(std::fs::read(dir.path().join("m_B.stl")).unwrap(), b"old");
    }

    #[test]
    fn overwrite_replaces_existing_files() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("m.ply");
        std::fs::write(&out, b"old").unwrap();
        write_export(&out, &[file("", b"new")], true).unwrap();
        assert_eq!(std::fs::read(&out).unwrap(), b"new");
        assert_eq!(entries(dir.path()), ["m.ply"]);
    }

    #[test]
    fn missing_directory_is_an_io_error_naming_the_path() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("no/such/dir/m.vtk");
        let err = write_export(&out, &[file("", b"x")], false).unwrap_err();
        assert!(
            matches!(&err, ExportError::Io { path, .. } if *path == out),
            "{err}"
        );
        assert!(err.to_string().contains("no/such/dir/m.vtk"));
    }

    #[test]
    fn duplicate_suffixes_and_nameless_paths_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let err = write_export(
            &dir.path().join("m.stl"),
            &[file("_A", b"1"), file("_A", b"2")],
            true,
        )
        .unwrap_err();
        assert!(matches!(err, ExportError::DuplicateSuffix { .. }));
        assert!(matches!(
            write_export(Path::new("/"), &[file("", b"")], true),
            Err(ExportError::NoFileName { .. })
        ));
        assert!(entries(dir.path()).is_empty());
    }

    #[test]
    fn extensionless_path_gets_only_the_suffix() {
        let files = [file("_LV", b"")];
        assert_eq!(
            target_paths(Path::new("out"), &files).unwrap(),
            [PathBuf::from("out_LV")]
        );
        assert_eq!(directory_of(Path::new("out_LV")), Path::new("."));
    }
}
