//! Flags and loading shared by the subcommands that run the networks
//! (`pose`, `query`, `eval`, `serve`, `build-index`), and where the networks
//! are found when no flag names them ([`ModelDir::resolve`]).

mod shipped;

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use viewdex::pose::estimate::PoseNet;

use super::values::BackendArg;

/// The environment variable naming the networks' folder (after `--model-dir`).
pub const MODEL_DIR_ENV: &str = "VIEWDEX_MODEL_DIR";

/// Where a folder of networks came from, in the order [`ModelDir::resolve`] tries.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Origin {
    /// `--model-dir`.
    Flag,
    /// `$VIEWDEX_MODEL_DIR`.
    Env,
    /// `fixtures/models` in the current directory (a checkout of the repository).
    Repository,
    /// `models/` or `../share/viewdex/models` beside the executable.
    BesideExe,
    /// The copies built into the binary, unpacked to a cache folder.
    BuiltIn,
}

/// The folder the networks are taken from, and why that one.
#[derive(Clone, Debug)]
pub struct ModelDir {
    pub dir: PathBuf,
    pub origin: Origin,
}

impl ModelDir {
    /// The networks' folder: `flag` (`--model-dir`), else `$VIEWDEX_MODEL_DIR`,
    /// else the first of `./fixtures/models`, `models/` beside the executable
    /// and `../share/viewdex/models` beside it that holds a network (`pose.onnx`
    /// or `depth.onnx`), else the shipped networks built into viewdex. A folder
    /// named by the flag or the variable is used even if empty, so that a typo
    /// is an error rather than another network.
    pub fn resolve(flag: Option<&Path>) -> Result<ModelDir> {
        if let Some(d) = flag {
            return Ok(ModelDir {
                dir: d.to_path_buf(),
                origin: Origin::Flag,
            });
        }
        if let Some(d) = std::env::var_os(MODEL_DIR_ENV).filter(|v| !v.is_empty()) {
            return Ok(ModelDir::chosen(PathBuf::from(d), Origin::Env));
        }
        let candidates = candidates();
        for (dir, origin) in &candidates {
            if ["pose.onnx", "depth.onnx"]
                .iter()
                .any(|n| dir.join(n).is_file())
            {
                return Ok(ModelDir::chosen(dir.clone(), *origin));
            }
        }
        match shipped::dir() {
            Ok(d) => Ok(ModelDir::chosen(d.to_path_buf(), Origin::BuiltIn)),
            Err(e) => {
                let looked: Vec<String> = candidates
                    .iter()
                    .map(|(d, _)| d.display().to_string())
                    .collect();
                bail!(
                    "no networks found: --model-dir and {MODEL_DIR_ENV} unset, none in {}, and {e}; pass --model-dir",
                    looked.join(", ")
                )
            }
        }
    }

    /// A folder not named by `--model-dir`: says once per process which one
    /// (`--model-dir` and the repository's own are what they always were).
    fn chosen(dir: PathBuf, origin: Origin) -> ModelDir {
        static SAID: std::sync::Once = std::sync::Once::new();
        let m = ModelDir { dir, origin };
        if origin != Origin::Repository {
            SAID.call_once(|| log::info!("networks: {}", m.describe()));
        }
        m
    }

    /// Where the folder came from, for messages: "VIEWDEX_MODEL_DIR=/x" ….
    pub fn describe(&self) -> String {
        let d = self.dir.display();
        match self.origin {
            Origin::Flag => format!("--model-dir {d}"),
            Origin::Env => format!("{MODEL_DIR_ENV}={d}"),
            Origin::Repository => format!("{d} in the current directory"),
            Origin::BesideExe => format!("{d}, beside the executable"),
            Origin::BuiltIn => format!("the copies built into viewdex, unpacked to {d}"),
        }
    }

    /// The network `name` (`pose.onnx`, `depth.onnx`) in this folder, or an
    /// error naming where it was looked for and `hint` (what to pass instead).
    pub fn network(&self, name: &str, hint: &str) -> Result<PathBuf> {
        let p = self.dir.join(name);
        if !p.is_file() {
            bail!("{}", self.missing(name, hint));
        }
        Ok(p)
    }

    fn missing(&self, name: &str, hint: &str) -> String {
        let what = name.strip_suffix(".onnx").unwrap_or(name);
        format!(
            "no {what} network at {} (taken from {}; {hint})",
            self.dir.join(name).display(),
            self.describe()
        )
    }
}

/// The folders tried after `--model-dir` and `$VIEWDEX_MODEL_DIR`, in order.
fn candidates() -> Vec<(PathBuf, Origin)> {
    let mut c = vec![(PathBuf::from("fixtures/models"), Origin::Repository)];
    if let Some(bin) = std::env::current_exe()
        .ok()
        .and_then(|e| e.parent().map(Path::to_path_buf))
    {
        c.push((bin.join("models"), Origin::BesideExe));
        // `../share/viewdex/models`, as `/usr/local/share/…` rather than `/usr/local/bin/../share/…`.
        if let Some(prefix) = bin.parent() {
            c.push((prefix.join("share/viewdex/models"), Origin::BesideExe));
        }
    }
    c
}

