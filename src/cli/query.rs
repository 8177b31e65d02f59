//! `viewdex query`: image crops in; pose, box dimensions and the top-k
//! models of an index out, with per-stage timings.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use viewdex::camera::GridLookup;
use viewdex::embed::BackendChoice;
use viewdex::index::Index;
use viewdex::pose::estimate::PoseNet;
use viewdex::query::{query, QueryOptions};
use viewdex::render::image_io;
use viewdex::search::Method;

/// Flags of `viewdex query`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The index to search (built by `viewdex build-index`).
    #[arg(short = 'i', long, value_name = "INDEX")]
    pub index: PathBuf,
    /// PNG images; each is one object's crop, or a photo with --bbox.
    #[arg(required = true)]
    pub images: Vec<PathBuf>,
    /// The object's box in the image, `x0,y0,x1,y1` pixels (default: the whole image).
    #[arg(long, value_name = "BOX")]
    pub bbox: Option<String>,
    /// Restrict to this category (its pose head and its rows); default: all models, agnostic head.
    #[arg(long)]
    pub category: Option<String>,
    /// How many models to return.
    #[arg(short, long, default_value_t = 5)]
    pub k: usize,
    /// Search method: exact or hnsw (the index must have graphs).
    #[arg(long, default_value = "exact")]
    pub search: String,
    /// HNSW beam width.
    #[arg(long, default_value_t = 64)]
    pub ef: usize,
    /// Search the shards of this many grid viewpoints nearest the predicted pose, merged per model.
    #[arg(long, default_value_t = 1)]
    pub viewpoints: usize,
    /// Focal length of the image's camera in pixels (default: 1.2 × the longer image side).
    #[arg(long, value_name = "PX")]
    pub focal: Option<f64>,
    /// Folder with the networks (`pose.onnx` and its card `pose.json`).
    #[arg(long, value_name = "DIR", default_value = "fixtures/models")]
    pub model_dir: PathBuf,
    /// The pose network itself (overrides --model-dir).
    #[arg(long, value_name = "FILE")]
    pub pose_model: Option<PathBuf>,
    /// Inference engine: ONNX Runtime when found, else pure-Rust tract.
    #[arg(long, value_enum, default_value_t = BackendChoice::Auto)]
    pub backend: BackendChoice,
    /// One JSON document (an array, one object per image) instead of text.
    #[arg(long)]
    pub json: bool,
}

pub fn run(a: Args) -> Result<i32> {
    let method = match a.search.as_str() {
        "exact" => Method::Exact,
        "hnsw" => Method::Hnsw { ef: a.ef.max(a.k) },
        s => bail!("--search {s}: expected exact or hnsw"),
    };
    if a.k == 0 {
        bail!("-k must be at least 1");
    }
    let model = a
        .pose_model
        .clone()
        .unwrap_or_else(|| a.model_dir.join("pose.onnx"));
    if !model.is_file() {
        bail!(
            "no pose network at {} (pass --model-dir or --pose-model; trained networks are not shipped yet, see README \"Status\")",
            model.display()
        );
    }
    let index =
        Index::open(&a.index).with_context(|| format!("opening index {}", a.index.display()))?;
    let net = PoseNet::load(
        &model,
        a.backend,
        std::thread::available_parallelism().map_or(1, |n| n.get()),
    )
    .with_context(|| format!("loading {}", model.display()))?;
    let lookup = GridLookup::new(&index.manifest.params.grid, a.viewpoints.max(1))
        .with_context(|| format!("{}: pose grid", a.index.display()))?;
    let bbox = match a.bbox.as_deref() {
        None => None,
        Some(s) => {
            let v: Vec<f64> = s
                .split(',')
                .map(|p| p.trim().parse::<f64>())
                .collect::<Result<_, _>>()
                .with_context(|| format!("--bbox {s}"))?;
            if v.len() != 4 || v[2] <= v[0] || v[3] <= v[1] || v.iter().any(|x| !x.is_finite()) {
                bail!("--bbox {s}: expected x0,y0,x1,y1 with x1 > x0 and y1 > y0");
            }
            Some([v[0], v[1], v[2], v[3]])
        }
    };
    let mut out = Vec::new();
    for path in &a.images {
        let img =
            image_io::read_rgb_png(path).with_context(|| format!("reading {}", path.display()))?;
        let opts = QueryOptions {
            k: a.k,
            viewpoints: a.viewpoints.max(1),
            method,
            category: a.category.clone(),
            focal_px: a.focal.unwrap_or(1.2 * img.width.max(img.height) as f64),
        };
        let b = bbox.unwrap_or([0.0, 0.0, img.width as f64, img.height as f64]);
        let r = query(&index, &lookup, &net, &img, b, &opts)
            .with_context(|| format!("querying with {}", path.display()))?;
        out.push((path.clone(), r));
    }
    if a.json {
        let v: Vec<_> = out
            .iter()
            .map(|(p, r)| {
                serde_json::json!({
                    "image": p,
                    "viewpoint": {"azimuth": r.estimate.viewpoint_deg[0], "elevation": r.estimate.viewpoint_deg[1], "theta": r.estimate.viewpoint_deg[2], "distance": r.estimate.distance},
                    "R": super::pose::rows(&r.estimate.pose.rotation),
                    "t": [r.estimate.pose.translation.x, r.estimate.pose.translation.y, r.estimate.pose.translation.z],
                    "dims": r.estimate.dims,
                    "grid_viewpoints": r.viewpoints,
                    "results": r.results,
                    "timings_ms": r.timings,
                })
            })
            .collect();
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        for (p, r) in &out {
            let e = &r.estimate;
            println!(
                "{}: azimuth {:.1}°, elevation {:.1}°, theta {:.1}°, dims {:.2}×{:.2}×{:.2}; searched viewpoint(s) {:?}",
                p.display(),
                e.viewpoint_deg[0],
                e.viewpoint_deg[1],
                e.viewpoint_deg[2],
                e.dims[0],
                e.dims[1],
                e.dims[2],
                r.viewpoints.iter().map(|v| v.0).collect::<Vec<_>>()
            );
            for h in &r.results {
                println!(
                    "  {:>2}. {:<12} {:<20} distance {:.4} (viewpoint {})",
                    h.rank, h.category, h.model_id, h.distance, h.viewpoint
                );
            }
            println!(
                "  timings: pose {:.1} ms, lookup {:.3} ms, search {:.3} ms, total {:.1} ms",
                r.timings.pose_ms, r.timings.lookup_ms, r.timings.search_ms, r.timings.total_ms
            );
        }
    }
    Ok(0)
}
