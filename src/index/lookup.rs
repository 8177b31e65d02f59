//! Searching one shard by a chosen method, and several viewpoints at once
//! with a per-model merge (best distance per model wins).
//!
//! Merging per-shard top-k is exact for the merged top-k: a model missing
//! from a shard's top-k has k better models there, each at least as good
//! overall.

use super::format::Metric;
use super::shard::Shard;
use super::{Index, IndexError};
use crate::search::hnsw::Searcher;
use crate::search::rows::RowSource;
use crate::search::topk::Hit;
use crate::search::{exact, kernels::normalize};
use rayon::prelude::*;
use std::collections::HashMap;
use std::path::PathBuf;

/// How to search a shard.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Method {
    Exact,
    /// HNSW with beam width `ef` (at least k is used).
    Hnsw {
        ef: usize,
    },
}

#[derive(Debug, thiserror::Error)]
pub enum SearchError {
    #[error("{file}: query has {got} values, index descriptors have {expected}")]
    Dim {
        file: PathBuf,
        expected: usize,
        got: usize,
    },
    #[error("{file}: no HNSW graph in this shard (index built without graphs); use exact search")]
    NoGraph { file: PathBuf },
    #[error("{file}: {msg}")]
    Graph { file: PathBuf, msg: String },
    #[error("{file}: viewpoint {viewpoint} out of range ({n} shards)")]
    Viewpoint {
        file: PathBuf,
        viewpoint: u32,
        n: usize,
    },
    #[error("{file}: query value {index} is not finite")]
    NotFinite { file: PathBuf, index: usize },
    #[error("{file}: no live model at row {row}")]
    Row { file: PathBuf, row: u64 },
    #[error(transparent)]
    Index(#[from] IndexError),
}

/// Up to how many rows a category-restricted HNSW search scans the
/// category's rows exactly instead of walking the shard's graph.
///
/// The graph's filtered walk must pass about `ef / share` nodes to fill its
/// beam with rows of the category, so a small category costs it many times
/// an unfiltered search; a scan costs one distance per row and is exact.
/// Measured with `viewdex bench --category-shares` (README, *Search within a
/// category*: 10⁵ rows × 128, ef 32–128): the scan of 1 %, 3 % and 10 % of
/// the rows took 17, 50 and 150 µs against 1.3–6 ms, 1.3–3.7 ms and
/// 0.6–2 ms for the filtered walk; at 30 % (30,000 rows, 15 MB, past the
/// cache) the walk won. The budget is in values, so longer rows get fewer.
pub fn exact_range_rows(dim: usize) -> usize {
    EXACT_RANGE_VALUES / dim.max(1)
}

/// See [`exact_range_rows`]: 16,384 rows of 128 values.
pub const EXACT_RANGE_VALUES: usize = 1 << 21;

/// `q` checked against `shard` (its length, finite values) and, for the
/// cosine metric, normalised into `buf`: what a distance to its rows takes.
fn prepared<'a>(
    shard: &Shard,
    q: &'a [f32],
    buf: &'a mut Vec<f32>,
) -> Result<&'a [f32], SearchError> {
    if q.len() != shard.dim() {
        return Err(SearchError::Dim {
            file: shard.file.path.clone(),
            expected: shard.dim(),
            got: q.len(),
        });
    }
    if let Some(index) = q.iter().position(|v| !v.is_finite()) {
        return Err(SearchError::NotFinite {
            file: shard.file.path.clone(),
            index,
        });
    }
    if shard.metric != Metric::Cosine {
        return Ok(q);
    }
    buf.clear();
    buf.extend_from_slice(q);
    normalize(buf);
    Ok(&buf[..])
}

/// Top-`k` of one query in one shard, optionally within rows `range`.
pub fn search_shard(
    shard: &Shard,
    q: &[f32],
    k: usize,
    method: Method,
    range: Option<(u64, u64)>,
    searcher: &mut Searcher,
) -> Result<Vec<Hit>, SearchError> {
    let file = || shard.file.path.clone();
    let mut qn = Vec::new();
    let q = prepared(shard, q, &mut qn)?;
    let rows = shard.rows()?;
    let range = range.map(|(a, b)| (a as usize, b as usize));
    match method {
        Method::Exact => Ok(exact::search(&rows, shard.metric, q, k, range)),
        // A small category: its rows, scanned, cost less than the graph's
        // filtered walk, which must pass ~ef/share nodes to fill its beam,
        // and give the exact answer.
        Method::Hnsw { .. }
            if range.is_some_and(|(a, b)| b - a <= exact_range_rows(shard.dim())) =>
        {
            Ok(exact::search(&rows, shard.metric, q, k, range))
        }
        Method::Hnsw { ef } => {
            let g = shard
                .graph()?
                .ok_or_else(|| SearchError::NoGraph { file: file() })?;
            crate::with_rows!(rows, r => searcher.search(&g, &r, shard.metric, q, k, ef, range))
                .map_err(|e| SearchError::Graph {
                    file: file(),
                    msg: e.to_string(),
                })
        }
    }
}

