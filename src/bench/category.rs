//! `viewdex bench --category-shares`: search restricted to one category.
//!
//! Queries nearly always name a category, and a shard's rows are grouped by
//! category, so a category is a contiguous row range. HNSW has one graph per
//! shard: a filtered traversal walks the whole graph but admits only rows of
//! the range, so for a small category it visits about `ef / share` nodes
//! before its beam fills. This benchmark measures, for categories holding
//! given shares of one shard's rows (spread over the descriptor clusters
//! independently of them: the hard case), at each `ef`:
//!
//! * `hnsw` — the unfiltered search of the whole shard (the latency to match),
//! * `hnsw-filtered` — the graph traversal restricted to the range,
//! * `exact-range` — an exact scan of the range,
//! * `planned` — what `search_shard` does with `Method::Hnsw` and a range
//!   (an exact scan of the range when it is small, see
//!   [`crate::index::lookup::exact_range_rows`]),
//!
//! with recall@k against an exact scan of the range.

use std::path::Path;

use super::{now_ns, Clock, Mixture};
use crate::index::error::Result;
use crate::index::format::{Dtype, Metric};
use crate::index::manifest::ModelEntry;
use crate::index::writer::IndexWriter;
use crate::index::{search_shard, Index, IndexError, Method};
use crate::rng::Rng;
use crate::search::hnsw::HnswParams;
use crate::search::{exact, Hit, Searcher};

/// Settings of one category benchmark.
#[derive(Clone, Debug, serde::Serialize)]
pub struct CategoryConfig {
    /// Rows of the one shard.
    pub rows: usize,
    pub dim: usize,
    /// Shares of the rows held by the measured categories (the rest is one
    /// more category).
    pub shares: Vec<f64>,
    pub efs: Vec<usize>,
    pub k: usize,
    pub queries: usize,
    pub clusters: usize,
    pub sigma: f32,
    pub seed: u64,
    pub m: u32,
    pub ef_construction: u32,
    #[serde(skip)]
    pub clock: Clock,
}

/// One measurement.
#[derive(Clone, Debug, serde::Serialize)]
pub struct CategoryRow {
    pub rows: usize,
    pub share: f64,
    pub category_rows: u64,
    pub method: String,
    pub ef: usize,
    pub p50_us: f64,
    pub p99_us: f64,
    /// Recall@k against the exact top-k of the category.
    pub recall: f64,
}

fn category_name(share: f64) -> String {
    format!("share-{share}")
}

/// Model `i`'s category: drawn from the shares by a hash of `i`, so that a
/// category's rows lie in every cluster.
fn category_of(shares: &[f64], seed: u64, i: usize) -> String {
    let u = Rng::derive(seed ^ 0xc47e_6021, i as u64).f64();
    let mut acc = 0.0;
    for &s in shares {
        acc += s;
        if u < acc {
            return category_name(s);
        }
    }
    "rest".into()
}

/// Writes the benchmark's one-viewpoint index into `dir`.
pub fn build(dir: &Path, c: &CategoryConfig, mix: &Mixture) -> Result<Index> {
    let params = super::synthetic_params(c.dim, 1, Dtype::F32, Metric::Cosine);
    let models = (0..c.rows)
        .map(|i| ModelEntry {
            id: format!("m{i:07}"),
            category: category_of(&c.shares, c.seed, i),
            source_path: format!("synthetic/{i}.obj"),
            box_dims: [1.0, 1.0, 1.0],
            source_sum: None,
        })
        .collect();
    if dir.exists() {
        std::fs::remove_dir_all(dir).map_err(|e| IndexError::Io {
            path: dir.to_path_buf(),
            source: e,
        })?;
    }
    let mut w = IndexWriter::create(dir, params, models)?;
    let mut buf = vec![0.0f32; c.dim];
    for row in w.pending_rows() {
        let i = super::synthetic_index_of(&w.models()[row as usize].id);
        mix.point(i, &mut buf);
        w.put(row, &buf)?;
    }
    w.finish(Some(HnswParams {
        m: c.m,
        ef_construction: c.ef_construction,
        ..HnswParams::default()
    }))?;
    Index::open(dir)
}

fn recall(got: &[Hit], truth: &[Hit]) -> f64 {
    let hit = got
        .iter()
        .filter(|g| truth.iter().any(|t| t.row == g.row))
        .count();
    hit as f64 / truth.len().max(1) as f64
}

