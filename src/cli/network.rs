//! Flags and loading shared by the subcommands that run the pose network
//! (`pose`, `query`, `eval`).

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use viewdex::pose::estimate::PoseNet;

use super::values::BackendArg;

/// Which pose network to run, and on what.
#[derive(clap::Args, Debug)]
pub struct PoseNetArgs {
    /// Folder with the networks (`pose.onnx` and its model card `pose.json`).
    #[arg(long, value_name = "DIR", default_value = "fixtures/models")]
    pub model_dir: PathBuf,
    /// The pose network itself (overrides --model-dir); its card is the .json beside it.
    #[arg(long, value_name = "FILE")]
    pub pose_model: Option<PathBuf>,
    /// Inference engine: ONNX Runtime when found, else pure-Rust tract.
    #[arg(long, value_enum, default_value_t = BackendArg::Auto)]
    pub backend: BackendArg,
}

impl PoseNetArgs {
    /// Loads the network (all cores), or says where it was looked for.
    pub fn load(&self) -> Result<PoseNet> {
        let model = self
            .pose_model
            .clone()
            .unwrap_or_else(|| self.model_dir.join("pose.onnx"));
        if !model.is_file() {
            bail!(
                "no pose network at {} (pass --model-dir or --pose-model; the shipped networks are in fixtures/models of the repository, relative to where viewdex runs)",
                model.display()
            );
        }
        let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
        PoseNet::load(&model, self.backend.into(), threads)
            .with_context(|| format!("loading {}", model.display()))
    }
}

/// Where the object is in each image, and the image's camera.
#[derive(clap::Args, Debug)]
pub struct CropArgs {
    /// The object's box in the image, `x0,y0,x1,y1` pixels (default: the whole image).
    #[arg(long, value_name = "BOX")]
    pub bbox: Option<String>,
    /// Focal length of the image's camera in pixels (default: 1.2 × the longer image side).
    #[arg(long, value_name = "PX")]
    pub focal: Option<f64>,
    /// The image is already framed like the network's crops, with the 5 % margin
    /// around the object (as `gen-queries` writes them): use it as it is. Without
    /// it (and without --bbox) the whole image is taken as the object's box.
    #[arg(long, conflicts_with = "bbox")]
    pub framed: bool,
    /// Principal point of the image's camera, `cx,cy` pixels (default: the image centre).
    #[arg(long, value_name = "CX,CY")]
    pub principal: Option<String>,
}

impl CropArgs {
    /// The parsed `--bbox`, if given.
    pub fn bbox(&self) -> Result<Option<[f64; 4]>> {
        let Some(s) = self.bbox.as_deref() else {
            return Ok(None);
        };
        let v: Vec<f64> = s
            .split(',')
            .map(|p| p.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .with_context(|| format!("--bbox {s}: expected x0,y0,x1,y1"))?;
        if v.len() != 4 || v.iter().any(|x| !x.is_finite()) || v[2] <= v[0] || v[3] <= v[1] {
            bail!("--bbox {s}: expected four finite numbers x0,y0,x1,y1 with x1 > x0 and y1 > y0");
        }
        Ok(Some([v[0], v[1], v[2], v[3]]))
    }

    /// The box to crop for an image of `width` × `height`.
    pub fn box_for(&self, bbox: Option<[f64; 4]>, width: u32, height: u32) -> [f64; 4] {
        match bbox {
            Some(b) => b,
            None if self.framed => viewdex::pose::estimate::framed_box(width, height),
            None => [0.0, 0.0, width as f64, height as f64],
        }
    }

    /// The camera of an image of `width` × `height`: --focal and --principal or their defaults.
    pub fn intrinsics(&self, width: u32, height: u32) -> Result<viewdex::pose::pnp::Intrinsics> {
        let f = self.focal(width, height)?;
        let (cx, cy) = match self.principal.as_deref() {
            None => (width as f64 / 2.0, height as f64 / 2.0),
            Some(s) => {
                let v: Vec<f64> = s
                    .split(',')
                    .map(|p| p.trim().parse::<f64>())
                    .collect::<Result<_, _>>()
                    .with_context(|| format!("--principal {s}: expected cx,cy"))?;
                if v.len() != 2 || v.iter().any(|x| !x.is_finite()) {
                    bail!("--principal {s}: expected two finite numbers cx,cy");
                }
                (v[0], v[1])
            }
        };
        Ok(viewdex::pose::pnp::Intrinsics {
            fx: f,
            fy: f,
            cx,
            cy,
        })
    }

    /// The focal length for an image of `width` × `height`.
    pub fn focal(&self, width: u32, height: u32) -> Result<f64> {
        let f = self.focal.unwrap_or(1.2 * width.max(height) as f64);
        if !(f.is_finite() && f > 0.0) {
            bail!("--focal {f} must be positive");
        }
        Ok(f)
    }
}

/// The depth network for online re-rendering (`--rerank`, the *Pred* setup).
#[derive(clap::Args, Debug)]
pub struct DepthNetArgs {
    /// The depth network used to embed online renders (default: `depth.onnx` beside
    /// --pose-model, else in --model-dir).
    #[arg(long, value_name = "FILE")]
    pub depth_model: Option<PathBuf>,
}

impl DepthNetArgs {
    /// The depth network the flags name: `--depth-model`, else `depth.onnx`
    /// beside `--pose-model`, else in `--model-dir`.
    fn named(&self, net: &PoseNetArgs) -> PathBuf {
        match (&self.depth_model, &net.pose_model) {
            (Some(d), _) => d.clone(),
            (None, Some(p)) => p.with_file_name("depth.onnx"),
            (None, None) => net.model_dir.join("depth.onnx"),
        }
    }

