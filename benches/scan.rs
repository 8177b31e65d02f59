//! Scan throughput (models/s, MB/s) on pybullet's 1000 random URDF meshes:
//! discovery + parallel load + validation + normalisation, as `viewdex scan`
//! does it. Data from `VIEWDEX_PYBULLET_DATA` (default
//! /tmp/pybullet/pybullet_data); skipped with a message when absent.

use std::path::PathBuf;
use std::time::Instant;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use viewdex::dataset::{discover, scan_discovered, DiscoverOptions, ScanOptions};

fn root() -> Option<PathBuf> {
    let data = std::env::var("VIEWDEX_PYBULLET_DATA")
        .unwrap_or_else(|_| "/tmp/pybullet/pybullet_data".into());
    let root = PathBuf::from(data).join("random_urdfs");
    root.is_dir().then_some(root)
}

fn bench(c: &mut Criterion) {
    let Some(root) = root() else {
        eprintln!("*** SKIP scan bench: no pybullet_data (set VIEWDEX_PYBULLET_DATA) ***");
        return;
    };
    let t = Instant::now();
    let d = discover(&root, &DiscoverOptions::default()).unwrap();
    let discover_ms = t.elapsed().as_secs_f64() * 1e3;
    let n = d.models.len();
    let bytes: u64 = d
        .models
        .iter()
        .filter_map(|m| std::fs::metadata(&m.path).ok())
        .map(|m| m.len())
        .sum();
    println!(
        "discovery: {n} models, {:.1} MB in {discover_ms:.1} ms",
        bytes as f64 / 1e6
    );
    for threads in [1, 0] {
        let opts = ScanOptions {
            threads,
            ..Default::default()
        };
        // Median of 5 passes (the first warms the page cache).
        let mut secs: Vec<f64> = (0..5)
            .map(|_| {
                let t = Instant::now();
                let r = scan_discovered(&d, &opts, &|_| {});
                assert_eq!(r.models.len(), n);
                t.elapsed().as_secs_f64()
            })
            .collect();
        secs.sort_by(|a, b| a.total_cmp(b));
        let s = secs[2];
        println!(
            "scan, {} threads: {:.3} s median: {:.0} models/s, {:.1} MB/s",
            if threads == 0 {
                rayon::current_num_threads()
            } else {
                threads
            },
            s,
            n as f64 / s,
            bytes as f64 / 1e6 / s
        );
    }
    let mut g = c.benchmark_group("scan");
    g.sample_size(10);
    g.throughput(Throughput::Elements(n as u64));
    let opts = ScanOptions::default();
    g.bench_function("pybullet_random_urdfs", |b| {
        b.iter(|| scan_discovered(&d, &opts, &|_| {}))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
