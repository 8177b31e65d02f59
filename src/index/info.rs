//! A summary of an open index for `viewdex info` (sizes from headers only).

use super::reader::Index;
use serde::Serialize;

#[derive(Clone, Debug, Serialize)]
pub struct CategoryInfo {
    pub name: String,
    pub start: u64,
    pub end: u64,
}

/// One segment as `info` shows it.
#[derive(Clone, Debug, Serialize)]
pub struct SegmentInfo {
    /// Its folder relative to the index ("." for the base segment).
    pub dir: String,
    pub n_models: u64,
    pub n_deleted: u64,
    pub bytes: u64,
}

#[derive(Clone, Debug, Serialize)]
pub struct IndexInfo {
    pub dir: String,
    pub manifest: super::manifest::Manifest,
    /// Rows of every segment (the manifest's `n_models` is the base segment's).
    pub n_models: u64,
    /// Rows replaced by a later segment, which no search returns.
    pub n_deleted: u64,
    /// Categories over every segment, as global row ranges.
    pub categories: Vec<CategoryInfo>,
    pub segments: Vec<SegmentInfo>,
    pub n_shards: usize,
    pub bytes_total: u64,
    pub bytes_models: u64,
    pub bytes_matrices: u64,
    pub bytes_graphs: u64,
    /// Bytes of `silhouettes.vdx` (0 when the index keeps none).
    pub bytes_silhouettes: u64,
    /// Whether `query --verify` / `--refine` can use this index.
    pub has_silhouettes: bool,
    /// Whether every segment records its models' source sums (for `build-index --add`).
    pub has_source_sums: bool,
    pub bytes_per_model_per_viewpoint: f64,
}

impl Index {
    pub fn info(&self) -> IndexInfo {
        let m = &self.manifest;
        let elem = m.params.dtype.elem_size() as u64;
        let n_views = m.n_viewpoints as u64;
        let n = self.n_models();
        let matrices = n_views * n * m.params.dim as u64 * elem;
        let graphs = self
            .segments
            .iter()
            .flat_map(|s| s.shards.iter())
            .map(|s| s.meta.graph_len)
            .sum();
        let total = self.bytes_on_disk();
        let denom = (n * n_views).max(1) as f64;
        let sum = |f: &dyn Fn(&super::segment::Segment) -> u64| self.segments.iter().map(f).sum();
        IndexInfo {
            dir: self.dir.display().to_string(),
            manifest: m.clone(),
            n_models: n,
            n_deleted: self.n_deleted(),
            categories: self
                .categories()
                .iter()
                .map(|c| CategoryInfo {
                    name: c.name.clone(),
                    start: c.start,
                    end: c.end,
                })
                .collect(),
            segments: self
                .segments
                .iter()
                .enumerate()
                .map(|(i, s)| SegmentInfo {
                    dir: if i == 0 {
                        ".".into()
                    } else {
                        m.segments[i - 1].dir.clone()
                    },
                    n_models: s.n_models(),
                    n_deleted: s.deleted.len() as u64,
                    bytes: s.bytes_on_disk(),
                })
                .collect(),
            n_shards: m.shards.len(),
            bytes_total: total,
            bytes_models: sum(&|s| s.models.file.header.file_len),
            bytes_matrices: matrices,
            bytes_graphs: graphs,
            bytes_silhouettes: sum(&|s| {
                s.silhouettes.as_ref().map_or(0, |t| t.file.header.file_len)
            }),
            has_silhouettes: self.has_silhouettes(),
            has_source_sums: self.segments.iter().all(|s| s.sources.is_some()),
            bytes_per_model_per_viewpoint: total as f64 / denom,
        }
    }
}
