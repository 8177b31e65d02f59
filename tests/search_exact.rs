//! Exact search equals brute force (ties, k > n, ranges, batches, dtypes),
//! and the multi-viewpoint merge equals brute force over the union.

use std::path::Path;
use viewdex::bench::{build_synthetic, synthetic_params, Mixture};
use viewdex::index::{search_shard, search_viewpoints, Dtype, Index, IndexWriter, Method, Metric};
use viewdex::search::exact;
use viewdex::search::rows::RowSource;
use viewdex::search::{Hit, Searcher};

const DIM: usize = 20;

/// Every row's distance, sorted by (distance, row).
fn brute(
    idx: &Index,
    v: usize,
    metric: Metric,
    q: &[f32],
    k: usize,
    range: (u64, u64),
) -> Vec<Hit> {
    let mut q = q.to_vec();
    if metric == Metric::Cosine {
        viewdex::search::kernels::normalize(&mut q); // as search_shard does
    }
    let q = &q[..];
    let view = idx.segments[0].shards[v].rows().unwrap();
    let mut scratch = vec![0.0; DIM];
    // The same per-row distance the search uses (fused decode for f16/i8;
    // kernels are checked against naive sums in the unit tests).
    let mut all: Vec<Hit> = (range.0..range.1)
        .map(|r| Hit {
            row: r,
            distance: viewdex::with_rows!(view, s => s.dist(metric, q, r as usize, &mut scratch)),
        })
        .collect();
    all.sort_by(|a, b| a.distance.total_cmp(&b.distance).then(a.row.cmp(&b.row)));
    all.truncate(k);
    all
}

fn build(dir: &Path, n: usize, nv: usize, dtype: Dtype, metric: Metric) -> Mixture {
    let mix = Mixture::new(DIM, 6, 0.4, 21);
    build_synthetic(
        dir,
        &mix,
        n,
        4,
        synthetic_params(DIM, nv, dtype, metric),
        None,
        1000,
    )
    .unwrap();
    mix
}

#[test]
fn exact_equals_brute_force_all_dtypes_ranges_and_batches() {
    for dtype in [Dtype::F32, Dtype::F16, Dtype::I8Row, Dtype::I8Shard] {
        for metric in [Metric::L2, Metric::Cosine] {
            let t = tempfile::tempdir().unwrap();
            let mix = build(t.path(), 157, 2, dtype, metric);
            let idx = Index::open(t.path()).unwrap();
            let cat = idx.manifest.categories[1].clone();
            let mut s = Searcher::new();
            let qs: Vec<Vec<f32>> = (0..19)
                .map(|j| {
                    let mut q = vec![0.0; DIM];
                    mix.query(j, &mut q);
                    q
                })
                .collect();
            for k in [1, 10, 157, 400] {
                for range in [None, Some((cat.start, cat.end)), Some((150, 1000))] {
                    let rr = range.unwrap_or((0, 157));
                    let rr = (rr.0, rr.1.min(157));
                    let view = idx.segments[0].shards[1].rows().unwrap();
                    let normed: Vec<Vec<f32>> = qs
                        .iter()
                        .map(|q| {
                            let mut q = q.clone();
                            if metric == Metric::Cosine {
                                viewdex::search::kernels::normalize(&mut q);
                            }
                            q
                        })
                        .collect();
                    let qrefs: Vec<&[f32]> = normed.iter().map(|q| q.as_slice()).collect();
                    let batch = exact::search_batch(
                        &view,
                        metric,
                        &qrefs,
                        k,
                        range.map(|(a, b)| (a as usize, b as usize)),
                        true,
                    );
                    for (j, q) in qs.iter().enumerate() {
                        let want = brute(&idx, 1, metric, q, k, rr);
                        let got = search_shard(
                            &idx.segments[0].shards[1],
                            q,
                            k,
                            Method::Exact,
                            range,
                            &mut s,
                        )
                        .unwrap();
                        assert_eq!(got, want, "{dtype:?} {metric:?} k={k} {range:?} q{j}");
                        assert_eq!(got.len(), k.min((rr.1 - rr.0) as usize));
                        // Batches use the multi-query kernel: same rows, distances equal to rounding.
                        assert_eq!(batch[j].len(), want.len());
                        for (a, b) in batch[j].iter().zip(&want) {
                            assert!((a.distance - b.distance).abs() <= 1e-5, "{a:?} {b:?}");
                        }
                        let rows_a: Vec<u64> = batch[j].iter().map(|h| h.row).collect();
                        let rows_b: Vec<u64> = want.iter().map(|h| h.row).collect();
                        if metric == Metric::L2 {
                            assert_eq!(rows_a, rows_b);
                        }
                    }
                }
            }
        }
    }
}

