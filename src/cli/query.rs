//! `viewdex query`: image crops in; pose, box dimensions and the top-k
//! models of an index out, with per-stage timings.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use viewdex::camera::GridLookup;
use viewdex::index::Index;
use viewdex::query::{query, QueryOptions};
use viewdex::render::image_io;

use super::network::{CropArgs, DepthNetArgs, PoseNetArgs, VerifyArgs};

/// Flags of `viewdex query`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The index to search (built by `viewdex build-index`).
    #[arg(short = 'i', long, value_name = "INDEX")]
    pub index: PathBuf,
    /// PNG or JPEG images; each is one object's crop, or a photo with --bbox.
    #[arg(required = true)]
    pub images: Vec<PathBuf>,
    #[command(flatten)]
    pub crop: CropArgs,
    /// Restrict to this category (its pose head and its rows); default: all models, agnostic head.
    #[arg(long)]
    pub category: Option<String>,
    /// How many models to return.
    #[arg(short, long, default_value_t = 5, value_parser = super::bounded::<1, 100_000>)]
    pub k: usize,
    /// Search method: exact or hnsw (the index must have graphs).
    #[arg(long, value_enum, default_value = "exact")]
    pub search: super::values::SearchArg,
    /// HNSW beam width.
    #[arg(long, default_value_t = 64, value_parser = super::bounded::<1, 100_000>)]
    pub ef: usize,
    /// Search the shards of this many grid viewpoints nearest the predicted pose, merged per model.
    #[arg(long, default_value_t = 1, value_parser = super::bounded::<1, 100_000>)]
    pub viewpoints: usize,
    /// Render the N best offline candidates again under the exact predicted pose,
    /// embed them with the depth network and reorder them (the paper's *Pred*).
    #[arg(long, value_name = "N", default_value_t = 0, value_parser = super::bounded::<0, 10_000>)]
    pub rerank: usize,
    /// With --rerank: frame each online render by the model's own box (fit) or use
    /// the crop's camera with the full predicted translation (crop), as `eval --pred-framing`.
    #[arg(long, value_enum, default_value_t = super::values::FramingArg::Fit)]
    pub rerank_framing: super::values::FramingArg,
    /// Re-score the N best candidates by the IoU of the predicted silhouette with
    /// each model's stored silhouettes around the predicted pose (render and
    /// compare; needs a pose network with a mask output and an index with silhouettes).
    #[arg(long, value_name = "N", default_value_t = 0, value_parser = super::bounded::<0, 1_000_000>)]
    pub verify: usize,
    /// Refine the rotation against the top model's silhouettes (its grid views,
    /// then online renders); reported beside the network's pose.
    #[arg(long)]
    pub refine: bool,
    #[command(flatten)]
    pub sil: VerifyArgs,
    #[command(flatten)]
    pub net: PoseNetArgs,
    #[command(flatten)]
    pub depth: DepthNetArgs,
    /// Write the input with the top-1 model rendered over it under the predicted
    /// 6-DoF pose and box dimensions, plus the predicted 3D box (front face in red).
    /// With several images, one file per image: OUT-<image name>.png.
    #[arg(long, value_name = "OUT.png")]
    pub overlay: Option<PathBuf>,
    /// One JSON document (an array, one object per image) instead of text.
    #[arg(long)]
    pub json: bool,
}