/// One model found by [`search_viewpoints`].
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct ModelHit {
    pub row: u64,
    pub distance: f32,
    /// The viewpoint (shard) where the model matched best.
    pub viewpoint: u32,
}

/// One task's hits: (viewpoint, segment, hits in local rows).
type SegmentHits = (u32, u32, Vec<Hit>);

/// Searches the shards of `viewpoints` (e.g. the k grid viewpoints nearest a
/// predicted pose) in every segment and returns the top-`k` models by their
/// best distance. `range` is in global rows ([`super::rows::RowMap`]); each
/// segment searches its local rows of it, asking for as many more hits as it
/// has deleted rows there (so the top-`k` of its live rows is exact), and
/// deleted rows are dropped.
pub fn search_viewpoints(
    index: &Index,
    q: &[f32],
    viewpoints: &[u32],
    k: usize,
    method: Method,
    range: Option<(u64, u64)>,
) -> Result<Vec<ModelHit>, SearchError> {
    let n_views = index.n_viewpoints() as usize;
    for &v in viewpoints {
        if v as usize >= n_views {
            return Err(SearchError::Viewpoint {
                file: index.dir.clone(),
                viewpoint: v,
                n: n_views,
            });
        }
    }
    // One task per (viewpoint, segment, local range): a category is one
    // local range per segment.
    let mut tasks: Vec<(u32, u32, (u64, u64))> = Vec::new();
    for s in 0..index.segments.len() {
        let ranges = index.rows().local_ranges(s as u32, range);
        // No range: the whole shard, searched as before (no filter).
        let whole = range.is_none();
        for &v in viewpoints {
            for &r in &ranges {
                tasks.push((v, s as u32, if whole { (r.0, u64::MAX) } else { r }));
            }
        }
    }
    let per: Vec<Result<SegmentHits, SearchError>> = tasks
        .par_iter()
        .map_init(Searcher::new, |searcher, &(v, s, r)| {
            let seg = &index.segments[s as usize];
            let (local, (a, b)) = if r.1 == u64::MAX {
                (None, (0, seg.n_models()))
            } else {
                (Some(r), r)
            };
            let extra = seg.deleted_in(a, b);
            search_shard(
                &seg.shards[v as usize],
                q,
                k + extra,
                method,
                local,
                searcher,
            )
            .map(|h| (v, s, h))
        })
        .collect();
    let mut best: HashMap<u64, (f32, u32)> = HashMap::new();
    for r in per {
        let (v, s, hits) = r?;
        let seg = &index.segments[s as usize];
        for h in hits {
            if seg.is_deleted(h.row) {
                continue;
            }
            let Some(row) = index.rows().global(s, h.row) else {
                continue;
            };
            let e = best.entry(row).or_insert((h.distance, v));
            if h.distance.total_cmp(&e.0).then(v.cmp(&e.1)).is_lt() {
                *e = (h.distance, v);
            }
        }
    }
    let mut out: Vec<ModelHit> = best
        .into_iter()
        .map(|(row, (distance, viewpoint))| ModelHit {
            row,
            distance,
            viewpoint,
        })
        .collect();
    out.sort_by(|a, b| a.distance.total_cmp(&b.distance).then(a.row.cmp(&b.row)));
    out.truncate(k);
    Ok(out)
}

/// The distance of `q` to model `row`'s descriptor in each shard of
/// `viewpoints` (the index's metric), in that order: how well the crop
/// matches one model seen from each of those views. A deleted or missing
/// row is an error naming the index folder.
pub fn view_distances(
    index: &Index,
    q: &[f32],
    row: u64,
    viewpoints: &[u32],
) -> Result<Vec<f32>, SearchError> {
    let missing = || SearchError::Row {
        file: index.dir.clone(),
        row,
    };
    let (s, local) = index.rows().locate(row).ok_or_else(missing)?;
    let seg = &index.segments[s as usize];
    if seg.is_deleted(local) {
        return Err(missing());
    }
    let shard = |v: u32| {
        seg.shards.get(v as usize).ok_or(SearchError::Viewpoint {
            file: index.dir.clone(),
            viewpoint: v,
            n: seg.shards.len(),
        })
    };
    let Some(&first) = viewpoints.first() else {
        return Ok(Vec::new());
    };
    // One segment's shards share dimension and metric: the query is
    // checked and normalised once.
    let mut qn = Vec::new();
    let q = prepared(shard(first)?, q, &mut qn)?;
    let mut scratch = vec![0.0f32; q.len()];
    viewpoints
        .iter()
        .map(|&v| {
            let sh = shard(v)?;
            let rows = sh.rows()?;
            if local as usize >= rows.len() {
                return Err(missing());
            }
            Ok(crate::with_rows!(rows, r => r.dist(sh.metric, q, local as usize, &mut scratch)))
        })
        .collect()
}