#[test]
fn ties_are_broken_by_row() {
    let t = tempfile::tempdir().unwrap();
    let models = viewdex::bench::synthetic_models(50, 1);
    let mut w = IndexWriter::create(
        t.path(),
        synthetic_params(DIM, 1, Dtype::F32, Metric::L2),
        models,
    )
    .unwrap();
    for r in 0..50u32 {
        // Five distinct vectors, each repeated ten times.
        let v = vec![(r % 5) as f32; DIM];
        w.put(r, &v).unwrap();
    }
    w.finish(None).unwrap();
    let idx = Index::open(t.path()).unwrap();
    let q = vec![1.2; DIM];
    let got = search_shard(
        &idx.segments[0].shards[0],
        &q,
        15,
        Method::Exact,
        None,
        &mut Searcher::new(),
    )
    .unwrap();
    let want = brute(&idx, 0, Metric::L2, &q, 15, (0, 50));
    assert_eq!(got, want);
    let rows: Vec<u64> = got.iter().map(|h| h.row).collect();
    assert_eq!(
        rows,
        [1, 6, 11, 16, 21, 26, 31, 36, 41, 46, 2, 7, 12, 17, 22]
    );
    let view = idx.segments[0].shards[0].rows().unwrap();
    let b = exact::search_batch(&view, Metric::L2, &[&q, &q], 15, None, false);
    assert_eq!(b[0], want);
    assert_eq!(b[1], want);
}

#[test]
fn multi_viewpoint_merge_equals_brute_force_over_the_union() {
    let t = tempfile::tempdir().unwrap();
    let mix = build(t.path(), 120, 6, Dtype::F32, Metric::L2);
    let idx = Index::open(t.path()).unwrap();
    let mut q = vec![0.0; DIM];
    for j in 0..10 {
        mix.query(j, &mut q);
        let vps = [0u32, 2, 5];
        let got = search_viewpoints(&idx, &q, &vps, 7, Method::Exact, None).unwrap();
        // Brute force: each model's best distance over the chosen shards.
        let mut best: Vec<(f32, u64, u32)> = (0..120u64)
            .map(|r| {
                vps.iter()
                    .map(|&v| (brute(&idx, v as usize, Metric::L2, &q, 120, (0, 120)), v))
                    .map(|(all, v)| (all.iter().find(|h| h.row == r).unwrap().distance, r, v))
                    .min_by(|a, b| a.0.total_cmp(&b.0).then(a.2.cmp(&b.2)))
                    .unwrap()
            })
            .collect();
        best.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let want: Vec<(u64, f32, u32)> = best[..7].iter().map(|b| (b.1, b.0, b.2)).collect();
        let got: Vec<(u64, f32, u32)> = got
            .iter()
            .map(|h| (h.row, h.distance, h.viewpoint))
            .collect();
        assert_eq!(got, want);
    }
    assert!(search_viewpoints(&idx, &q, &[6], 3, Method::Exact, None).is_err());
    assert!(search_viewpoints(&idx, &q[..3], &[1], 3, Method::Exact, None).is_err());
    assert!(search_viewpoints(&idx, &q, &[1], 3, Method::Hnsw { ef: 10 }, None).is_err());
}
