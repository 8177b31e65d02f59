//! `viewdex build-index`: render every model of a collection on the pose
//! grid, embed the depth images and write the per-viewpoint index.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::sync::Mutex;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use viewdex::camera::GridSpec;
use viewdex::dataset::DiscoverOptions;
use viewdex::index::{Dtype, IndexError, Metric};
use viewdex::mesh::{Axes, Axis, LoadOptions};
use viewdex::pipeline::{build_index, BuildError, BuildOptions, Setting};
use viewdex::search::HnswParams;

use super::values::{BackendArg, DtypeArg, MetricArg, RendererArg};

/// Flags of `viewdex build-index`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The collection: ShapeNetCore v1/v2 layout or any folder tree of .obj/.gltf/.glb.
    pub dataset: PathBuf,
    /// Output index directory (created; must not already hold an index).
    #[arg(short, long, value_name = "INDEX")]
    pub output: PathBuf,
    /// Pose grid, e.g. `az=10,el=-20:60:10,theta=0,dist=3` (default: the paper's 10° grid).
    #[arg(long, value_name = "SPEC")]
    pub grid: Option<String>,
    /// Render size in pixels (default: the depth network's input size; must match it).
    #[arg(long, value_name = "S")]
    pub size: Option<u32>,
    /// Crop-framing margin, as a fraction of the image side on each edge.
    #[arg(long, value_name = "M", default_value_t = 0.05)]
    pub margin: f64,
    /// Which renderer draws the depth images.
    #[arg(long, value_enum, default_value_t = RendererArg::Auto)]
    pub renderer: RendererArg,
    /// Folder with the networks (`depth.onnx` and its model card `depth.json`);
    /// default as for `query` (README, "Install").
    #[arg(long, value_name = "DIR")]
    pub model_dir: Option<PathBuf>,
    /// The depth network itself (overrides --model-dir); its card is the .json beside it.
    #[arg(long, value_name = "FILE")]
    pub depth_model: Option<PathBuf>,
    /// Inference engine: ONNX Runtime when found, else pure-Rust tract.
    #[arg(long, value_enum, default_value_t = BackendArg::Auto)]
    pub backend: BackendArg,
    /// Also build an HNSW graph in every shard.
    #[arg(long)]
    pub hnsw: bool,
    /// HNSW links per node (upper levels; level 0 gets 2·M).
    #[arg(long, value_name = "M", default_value_t = 16,
          value_parser = clap::value_parser!(u32).range(2..=viewdex::index::writer::MAX_HNSW_M as i64))]
    pub m: u32,
    /// HNSW candidate list size while building.
    #[arg(long, value_name = "N", default_value_t = 200,
          value_parser = clap::value_parser!(u32).range(1..=100_000))]
    pub ef_construction: u32,
    /// Only these categories (names or synset ids), comma-separated.
    #[arg(long, value_delimiter = ',')]
    pub categories: Vec<String>,
    /// ShapeNet taxonomy.json to name extra synsets.
    #[arg(long, value_name = "FILE")]
    pub taxonomy: Option<PathBuf>,
    /// Source up axis (+x,-x,+y,-y,+z,-z); ShapeNet's is +y.
    #[arg(long, default_value = "+y", allow_hyphen_values = true)]
    pub up: String,
    /// Source front axis; ShapeNet's is -z.
    #[arg(long, default_value = "-z", allow_hyphen_values = true)]
    pub front: String,
    /// Continue an interrupted build in INDEX: finished models are not redone.
    #[arg(long)]
    pub resume: bool,
    /// Index only the models INDEX lacks (by id) into a new segment, leaving
    /// its files as they are; models whose source file changed are reported.
    /// Rerun the same command to continue a killed add.
    #[arg(long, conflicts_with = "resume")]
    pub add: bool,
    /// With --add: also replace the changed models (the new version goes
    /// into the new segment; the old row is no longer searched).
    #[arg(long, requires = "add")]
    pub replace_changed: bool,
    /// Build only partition I of N (0-based) of the collection: the models
    /// with crc32(id) mod N = I. Merge the N indexes with `viewdex merge`.
    #[arg(long, value_name = "I/N")]
    pub partition: Option<viewdex::pipeline::Partition>,
    /// Worker threads (0 = all cores).
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub threads: usize,
    /// Depth views per inference batch.
    #[arg(long, value_name = "N", default_value_t = 108)]
    pub batch: usize,
    /// Stored element type: f32, f16, i8-row, i8-shard.
    #[arg(long, value_enum, default_value = "f32")]
    pub dtype: DtypeArg,
    /// Distance: l2 or cosine.
    #[arg(long, value_enum, default_value = "l2")]
    pub metric: MetricArg,
    /// Leave out the per-view silhouettes (128 bytes per view) that `query
    /// --verify` and pose refinement compare against.
    #[arg(long)]
    pub no_silhouettes: bool,
    /// Stop after writing N models (the build stays resumable); for testing resume.
    #[arg(long, value_name = "N", hide = true)]
    pub stop_after: Option<usize>,
    /// Models per fsync batch of the build journal (default 256; fewer =
    /// less redone after a kill); for the kill sweep.
    #[arg(long, value_name = "N", hide = true, value_parser = super::bounded::<1, 1_000_000>)]
    pub sync_every: Option<usize>,
}

