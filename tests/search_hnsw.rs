//! HNSW: every point finds itself, recall@10 on clustered held-out queries,
//! deterministic bytes, category filter.

use viewdex::bench::{build_synthetic, synthetic_params, Mixture};
use viewdex::index::{search_shard, Dtype, Index, Method, Metric};
use viewdex::search::rows::RowSource;
use viewdex::search::{HnswParams, Searcher};

const DIM: usize = 32;
const N: usize = 3000;
const EF: usize = 64;

fn params() -> HnswParams {
    HnswParams {
        m: 12,
        ef_construction: 100,
        seed: 42,
    }
}

fn build(dir: &std::path::Path, dtype: Dtype, metric: Metric) -> Mixture {
    let mix = Mixture::new(DIM, 30, 0.35, 8);
    build_synthetic(
        dir,
        &mix,
        N,
        3,
        synthetic_params(DIM, 1, dtype, metric),
        Some(params()),
        4096,
    )
    .unwrap();
    mix
}

#[test]
fn every_point_finds_itself_and_recall_at_10_is_high() {
    let t = tempfile::tempdir().unwrap();
    let mix = build(t.path(), Dtype::F32, Metric::L2);
    let idx = Index::open(t.path()).unwrap();
    let shard = &idx.segments[0].shards[0];
    let view = shard.rows().unwrap();
    let mut s = Searcher::new();
    let mut scratch = vec![0.0; DIM];
    for r in 0..N {
        let q = viewdex::with_rows!(view, v => v.row(r, &mut scratch).to_vec());
        let hits = search_shard(shard, &q, 1, Method::Hnsw { ef: EF }, None, &mut s).unwrap();
        assert_eq!(hits[0].row, r as u64, "point {r} did not find itself");
        assert_eq!(hits[0].distance, 0.0);
    }
    let mut q = vec![0.0; DIM];
    let (mut found, mut total) = (0usize, 0usize);
    for j in 0..300 {
        mix.query(j, &mut q);
        let truth = search_shard(shard, &q, 10, Method::Exact, None, &mut s).unwrap();
        let got = search_shard(shard, &q, 10, Method::Hnsw { ef: EF }, None, &mut s).unwrap();
        assert_eq!(got.len(), 10);
        found += got
            .iter()
            .filter(|h| truth.iter().any(|t| t.row == h.row))
            .count();
        total += 10;
    }
    let recall = found as f64 / total as f64;
    assert!(recall >= 0.95, "recall@10 = {recall} at ef={EF}");
}

#[test]
fn quantised_and_cosine_graphs_find_themselves() {
    for (dtype, metric) in [(Dtype::F16, Metric::Cosine), (Dtype::I8Row, Metric::L2)] {
        let t = tempfile::tempdir().unwrap();
        build(t.path(), dtype, metric);
        let idx = Index::open(t.path()).unwrap();
        let shard = &idx.segments[0].shards[0];
        let view = shard.rows().unwrap();
        let mut s = Searcher::new();
        let mut scratch = vec![0.0; DIM];
        let mut ok = 0;
        for r in (0..N).step_by(7) {
            let q = viewdex::with_rows!(view, v => v.row(r, &mut scratch).to_vec());
            let hits = search_shard(shard, &q, 1, Method::Hnsw { ef: EF }, None, &mut s).unwrap();
            ok += (hits[0].row == r as u64) as usize;
        }
        // Quantisation can create exact duplicates, so allow a few misses.
        let total = N.div_ceil(7);
        assert!(ok as f64 >= 0.99 * total as f64, "{dtype:?}: {ok}/{total}");
    }
}

#[test]
fn build_is_deterministic() {
    let a = tempfile::tempdir().unwrap();
    let b = tempfile::tempdir().unwrap();
    build(a.path(), Dtype::F32, Metric::L2);
    build(b.path(), Dtype::F32, Metric::L2);
    for f in ["shard-00000.vdx", "models.vdx", "MANIFEST.vdx"] {
        let x = std::fs::read(a.path().join(f)).unwrap();
        let y = std::fs::read(b.path().join(f)).unwrap();
        assert!(x == y, "{f} differs between two builds");
    }
}

#[test]
fn category_filter_returns_only_that_range() {
    let t = tempfile::tempdir().unwrap();
    let mix = build(t.path(), Dtype::F32, Metric::L2);
    let idx = Index::open(t.path()).unwrap();
    let (a, b) = idx.category_range("cat01").unwrap();
    let mut s = Searcher::new();
    let mut q = vec![0.0; DIM];
    let (mut found, mut total) = (0, 0);
    for j in 0..100 {
        mix.query(j, &mut q);
        let truth = search_shard(
            &idx.segments[0].shards[0],
            &q,
            10,
            Method::Exact,
            Some((a, b)),
            &mut s,
        )
        .unwrap();
        let got = search_shard(
            &idx.segments[0].shards[0],
            &q,
            10,
            Method::Hnsw { ef: 128 },
            Some((a, b)),
            &mut s,
        )
        .unwrap();
        assert!(got.iter().all(|h| h.row >= a && h.row < b));
        found += got
            .iter()
            .filter(|h| truth.iter().any(|t| t.row == h.row))
            .count();
        total += truth.len();
    }
    assert!(found as f64 >= 0.9 * total as f64, "{found}/{total}");
}

#[test]
fn a_small_category_is_scanned_exactly_and_the_graph_walk_still_filters() {
    let t = tempfile::tempdir().unwrap();
    let mix = build(t.path(), Dtype::F32, Metric::L2);
    let idx = Index::open(t.path()).unwrap();
    let shard = &idx.segments[0].shards[0];
    let (a, b) = idx.category_range("cat02").unwrap();
    assert!(((b - a) as usize) <= viewdex::index::lookup::exact_range_rows(DIM));
    let rows = shard.rows().unwrap();
    let graph = shard.graph().unwrap().unwrap();
    let mut s = Searcher::new();
    let mut q = vec![0.0; DIM];
    let (mut found, mut total) = (0, 0);
    for j in 0..100 {
        mix.query(j, &mut q);
        let truth = search_shard(shard, &q, 10, Method::Exact, Some((a, b)), &mut s).unwrap();
        // Planned: the category's rows scanned, so the exact answer.
        let planned =
            search_shard(shard, &q, 10, Method::Hnsw { ef: 16 }, Some((a, b)), &mut s).unwrap();
        assert_eq!(planned, truth);
        // The graph's own filtered walk (what larger categories get).
        let r = (a as usize, b as usize);
        let walked =
            viewdex::with_rows!(rows, v => s.search(&graph, &v, Metric::L2, &q, 10, 128, Some(r)))
                .unwrap();
        assert!(walked.iter().all(|h| h.row >= a && h.row < b));
        found += walked
            .iter()
            .filter(|h| truth.iter().any(|t| t.row == h.row))
            .count();
        total += truth.len();
    }
    assert!(found as f64 >= 0.9 * total as f64, "{found}/{total}");
}
