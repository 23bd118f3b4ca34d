//! File outputs: VTK ImageData for ParaView, PNG frames, and the atomic
//! write that both go through so a crash never leaves a truncated file.

pub mod animate;
pub mod atomic;
pub mod frame_text;
pub mod out_dir;
pub mod png;
pub mod vti;
pub mod writer;

use std::path::{Path, PathBuf};

/// Output errors carry the file path. The I/O variant shows the path and leaves the OS
/// error to its source, so `{:#}` prints each once.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    #[error("{path}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Format { path: PathBuf, message: String },
}

impl OutputError {
    /// Shorthand used by the writers, which always know the path.
    pub(crate) fn io(path: &Path, source: std::io::Error) -> Self {
        Self::Io {
            path: path.to_path_buf(),
            source,
        }
    }

    /// Shorthand for a content or encoding problem at `path`.
    pub(crate) fn format(path: &Path, message: impl Into<String>) -> Self {
        Self::Format {
            path: path.to_path_buf(),
            message: message.into(),
        }
    }
}

/// Precision of the stored arrays.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Precision {
    F32,
    F64,
}

/// One cell-data array. `data.len() == nx*ny*components`, cell index =
/// x + nx*y (y = 0 is the BOTTOM row), components interleaved per cell.
#[derive(Clone, Debug, PartialEq)]
pub struct FieldArray {
    pub name: String,
    pub components: usize,
    pub data: Vec<f64>,
}

/// A 2-D cell-centred image: nx × ny cells of size `spacing`, lower-left
/// corner at `origin`.
#[derive(Clone, Debug, PartialEq)]
pub struct Fields {
    pub nx: usize,
    pub ny: usize,
    pub spacing: f64,
    pub origin: [f64; 2],
    pub precision: Precision,
    pub arrays: Vec<FieldArray>,
}

impl Fields {
    /// The first array called `name`, if any.
    pub fn array(&self, name: &str) -> Option<&FieldArray> {
        self.arrays.iter().find(|a| a.name == name)
    }
}
