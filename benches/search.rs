//! Criterion micro-benchmarks of the search kernels on a 10 000 × 128
//! synthetic shard (the full study is `viewdex bench`).

use criterion::{criterion_group, criterion_main, Criterion};
use viewdex::bench::{build_synthetic, synthetic_params, Mixture};
use viewdex::index::{search_shard, Dtype, Index, Method, Metric};
use viewdex::search::{HnswParams, Searcher};

fn bench(c: &mut Criterion) {
    let t = tempfile::tempdir().unwrap();
    let mix = Mixture::new(128, 100, 0.6, 1);
    let hp = HnswParams::default();
    build_synthetic(
        t.path(),
        &mix,
        10_000,
        1,
        synthetic_params(128, 1, Dtype::F32, Metric::L2),
        Some(hp),
        1 << 16,
    )
    .unwrap();
    let idx = Index::open(t.path()).unwrap();
    let mut q = vec![0.0; 128];
    mix.query(0, &mut q);
    let mut s = Searcher::new();
    c.bench_function("exact 1e4x128 f32", |b| {
        b.iter(|| {
            search_shard(
                &idx.segments[0].shards[0],
                &q,
                10,
                Method::Exact,
                None,
                &mut s,
            )
            .unwrap()
        })
    });
    c.bench_function("hnsw ef=64 1e4x128 f32", |b| {
        b.iter(|| {
            search_shard(
                &idx.segments[0].shards[0],
                &q,
                10,
                Method::Hnsw { ef: 64 },
                None,
                &mut s,
            )
            .unwrap()
        })
    });
    c.bench_function("open 1e4x128", |b| {
        b.iter(|| Index::open(t.path()).unwrap())
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
