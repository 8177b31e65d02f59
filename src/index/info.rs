//! A summary of an open index for `viewdex info` (sizes from headers only).

use super::reader::Index;
use serde::Serialize;

#[derive(Clone, Debug, Serialize)]
pub struct CategoryInfo {
    pub name: String,
    pub start: u64,
    pub end: u64,
}

#[derive(Clone, Debug, Serialize)]
pub struct IndexInfo {
    pub dir: String,
    pub manifest: super::manifest::Manifest,
    pub n_shards: usize,
    pub bytes_total: u64,
    pub bytes_models: u64,
    pub bytes_matrices: u64,
    pub bytes_graphs: u64,
    /// Bytes of `silhouettes.vdx` (0 when the index keeps none).
    pub bytes_silhouettes: u64,
    /// Whether `query --verify` / `--refine` can use this index.
    pub has_silhouettes: bool,
    pub bytes_per_model_per_viewpoint: f64,
}

impl Index {
    pub fn info(&self) -> IndexInfo {
        let m = &self.manifest;
        let elem = m.params.dtype.elem_size() as u64;
        let matrices = self.shards.len() as u64 * m.n_models * m.params.dim as u64 * elem;
        let graphs = self.shards.iter().map(|s| s.meta.graph_len).sum();
        let total = self.bytes_on_disk();
        let denom = (m.n_models * self.shards.len() as u64).max(1) as f64;
        IndexInfo {
            dir: self.dir.display().to_string(),
            manifest: m.clone(),
            n_shards: self.shards.len(),
            bytes_total: total,
            bytes_models: self.models.file.header.file_len,
            bytes_matrices: matrices,
            bytes_graphs: graphs,
            bytes_silhouettes: self
                .silhouettes
                .as_ref()
                .map_or(0, |s| s.file.header.file_len),
            has_silhouettes: self.silhouettes.is_some(),
            bytes_per_model_per_viewpoint: total as f64 / denom,
        }
    }
}