    /// The depth network for re-ranking: the one [`named`](Self::named), or
    /// the one in `--model-dir` when `--pose-model` has none beside it.
    pub fn path(&self, net: &PoseNetArgs) -> PathBuf {
        let named = self.named(net);
        if self.depth_model.is_none() && net.pose_model.is_some() && !named.is_file() {
            return net.model_dir.join("depth.onnx");
        }
        named
    }

    /// Refuses an index embedded by another depth network than the pose
    /// network's partner (`viewdex::query::pair_old_card`): the one the pose
    /// card names, or for a card without it (older exports) the network the
    /// flags [`named`](Self::named), where that file is missing only a
    /// warning is logged. Later queries with `pose` refuse the same.
    pub fn check_index(
        &self,
        net: &PoseNetArgs,
        pose: &mut PoseNet,
        index: &viewdex::index::Index,
    ) -> Result<()> {
        use viewdex::query::PairingError;
        match viewdex::query::pair_old_card(pose, index, &self.named(net)) {
            Err(PairingError::NotPaired(e)) if e.card.is_none() => bail!(
                "{} Rebuild the index with the partner, or pass the --model-dir (or --pose-model) of the networks it was built with",
                e.what()
            ),
            r => Ok(r?),
        }
    }

    /// Loads the re-ranker next to the pose network of `net`. When the pose
    /// card names its paired depth network, the re-ranker must be that one: its
    /// renders' descriptors are compared with the pose network's.
    pub fn load(&self, net: &PoseNetArgs, pose: &PoseNet) -> Result<viewdex::rerank::Reranker> {
        let model = self.path(net);
        if let (Some(p), true) = (&pose.card.paired_depth, model.is_file()) {
            let have = viewdex::embed::file_checksum(&model)?;
            if have != p.checksum {
                bail!(
                    "{} ({have}) is not the depth network paired with {} ({}, {}): re-ranked distances would compare descriptors of different spaces",
                    model.display(),
                    pose.model.path().display(),
                    p.file,
                    p.checksum
                );
            }
        }
        if !model.is_file() {
            bail!(
                "no depth network at {} (pass --depth-model, or --model-dir; eval without the Pred setup needs none: --setups gt,off,cano,rand)",
                model.display()
            );
        }
        let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
        viewdex::rerank::Reranker::load(&model, net.backend.into(), threads)
            .with_context(|| format!("loading {}", model.display()))
    }
}

/// Render-and-compare flags shared by `query` (`--verify N`) and `eval`
/// (*Off+Sil*, *GT+Sil*).
#[derive(clap::Args, Debug)]
pub struct VerifyArgs {
    /// Silhouette verification: weight of the descriptor distance (relative to
    /// the best candidate's) against the IoU; 0 = silhouettes alone.
    #[arg(long, value_name = "W", default_value_t = viewdex::verify::VerifyOptions::default().weight)]
    pub verify_weight: f32,
    /// Silhouette verification: compare views within this azimuth of the pose (180 = all).
    #[arg(long, value_name = "DEG", default_value_t = viewdex::verify::VerifyOptions::default().azimuth_span_deg)]
    pub verify_azimuth: f64,
    /// Silhouette verification: … and the elevation rings within this of the nearest one.
    #[arg(long, value_name = "DEG", default_value_t = viewdex::verify::VerifyOptions::default().elevation_span_deg)]
    pub verify_elevation: f64,
    /// Refine the rotation against the top model's silhouettes (its grid views,
    /// then online renders); reported beside the network's pose.
    #[arg(long)]
    pub refine: bool,
    /// With --refine: keep the network's pose unless the best view's silhouette
    /// IoU beats its own by this much.
    #[arg(long, value_name = "IOU", default_value_t = viewdex::verify::DEFAULT_REFINE_MIN_GAIN)]
    pub refine_min_gain: f32,
}

impl VerifyArgs {
    /// The verification options for `candidates`, after checking the ranges.
    pub fn options(&self, candidates: usize) -> anyhow::Result<viewdex::verify::VerifyOptions> {
        if !(0.0..=1e3).contains(&self.verify_weight)
            || !(0.0..=180.0).contains(&self.verify_azimuth)
            || !(0.0..=180.0).contains(&self.verify_elevation)
            || !(0.0..=1.0).contains(&self.refine_min_gain)
        {
            anyhow::bail!(
                "--verify-weight must be in [0, 1000], --verify-azimuth and --verify-elevation in [0, 180], --refine-min-gain in [0, 1]"
            );
        }
        Ok(viewdex::verify::VerifyOptions {
            candidates,
            weight: self.verify_weight,
            azimuth_span_deg: self.verify_azimuth,
            elevation_span_deg: self.verify_elevation,
        })
    }
}
