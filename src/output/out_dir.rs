//! The `--out` folder: checked before a run starts, and cleared of what an earlier or killed
//! run left there when a new run starts in it.
//!
//! [`remove_stale`] removes only regular files whose names match rockflow's own output
//! patterns, directly in `--out` and in its `fields/` and `frames/` folders (when those are
//! real folders, not links): the atomic writer's temporary files `.rockflow-*.tmp`,
//! `particles.csv.partial`, `checkpoint.bin`, `summary.json`, `particles.csv`, `fluxes.csv`,
//! `passages.csv`, `channels.csv`, `velocity.gif` and `yielded.gif` (`rockflow animate`'s
//! default names), `fields/final.vti`, `fields/step_<digits>.vti`,
//! `frames/velocity_<digits>.png` and `frames/yielded_<digits>.png`. It never removes a folder, never descends further, never
//! follows a link and never touches anything outside `--out`. A resumed run
//! ([`remove_temporary`]) removes only the temporary files: the rest is its own earlier part.

use super::OutputError;
use std::path::{Path, PathBuf};

/// `--out` cannot be used as the output folder.
#[derive(Debug, thiserror::Error)]
#[error("--out {path}: {reason}")]
pub struct OutDirError {
    pub path: PathBuf,
    pub reason: String,
}

/// Checks that `out` is a folder, or can be created as one (its nearest existing ancestor is a
/// folder), without creating anything: bad input writes nothing.
pub fn check(out: &Path) -> Result<(), OutDirError> {
    let err = |reason: String| OutDirError {
        path: out.to_path_buf(),
        reason,
    };
    let mut p = out;
    loop {
        match std::fs::metadata(p) {
            Ok(m) if m.is_dir() => return Ok(()),
            Ok(_) if p == out => {
                return Err(err(
                    "is a regular file, not a folder: name a folder (it is created if missing)"
                        .into(),
                ))
            }
            Ok(_) => {
                return Err(err(format!(
                    "{} is a regular file, so the folder cannot be created inside it",
                    p.display()
                )))
            }
            // Missing, or below a regular file (ENOTDIR): the ancestors tell which.
            Err(_) => {}
        }
        match p.parent() {
            Some(parent) if !parent.as_os_str().is_empty() => p = parent,
            // A relative path's last ancestor is the working directory.
            _ => return Ok(()),
        }
    }
}

/// Whether `name` is one of rockflow's own output files in the folder `sub` of `--out`
/// (`""`, `"fields"` or `"frames"`).
pub fn is_own_output(sub: &str, name: &str) -> bool {
    let temporary = name.starts_with(".rockflow-") && name.ends_with(".tmp");
    let numbered = |prefix: &str, ext: &str| {
        name.strip_prefix(prefix)
            .and_then(|r| r.strip_suffix(ext))
            .is_some_and(|d| d.len() >= 8 && d.bytes().all(|b| b.is_ascii_digit()))
    };
    temporary
        || match sub {
            "" => matches!(
                name,
                "particles.csv.partial"
                    | "checkpoint.bin"
                    | "summary.json"
                    | "particles.csv"
                    | "fluxes.csv"
                    | "passages.csv"
                    | "channels.csv"
                    // `rockflow animate`'s default GIFs, made from the frames removed here.
                    | "velocity.gif"
                    | "yielded.gif"
            ),
            "fields" => name == "final.vti" || numbered("step_", ".vti"),
            "frames" => numbered("velocity_", ".png") || numbered("yielded_", ".png"),
            _ => false,
        }
}

/// Removes the files an earlier (or killed) run left in `out` (see the module docs) and
/// returns them. A missing `out` has nothing to remove.
pub fn remove_stale(out: &Path) -> Result<Vec<PathBuf>, OutputError> {
    remove_matching(out, is_own_output)
}

/// Removes only the atomic writer's temporary files `.rockflow-*.tmp` (what a killed run
/// leaves that a resumed one does not continue).
pub fn remove_temporary(out: &Path) -> Result<Vec<PathBuf>, OutputError> {
    remove_matching(out, |_, name| {
        name.starts_with(".rockflow-") && name.ends_with(".tmp")
    })
}

fn remove_matching(
    out: &Path,
    matches: impl Fn(&str, &str) -> bool,
) -> Result<Vec<PathBuf>, OutputError> {
    let mut removed = Vec::new();
    for sub in ["", "fields", "frames"] {
        let dir = if sub.is_empty() {
            out.to_path_buf()
        } else {
            out.join(sub)
        };
        // Only real folders: a link could lead outside --out.
        match std::fs::symlink_metadata(&dir) {
            Ok(m) if m.is_dir() => {}
            _ => continue,
        }
        let entries = std::fs::read_dir(&dir).map_err(|e| OutputError::io(&dir, e))?;
        for entry in entries {
            let entry = entry.map_err(|e| OutputError::io(&dir, e))?;
            let Some(name) = entry.file_name().to_str().map(str::to_string) else {
                continue;
            };
            let is_file = entry.file_type().is_ok_and(|t| t.is_file());
            if is_file && matches(sub, &name) {
                let path = entry.path();
                std::fs::remove_file(&path).map_err(|e| OutputError::io(&path, e))?;
                removed.push(path);
            }
        }
    }
    Ok(removed)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn own_output_names() {
        assert!(is_own_output("", ".rockflow-Ab12cd.tmp"));
        assert!(is_own_output("", "summary.json"));
        assert!(is_own_output("fields", "step_00000100.vti"));
        assert!(is_own_output("fields", "step_123456789.vti"));
        assert!(is_own_output("frames", "yielded_00000000.png"));
        assert!(!is_own_output("fields", "step_1.vti"));
        assert!(!is_own_output("fields", "step_0000010x.vti"));
        assert!(!is_own_output("", "final.vti"));
        assert!(!is_own_output("", "notes.txt"));
        assert!(is_own_output("", "velocity.gif"));
        assert!(!is_own_output("frames", "velocity.gif"));
        assert!(!is_own_output("", "my_animation.gif"));
        assert!(!is_own_output("frames", "velocity_00000100.png.bak"));
        assert!(!is_own_output("other", "summary.json"));
    }
}
