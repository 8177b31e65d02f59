//! `viewdex bench --networks`: throughput of the shipped networks in Rust,
//! as `build-index` and `query` run them. The depth network embeds real
//! depth renders of a fixture-like model (the pose grid's views) in batches;
//! the pose network runs one crop at a time, as a query does. Each available
//! backend is measured (ONNX Runtime when its library is found, and tract).

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use viewdex::camera::GridSpec;
use viewdex::embed::card::ModelCard;
use viewdex::embed::{BackendChoice, OnnxModel};
use viewdex::procgen;
use viewdex::render::{framing, CpuRenderer, Renderer};

/// Seconds each measurement runs.
const SECONDS: f64 = 3.0;

#[derive(serde::Serialize)]
struct Row {
    network: String,
    backend: String,
    batch: usize,
    images_per_s: f64,
    ms_per_batch: f64,
}

pub fn run(model_dir: &std::path::Path, out: &std::path::Path) -> Result<i32> {
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let depth_path = model_dir.join("depth.onnx");
    let pose_path = model_dir.join("pose.onnx");
    let dcard = ModelCard::load(&ModelCard::path_for(&depth_path))
        .with_context(|| format!("loading the card of {}", depth_path.display()))?;
    let pcard = ModelCard::load(&ModelCard::path_for(&pose_path))
        .with_context(|| format!("loading the card of {}", pose_path.display()))?;
    // Real inputs: depth renders of a generated chair on the default grid.
    let mesh = procgen::generate(procgen::Category::Chair, 7, 0).canonical_mesh();
    let s = dcard.input_size;
    let grid = GridSpec::default();
    let cams: Vec<_> = (0..grid.len())
        .map(|v| framing::frame_viewpoint(&mesh, &grid.viewpoint(v), s, 0.05))
        .collect::<Result<_, _>>()
        .context("framing")?;
    let views = CpuRenderer::default().depth(&mesh, &cams)?;
    let mut rows = Vec::new();
    let backends: Vec<BackendChoice> = if viewdex::embed::find_onnxruntime().is_some() {
        vec![BackendChoice::Onnxruntime, BackendChoice::Tract]
    } else {
        eprintln!("ONNX Runtime not found: measuring tract only");
        vec![BackendChoice::Tract]
    };
    for &b in &backends {
        let net = OnnxModel::load(&depth_path, b, threads)
            .with_context(|| format!("loading {}", depth_path.display()))?;
        for batch in [1usize, 16, 64, 108] {
            let mut input = Vec::new();
            for v in views.iter().cycle().take(batch) {
                dcard.encode_depth(v, &mut input);
            }
            let (side, dim) = (s as usize, dcard.descriptor_dim);
            net.depth_descriptors(&input, batch, side, dim)?; // warm-up
            let (t0, mut n, mut runs) = (Instant::now(), 0usize, 0usize);
            while t0.elapsed().as_secs_f64() < SECONDS {
                net.depth_descriptors(&input, batch, side, dim)?;
                n += batch;
                runs += 1;
            }
            let secs = t0.elapsed().as_secs_f64();
            rows.push(Row {
                network: "depth".into(),
                backend: net.backend().to_string(),
                batch,
                images_per_s: n as f64 / secs,
                ms_per_batch: secs * 1e3 / runs as f64,
            });
        }
        let pnet = OnnxModel::load(&pose_path, b, threads)
            .with_context(|| format!("loading {}", pose_path.display()))?;
        let ps = pcard.input_size as usize;
        let input = vec![0.1f32; 3 * ps * ps];
        pnet.run(&input, [1, 3, ps, ps])?;
        let (t0, mut n) = (Instant::now(), 0usize);
        while t0.elapsed().as_secs_f64() < SECONDS {
            pnet.run(&input, [1, 3, ps, ps])?;
            n += 1;
        }
        let secs = t0.elapsed().as_secs_f64();
        rows.push(Row {
            network: "pose".into(),
            backend: pnet.backend().to_string(),
            batch: 1,
            images_per_s: n as f64 / secs,
            ms_per_batch: secs * 1e3 / n as f64,
        });
    }
    let mut md = String::from(
        "| network | backend | batch | images/s | ms per batch |\n|---|---|---|---|---|\n",
    );
    for r in &rows {
        md += &format!(
            "| {} | {} | {} | {:.0} | {:.2} |\n",
            r.network, r.backend, r.batch, r.images_per_s, r.ms_per_batch
        );
    }
    print!("{md}");
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let j: PathBuf = out.join("networks.json");
    std::fs::write(&j, serde_json::to_string_pretty(&rows)?)
        .with_context(|| format!("writing {}", j.display()))?;
    eprintln!("wrote {}", j.display());
    Ok(0)
}
