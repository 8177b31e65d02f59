//! `viewdex bench`: synthetic clustered descriptors, index builds at several
//! sizes, latency/recall/size/open-time measurements, CSV/JSON/SVG output.

use crate::rng::Rng;

/// A seeded Gaussian mixture on the unit sphere: point `i` is a function of
/// `(seed, i)` alone, so any point can be generated on its own (streaming
/// builds) and queries are held-out draws of the same mixture.
pub struct Mixture {
    pub dim: usize,
    pub n_clusters: usize,
    pub sigma: f32,
    pub seed: u64,
    centers: Vec<f32>,
}

const QUERY_STREAM: u64 = 0x9e3779b97f4a7c15;

impl Mixture {
    pub fn new(dim: usize, n_clusters: usize, sigma: f32, seed: u64) -> Self {
        let mut rng = Rng::new(seed);
        let centers = (0..dim * n_clusters.max(1)).map(|_| rng.normal() as f32).collect();
        Mixture {
            dim,
            n_clusters: n_clusters.max(1),
            sigma,
            seed,
            centers,
        }
    }

    fn draw(&self, mut rng: Rng, out: &mut [f32]) {
        let c = rng.below(self.n_clusters as u64) as usize;
        let center = &self.centers[c * self.dim..(c + 1) * self.dim];
        for (o, &m) in out.iter_mut().zip(center) {
            *o = m + self.sigma * rng.normal() as f32;
        }
        crate::search::kernels::normalize(out);
    }

    /// Index point `i` (unit length).
    pub fn point(&self, i: u64, out: &mut [f32]) {
        self.draw(Rng::derive(self.seed, i), out)
    }

    /// Held-out query `j` (unit length), never equal to an index point.
    pub fn query(&self, j: u64, out: &mut [f32]) {
        self.draw(Rng::derive(self.seed ^ QUERY_STREAM, j), out)
    }
}

use super::error::Result;
use super::format::{Dtype, Metric};
use super::manifest::{EmbeddingId, IndexParams, ModelEntry};
use super::writer::{IndexSummary, IndexWriter};
use crate::camera::grid::GridSpec;
use crate::search::hnsw::HnswParams;
use std::path::Path;

/// A grid of `n` azimuths at elevation 0 (bench indexes need only a count).
pub fn ring_grid(n: usize) -> GridSpec {
    GridSpec {
        azimuth_step: 360.0 / n.max(1) as f64,
        elevation_min: 0.0,
        elevation_max: 0.0,
        elevation_step: 10.0,
        theta_min: 0.0,
        theta_max: 0.0,
        theta_step: 10.0,
        distance: 3.0,
    }
}

/// Build parameters of a synthetic index.
pub fn synthetic_params(dim: usize, n_viewpoints: usize, dtype: Dtype, metric: Metric) -> IndexParams {
    IndexParams {
        grid: ring_grid(n_viewpoints),
        render_size: 128,
        framing_margin: 0.1,
        embedding: EmbeddingId {
            name: "synthetic-gaussian-mixture".into(),
            checksum: "none".into(),
        },
        dim: dim as u32,
        dtype,
        metric,
    }
}

/// `n` synthetic models spread over `n_categories` categories (interleaved,
/// so the writer's grouping matters).
pub fn synthetic_models(n: usize, n_categories: usize) -> Vec<ModelEntry> {
    (0..n)
        .map(|i| ModelEntry {
            id: format!("m{i:07}"),
            category: format!("cat{:02}", i % n_categories.max(1)),
            source_path: format!("synthetic/{i}.obj"),
            box_dims: [1.0, 0.5 + (i % 7) as f32 * 0.05, 0.25],
        })
        .collect()
}

/// Descriptors of the model with id `m{i}`: viewpoint v is mixture point
/// `i·n_viewpoints + v`.
pub fn synthetic_descriptors(mix: &Mixture, i: u64, n_viewpoints: usize, out: &mut [f32]) {
    let d = mix.dim;
    for v in 0..n_viewpoints {
        mix.point(i * n_viewpoints as u64 + v as u64, &mut out[v * d..(v + 1) * d]);
    }
}

/// Parses the number in a synthetic model id.
pub fn synthetic_index_of(id: &str) -> u64 {
    id.trim_start_matches('m').parse().unwrap_or(0)
}

/// Writes a synthetic index into `dir`, streaming one model at a time.
pub fn build_synthetic(
    dir: &Path,
    mix: &Mixture,
    n: usize,
    n_categories: usize,
    params: IndexParams,
    hnsw: Option<HnswParams>,
    sync_every: usize,
) -> Result<IndexSummary> {
    let nv = params.grid.len();
    let mut w = IndexWriter::create(dir, params, synthetic_models(n, n_categories))?;
    w.set_sync_every(sync_every);
    let mut buf = vec![0.0f32; nv * mix.dim];
    for row in w.pending_rows() {
        let i = synthetic_index_of(&w.models()[row as usize].id);
        synthetic_descriptors(mix, i, nv, &mut buf);
        w.put(row, &buf)?;
    }
    w.finish(hnsw)
}