fn p(us: &mut [f64], q: f64) -> f64 {
    crate::stats::sorted_percentile(us, q).unwrap_or(f64::NAN)
}

/// Builds the index in `dir` and measures every share, method and `ef`.
pub fn run(dir: &Path, c: &CategoryConfig, mut log: impl FnMut(&str)) -> Result<Vec<CategoryRow>> {
    let mix = Mixture::new(c.dim, c.clusters, c.sigma, c.seed);
    log(&format!(
        "building {} rows × {} with HNSW (M {}, efC {})",
        c.rows, c.dim, c.m, c.ef_construction
    ));
    let index = build(dir, c, &mix)?;
    let shard = &index.segments[0].shards[0];
    let rows = shard.rows()?;
    let usage = |what: String| IndexError::Usage {
        path: dir.to_path_buf(),
        what,
    };
    let graph = shard.graph()?.ok_or_else(|| usage("no graph".into()))?;
    let queries: Vec<Vec<f32>> = (0..c.queries)
        .map(|j| {
            let mut q = vec![0.0f32; c.dim];
            mix.query(j as u64, &mut q);
            q
        })
        .collect();
    let mut out = Vec::new();
    let mut searcher = Searcher::new();
    for &share in &c.shares {
        let Some(range) = index.category_range(&category_name(share)) else {
            continue;
        };
        let r = (range.0 as usize, range.1 as usize);
        let truth: Vec<Vec<Hit>> = queries
            .iter()
            .map(|q| exact::search(&rows, Metric::Cosine, q, c.k, Some(r)))
            .collect();
        let full: Vec<Vec<Hit>> = queries
            .iter()
            .map(|q| exact::search(&rows, Metric::Cosine, q, c.k, None))
            .collect();
        for &ef in &c.efs {
            for method in ["hnsw", "hnsw-filtered", "exact-range", "planned"] {
                let mut us = Vec::with_capacity(queries.len());
                let mut rec = 0.0;
                for (qi, q) in queries.iter().enumerate() {
                    let t0 = now_ns(c.clock);
                    let got = match method {
                        "hnsw" => {
                            search_shard(shard, q, c.k, Method::Hnsw { ef }, None, &mut searcher)
                        }
                        "hnsw-filtered" => crate::with_rows!(rows, rv => searcher
                            .search(&graph, &rv, Metric::Cosine, q, c.k, ef, Some(r)))
                        .map_err(|e| crate::index::SearchError::Graph {
                            file: shard.file.path.clone(),
                            msg: e.to_string(),
                        }),
                        "exact-range" => {
                            search_shard(shard, q, c.k, Method::Exact, Some(range), &mut searcher)
                        }
                        _ => search_shard(
                            shard,
                            q,
                            c.k,
                            Method::Hnsw { ef },
                            Some(range),
                            &mut searcher,
                        ),
                    }
                    .map_err(|e| usage(e.to_string()))?;
                    us.push((now_ns(c.clock) - t0) as f64 / 1e3);
                    let t = if method == "hnsw" {
                        &full[qi]
                    } else {
                        &truth[qi]
                    };
                    rec += recall(&got, t);
                }
                us.sort_by(f64::total_cmp);
                let row = CategoryRow {
                    rows: c.rows,
                    share,
                    category_rows: range.1 - range.0,
                    method: method.into(),
                    ef,
                    p50_us: p(&mut us, 0.5),
                    p99_us: p(&mut us, 0.99),
                    recall: rec / queries.len().max(1) as f64,
                };
                log(&format!(
                    "share {share} ({} rows) {method} ef {ef}: p50 {:.1} µs, p99 {:.1} µs, recall@{} {:.3}",
                    row.category_rows, row.p50_us, row.p99_us, c.k, row.recall
                ));
                out.push(row);
            }
        }
    }
    Ok(out)
}

/// The Markdown table of `rows`.
pub fn markdown(rows: &[CategoryRow], k: usize) -> String {
    let mut md = format!(
        "| rows | category share | category rows | search | ef | p50 µs | p99 µs | recall@{k} |\n|---|---|---|---|---|---|---|---|\n"
    );
    for r in rows {
        md += &format!(
            "| {} | {} | {} | {} | {} | {:.1} | {:.1} | {:.3} |\n",
            r.rows, r.share, r.category_rows, r.method, r.ef, r.p50_us, r.p99_us, r.recall
        );
    }
    md
}