pub fn run(a: Args) -> Result<i32> {
    let method = a.search.method(a.ef.max(a.k));
    if a.k == 0 {
        bail!("-k must be at least 1");
    }
    let index =
        Index::open(&a.index).with_context(|| format!("opening index {}", a.index.display()))?;
    let mut net = a.net.load()?;
    a.depth.check_index(&a.net, &mut net, &index)?;
    let verify = a.sil.options(a.verify)?;
    let reranker = if a.rerank > 0 || a.refine {
        let mut r = a.depth.load(&a.net, &net)?;
        r.framing = a.rerank_framing.into();
        Some(r)
    } else {
        None
    };
    let lookup = GridLookup::new(&index.manifest.params.grid, a.viewpoints.max(1))
        .with_context(|| format!("{}: pose grid", a.index.display()))?;
    let bbox = a.crop.bbox()?;
    let mut out = Vec::new();
    for path in &a.images {
        let img =
            image_io::read_photo(path).with_context(|| format!("reading {}", path.display()))?;
        let (b, intrinsics) =
            super::pose::checked_crop(&a.crop, bbox, path, img.width, img.height)?;
        let opts = QueryOptions {
            k: a.k,
            viewpoints: a.viewpoints.max(1),
            method,
            category: a.category.clone(),
            intrinsics,
            rerank: a.rerank,
            verify,
            refine: a.refine,
            refine_with: a.sil.refine_options()?,
        };
        let r = query(&index, &lookup, &net, &img, b, &opts, reranker.as_ref())
            .map_err(super::words::query)
            .with_context(|| format!("querying with {}", path.display()))?;
        if let Some(o) = &a.overlay {
            let dest = if a.images.len() == 1 {
                o.clone()
            } else {
                let stem = o.file_stem().unwrap_or_default().to_string_lossy();
                let name = path.file_stem().unwrap_or_default().to_string_lossy();
                o.with_file_name(format!("{stem}-{name}.png"))
            };
            write_overlay(&dest, &img, &opts.intrinsics, &r, &index)?;
        }
        out.push((path.clone(), r));
    }
    if a.json {
        let v: Vec<_> = out
            .iter()
            .map(|(p, r)| {
                // The object `viewdex serve` answers `POST /v1/query` with, plus the image.
                let mut o = viewdex::serve::json::query(r);
                o["image"] = serde_json::json!(p);
                o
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
                let mut online = h
                    .rerank_distance
                    .map_or(String::new(), |d| format!(", online render {d:.4}"));
                if let Some(iou) = h.iou {
                    online.push_str(&format!(", silhouette IoU {iou:.3}"));
                }
                println!(
                    "  {:>2}. {:<12} {:<20} distance {:.4} (viewpoint {}{online})",
                    h.rank, h.category, h.model_id, h.distance, h.viewpoint
                );
            }
            if let Some(f) = &r.refined {
                println!(
                    "  refined: azimuth {:.1}°, elevation {:.1}°, theta {:.1}° (silhouette IoU {:.3}; network's pose {:.3}, best grid view {:.3}; {} renders)",
                    f.viewpoint_deg[0], f.viewpoint_deg[1], f.viewpoint_deg[2], f.iou, f.predicted_iou, f.grid_iou, f.renders
                );
                if let (Some(p), Some(h), Some(unsure)) =
                    (f.pose_grid_iou, f.half_turn_grid_iou, f.front_back_unsure)
                {
                    println!(
                        "  front–back: stored views near this pose fit IoU {p:.3}, near its half turn {h:.3}{}",
                        if unsure {
                            " (unsure: the pose may be turned 180° about the up axis)"
                        } else {
                            ""
                        }
                    );
                }
            }
            let t = &r.timings;
            println!(
                "  timings: pose {:.1} ms, lookup {:.3} ms, search {:.3} ms, verify {:.3} ms, rerank {:.1} ms, refine {:.1} ms, total {:.1} ms",
                t.pose_ms, t.lookup_ms, t.search_ms, t.verify_ms, t.rerank_ms, t.refine_ms, t.total_ms
            );
        }
    }
    Ok(0)
}

/// Draws the top-1 model and the predicted box over `img` into `dest`.
fn write_overlay(
    dest: &std::path::Path,
    img: &viewdex::render::RgbImage,
    k: &viewdex::pose::pnp::Intrinsics,
    r: &viewdex::query::QueryResult,
    index: &Index,
) -> Result<()> {
    // Without the top-1 model the box alone is drawn (and the reason logged).
    let mesh = viewdex::overlay::top_model(r, index.manifest.params.axes());
    let renderer = viewdex::render::CpuRenderer::default();
    // With --refine, the model and the box are drawn under the refined pose
    // when it was fitted to the model drawn (the top answer).
    let refined_top = |f: &viewdex::verify::Refined| {
        let id = index.model(f.row).map(|m| m.id.to_string()).ok();
        id.is_some() && id.as_deref() == r.results.first().map(|h| h.model_id.as_str())
    };
    let estimate = match &r.refined {
        Some(f) if f.moved && refined_top(f) => r.estimate.turned(f.rotation, k),
        _ => r.estimate.clone(),
    };
    let (out, _) = viewdex::overlay::draw_enlarged(
        img,
        k,
        &estimate,
        mesh.as_ref(),
        &renderer,
        &viewdex::overlay::OverlayStyle::default(),
        256,
    )
    .with_context(|| format!("drawing the overlay {}", dest.display()))?;
    image_io::write_rgb_png(dest, &out).with_context(|| format!("writing {}", dest.display()))?;
    eprintln!("wrote {}", dest.display());
    Ok(())
}
