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
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let name = path.file_name().ok_or_else(|| {
        std::io::Error::new(std::io::ErrorKind::InvalidInput, "the path names no file")
    })?;
    let mut prefix = std::ffi::OsString::from(".");
    prefix.push(name);
    prefix.push(".");
    let mut builder = tempfile::Builder::new();
    builder.prefix(&prefix).suffix(".tmp");
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        builder.permissions(std::fs::Permissions::from_mode(0o666));
    }
    let mut temp = builder.tempfile_in(dir)?;
    temp.write_all(bytes)?;
    temp.as_file().sync_all()?;
    temp.persist(path).map_err(|e| e.error)?;
    // Opening a folder to sync it works on Unix only; elsewhere the rename is as durable as the
    // platform makes it.
    #[cfg(unix)]
    std::fs::File::open(dir)?.sync_all()?;
    Ok(())
}
