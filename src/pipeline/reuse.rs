//! Reusing an index built by an earlier run (`demo`, `bench --e2e`): whether
//! the finished index in a folder was built with the depth network at hand,
//! and removing a stale one, but only one that such a run built itself (it
//! carries [`OWN_INDEX_MARKER`]).

use std::path::{Path, PathBuf};

use crate::embed::EmbedError;
use crate::index::{Index, IndexError};

/// Written into the indexes that `demo` and `bench --e2e` build, so that only
/// those are ever removed as stale.
pub const OWN_INDEX_MARKER: &str = ".viewdex-demo-index";

/// What [`reusable_index`] found.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Reuse {
    /// No finished index there (a partial build may be): build it.
    Missing,
    /// A finished index with that network's descriptors and silhouettes.
    Reusable,
    /// A stale index of our own, removed: build it again. `why` completes
    /// "the index … ": "was built with another depth network than …".
    Removed { why: String },
}

/// Why an earlier index could not be judged or removed.
#[derive(Debug, thiserror::Error)]
pub enum ReuseError {
    #[error("opening the earlier index {}", dir.display())]
    Open {
        dir: PathBuf,
        #[source]
        source: IndexError,
    },
    #[error(transparent)]
    Checksum(#[from] EmbedError),
    /// A stale index that no run of ours built: left alone.
    #[error("{} holds an index that {why}, and not one this command built", dir.display())]
    NotOurs { dir: PathBuf, why: String },
    #[error("{what} {}", path.display())]
    Io {
        what: &'static str,
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

/// Whether the finished index in `dir` can be reused with `depth_model`: it
/// exists and its descriptors come from that network. A stale one (built
/// before the networks changed) is removed so that the caller rebuilds it, if
/// one of our runs built it ([`OWN_INDEX_MARKER`]); anyone else's is refused.
pub fn reusable_index(dir: &Path, depth_model: &Path) -> Result<Reuse, ReuseError> {
    if !dir.join("MANIFEST.vdx").is_file() {
        return Ok(Reuse::Missing);
    }
    let index = Index::open(dir).map_err(|source| ReuseError::Open {
        dir: dir.to_path_buf(),
        source,
    })?;
    let want = crate::embed::file_checksum(depth_model)?;
    let why = if index.manifest.params.embedding.checksum != want {
        format!(
            "was built with another depth network than {}",
            depth_model.display()
        )
    } else if !index.has_silhouettes() {
        "has no silhouettes (it was built before them)".to_string()
    } else if let Some(path) = changed_source(&index).map_err(|source| ReuseError::Open {
        dir: dir.to_path_buf(),
        source,
    })? {
        format!("was built from another version of {path}")
    } else {
        return Ok(Reuse::Reusable);
    };
    drop(index);
    if !dir.join(OWN_INDEX_MARKER).is_file() {
        return Err(ReuseError::NotOurs {
            dir: dir.to_path_buf(),
            why,
        });
    }
    std::fs::remove_dir_all(dir).map_err(|source| ReuseError::Io {
        what: "removing",
        path: dir.to_path_buf(),
        source,
    })?;
    Ok(Reuse::Removed { why })
}

/// The source file of the first live model whose recorded length and CRC-32
/// differ from the file's now (the models were regenerated since, e.g. the
/// fixtures by a new version of the generator); `None` when all match. A file
/// that cannot be read now, or a model indexed before sums were recorded, is
/// taken as unchanged, as `build-index --add` takes it.
fn changed_source(index: &Index) -> Result<Option<String>, IndexError> {
    for row in 0..index.n_models() {
        if !index.is_live(row) {
            continue;
        }
        let Some(old) = index.source_sum(row)? else {
            continue;
        };
        let path = index.model(row)?.source_path;
        if old.changed_at(Path::new(path)) {
            return Ok(Some(path.to_string()));
        }
    }
    Ok(None)
}

/// Marks `dir` (a finished index) as built by one of our runs.
pub fn mark_own_index(dir: &Path) -> Result<(), ReuseError> {
    let m = dir.join(OWN_INDEX_MARKER);
    std::fs::write(&m, b"").map_err(|source| ReuseError::Io {
        what: "writing",
        path: m.clone(),
        source,
    })
}