pub fn run(a: Args) -> Result<i32> {
    let threads = if a.threads == 0 {
        std::thread::available_parallelism().map_or(1, |n| n.get())
    } else {
        a.threads
    };
    // Ignore the error if a pool already exists (library users may set one up).
    let _ = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build_global();
    let grid = match &a.grid {
        Some(s) => s
            .parse::<GridSpec>()
            .with_context(|| format!("--grid {s}"))?,
        None => GridSpec::default(),
    };
    let up: Axis = a.up.parse().context("--up")?;
    let front: Axis = a.front.parse().context("--front")?;
    let axes = Axes::new(up, front).context("--up/--front")?;
    let dtype: Dtype = a.dtype.into();
    let metric: Metric = a.metric.into();
    if !(0.0..0.5).contains(&a.margin) {
        bail!("--margin {} must be in [0, 0.5)", a.margin);
    }
    let depth_model =
        super::network::depth_network(a.depth_model.as_deref(), a.model_dir.as_deref())?;
    // The index records each model's source path as discovery found it:
    // from an absolute collection path, so that re-ranking, refinement and
    // overlays find the models from any working directory, not only the
    // build's.
    let dataset = std::path::absolute(&a.dataset)
        .with_context(|| format!("resolving the collection path {}", a.dataset.display()))?;
    let opts = BuildOptions {
        dataset: dataset.clone(),
        out: a.output.clone(),
        grid,
        size: a.size,
        margin: a.margin,
        depth_model,
        backend: a.backend.into(),
        hnsw: a.hnsw.then_some(HnswParams {
            m: a.m,
            ef_construction: a.ef_construction,
            seed: 42,
        }),
        discover: DiscoverOptions {
            taxonomy: a.taxonomy.clone(),
            categories: a.categories.clone(),
        },
        load: LoadOptions {
            axes,
            root: Some(dataset),
            ..Default::default()
        },
        resume: a.resume,
        threads,
        batch: a.batch.max(1),
        dtype,
        metric,
        stop_after: a.stop_after,
        sync_every: a.sync_every,
        silhouettes: !a.no_silhouettes,
        partition: a.partition,
        only_ids: None,
    };
    // Re-running a finished job's resume command is a no-op, not an error (a
    // batch script that resumes until done can always end with a success).
    if let Some((models, viewpoints)) =
        viewdex::pipeline::finished_index(&opts).map_err(in_flags)?
    {
        println!(
            "nothing to resume: {} already holds a complete index ({models} models, {viewpoints} viewpoints); remove it to rebuild",
            a.output.display()
        );
        return Ok(0);
    }
    let renderer = super::render::make_renderer(a.renderer.into(), true)?;
    if a.add {
        return add(&a, &opts, renderer.as_ref());
    }
    let tty = std::io::stderr().is_terminal();
    let bar = indicatif::ProgressBar::hidden();
    if tty {
        bar.set_draw_target(indicatif::ProgressDrawTarget::stderr());
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{bar:40} {pos}/{len} models  {msg}  eta {eta}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
    }
    let last_log = Mutex::new(Instant::now());
    let progress = |done: usize, total: usize, vps: f64| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
        bar.set_message(format!("{vps:.0} views/s"));
        if !tty {
            let mut last = last_log.lock().unwrap_or_else(|e| e.into_inner());
            if last.elapsed().as_secs_f64() >= 5.0 || done == total {
                *last = Instant::now();
                log::info!("{done}/{total} models, {vps:.0} views/s");
            }
        }
    };
    let report = build_index(&opts, renderer.as_ref(), &progress)
        .map_err(in_flags)
        .with_context(|| {
            format!(
                "building {} from {}",
                a.output.display(),
                a.dataset.display()
            )
        })?;
    bar.finish_and_clear();
    println!(
        "{} {}: {} models indexed ({} resumed, {} this run, {} skipped), {} viewpoints at {} px",
        if report.complete {
            "built"
        } else {
            "partial build (resume with --resume)"
        },
        report.index.display(),
        report.models_indexed,
        report.models_resumed,
        report.models_this_run,
        report.skipped.len(),
        report.viewpoints,
        report.render_size
    );
    println!(
        "  {:.0} views/s end to end (render {:.0}/s, embed {:.0}/s), {:.1} s, peak memory {:.0} MB; renderer {}, backend {}",
        report.views_per_s,
        report.render_views_per_s,
        report.embed_views_per_s,
        report.wall_seconds,
        report.peak_rss_mb,
        report.renderer,
        report.backend
    );
    println!("  {}", viewdex::pipeline::report::cpu_line(&report.cpu));
    if let Some(p) = &report.projection {
        println!("  {}", viewdex::pipeline::report::projection_line(p));
    }
    for s in &report.skipped {
        println!("  skipped {}: {}", s.id, s.reason);
    }
    println!(
        "  report: {}",
        report.index.join("build-report.json").display()
    );
    Ok(0)
}

