//! Search algorithms over in-memory slices: distance kernels, typed row
//! views, exact top-k, HNSW (build and beam search over flat neighbour
//! lists). Nothing here knows about files: `index` maps shards and hands
//! their rows and graphs to these functions as slices.

pub mod exact;
pub mod hnsw;
pub mod kernels;
pub mod metric;
pub mod rows;
pub mod topk;

pub use hnsw::{HnswParams, Searcher};
pub use metric::Metric;
pub use topk::Hit;
