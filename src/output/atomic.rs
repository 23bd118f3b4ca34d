//! Write-then-rename, so readers (ParaView, a resumed run) only ever see
//! the old file or the complete new one, never a half-written one.

use std::io::Write;
use std::path::Path;

use super::OutputError;

/// Writes `bytes` to `path` atomically, creating parent directories.
///
/// The data goes to a temporary file in the same directory (a rename is
/// only atomic within one file system) and is then renamed over `path`.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), OutputError> {
    let err = |e| OutputError::io(path, e);
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    std::fs::create_dir_all(dir).map_err(err)?;
    let mut builder = tempfile::Builder::new();
    builder.prefix(".rockflow-").suffix(".tmp");
    // tempfile defaults to 0600; ask for 0666 so the umask decides, as with
    // an ordinary `fs::write`.
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        builder.permissions(std::fs::Permissions::from_mode(0o666));
    }
    let mut tmp = builder.tempfile_in(dir).map_err(err)?;
    tmp.write_all(bytes).map_err(err)?;
    tmp.flush().map_err(err)?;
    tmp.persist(path).map_err(|e| err(e.error))?;
    Ok(())
}

/// Writes `value` as pretty JSON with a trailing newline, atomically.
pub fn write_json_atomic<T: serde::Serialize>(path: &Path, value: &T) -> Result<(), OutputError> {
    let mut bytes = serde_json::to_vec_pretty(value)
        .map_err(|e| OutputError::format(path, format!("JSON serialisation failed: {e}")))?;
    bytes.push(b'\n');
    write_atomic(path, &bytes)
}