/// A network file named by a flag (`--pose-model`, `--depth-model`), or an
/// error saying that it is missing.
fn named_file(path: &Path, what: &str, flag: &str) -> Result<PathBuf> {
    if !path.is_file() {
        bail!("no {what} network at {} ({flag})", path.display());
    }
    Ok(path.to_path_buf())
}

/// The depth network of `build-index`: `--depth-model`, else `depth.onnx` in
/// the folder [`ModelDir::resolve`] finds from `--model-dir`.
pub fn depth_network(depth_model: Option<&Path>, model_dir: Option<&Path>) -> Result<PathBuf> {
    match depth_model {
        Some(p) => named_file(p, "depth", "--depth-model"),
        None => {
            ModelDir::resolve(model_dir)?.network("depth.onnx", "pass --model-dir or --depth-model")
        }
    }
}

/// Which pose network to run, and on what.
#[derive(clap::Args, Debug)]
pub struct PoseNetArgs {
    /// Folder with the networks (`pose.onnx`, `depth.onnx` and their model cards,
    /// the `.json` beside each). Default: $VIEWDEX_MODEL_DIR, else
    /// ./fixtures/models, else models/ or ../share/viewdex/models beside the
    /// executable, else the shipped networks built into viewdex.
    #[arg(long, value_name = "DIR")]
    pub model_dir: Option<PathBuf>,
    /// The pose network itself (overrides --model-dir); its card is the .json beside it.
    #[arg(long, value_name = "FILE")]
    pub pose_model: Option<PathBuf>,
    /// Inference engine: ONNX Runtime when found, else pure-Rust tract.
    #[arg(long, value_enum, default_value_t = BackendArg::Auto)]
    pub backend: BackendArg,
}

impl PoseNetArgs {
    /// The networks' folder these flags lead to ([`ModelDir::resolve`]).
    pub fn models(&self) -> Result<ModelDir> {
        ModelDir::resolve(self.model_dir.as_deref())
    }

    /// Loads the network (all cores), or says where it was looked for.
    pub fn load(&self) -> Result<PoseNet> {
        let model = match &self.pose_model {
            Some(p) => named_file(p, "pose", "--pose-model")?,
            None => self
                .models()?
                .network("pose.onnx", "pass --model-dir or --pose-model")?,
        };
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
    /// --pose-model, else in the networks' folder, see --model-dir).
    #[arg(long, value_name = "FILE")]
    pub depth_model: Option<PathBuf>,
}

impl DepthNetArgs {
    /// The depth network the flags name: `--depth-model`, else `depth.onnx`
    /// beside `--pose-model`, else in the networks' folder.
    fn named(&self, net: &PoseNetArgs) -> Result<PathBuf> {
        Ok(match (&self.depth_model, &net.pose_model) {
            (Some(d), _) => d.clone(),
            (None, Some(p)) => p.with_file_name("depth.onnx"),
            (None, None) => net.models()?.dir.join("depth.onnx"),
        })
    }

    /// The depth network for re-ranking: the one [`named`](Self::named), or
    /// the one in the networks' folder when `--pose-model` has none beside it
    /// (with that folder, to say where it was looked for).
    fn locate(&self, net: &PoseNetArgs) -> Result<(PathBuf, Option<ModelDir>)> {
        if self.depth_model.is_none() {
            if let Some(p) = &net.pose_model {
                let beside = p.with_file_name("depth.onnx");
                if beside.is_file() {
                    return Ok((beside, None));
                }
            }
            let m = net.models()?;
            return Ok((m.dir.join("depth.onnx"), Some(m)));
        }
        Ok((self.named(net)?, None))
    }

