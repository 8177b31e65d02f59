//! The on-disk index: format, writer, reader, verify (see `index-format.md`),
//! and searching an open index's shards ([`lookup`]) with the algorithms of
//! `search`, which knows nothing of files.
//!
//! An index is a directory: `MANIFEST.vdx` (build parameters, counts,
//! category ranges, the files it binds), `models.vdx` (row → model) and one
//! `shard-NNNNN.vdx` per grid viewpoint (the descriptor matrix, optionally
//! its HNSW graph). Every file shares the container of [`format`].

pub mod error;
pub mod format;
pub mod graph;
pub mod info;
pub mod lookup;
pub mod manifest;
pub mod merge;
pub mod models;
pub mod reader;
pub mod rows;
pub mod segment;
pub mod shard;
pub mod silhouettes;
pub mod sources;
pub mod writer;

pub use error::IndexError;
pub use format::{Dtype, Metric};
pub use lookup::{search_shard, search_viewpoints, view_distances, Method, ModelHit, SearchError};
pub use manifest::{CategoryRange, EmbeddingId, IndexParams, Manifest, ModelEntry};
pub use reader::{verify, Index, Problem, VerifyReport};
pub use writer::{IndexSummary, IndexWriter};
