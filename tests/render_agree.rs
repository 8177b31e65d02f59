//! The two renderers against each other: the same fixture models, the whole
//! default pose grid, crop framing at 128 px. Silhouettes must agree
//! (IoU ≥ 0.99) and depths where both see the surface must agree closely.
//!
//! Needs a wgpu adapter (lavapipe on CPU-only machines): without one the
//! test says SKIP, unless `VIEWDEX_REQUIRE_GPU=1` (CI), where it fails.

use std::path::Path;

use viewdex::camera::GridSpec;
use viewdex::mesh::{load, LoadOptions};
use viewdex::render::{
    framing, CpuRenderer, GpuOptions, GpuRenderer, RenderError, Renderer, Shading,
};

fn fixture(synset: &str) -> std::path::PathBuf {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures/shapenet")
        .join(synset);
    let mut ids: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .collect();
    ids.sort();
    ids[0].join("models/model_normalized.obj")
}

#[test]
fn cpu_and_gpu_renderers_agree_on_fixture_models() {
    crate::quiet_device_select();
    let gpu = match GpuRenderer::new(GpuOptions::default()) {
        Ok(g) => g,
        Err(RenderError::NoAdapter) => {
            assert!(
                std::env::var("VIEWDEX_REQUIRE_GPU").map_or(true, |v| v != "1"),
                "VIEWDEX_REQUIRE_GPU=1 but wgpu found no adapter"
            );
            eprintln!("SKIP cpu/gpu agreement: no wgpu adapter");
            return;
        }
        Err(e) => panic!("GPU renderer failed to start: {e}"),
    };
    let cpu = CpuRenderer {
        cull_backfaces: false,
        ..Default::default()
    };
    let grid = GridSpec::default();
    // chair, car, aeroplane, bicycle (thin parts are the hard case).
    for synset in ["03001627", "02958343", "02691156", "02834778"] {
        let path = fixture(synset);
        let model = load(&path, &LoadOptions::default()).unwrap();
        // Generated models are closed, so the CPU renderer's culling applies to them.
        assert!(model.mesh.is_closed(), "{}", path.display());
        let cams: Vec<_> = (0..grid.len())
            .map(|i| framing::frame_viewpoint(&model.mesh, &grid.viewpoint(i), 128, 0.05).unwrap())
            .collect();
        let a = cpu.depth(&model.mesh, &cams).unwrap();
        let b = gpu.depth(&model.mesh, &cams).unwrap();
        let (mut inter, mut union, mut diff_sum, mut both) = (0u64, 0u64, 0f64, 0u64);
        let mut worst_iou = 1.0f64;
        for (x, y) in a.iter().zip(&b) {
            let (mut i1, mut u1) = (0u64, 0u64);
            for (&p, &q) in x.data.iter().zip(&y.data) {
                let (fp, fq) = (p > 0.0, q > 0.0);
                if fp && fq {
                    i1 += 1;
                    diff_sum += (p - q).abs() as f64;
                    both += 1;
                }
                if fp || fq {
                    u1 += 1;
                }
            }
            inter += i1;
            union += u1;
            worst_iou = worst_iou.min(i1 as f64 / u1.max(1) as f64);
        }
        let iou = inter as f64 / union as f64;
        let mean_diff = diff_sum / both as f64;
        println!(
            "{synset}: silhouette IoU {iou:.5} (worst view {worst_iou:.4}), mean |depth cpu − gpu| {mean_diff:.2e} over {both} pixels, {} views",
            cams.len()
        );
        assert!(iou >= 0.99, "{synset}: IoU {iou}");
        assert!(worst_iou >= 0.95, "{synset}: worst view IoU {worst_iou}");
        assert!(
            mean_diff < 1e-3,
            "{synset}: mean depth difference {mean_diff}"
        );

        // RGB: same shading model and colour encoding on both.
        let shading = Shading::default();
        let cams = &cams[..36];
        let a = cpu.rgb(&model.mesh, cams, &shading).unwrap();
        let b = gpu.rgb(&model.mesh, cams, &shading).unwrap();
        let (mut sum, mut n, mut big) = (0u64, 0u64, 0u64);
        for (x, y) in a.iter().zip(&b) {
            for (p, q) in x.data.iter().zip(&y.data) {
                let d = (*p as i32 - *q as i32).unsigned_abs() as u64;
                sum += d;
                n += 1;
                big += (d > 8) as u64;
            }
        }
        let mean = sum as f64 / n as f64;
        let frac_big = big as f64 / n as f64;
        println!(
            "{synset}: RGB mean |cpu - gpu| {mean:.3}/255, {:.3}% of values differ by > 8",
            100.0 * frac_big
        );
        assert!(mean < 2.0, "{synset}: RGB mean difference {mean}");
        assert!(
            frac_big < 0.02,
            "{synset}: {frac_big} of RGB values differ by > 8"
        );
    }
}
