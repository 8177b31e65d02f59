//! GPU depth rendering throughput: views/s including readback, batches of
//! 324 views (the paper's 10° grid: 36 azimuths × 9 elevations) of UV
//! spheres of ~1k/10k/100k triangles at 64/128/224 px.
//!
//! `cargo bench --bench render_gpu`; prints SKIP without an adapter.
//! `VIEWDEX_BENCH_QUICK=1` keeps only the 128 px / 10k-triangle case.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use nalgebra::{Matrix3, Vector3};
use viewdex::camera::{PinholeCamera, Pose};
use viewdex::render::gpu::{GpuOptions, GpuRenderer};
use viewdex::render::select::probe_mesh;
use viewdex::render::Renderer;

/// 324 cameras on the 10° grid around the origin at distance 2.5, looking at it.
fn grid_cameras(size: u32) -> Vec<PinholeCamera> {
    let mut cams = Vec::with_capacity(324);
    for e in 0..9 {
        for a in 0..36 {
            let az = (a as f64 * 10.0).to_radians();
            let el = (e as f64 * 10.0 - 40.0).to_radians();
            let eye = Vector3::new(el.cos() * az.sin(), -el.cos() * az.cos(), el.sin()) * 2.5;
            let f = (-eye).normalize();
            let right = f.cross(&Vector3::z()).normalize();
            let down = f.cross(&right);
            let r = Matrix3::from_rows(&[right.transpose(), down.transpose(), f.transpose()]);
            let s = size as f64;
            cams.push(PinholeCamera {
                pose: Pose::new(r, -(r * eye)),
                fx: 2.0 * s,
                fy: 2.0 * s,
                cx: s / 2.0,
                cy: s / 2.0,
                width: size,
                height: size,
            });
        }
    }
    cams
}

fn bench(c: &mut Criterion) {
    std::env::set_var("NODEVICE_SELECT", "1");
    let gpu = match GpuRenderer::new(GpuOptions::default()) {
        Ok(g) => g,
        Err(e) => {
            eprintln!("SKIP render_gpu bench: {e}");
            return;
        }
    };
    eprintln!("adapter: {}", gpu.adapter_info());
    let quick = std::env::var("VIEWDEX_BENCH_QUICK").as_deref() == Ok("1");
    let meshes: Vec<(usize, _)> = [1_000, 10_000, 100_000]
        .into_iter()
        .filter(|&n| !quick || n == 10_000)
        .map(|n| (n, probe_mesh(n)))
        .collect();
    let sizes: Vec<u32> = [64, 128, 224]
        .into_iter()
        .filter(|&s| !quick || s == 128)
        .collect();
    let mut group = c.benchmark_group("gpu_depth_324_views");
    group.sample_size(10);
    group.warm_up_time(std::time::Duration::from_millis(500));
    group.measurement_time(std::time::Duration::from_secs(3));
    group.throughput(Throughput::Elements(324));
    for (n, mesh) in &meshes {
        for &size in &sizes {
            let cams = grid_cameras(size);
            let id = BenchmarkId::new(format!("{}k_tris", n / 1000), format!("{size}px"));
            group.bench_with_input(id, &cams, |b, cams| {
                b.iter(|| gpu.depth(mesh, cams).expect("render"))
            });
        }
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
