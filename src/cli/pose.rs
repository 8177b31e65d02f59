//! `viewdex pose`: image crops in; rotation, translation, box dimensions and
//! the Pascal3D+ viewpoint out.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use viewdex::pose::input::{checked_intrinsics, CropBox, InputError};
use viewdex::pose::pnp::Intrinsics;
use viewdex::render::image_io;

use super::network::{CropArgs, PoseNetArgs};

/// Flags of `viewdex pose`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// PNG or JPEG images; each is one object's crop, or a photo with --bbox.
    #[arg(required = true)]
    pub images: Vec<PathBuf>,
    #[command(flatten)]
    pub crop: CropArgs,
    /// Use this category's head (default: the category-agnostic head).
    #[arg(long)]
    pub category: Option<String>,
    #[command(flatten)]
    pub net: PoseNetArgs,
    /// One JSON document (an array, one object per image) instead of text.
    #[arg(long)]
    pub json: bool,
}

/// The box and camera `crop`'s flags give for `path` (`bbox`: the parsed
/// `--bbox`), checked against its `width` × `height` as the library checks
/// them (`viewdex::pose::input`), a refusal naming the flag.
pub(super) fn checked_crop(
    crop: &CropArgs,
    bbox: Option<[f64; 4]>,
    path: &Path,
    width: u32,
    height: u32,
) -> Result<([f64; 4], Intrinsics)> {
    let flag = |e: &InputError| match e {
        InputError::Focal { .. } => "--focal",
        InputError::Principal { .. } => "--principal",
        InputError::EmptyImage { .. } => "the image",
        _ if bbox.is_some() => "--bbox",
        _ if crop.framed => "--framed",
        _ => "the whole image as the box",
    };
    let named = |e: InputError| {
        let f = flag(&e);
        anyhow::Error::new(e).context(format!("{f} for {}", path.display()))
    };
    let b = CropBox::new(crop.box_for(bbox, width, height), width, height).map_err(named)?;
    let k = checked_intrinsics(crop.intrinsics(width, height)?, width, height).map_err(named)?;
    Ok((b.px(), k))
}

pub fn run(a: Args) -> Result<i32> {
    let bbox = a.crop.bbox()?;
    let net = a.net.load()?;
    net.head_of(a.category.as_deref()).context("--category")?;
    let mut results = Vec::new();
    for path in &a.images {
        let img =
            image_io::read_photo(path).with_context(|| format!("reading {}", path.display()))?;
        // --focal and --principal, as `query` takes them.
        let (b, k) = checked_crop(&a.crop, bbox, path, img.width, img.height)?;
        let est = net
            .estimate_with_intrinsics(&img, b, &k, a.category.as_deref())
            .map_err(super::words::pose)
            .with_context(|| format!("estimating the pose in {}", path.display()))?;
        results.push((path.clone(), est));
    }
    if a.json {
        let v: Vec<_> = results
            .iter()
            .map(|(p, e)| {
                let mut v = viewdex::serve::json::pose(e);
                v["image"] = serde_json::json!(p);
                v
            })
            .collect();
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        for (p, e) in &results {
            let r = &e.pose.rotation;
            let norm = e.descriptor.iter().map(|x| x * x).sum::<f32>().sqrt();
            println!("{} (head {}):", p.display(), e.head);
            println!(
                "  viewpoint  azimuth {:.1}°  elevation {:.1}°  theta {:.1}°  distance {:.3}",
                e.viewpoint_deg[0], e.viewpoint_deg[1], e.viewpoint_deg[2], e.distance
            );
            for i in 0..3 {
                println!(
                    "  R{}         [{:8.4} {:8.4} {:8.4}]{}",
                    i,
                    r[(i, 0)],
                    r[(i, 1)],
                    r[(i, 2)],
                    if i == 0 {
                        format!(
                            "   t = [{:.4} {:.4} {:.4}]",
                            e.pose.translation.x, e.pose.translation.y, e.pose.translation.z
                        )
                    } else {
                        String::new()
                    }
                );
            }
            println!(
                "  dims       {:.3} × {:.3} × {:.3}   reprojection {:.2} px{}   descriptor norm {:.3}",
                e.dims[0],
                e.dims[1],
                e.dims[2],
                e.reprojection_rms_px,
                e.outlier_corner.map(|c| format!(" (corner {c} dropped)")).unwrap_or_default(),
                norm
            );
        }
    }
    Ok(0)
}
