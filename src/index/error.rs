//! Errors of the index module; every variant names the file it is about.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum IndexError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: missing (is this an index directory?)")]
    Missing { path: PathBuf },
    #[error("{path}: not a viewdex {expected} file (magic {found:?})")]
    WrongMagic {
        path: PathBuf,
        expected: &'static str,
        found: String,
    },
    #[error("{path}: format version {found} is not supported (this reader accepts {accepted})")]
    UnsupportedVersion {
        path: PathBuf,
        found: u32,
        accepted: String,
    },
    #[error("{path}: truncated: {actual} bytes, header says {expected}")]
    Truncated {
        path: PathBuf,
        expected: u64,
        actual: u64,
    },
    #[error("{path}: checksum mismatch in {region}")]
    Checksum { path: PathBuf, region: String },
    #[error("{path}: inconsistent: {what}")]
    Inconsistent { path: PathBuf, what: String },
    #[error("{path}: index is incomplete (no MANIFEST.vdx); a build is in progress or was killed: resume it")]
    Incomplete { path: PathBuf },
    #[error("{path}: {what}")]
    Usage { path: PathBuf, what: String },
}

impl IndexError {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        let path = path.into();
        if source.kind() == std::io::ErrorKind::NotFound {
            IndexError::Missing { path }
        } else {
            IndexError::Io { path, source }
        }
    }
    pub(crate) fn inconsistent(path: impl Into<PathBuf>, what: impl Into<String>) -> Self {
        IndexError::Inconsistent {
            path: path.into(),
            what: what.into(),
        }
    }
}

pub type Result<T, E = IndexError> = std::result::Result<T, E>;