/// `build-index --add`: the new segment, and what was found in the collection.
fn add(a: &Args, opts: &BuildOptions, renderer: &dyn viewdex::render::Renderer) -> Result<i32> {
    let last_log = Mutex::new(Instant::now());
    let progress = |done: usize, total: usize, vps: f64| {
        let mut last = last_log.lock().unwrap_or_else(|e| e.into_inner());
        if last.elapsed().as_secs_f64() >= 5.0 || done == total {
            *last = Instant::now();
            log::info!("{done}/{total} models, {vps:.0} views/s");
        }
    };
    let r = viewdex::pipeline::add::add_to_index(opts, a.replace_changed, renderer, &progress)
        .map_err(in_flags)
        .with_context(|| format!("adding {} to {}", a.dataset.display(), a.output.display()))?;
    match (&r.segment, &r.build) {
        (None, Some(b)) => println!(
            "built {}: {} models indexed ({} skipped); there was no index to add to",
            a.output.display(),
            b.models_indexed,
            b.skipped.len()
        ),
        (None, None) => println!(
            "nothing to add to {}: {} models already indexed{}",
            a.output.display(),
            r.unchanged + r.unknown + r.changed.len(),
            if r.changed.is_empty() {
                String::new()
            } else {
                format!(
                    ", {} changed (pass --replace-changed to replace them)",
                    r.changed.len()
                )
            }
        ),
        (Some(seg), b) => {
            let complete = b.as_ref().is_none_or(|b| b.complete);
            println!(
                "{} {}/{seg}: {} models added{}; {} already indexed",
                if complete {
                    "added segment"
                } else {
                    "partial segment (rerun the same command to continue)"
                },
                a.output.display(),
                r.added,
                if r.replaced {
                    format!(", {} changed models replaced", r.changed.len())
                } else {
                    String::new()
                },
                r.unchanged + r.unknown
            );
            if let Some(b) = b {
                for s in &b.skipped {
                    println!("  skipped {}: {}", s.id, s.reason);
                }
            }
        }
    }
    if !r.replaced {
        for c in &r.changed {
            println!(
                "  changed {} ({}): not replaced (pass --replace-changed)",
                c.id, c.path
            );
        }
    }
    if r.unknown > 0 {
        println!(
            "  {} indexed models could not be compared: the index records no source sums (built before they were)",
            r.unknown
        );
    }
    Ok(0)
}

/// A build error in this command's words: the settings a resume must keep,
/// the render size and the resume that redoes changed raw rows named by
/// their flags.
fn in_flags(e: BuildError) -> anyhow::Error {
    let flag = |s: Setting| match s {
        Setting::SourceAxes => "source axes (--up/--front)",
        Setting::Silhouettes => "silhouettes (--no-silhouettes)",
        Setting::Dtype => "--dtype",
        Setting::Metric => "--metric",
        s => s.name(),
    };
    let hnsw = |h: Option<HnswParams>| match h {
        None => "exact only".to_string(),
        Some(h) => format!("--hnsw --m {} --ef-construction {}", h.m, h.ef_construction),
    };
    match e {
        BuildError::Size { path, size, input } => anyhow::anyhow!(
            "{}: --size {size} differs from the network's input size {input}",
            path.display()
        ),
        BuildError::ResumeDiffers {
            path,
            finished,
            differs,
        } => {
            let d = differs.into_iter().map(flag).collect::<Vec<_>>().join(", ");
            if finished {
                anyhow::anyhow!(
                    "{}: --resume: a finished index built with another {d}; remove it to rebuild",
                    path.display()
                )
            } else {
                anyhow::anyhow!(
                    "{}: --resume with another {d} than the interrupted build",
                    path.display()
                )
            }
        }
        BuildError::AddDiffers { path, differs } => {
            let d = differs.into_iter().map(flag).collect::<Vec<_>>().join(", ");
            anyhow::anyhow!(
                "{}: --add with another {d} than the index was built with (an index's segments share its settings)",
                path.display()
            )
        }
        BuildError::AddHnsw { path, index, asked } => anyhow::anyhow!(
            "{}: --add with other HNSW settings than the index's ({}; asked: {})",
            path.display(),
            hnsw(index),
            hnsw(asked)
        ),
        BuildError::ResumeHnsw {
            path,
            planned,
            asked,
        } => anyhow::anyhow!(
            "{}: --resume with other HNSW settings than the interrupted build ({}; asked: {})",
            path.display(),
            hnsw(planned),
            hnsw(asked)
        ),
        BuildError::Index(IndexError::RawRowsChanged {
            path,
            rows,
            first_row,
            model,
        }) => anyhow::anyhow!(
            "{}: checksum mismatch in {rows} raw rows (first: row {first_row}, model {model}); run build-index --resume to redo them",
            path.display()
        ),
        e => e.into(),
    }
}
