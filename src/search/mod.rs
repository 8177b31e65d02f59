//! Search over shards: exact top-k, HNSW, multi-viewpoint merge.
