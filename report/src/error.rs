//! Errors of the report stage.

use std::path::{Path, PathBuf};

/// What can go wrong while writing a report.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{0}: {1}")]
    BadInput(String, String),
    #[error("drawing figure {0}: {1}")]
    Draw(String, String),
    #[error("writing the CSV of figure {0}: {1}")]
    Csv(String, String),
}

impl ReportError {
    pub fn io(path: &Path, source: std::io::Error) -> Self {
        Self::Io {
            path: path.to_path_buf(),
            source,
        }
    }
    pub fn bad(what: impl Into<String>, why: impl Into<String>) -> Self {
        Self::BadInput(what.into(), why.into())
    }
}
