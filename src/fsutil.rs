//! Filesystem helpers (native only).
#![cfg(not(target_arch = "wasm32"))]

use std::io::Write;
use std::path::Path;

/// Replaces `path` with `bytes` so that a kill or a crash at any moment leaves either the old
/// file or the new one under that name, never a part: the bytes go to a temporary file in the
/// same folder (named `.<file name>.<random>.tmp`, so whoever owns `path` can recognise and
/// remove one left behind by a kill), which is synced, renamed over `path`, and the folder is
/// synced so the rename itself survives a power cut. The file gets the usual 0666-minus-umask
/// mode (on Unix), not a temporary file's private 0600.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let dir = directory_of(path);
    let name = path.file_name().ok_or_else(|| {
        std::io::Error::new(std::io::ErrorKind::InvalidInput, "the path names no file")
    })?;
    let mut prefix = std::ffi::OsString::from(".");
    prefix.push(name);
    prefix.push(".");
    let mut temp = temp_builder(&prefix).tempfile_in(dir)?;
    temp.write_all(bytes)?;
    temp.as_file().sync_all()?;
    temp.persist(path).map_err(|e| e.error)?;
    // Opening a folder to sync it works on Unix only; elsewhere the rename is as durable as the
    // platform makes it.
    #[cfg(unix)]
    std::fs::File::open(dir)?.sync_all()?;
    Ok(())
}

/// The folder `target` lives in; a bare relative file name lives in the current one.
pub(crate) fn directory_of(target: &Path) -> &Path {
    match target.parent() {
        Some(dir) if !dir.as_os_str().is_empty() => dir,
        _ => Path::new("."),
    }
}

/// Temporary files named `<prefix><random>.tmp`, with (on Unix) the usual 0666-minus-umask mode
/// instead of tempfile's private 0600, so a written file is as readable as any other file the
/// user writes.
pub(crate) fn temp_builder(prefix: &std::ffi::OsStr) -> tempfile::Builder<'_, 'static> {
    let mut builder = tempfile::Builder::new();
    builder.prefix(prefix).suffix(".tmp");
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        builder.permissions(std::fs::Permissions::from_mode(0o666));
    }
    builder
}
