//! Finding models in collections (ShapeNet v1/v2 layouts and plain folder
//! trees) without loading them, naming their categories, and scanning them
//! (load + report) in parallel.

pub mod discover;
pub mod scan;
pub mod taxonomy;

use std::path::PathBuf;

pub use discover::{discover, DiscoverOptions, Discovered, DiscoveredModel, Layout};
pub use scan::{
    scan, scan_discovered, CategoryCounts, ModelReport, ModelStatus, ScanOptions, ScanReport,
    ScanSummary,
};
pub use taxonomy::Taxonomy;

/// The dataset itself cannot be read (bad models are never an error).
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    #[error("{}: dataset folder does not exist", .0.display())]
    NotFound(PathBuf),
    #[error("{}: dataset is not a folder", .0.display())]
    NotADirectory(PathBuf),
    #[error("{}: cannot read: {source}", .path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{}: bad taxonomy: {message}", .path.display())]
    Taxonomy { path: PathBuf, message: String },
}
