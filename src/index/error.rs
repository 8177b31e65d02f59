//! Errors of the index module; every variant names the file it is about.
//!
//! No message quotes bytes of the file it is about: a file that fails its
//! magic or checksum may be anything (a key, a photo, another program's
//! data), so errors describe what is wrong, not what is there.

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
    /// The file does not start with the magic of the expected kind; `found`
    /// names the kind of index file it is when it is another one of ours.
    #[error("{path}: not a viewdex {expected} file (bad magic{})", found_suffix(.found))]
    WrongMagic {
        path: PathBuf,
        expected: &'static str,
        found: Option<&'static str>,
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
    /// At finish, rows journaled done whose raw bytes no longer match their
    /// sum (`path`: the build's first raw file); resuming the build redoes them.
    #[error("{path}: checksum mismatch in {rows} raw rows (first: row {first_row}, model {model}); resume the build to redo them")]
    RawRowsChanged {
        path: PathBuf,
        rows: usize,
        first_row: u32,
        model: String,
    },
    /// A data block failed its checksum when first used (shards, model
    /// table and silhouettes are checked lazily, see `index-format.md` §7).
    #[error("{path}: checksum mismatch in {region} block {block} (bytes {start}..{end}): the file is corrupt (`viewdex verify` lists every bad block)")]
    CorruptBlock {
        path: PathBuf,
        region: String,
        block: u32,
        start: u64,
        end: u64,
    },
    #[error("{path}: inconsistent: {what}")]
    Inconsistent { path: PathBuf, what: String },
    #[error("{path}: index is incomplete (no MANIFEST.vdx); a build is in progress or was killed: resume it")]
    Incomplete { path: PathBuf },
    /// A file name in the manifest that is not a plain name inside the
    /// index folder (a separator, `..`, an absolute path, a NUL, …).
    #[error("{manifest}: file name {name} refused: {why}")]
    BadFileName {
        manifest: PathBuf,
        /// The name, escaped and cut to 80 characters.
        name: String,
        why: &'static str,
    },
    /// An index file that is not a regular file (FIFO, device, directory,
    /// socket) or a symlink leading out of the index folder; refused before
    /// it is opened, so a FIFO cannot block the reader.
    #[error("{path}: {what}: refused (index files must be regular files in the index folder)")]
    NotRegularFile { path: PathBuf, what: String },
    #[error("{path}: {what}")]
    Usage { path: PathBuf, what: String },
}

fn found_suffix(found: &Option<&'static str>) -> String {
    match found {
        Some(kind) => format!("; it is a viewdex {kind} file"),
        None => String::new(),
    }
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

    /// The file the error is about (for `BadFileName`, the manifest).
    pub fn path(&self) -> &std::path::Path {
        match self {
            IndexError::Io { path, .. }
            | IndexError::Missing { path }
            | IndexError::WrongMagic { path, .. }
            | IndexError::UnsupportedVersion { path, .. }
            | IndexError::Truncated { path, .. }
            | IndexError::Checksum { path, .. }
            | IndexError::RawRowsChanged { path, .. }
            | IndexError::CorruptBlock { path, .. }
            | IndexError::Inconsistent { path, .. }
            | IndexError::Incomplete { path }
            | IndexError::NotRegularFile { path, .. }
            | IndexError::Usage { path, .. } => path,
            IndexError::BadFileName { manifest, .. } => manifest,
        }
    }
}

pub type Result<T, E = IndexError> = std::result::Result<T, E>;
