//! Exact top-k by a linear scan of a shard (or a row range of it).
//!
//! One query: one streaming pass, the distance kernel per row and a bounded
//! heap. A batch: groups of [`QUERIES_PER_PASS`] queries share one pass, so
//! each row is read from memory once per group (decoded once for f16/i8);
//! groups run in parallel on rayon.

use super::kernels::kernels;
use super::rows::{distance, RowSource, RowsView};
use super::topk::{Hit, TopK};
use super::Metric;
use crate::with_rows;
use rayon::prelude::*;

/// Queries scanned together in one pass over the rows.
pub const QUERIES_PER_PASS: usize = 8;
/// Rows per kernel call in a one-query scan of f32 rows.
const BLOCK_ROWS: usize = 256;

fn clamp(range: Option<(usize, usize)>, n: usize) -> (usize, usize) {
    match range {
        Some((a, b)) => (a.min(n), b.min(n).max(a.min(n))),
        None => (0, n),
    }
}

fn scan_one<R: RowSource>(
    rows: &R,
    metric: Metric,
    q: &[f32],
    k: usize,
    range: Option<(usize, usize)>,
) -> Vec<Hit> {
    let (a, b) = clamp(range, rows.len());
    let mut top = TopK::new(k);
    let mut scratch = vec![0.0f32; rows.dim()];
    let kern = kernels();
    let mut thr = top.threshold();
    if rows.f32_block(a, b).is_some() {
        // f32 rows: distances of a block of rows in one kernel call.
        let block_kernel = match metric {
            Metric::L2 => kern.l2_rows,
            Metric::Cosine => kern.dot_rows,
        };
        let mut d = [0.0f32; BLOCK_ROWS];
        let mut s = a;
        while s < b {
            let e = (s + BLOCK_ROWS).min(b);
            let block = rows.f32_block(s, e).unwrap_or(&[]);
            block_kernel(q, block, rows.dim(), &mut d[..e - s]);
            for (i, &di) in d[..e - s].iter().enumerate() {
                let di = if metric == Metric::Cosine {
                    1.0 - di
                } else {
                    di
                };
                if di <= thr {
                    top.push(di, (s + i) as u64);
                    thr = top.threshold();
                }
            }
            s = e;
        }
        return top.into_sorted();
    }
    for r in a..b {
        let d = rows.dist(metric, q, r, &mut scratch);
        if d <= thr {
            top.push(d, r as u64);
            thr = top.threshold();
        }
    }
    top.into_sorted()
}

fn scan_group<R: RowSource>(
    rows: &R,
    metric: Metric,
    qs: &[&[f32]],
    k: usize,
    range: Option<(usize, usize)>,
) -> Vec<Vec<Hit>> {
    let (a, b) = clamp(range, rows.len());
    let mut tops: Vec<TopK> = qs.iter().map(|_| TopK::new(k)).collect();
    let mut thr: Vec<f32> = tops.iter().map(|t| t.threshold()).collect();
    let mut scratch = vec![0.0f32; rows.dim()];
    let mut d = vec![0.0f32; qs.len()];
    let multi = kernels().l2_multi;
    for r in a..b {
        let x = rows.row(r, &mut scratch);
        match metric {
            Metric::L2 => multi(qs, x, &mut d),
            Metric::Cosine => {
                for (o, q) in d.iter_mut().zip(qs) {
                    *o = distance(metric, q, x);
                }
            }
        }
        for j in 0..qs.len() {
            if d[j] <= thr[j] {
                tops[j].push(d[j], r as u64);
                thr[j] = tops[j].threshold();
            }
        }
    }
    tops.into_iter().map(TopK::into_sorted).collect()
}

/// Exact top-`k` of one query over rows `range` (default all).
pub fn search(
    view: &RowsView<'_>,
    metric: Metric,
    q: &[f32],
    k: usize,
    range: Option<(usize, usize)>,
) -> Vec<Hit> {
    with_rows!(view, r => scan_one(r, metric, q, k, range))
}

/// Exact top-`k` of each query; `parallel` spreads query groups over rayon.
pub fn search_batch(
    view: &RowsView<'_>,
    metric: Metric,
    queries: &[&[f32]],
    k: usize,
    range: Option<(usize, usize)>,
    parallel: bool,
) -> Vec<Vec<Hit>> {
    let run = |g: &[&[f32]]| with_rows!(view, r => scan_group(r, metric, g, k, range));
    if parallel {
        queries
            .par_chunks(QUERIES_PER_PASS)
            .flat_map_iter(run)
            .collect()
    } else {
        queries.chunks(QUERIES_PER_PASS).flat_map(run).collect()
    }
}
