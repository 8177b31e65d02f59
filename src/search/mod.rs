//! Search over shards: exact top-k, HNSW, multi-viewpoint merge.

pub mod exact;
pub mod hnsw;
pub mod kernels;
pub mod multi;
pub mod rows;
pub mod topk;

pub use hnsw::{HnswParams, Searcher};
pub use multi::{search_shard, Method, ModelHit, SearchError};
pub use topk::Hit;
