//! The on-disk index: format, writer, reader, verify (see `index-format.md`).
//!
//! An index is a directory: `MANIFEST.vdx` (build parameters, counts,
//! category ranges, the files it binds), `models.vdx` (row → model) and one
//! `shard-NNNNN.vdx` per grid viewpoint (the descriptor matrix, optionally
//! its HNSW graph). Every file shares the container of [`format`].

pub mod bench;
pub mod bench_plot;
pub mod error;
pub mod format;
pub mod info;
pub mod manifest;
pub mod models;
pub mod reader;
pub mod shard;
pub mod silhouettes;
pub mod writer;

pub use error::IndexError;
pub use format::{Dtype, Metric};
pub use manifest::{CategoryRange, EmbeddingId, IndexParams, Manifest, ModelEntry};
pub use reader::{verify, Index, Problem, VerifyReport};
pub use writer::{IndexSummary, IndexWriter};
