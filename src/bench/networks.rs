//! `viewdex bench --networks`: throughput of the shipped networks in Rust,
//! as `build-index` and `query` run them. The depth network embeds real
//! depth renders of a fixture-like model (the pose grid's views) in batches;
//! the pose network runs one crop at a time, as a query does. Each backend
//! asked for is measured ([`available_backends`]: ONNX Runtime when its
//! library is found, and tract).

use std::path::PathBuf;
use std::time::Instant;

use super::error::{other, Context, RunError};
use crate::camera::GridSpec;
use crate::embed::card::ModelCard;
use crate::embed::{BackendChoice, OnnxModel};
use crate::procgen;
use crate::render::{framing, CpuRenderer, Renderer};

/// What `bench --networks` measures.
pub struct NetworksOptions {
    /// Folder with `depth.onnx` and `pose.onnx` (and their cards).
    pub model_dir: PathBuf,
    /// The backends to measure, in this order.
    pub backends: Vec<BackendChoice>,
    /// Inference threads.
    pub threads: usize,
    /// Seconds each measurement runs.
    pub seconds: f64,
}

/// Seconds each measurement runs by default.
pub const SECONDS: f64 = 3.0;

/// ONNX Runtime and tract when ONNX Runtime's library is found, else tract.
pub fn available_backends() -> Vec<BackendChoice> {
    if crate::embed::find_onnxruntime().is_some() {
        vec![BackendChoice::Onnxruntime, BackendChoice::Tract]
    } else {
        vec![BackendChoice::Tract]
    }
}

/// One measurement (a row of `networks.json`).
#[derive(Debug, Clone, serde::Serialize)]
pub struct NetworkRow {
    pub network: String,
    pub backend: String,
    pub batch: usize,
    pub images_per_s: f64,
    pub ms_per_batch: f64,
}

/// Measures both networks on every backend of `o`.
pub fn run(o: &NetworksOptions) -> Result<Vec<NetworkRow>, RunError> {
    let threads = o.threads;
    let depth_path = o.model_dir.join("depth.onnx");
    let pose_path = o.model_dir.join("pose.onnx");
    let dcard = ModelCard::load(&ModelCard::path_for(&depth_path))
        .context_with(|| format!("loading the card of {}", depth_path.display()))?;
    let pcard = ModelCard::load(&ModelCard::path_for(&pose_path))
        .context_with(|| format!("loading the card of {}", pose_path.display()))?;
    // Real inputs: depth renders of a generated chair on the default grid.
    let mesh = procgen::generate(procgen::Category::Chair, 7, 0).canonical_mesh();
    let s = dcard.input_size;
    let grid = GridSpec::default();
    let cams: Vec<_> = (0..grid.len())
        .map(|v| framing::frame_viewpoint(&mesh, &grid.viewpoint(v), s, 0.05))
        .collect::<Result<_, _>>()
        .context_with(|| "framing".into())?;
    let views = CpuRenderer::default().depth(&mesh, &cams).map_err(other)?;
    let mut rows = Vec::new();
    for &b in &o.backends {
        let net = OnnxModel::load(&depth_path, b, threads)
            .context_with(|| format!("loading {}", depth_path.display()))?;
        for batch in [1usize, 16, 64, 108] {
            let mut input = Vec::new();
            for v in views.iter().cycle().take(batch) {
                dcard.encode_depth(v, &mut input);
            }
            let (side, dim) = (s as usize, dcard.descriptor_dim);
            net.depth_descriptors(&input, batch, side, dim)
                .map_err(other)?; // warm-up
            let (t0, mut n, mut runs) = (Instant::now(), 0usize, 0usize);
            while t0.elapsed().as_secs_f64() < o.seconds {
                net.depth_descriptors(&input, batch, side, dim)
                    .map_err(other)?;
                n += batch;
                runs += 1;
            }
            let secs = t0.elapsed().as_secs_f64();
            rows.push(NetworkRow {
                network: "depth".into(),
                backend: net.backend().to_string(),
                batch,
                images_per_s: n as f64 / secs,
                ms_per_batch: secs * 1e3 / runs as f64,
            });
        }
        let pnet = OnnxModel::load(&pose_path, b, threads)
            .context_with(|| format!("loading {}", pose_path.display()))?;
        let ps = pcard.input_size as usize;
        let input = vec![0.1f32; 3 * ps * ps];
        pnet.run(&input, [1, 3, ps, ps]).map_err(other)?;
        let (t0, mut n) = (Instant::now(), 0usize);
        while t0.elapsed().as_secs_f64() < o.seconds {
            pnet.run(&input, [1, 3, ps, ps]).map_err(other)?;
            n += 1;
        }
        let secs = t0.elapsed().as_secs_f64();
        rows.push(NetworkRow {
            network: "pose".into(),
            backend: pnet.backend().to_string(),
            batch: 1,
            images_per_s: n as f64 / secs,
            ms_per_batch: secs * 1e3 / n as f64,
        });
    }
    Ok(rows)
}

/// The Markdown table of `rows`.
pub fn markdown(rows: &[NetworkRow]) -> String {
    let mut md = String::from(
        "| network | backend | batch | images/s | ms per batch |\n|---|---|---|---|---|\n",
    );
    for r in rows {
        md += &format!(
            "| {} | {} | {} | {:.0} | {:.2} |\n",
            r.network, r.backend, r.batch, r.images_per_s, r.ms_per_batch
        );
    }
    md
}
