//! `viewdex gen-queries`: synthetic query crops with full pose annotations.

use std::path::PathBuf;
use std::sync::Arc;

use anyhow::{bail, Context, Result};
use viewdex::mesh::{Axes, Axis, LoadOptions};
use viewdex::synth::{self, background, Collection, GenOptions, QueryConfig};

/// Flags of `viewdex gen-queries`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Model collection (ShapeNet v1/v2 layout or a folder tree).
    pub collection: PathBuf,
    /// Output folder (created; rerun the same command to resume).
    pub out: PathBuf,
    /// Number of samples (indices 0..N).
    #[arg(long)]
    pub count: usize,
    /// Seed: the same seed writes byte-identical files at any thread count.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Crop side in pixels.
    #[arg(long, default_value_t = 64)]
    pub size: u32,
    /// Comma-separated category names or synset ids (default: all).
    #[arg(long, value_delimiter = ',')]
    pub categories: Vec<String>,
    /// Folder of PNG or JPEG photos for backgrounds (random crops).
    #[arg(long)]
    pub backgrounds: Option<PathBuf>,
    /// Probability of a photo background when --backgrounds is given.
    #[arg(long, default_value_t = 0.7)]
    pub photo_prob: f64,
    /// How the object is lit: `flat` (one Lambert light per face, the look
    /// the shipped networks were trained on) or `rich` (per-pixel normals,
    /// flat or smooth, one to three coloured lights with highlights, a third
    /// of the objects in greys).
    #[arg(long, default_value = "flat")]
    pub lighting: viewdex::synth::LightingMode,
    /// Probability of JPEG compression artefacts (quality 25–95).
    #[arg(long, default_value_t = 0.0)]
    pub jpeg: f64,
    /// Probability of an occluder in front of the object (0..1).
    #[arg(long, default_value_t = 0.0)]
    pub occluders: f64,
    /// Also render a depth image of another model of the same category.
    #[arg(long)]
    pub negatives: bool,
    /// Draw every azimuth for every model. By default a model that looks the
    /// same turned about its up axis (found by rendering: order 2, 4 or a solid
    /// of revolution) gets azimuths in its canonical range only, as Pascal3D+
    /// annotators chose one azimuth for symmetric objects.
    #[arg(long)]
    pub no_canonical_symmetry: bool,
    /// Split name written into every annotation.
    #[arg(long, default_value = "train")]
    pub split: String,
    /// Worker threads (0 = all cores).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Framing margin on each side, as a fraction of the crop (as the index renders).
    #[arg(long, default_value_t = viewdex::render::framing::DEFAULT_MARGIN)]
    pub margin: f64,
    /// Probability of clutter models behind the object.
    #[arg(long, default_value_t = 0.6)]
    pub clutter: f64,
    /// The source files' up axis.
    #[arg(long, default_value = "+y")]
    pub up: String,
    /// The source files' front axis.
    #[arg(long, default_value = "-z")]
    pub front: String,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

pub fn run(args: Args) -> Result<i32> {
    if args.count == 0 {
        bail!("--count must be positive");
    }
    let up: Axis = args.up.parse().context("--up")?;
    let front: Axis = args.front.parse().context("--front")?;
    let axes = Axes::new(up, front).context("--up/--front")?;
    let mut cfg = QueryConfig {
        seed: args.seed,
        size: args.size,
        margin: args.margin,
        occluder_prob: args.occluders,
        clutter_prob: args.clutter,
        negatives: args.negatives,
        canonical_symmetry: !args.no_canonical_symmetry,
        split: args.split.clone(),
        photo_prob: args.photo_prob,
        lighting: args.lighting,
        jpeg_prob: args.jpeg,
        ..QueryConfig::default()
    };
    if let Some(dir) = &args.backgrounds {
        let (photos, bad) = background::load_photos(dir)
            .with_context(|| format!("reading backgrounds from {}", dir.display()))?;
        for b in &bad {
            log::warn!("skipping background {b}");
        }
        if photos.is_empty() {
            bail!("{}: no readable PNG or JPEG backgrounds", dir.display());
        }
        eprintln!("{} background photos from {}", photos.len(), dir.display());
        cfg.backgrounds = Arc::new(photos);
        cfg.backgrounds_dir = Some(dir.clone());
    }
    cfg.validate().context("flags")?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(args.threads)
        .build()
        .context("thread pool")?;
    let load = LoadOptions {
        axes,
        load_textures: true,
        root: Some(args.collection.clone()),
        ..LoadOptions::default()
    };
    let coll = pool
        .install(|| Collection::load(&args.collection, &args.categories, &load))
        .with_context(|| format!("loading models from {}", args.collection.display()))?;
    for s in &coll.skipped {
        eprintln!("skipped model {} ({}): {}", s.id, s.kind, s.message);
    }
    eprintln!(
        "{} models in {} categories ({} skipped)",
        coll.models.len(),
        coll.categories.len(),
        coll.skipped.len()
    );
    let opts = GenOptions {
        out: args.out.clone(),
        count: args.count,
        threads: args.threads,
        progress: !args.quiet,
        command_line: std::env::args().collect(),
    };
    let bar = std::sync::OnceLock::new();
    let rep = synth::generate_with(&cfg, &coll, &opts, &|done, todo| {
        let b = bar.get_or_init(|| {
            let b = if opts.progress {
                indicatif::ProgressBar::new(todo as u64)
            } else {
                indicatif::ProgressBar::hidden()
            };
            b.set_style(
                indicatif::ProgressStyle::with_template(
                    "{spinner} [{elapsed_precise}] {bar:40} {pos}/{len} samples  {per_sec}  ETA {eta}",
                )
                .expect("valid template"),
            );
            b
        });
        b.set_position(done as u64);
    });
    if let Some(b) = bar.get() {
        b.finish_and_clear();
    }
    let rep = rep.with_context(|| format!("writing queries to {}", args.out.display()))?;
    for (c, n) in &rep.per_category {
        println!("{c:<14} {n:>7}");
    }
    println!(
        "{} samples in {}: {} new, {} resumed, {} failed, {} models skipped; {:.1} s, {:.1} samples/s",
        rep.count,
        args.out.display(),
        rep.generated,
        rep.resumed,
        rep.failed.len(),
        coll.skipped.len(),
        rep.seconds,
        rep.samples_per_s
    );
    Ok(if rep.failed.is_empty() { 0 } else { 1 })
}
