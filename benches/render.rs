//! Render throughput (views/s, output images included): depth mode at 64,
//! 128 and 224 px for ~1k, 10k and 100k-triangle meshes on the default
//! pose grid. `bench_renderer` takes any `&dyn Renderer`, so a GPU renderer
//! is one more call.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use viewdex::camera::{GridSpec, PinholeCamera};
use viewdex::mesh::Mesh;
use viewdex::render::{framing, CpuRenderer, Renderer};

#[path = "../tests/render_cpu_common/mod.rs"]
mod render_cpu_common;

/// Views per measured batch (a stride over the 324 default grid viewpoints).
const VIEWS: usize = 108;

fn cameras(mesh: &Mesh, size: u32) -> Vec<PinholeCamera> {
    let g = GridSpec::default();
    (0..g.len())
        .step_by(g.len() / VIEWS)
        .map(|i| framing::frame_viewpoint(mesh, &g.viewpoint(i), size, 0.05).unwrap())
        .collect()
}

/// Process CPU time (user + system) in seconds, from /proc (Linux); 0 elsewhere.
fn cpu_seconds() -> f64 {
    let Ok(stat) = std::fs::read_to_string("/proc/self/stat") else {
        return 0.0;
    };
    // Fields after the parenthesised command name; utime and stime are 14 and 15.
    let rest = stat.rsplit(')').next().unwrap_or("");
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    (ticks(11) + ticks(12)) / 100.0
}

/// Wall-clock views/s and views per CPU-second over ~2 s: on a machine
/// shared with other jobs the second, times the core count, estimates the
/// unloaded throughput.
fn report(renderer: &dyn Renderer, label: &str, name: &str, mesh: &Mesh, cams: &[PinholeCamera]) {
    let (t0, c0) = (std::time::Instant::now(), cpu_seconds());
    let mut n = 0usize;
    while t0.elapsed().as_secs_f64() < 2.0 {
        n += renderer.depth(mesh, cams).unwrap().len();
    }
    let (wall, cpu) = (t0.elapsed().as_secs_f64(), cpu_seconds() - c0);
    println!(
        "RESULT {label} {name} {}px: {:.0} views/s wall, {:.0} views per CPU-second",
        cams[0].width,
        n as f64 / wall,
        if cpu > 0.0 { n as f64 / cpu } else { f64::NAN }
    );
}

/// One row per (mesh, size): depth views/s of `renderer`.
fn bench_renderer(
    c: &mut Criterion,
    renderer: &dyn Renderer,
    label: &str,
    cases: &[(&str, &Mesh, u32)],
) {
    let mut group = c.benchmark_group(format!("render-depth/{label}"));
    group.sample_size(10);
    group.warm_up_time(std::time::Duration::from_millis(500));
    group.measurement_time(std::time::Duration::from_secs(3));
    for (name, mesh, size) in cases {
        let cams = cameras(mesh, *size);
        group.throughput(Throughput::Elements(cams.len() as u64));
        group.bench_function(format!("{name}/{size}px"), |b| {
            b.iter(|| renderer.depth(mesh, &cams).unwrap())
        });
        // The extra wall/CPU report only for the benchmarks a filter selects.
        let id = format!("render-depth/{label}/{name}/{size}px");
        let filters: Vec<String> = std::env::args()
            .skip(1)
            .filter(|a| !a.starts_with('-'))
            .collect();
        if filters.is_empty() || filters.iter().any(|f| id.contains(f.as_str())) {
            report(renderer, label, name, mesh, &cams);
        }
    }
    group.finish();
}

fn benches(c: &mut Criterion) {
    let m1k = render_cpu_common::sphere_with_triangles(1_000);
    let m10k = render_cpu_common::sphere_with_triangles(10_000);
    let m100k = render_cpu_common::sphere_with_triangles(100_000);
    let names = [
        (format!("{}tri", m1k.triangles.len()), &m1k),
        (format!("{}tri", m10k.triangles.len()), &m10k),
        (format!("{}tri", m100k.triangles.len()), &m100k),
    ];
    let mut cases = vec![];
    for (n, m) in &names {
        for size in [64, 128, 224] {
            cases.push((n.as_str(), *m, size));
        }
    }
    let cpu = CpuRenderer::default();
    bench_renderer(c, &cpu, "cpu-culled", &cases);
    let nocull = CpuRenderer {
        cull_backfaces: false,
        ..Default::default()
    };
    bench_renderer(
        c,
        &nocull,
        "cpu-no-cull",
        &[(names[1].0.as_str(), &m10k, 128)],
    );
}

criterion_group!(render, benches);
criterion_main!(render);