    /// The depth network for re-ranking (see [`locate`](Self::locate)); it may be missing.
    pub fn path(&self, net: &PoseNetArgs) -> Result<PathBuf> {
        Ok(self.locate(net)?.0)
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
        match viewdex::query::pair_old_card(pose, index, &self.named(net)?) {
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
        let (model, dir) = self.locate(net)?;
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
            let hint = "pass --depth-model, or --model-dir; eval without the Pred setup needs none: --setups gt,off,cano,rand";
            match dir {
                Some(d) => bail!("{}", d.missing("depth.onnx", hint)),
                None => bail!("no depth network at {} ({hint})", model.display()),
            }
        }
        let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
        viewdex::rerank::Reranker::load(&model, net.backend.into(), threads)
            .with_context(|| format!("loading {}", model.display()))
    }
}

/// Render-and-compare flags shared by `query` (`--verify N`, `--refine`),
/// `serve` (`verify=N`, `refine=1`) and `eval` (*Off+Sil*, *GT+Sil*, `--refine`).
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
    /// Silhouette verification: IoU taken off a view per degree from the predicted pose.
    #[arg(long, value_name = "IOU", default_value_t = viewdex::verify::VerifyOptions::default().prior_per_deg)]
    pub verify_prior: f32,
    /// With refinement: keep the network's pose unless the best view's silhouette
    /// IoU beats its own by this much.
    #[arg(long, value_name = "IOU", default_value_t = viewdex::verify::RefineOptions::default().min_gain)]
    pub refine_min_gain: f32,
    /// With refinement: search the stored views within this azimuth of the network's pose.
    #[arg(long, value_name = "DEG", default_value_t = viewdex::verify::RefineOptions::default().azimuth_span_deg)]
    pub refine_azimuth: f64,
    /// With refinement: … and the elevation rings within this of the nearest one.
    #[arg(long, value_name = "DEG", default_value_t = viewdex::verify::RefineOptions::default().elevation_span_deg)]
    pub refine_elevation: f64,
    /// With refinement: IoU taken off a view per degree from the network's pose.
    #[arg(long, value_name = "IOU", default_value_t = viewdex::verify::RefineOptions::default().prior_per_deg)]
    pub refine_prior: f32,
    /// With refinement: refine against the best N candidates and keep the best match.
    #[arg(long, value_name = "N", default_value_t = viewdex::verify::RefineOptions::default().models)]
    pub refine_models: usize,
    /// With refinement: weight of the crop's descriptor distance to each stored
    /// view against its silhouette IoU (0 = silhouettes alone).
    #[arg(long, value_name = "W", default_value_t = viewdex::verify::RefineOptions::default().descriptor_weight)]
    pub refine_descriptor: f32,
    /// With refinement and verification: verify the candidates again around the
    /// refined pose (eval: the Ref+Sil setup).
    #[arg(long)]
    pub reverify: bool,
    /// … over the views within this azimuth of the refined pose.
    #[arg(long, value_name = "DEG", default_value_t = viewdex::verify::RefineOptions::default().reverify_azimuth_deg)]
    pub reverify_azimuth: f64,
    /// Verification and refinement: average the mask with the mirrored crop's
    /// (the two in one batch: +1.2 ms; eval: for every crop, the mask IoU too).
    #[arg(long)]
    pub mirror_mask: bool,
    /// Verification and refinement: refine the mask by the crop's colours with
    /// this weight (0 = the network's mask alone; eval: the mask IoU too).
    #[arg(long, value_name = "W", default_value_t = viewdex::verify::VerifyOptions::default().mask.colour_weight)]
    pub mask_colour: f32,
    /// Verification and refinement: clean the mask by a GrabCut-style minimum
    /// cut with this smoothness weight (0 = off; eval: the mask IoU too).
    #[arg(long, value_name = "W", default_value_t = viewdex::verify::VerifyOptions::default().mask.cut_weight)]
    pub mask_cut: f32,
    /// … over this many rounds of colour histograms and cut.
    #[arg(long, value_name = "N", default_value_t = viewdex::verify::VerifyOptions::default().mask.cut_iterations)]
    pub mask_cut_iterations: u32,
}

impl VerifyArgs {
    /// The refinement options, after checking the ranges.
    pub fn refine_options(&self) -> anyhow::Result<viewdex::verify::RefineOptions> {
        let o = viewdex::verify::RefineOptions {
            min_gain: self.refine_min_gain,
            azimuth_span_deg: self.refine_azimuth,
            elevation_span_deg: self.refine_elevation,
            prior_per_deg: self.refine_prior,
            models: self.refine_models,
            reverify: self.reverify,
            reverify_azimuth_deg: self.reverify_azimuth,
            descriptor_weight: self.refine_descriptor,
        };
        o.check().map_err(anyhow::Error::msg)?;
        Ok(o)
    }

    /// The verification options for `candidates`, after checking the ranges.
    pub fn options(&self, candidates: usize) -> anyhow::Result<viewdex::verify::VerifyOptions> {
        if !(0.0..=1e3).contains(&self.verify_weight)
            || !(0.0..=180.0).contains(&self.verify_azimuth)
            || !(0.0..=180.0).contains(&self.verify_elevation)
            || !(0.0..=1.0).contains(&self.verify_prior)
            || !(0.0..=10.0).contains(&self.mask_colour)
            || !(0.0..=100.0).contains(&self.mask_cut)
            || !(1..=10).contains(&self.mask_cut_iterations)
        {
            anyhow::bail!(
                "--verify-weight must be in [0, 1000], --verify-azimuth and --verify-elevation in [0, 180], --verify-prior in [0, 1], --mask-colour in [0, 10], --mask-cut in [0, 100], --mask-cut-iterations in [1, 10]"
            );
        }
        Ok(viewdex::verify::VerifyOptions {
            candidates,
            weight: self.verify_weight,
            azimuth_span_deg: self.verify_azimuth,
            elevation_span_deg: self.verify_elevation,
            prior_per_deg: self.verify_prior,
            mask: viewdex::pose::mask::MaskOptions {
                mirror: self.mirror_mask,
                colour_weight: self.mask_colour,
                cut_weight: self.mask_cut,
                cut_iterations: self.mask_cut_iterations,
            },
        })
    }
}
