//! `viewdex bench --networks`: throughput of the shipped networks in Rust,
//! as `build-index` and `query` run them. The depth network embeds real
//! depth renders of a fixture-like model (the pose grid's views) in batches;
//! the pose network runs one crop at a time, as a query does. Each backend
//! asked for is measured ([`available_backends`]: ONNX Runtime when its
//! library is found, and tract). On tract, batch 108 is also measured in
//! other layouts ([`TractLayout`]: the whole batch with intra-op threads,
//! and data-parallel pieces of several sizes), for choosing the default.

use std::path::PathBuf;
use std::time::Instant;

use super::error::{other, Context, RunError};
use crate::camera::GridSpec;
use crate::embed::card::ModelCard;
use crate::embed::{BackendChoice, OnnxModel, TractLayout};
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
    /// How the batch ran: `intra-op N` (one run, N threads) or
    /// `W×P` (W workers, pieces of P images, single-threaded each).
    pub layout: String,
    /// Descriptors bit-identical to the same batch run whole with intra-op
    /// threads (`TractLayout::whole_batch`, tract's layout before pieces);
    /// `None` where not compared (ONNX Runtime, the pose network).
    pub same_as_whole_batch: Option<bool>,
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
    let (side, dim) = (s as usize, dcard.descriptor_dim);
    let encode = |batch: usize| {
        let mut input = Vec::new();
        for v in views.iter().cycle().take(batch) {
            dcard.encode_depth(v, &mut input);
        }
        input
    };
    // Images per second and ms per batch of `batch` images for `seconds`,
    // and the descriptors.
    let measure =
        |net: &OnnxModel, batch: usize, seconds: f64| -> Result<(f64, f64, Vec<f32>), RunError> {
            let input = encode(batch);
            // Warm-up (and plan building).
            let d = net
                .depth_descriptors(&input, batch, side, dim)
                .map_err(other)?;
            let (t0, mut n, mut runs) = (Instant::now(), 0usize, 0usize);
            while t0.elapsed().as_secs_f64() < seconds {
                net.depth_descriptors(&input, batch, side, dim)
                    .map_err(other)?;
                n += batch;
                runs += 1;
            }
            let secs = t0.elapsed().as_secs_f64();
            Ok((n as f64 / secs, secs * 1e3 / runs as f64, d))
        };
    let same_bits = |a: &[f32], b: &[f32]| {
        a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
    };
    let mut rows = Vec::new();
    for &b in &o.backends {
        let mut net = OnnxModel::load(&depth_path, b, threads)
            .context_with(|| format!("loading {}", depth_path.display()))?;
        let default_layout = net.tract_layout();
        // The reference descriptors per batch: the whole batch in one run.
        let mut whole: Vec<(usize, Vec<f32>)> = Vec::new();
        if default_layout.is_some() {
            net.set_tract_layout(TractLayout::whole_batch());
            for batch in [1usize, 16, 64, 108] {
                let d = net
                    .depth_descriptors(&encode(batch), batch, side, dim)
                    .map_err(other)?;
                whole.push((batch, d));
            }
        }
        let same_as_whole = |batch: usize, d: &[f32]| {
            whole
                .iter()
                .find(|(b, _)| *b == batch)
                .map(|(_, w)| same_bits(w, d))
        };
        if let Some(l) = default_layout {
            net.set_tract_layout(l);
        }
        for batch in [1usize, 16, 64, 108] {
            let (images_per_s, ms_per_batch, d) = measure(&net, batch, o.seconds)?;
            rows.push(NetworkRow {
                network: "depth".into(),
                backend: net.backend().to_string(),
                batch,
                layout: layout_name(default_layout, batch, threads),
                same_as_whole_batch: same_as_whole(batch, &d),
                images_per_s,
                ms_per_batch,
            });
        }
        if let Some(default_layout) = default_layout {
            let w = threads.max(1);
            let mut others = vec![TractLayout::whole_batch()];
            for piece in [1usize, 2, 4, 8, 16, 27, 54] {
                others.push(TractLayout { workers: w, piece });
            }
            for l in others.into_iter().filter(|&l| l != default_layout) {
                net.set_tract_layout(l);
                let batch = 108;
                let (images_per_s, ms_per_batch, d) = measure(&net, batch, o.seconds / 3.0)?;
                rows.push(NetworkRow {
                    network: "depth".into(),
                    backend: net.backend().to_string(),
                    batch,
                    layout: layout_name(Some(l), batch, threads),
                    same_as_whole_batch: same_as_whole(batch, &d),
                    images_per_s,
                    ms_per_batch,
                });
            }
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
            layout: layout_name(pnet.tract_layout(), 1, threads),
            same_as_whole_batch: None,
            images_per_s: n as f64 / secs,
            ms_per_batch: secs * 1e3 / n as f64,
        });
    }
    Ok(rows)
}

/// How a batch of `batch` runs with `layout` (`None`: ONNX Runtime).
fn layout_name(layout: Option<TractLayout>, batch: usize, threads: usize) -> String {
    match layout {
        Some(l) if batch > l.piece => {
            format!("{}×{}", l.workers.min(batch.div_ceil(l.piece)), l.piece)
        }
        _ => format!("intra-op {}", threads.max(1)),
    }
}

/// The Markdown table of `rows`.
pub fn markdown(rows: &[NetworkRow]) -> String {
    let mut md = String::from(
        "| network | backend | batch | layout | same bytes as whole batch | images/s | ms per batch |\n|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        md += &format!(
            "| {} | {} | {} | {} | {} | {:.0} | {:.2} |\n",
            r.network,
            r.backend,
            r.batch,
            r.layout,
            match r.same_as_whole_batch {
                Some(true) => "yes",
                Some(false) => "**no**",
                None => "",
            },
            r.images_per_s,
            r.ms_per_batch
        );
    }
    md
}
