//! `build-index`: discover → load → render the pose grid → embed → write,
//! as three overlapping stages joined by bounded queues.
//!
//! ```text
//!  render thread ──(≤2 models of depth images)──► embed thread ──(≤2 models of descriptors)──► writer (caller's thread)
//!  load + frame + Renderer::depth                 ModelCard::encode_depth + OnnxModel::run        IndexWriter::put / skip
//! ```
//!
//! Memory is bounded by the queue depths (a few models' renders), not by the
//! collection. A pre-pass loads every model once (in parallel, like
//! `viewdex scan`) to learn its box dimensions, which the model table needs
//! before the first row is written; models that fail to load are skipped
//! there with their problem. Resume goes through `IndexWriter::resume`: the
//! writer's journal says which rows are durable, and only the others are
//! rendered again.

pub mod add;
pub mod report;
pub mod reuse;

use std::path::{Path, PathBuf};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender};
use std::time::{Duration, Instant};

use rayon::prelude::*;
use serde::Serialize;

use crate::camera::GridSpec;
use crate::dataset::{self, DiscoverOptions};
use crate::embed::card::ModelCard;
use crate::embed::{BackendChoice, EmbedError, OnnxModel};
use crate::index::sources::SourceSum;
use crate::index::{Dtype, EmbeddingId, IndexError, IndexParams, IndexWriter, Metric, ModelEntry};
use crate::mesh::LoadOptions;
use crate::render::{framing, DepthImage, Renderer};
use crate::search::HnswParams;
use crate::stats::{peak_rss_mb, rss_mb};

/// Why a build could not run (a bad *model* is never one of these: it is skipped).
#[derive(Debug, thiserror::Error)]
pub enum BuildError {
    #[error(transparent)]
    Dataset(#[from] dataset::DatasetError),
    #[error(transparent)]
    Index(#[from] IndexError),
    #[error(transparent)]
    Embed(#[from] EmbedError),
    #[error("{path}: {message}")]
    Config { path: PathBuf, message: String },
    /// The render size asked for is not the depth network's input size.
    #[error("{path}: render size {size} differs from the network's input size {input}")]
    Size {
        path: PathBuf,
        size: u32,
        input: u32,
    },
    /// A resume whose settings differ from the index's (a `finished` one, or
    /// an interrupted build).
    #[error("{path}: {}", resume_differs(*finished, &differs.iter().map(|s| s.name()).collect::<Vec<_>>().join(", ")))]
    ResumeDiffers {
        path: PathBuf,
        finished: bool,
        differs: Vec<Setting>,
    },
    /// A resume asking for other HNSW graphs than the interrupted build planned.
    #[error("{path}: resuming with other HNSW settings than the interrupted build ({}; asked: {})", describe_hnsw(*planned), describe_hnsw(*asked))]
    ResumeHnsw {
        path: PathBuf,
        planned: Option<HnswParams>,
        asked: Option<HnswParams>,
    },
    /// `--add` to an index built with other settings.
    #[error("{path}: adding to an index built with another {}", differs.iter().map(|s| s.name()).collect::<Vec<_>>().join(", "))]
    AddDiffers {
        path: PathBuf,
        differs: Vec<Setting>,
    },
    /// `--add` with other HNSW settings than the index's.
    #[error("{path}: adding with other HNSW settings than the index's ({}; asked: {})", describe_hnsw(*index), describe_hnsw(*asked))]
    AddHnsw {
        path: PathBuf,
        index: Option<HnswParams>,
        asked: Option<HnswParams>,
    },
    #[error("{0}")]
    Pipeline(String),
}

pub use crate::index::manifest::Setting;

/// The message of [`BuildError::ResumeDiffers`] for the settings `d`.
fn resume_differs(finished: bool, d: &str) -> String {
    if finished {
        format!("resuming a finished index built with another {d}; remove it to rebuild")
    } else {
        format!("resuming with another {d} than the interrupted build")
    }
}

/// Everything `build-index` needs.
#[derive(Clone, Debug)]
pub struct BuildOptions {
    pub dataset: PathBuf,
    pub out: PathBuf,
    pub grid: GridSpec,
    /// Render size; `None` = the depth network's input size.
    pub size: Option<u32>,
    pub margin: f64,
    /// The depth network; its model card is the `.json` beside it.
    pub depth_model: PathBuf,
    pub backend: BackendChoice,
    pub hnsw: Option<HnswParams>,
    pub discover: DiscoverOptions,
    pub load: LoadOptions,
    pub resume: bool,
    pub threads: usize,
    /// Views per inference batch.
    pub batch: usize,
    pub dtype: Dtype,
    pub metric: Metric,
    /// Stop after this many models have been written (for tests of resume).
    pub stop_after: Option<usize>,
    /// Rows per journal fsync batch (`IndexWriter::set_sync_every`); `None`:
    /// the writer's default.
    pub sync_every: Option<usize>,
    /// Store each view's silhouette (`silhouettes.vdx`) for verification.
    pub silhouettes: bool,
    /// Only the models of one partition of the collection (`--partition I/N`).
    pub partition: Option<Partition>,
    /// Only the models with these ids (`build-index --add` builds a segment
    /// of the models an index lacks); `None`: every model.
    pub only_ids: Option<std::collections::HashSet<String>>,
}

/// Partition `index` of `count` (0-based): the models whose id hashes to it,
/// `crc32(id) mod count = index` (CRC-32 as in `index-format.md` §2, over
/// the id's UTF-8 bytes). Stable across machines, runs and collection
/// changes: a model's partition depends on its id alone.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Partition {
    pub index: u32,
    pub count: u32,
}

impl Partition {
    /// Whether model `id` belongs to this partition.
    pub fn holds(&self, id: &str) -> bool {
        crc32fast::hash(id.as_bytes()) % self.count.max(1) == self.index
    }
}

impl std::str::FromStr for Partition {
    type Err = String;
    /// `I/N` with `0 ≤ I < N`.
    fn from_str(s: &str) -> Result<Self, String> {
        let (i, n) = s
            .split_once('/')
            .ok_or_else(|| format!("{s:?} is not I/N (e.g. 0/4)"))?;
        let index: u32 = i
            .trim()
            .parse()
            .map_err(|_| format!("{i:?} is not a partition number"))?;
        let count: u32 = n
            .trim()
            .parse()
            .map_err(|_| format!("{n:?} is not a partition count"))?;
        if count == 0 || index >= count {
            return Err(format!("partition {index}/{count}: need 0 ≤ I < N"));
        }
        Ok(Partition { index, count })
    }
}

/// One model left out, and why.
#[derive(Clone, Debug, Serialize)]
pub struct SkippedReport {
    pub id: String,
    pub path: String,
    pub reason: String,
}

/// Seconds each stage was busy (stages overlap, so they can sum to more than the wall time).
#[derive(Clone, Debug, Default, Serialize)]
pub struct StageSeconds {
    pub discover: f64,
    pub prepass_load: f64,
    pub load_and_frame: f64,
    pub render: f64,
    pub embed: f64,
    pub write: f64,
    pub finish: f64,
}

/// The build report, written as `build-report.json` beside the index.
#[derive(Clone, Debug, Serialize)]
pub struct BuildReport {
    pub index: PathBuf,
    pub dataset: PathBuf,
    pub models_total: usize,
    pub models_indexed: u64,
    /// Rows already durable when this run started (resume).
    pub models_resumed: usize,
    /// Rows journaled done whose raw bytes had changed on disk (failed
    /// their checksum) at resume, redone by this run.
    pub rows_redone: usize,
    /// Models rendered and embedded by this run.
    pub models_this_run: usize,
    pub skipped: Vec<SkippedReport>,
    pub viewpoints: usize,
    pub render_size: u32,
    pub views_this_run: u64,
    pub wall_seconds: f64,
    /// End-to-end views/s of this run (rendering through writing).
    pub views_per_s: f64,
    pub render_views_per_s: f64,
    pub embed_views_per_s: f64,
    pub stage_seconds: StageSeconds,
    pub renderer: String,
    pub backend: String,
    pub threads: usize,
    pub peak_rss_mb: f64,
    /// (models done this run, resident MB) about every 5 % of the run: flat
    /// when memory does not grow with the collection.
    pub rss_trace_mb: Vec<(usize, f64)>,
    pub bytes_on_disk: u64,
    /// False when the run stopped early (`stop_after`): resume it.
    pub complete: bool,
    /// CPU seconds and cores used, per stage and in all (`report::cpu_use`).
    pub cpu: report::CpuUse,
    /// A ShapeNetCore v2-size build (52,472 models × this run's viewpoints)
    /// at this run's measured rates on this machine: a projection, not a
    /// measurement (`report::project`); `None` when this run embedded no view.
    pub projection: Option<report::Projection>,
}

/// Progress callback: (models done, models to do, views/s so far).
pub type Progress<'a> = &'a (dyn Fn(usize, usize, f64) + Sync);

/// The packed silhouettes of one model's views, viewpoint order (an empty
/// render, e.g. a degenerate view, stores an empty silhouette).
fn silhouettes_of(views: &[DepthImage]) -> Vec<u8> {
    let mut out = Vec::with_capacity(views.len() * crate::silhouette::BYTES);
    for v in views {
        let b = crate::silhouette::from_depth(v).unwrap_or([0; crate::silhouette::WORDS]);
        out.extend_from_slice(&crate::silhouette::to_bytes(&b));
    }
    out
}

enum Rendered {
    Ok { row: u32, views: Vec<DepthImage> },
    Failed { row: u32, reason: String },
}

enum Embedded {
    Ok {
        row: u32,
        descriptors: Vec<f32>,
        silhouettes: Option<Vec<u8>>,
    },
    Failed {
        row: u32,
        reason: String,
    },
}

/// The parameters a build with `opts` writes (and its depth network's card),
/// after checking the card against the options.
pub(crate) fn index_params(opts: &BuildOptions) -> Result<(ModelCard, IndexParams), BuildError> {
    let card_file = ModelCard::path_for(&opts.depth_model);
    let card = ModelCard::load(&card_file)?;
    if card.channels != "depth" {
        return Err(BuildError::Config {
            path: card_file,
            message: format!(
                "model card says channels {:?}; build-index needs a depth network",
                card.channels
            ),
        });
    }
    let size = opts.size.unwrap_or(card.input_size);
    if size != card.input_size {
        return Err(BuildError::Size {
            path: card_file,
            size,
            input: card.input_size,
        });
    }
    let params = IndexParams {
        grid: opts.grid,
        render_size: size,
        framing_margin: opts.margin as f32,
        embedding: EmbeddingId {
            name: opts
                .depth_model
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default(),
            checksum: crate::embed::file_checksum(&opts.depth_model)?,
        },
        dim: card.descriptor_dim as u32,
        dtype: opts.dtype,
        metric: opts.metric,
        source_frame: (opts.load.axes != crate::mesh::Axes::SHAPENET).then_some(opts.load.axes),
        silhouette_side: opts.silhouettes.then_some(crate::silhouette::SIDE as u32),
    };

    Ok((card, params))
}

fn describe_hnsw(h: Option<HnswParams>) -> String {
    match h {
        None => "exact only".into(),
        Some(h) => format!("HNSW m {} ef-construction {}", h.m, h.ef_construction),
    }
}

/// Refuses a resume (of a `finished` or an interrupted build) whose settings
/// `want` differ from the parameters `had` the index was built with; the error
/// names the differing settings.
fn refuse_differences(
    opts: &BuildOptions,
    had: &IndexParams,
    want: &IndexParams,
    finished: bool,
) -> Result<(), BuildError> {
    let differs = had.differing(want);
    if differs.is_empty() {
        return Ok(());
    }
    Err(BuildError::ResumeDiffers {
        path: opts.out.clone(),
        finished,
        differs,
    })
}

/// With `resume`, an index in `opts.out` that is already finished: its model
/// and viewpoint counts if `opts` would have built it the same way (nothing to
/// do), an error naming what differs if not; `None` when there is no finished
/// index there (build or resume as usual).
pub fn finished_index(opts: &BuildOptions) -> Result<Option<(u64, u32)>, BuildError> {
    if !opts.resume
        || !opts
            .out
            .join(crate::index::manifest::MANIFEST_FILE)
            .is_file()
        || opts.out.join(crate::index::writer::BUILD_DIR).exists()
    {
        return Ok(None);
    }
    let index = crate::index::Index::open(&opts.out)?;
    let (_, want) = index_params(opts)?;
    refuse_differences(opts, &index.manifest.params, &want, true)?;
    Ok(Some((index.n_models(), index.manifest.n_viewpoints)))
}

/// Runs a whole build (or the rest of one, with `resume`).
pub fn build_index(
    opts: &BuildOptions,
    renderer: &dyn Renderer,
    progress: Progress<'_>,
) -> Result<BuildReport, BuildError> {
    let started = Instant::now();
    let cpu_started = report::process_cpu_s();
    let mut stages = StageSeconds::default();
    let (card, params) = index_params(opts)?;
    let size = params.render_size;
    let net = OnnxModel::load(&opts.depth_model, opts.backend, opts.threads)?;

    let (mut writer, mut skipped) = open_writer(opts, params, &mut stages)?;
    if let Some(n) = opts.sync_every {
        writer.set_sync_every(n);
    }
    let plan = Plan::of(&writer, opts.stop_after);
    let ctx = StageContext {
        opts,
        renderer,
        card: &card,
        net: &net,
        size,
        n_views: opts.grid.len(),
        dim: card.descriptor_dim,
        keep_sil: writer.params().silhouette_side.is_some(),
    };
    let run = run_stages(&ctx, &plan, &mut writer, &mut skipped, progress)?;

    let complete = writer.pending_rows().is_empty();
    let (indexed, bytes) = if complete {
        let t = Instant::now();
        let summary = writer.finish(opts.hnsw)?;
        stages.finish = t.elapsed().as_secs_f64();
        (summary.n_models, summary.bytes)
    } else {
        ((plan.models.len() - writer.pending_rows().len()) as u64, 0)
    };
    stages.load_and_frame = run.frame_busy.as_secs_f64();
    stages.render = run.render_busy.as_secs_f64();
    stages.embed = run.embed_busy.as_secs_f64();
    stages.write = run.write_busy.as_secs_f64();
    let views_done = run.views_done;
    let wall_seconds = started.elapsed().as_secs_f64();
    let measured = report::Measured {
        viewpoints: ctx.n_views,
        views: views_done,
        stages_s: run.run_secs,
        load_and_frame_s: stages.load_and_frame,
        render_s: stages.render,
        embed_s: stages.embed,
        write_s: stages.write,
        prepass: (stages.prepass_load > 0.0).then_some((plan.models.len(), stages.prepass_load)),
    };
    let report = BuildReport {
        index: opts.out.clone(),
        dataset: opts.dataset.clone(),
        models_total: plan.models.len(),
        models_indexed: indexed,
        models_resumed: plan.resumed,
        rows_redone: plan.redone_rows,
        models_this_run: run.this_run,
        skipped,
        viewpoints: ctx.n_views,
        render_size: size,
        views_this_run: views_done,
        wall_seconds,
        views_per_s: views_done as f64 / run.run_secs.max(1e-9),
        render_views_per_s: views_done as f64 / stages.render.max(1e-9),
        embed_views_per_s: views_done as f64 / stages.embed.max(1e-9),
        stage_seconds: stages,
        renderer: renderer.name(),
        backend: net.backend().to_string(),
        threads: opts.threads,
        peak_rss_mb: peak_rss_mb(),
        rss_trace_mb: run.rss_trace,
        bytes_on_disk: bytes,
        complete,
        cpu: report::cpu_use(
            &run.cpu,
            report::process_cpu_s() - cpu_started,
            wall_seconds,
            run.run_secs,
        ),
        projection: report::project(&measured, report::SHAPENET_CORE_V2_MODELS),
    };
    write_report(opts, &report)?;
    Ok(report)
}

/// Writes `report` as `build-report.json` in the index folder (temp + rename).
fn write_report(opts: &BuildOptions, report: &BuildReport) -> Result<(), BuildError> {
    let path = opts.out.join("build-report.json");
    let json =
        serde_json::to_vec_pretty(report).map_err(|e| BuildError::Pipeline(e.to_string()))?;
    let tmp = opts.out.join(".build-report.json.tmp");
    std::fs::write(&tmp, json)
        .and_then(|_| std::fs::rename(&tmp, &path))
        .map_err(|e| BuildError::Config {
            path: path.clone(),
            message: format!("cannot write build report: {e}"),
        })
}

/// The build's writer: resumed when `opts` resumes an interrupted build,
/// else created after the pre-pass; with the models the pre-pass skipped.
fn open_writer(
    opts: &BuildOptions,
    params: IndexParams,
    stages: &mut StageSeconds,
) -> Result<(IndexWriter, Vec<SkippedReport>), BuildError> {
    let t = Instant::now();
    let resuming = opts.resume && opts.out.join(crate::index::writer::BUILD_DIR).exists();
    if resuming {
        let w = resume_writer(opts, &params)?;
        stages.discover = t.elapsed().as_secs_f64();
        Ok((w, Vec::new()))
    } else {
        create_writer(opts, params, t, stages)
    }
}

/// Reopens the interrupted build in `opts.out`, refusing other settings
/// (`params`, the HNSW graphs) than it was started with.
fn resume_writer(opts: &BuildOptions, params: &IndexParams) -> Result<IndexWriter, BuildError> {
    let w = IndexWriter::resume(&opts.out)?;
    refuse_differences(opts, w.params(), params, false)?;
    if let Some(planned) = w.planned_hnsw() {
        if planned != opts.hnsw {
            return Err(BuildError::ResumeHnsw {
                path: opts.out.clone(),
                planned,
                asked: opts.hnsw,
            });
        }
    }
    Ok(w)
}

/// A discovered model and the pre-pass's verdict on it: its box dimensions,
/// or why it cannot be loaded.
type Prepassed = (dataset::DiscoveredModel, Result<[f32; 3], String>);

/// Loads every model once, in parallel, for its box dimensions; the result
/// is in the writer's row order (grouped by category, stably, exactly as
/// [`IndexWriter::create_planned`] orders rows), so item `i` is row `i`.
fn prepass(models: Vec<dataset::DiscoveredModel>, load: &LoadOptions) -> Vec<Prepassed> {
    let mut loaded: Vec<Prepassed> = models
        .into_par_iter()
        .map(|e| {
            let r = dataset::scan::load_entry(&e, load)
                .map(|m| m.dims)
                .map_err(|p| p.to_string());
            (e, r)
        })
        .collect();
    loaded.sort_by(|a, b| a.0.category.cmp(&b.0.category));
    loaded
}

/// Discovers the collection, runs the pre-pass and creates the writer (its
/// clock `discover_started`), journaling the models that failed to load as
/// skipped.
fn create_writer(
    opts: &BuildOptions,
    params: IndexParams,
    discover_started: Instant,
    stages: &mut StageSeconds,
) -> Result<(IndexWriter, Vec<SkippedReport>), BuildError> {
    let mut found = dataset::discover(&opts.dataset, &opts.discover)?;
    found.models.retain(|m| {
        opts.partition.is_none_or(|p| p.holds(&m.id))
            && opts.only_ids.as_ref().is_none_or(|ids| ids.contains(&m.id))
    });
    stages.discover = discover_started.elapsed().as_secs_f64();
    let t = Instant::now();
    let loaded = prepass(found.models, &opts.load);
    stages.prepass_load = t.elapsed().as_secs_f64();
    // Each source file's sum (read once more, in parallel), so a later
    // `build-index --add` can tell changed models from unchanged ones.
    let entries: Vec<ModelEntry> = loaded
        .par_iter()
        .map(|(e, r)| ModelEntry {
            id: e.id.clone(),
            category: e.category.clone(),
            source_path: e.path.to_string_lossy().into_owned(),
            box_dims: *r.as_ref().unwrap_or(&[0.0; 3]),
            source_sum: r
                .is_ok()
                .then(|| SourceSum::of_file(&e.path).ok())
                .flatten(),
        })
        .collect();
    let mut w = IndexWriter::create_planned(&opts.out, params, entries, Some(opts.hnsw))?;
    let mut skipped = Vec::new();
    // Row `i` is `loaded[i]` (see `prepass`).
    for (row, (_, r)) in loaded.iter().enumerate() {
        let Err(why) = r else { continue };
        let m = &w.models()[row];
        skipped.push(SkippedReport {
            id: m.id.clone(),
            path: m.source_path.clone(),
            reason: why.clone(),
        });
        w.skip(row as u32, why)?;
    }
    w.commit()?;
    Ok((w, skipped))
}

/// What this run does, read off the open writer.
struct Plan {
    /// Every model, in row order.
    models: Vec<ModelEntry>,
    /// Source files as the creating run saw them, whatever this run's cwd.
    sources: Vec<PathBuf>,
    /// Rows journaled done that failed their checksum at resume.
    redone_rows: usize,
    /// Rows already durable when this run started.
    resumed: usize,
    /// Rows this run renders, embeds and writes.
    todo: Vec<u32>,
}

impl Plan {
    fn of(writer: &IndexWriter, stop_after: Option<usize>) -> Self {
        let models = writer.models().to_vec();
        let sources = (0..models.len() as u32)
            .map(|r| writer.source_path(r))
            .collect();
        let pending = writer.pending_rows();
        let resumed = models.len() - pending.len();
        let todo = match stop_after {
            Some(n) => pending.into_iter().take(n).collect(),
            None => pending,
        };
        Plan {
            models,
            sources,
            redone_rows: writer.redone_rows().len(),
            resumed,
            todo,
        }
    }
}

/// What the render and embed stages share.
struct StageContext<'a> {
    opts: &'a BuildOptions,
    renderer: &'a dyn Renderer,
    card: &'a ModelCard,
    net: &'a OnnxModel,
    /// Render size (= the network's input size).
    size: u32,
    n_views: usize,
    /// Descriptor dimension.
    dim: usize,
    /// Whether the index keeps silhouettes.
    keep_sil: bool,
}

/// What the stages of one run did.
struct RunStats {
    render_busy: Duration,
    frame_busy: Duration,
    embed_busy: Duration,
    write_busy: Duration,
    /// Models written or skipped by the stages.
    this_run: usize,
    views_done: u64,
    rss_trace: Vec<(usize, f64)>,
    /// Wall time from the stages' start to the last commit.
    run_secs: f64,
    /// CPU used by the stages' threads and the process meanwhile.
    cpu: report::StageCpu,
}

/// Runs the render and embed threads and the writer over `plan.todo`, then
/// commits what they wrote.
fn run_stages(
    ctx: &StageContext<'_>,
    plan: &Plan,
    writer: &mut IndexWriter,
    skipped: &mut Vec<SkippedReport>,
    progress: Progress<'_>,
) -> Result<RunStats, BuildError> {
    let run_started = Instant::now();
    let cpu = report::StageCpu::start();
    let write_cpu = report::thread_cpu_s();
    let (tx_r, rx_r) = sync_channel::<Rendered>(2);
    let (tx_e, rx_e) = sync_channel::<Embedded>(2);
    let mut run = RunStats {
        render_busy: Duration::ZERO,
        frame_busy: Duration::ZERO,
        embed_busy: Duration::ZERO,
        write_busy: Duration::ZERO,
        this_run: 0,
        views_done: 0,
        rss_trace: vec![(0usize, rss_mb())],
        run_secs: 0.0,
        cpu,
    };
    let result: Result<(), BuildError> = std::thread::scope(|s| {
        let render_busy = &mut run.render_busy;
        let frame_busy = &mut run.frame_busy;
        let embed_busy = &mut run.embed_busy;
        let (render_cpu, embed_cpu) = (&mut run.cpu.render_thread_s, &mut run.cpu.embed_thread_s);
        s.spawn(move || {
            report::on_thread_cpu(render_cpu, || {
                render_stage(ctx, plan, &tx_r, render_busy, frame_busy)
            })
        });
        s.spawn(move || {
            report::on_thread_cpu(embed_cpu, || embed_stage(ctx, rx_r, &tx_e, embed_busy))
        });
        let mut w = WriteStage {
            writer,
            skipped,
            models: &plan.models,
            n_views: ctx.n_views,
            todo: plan.todo.len(),
            trace_every: (plan.todo.len() / 20).max(1),
            run_started,
            progress,
            write_busy: &mut run.write_busy,
            this_run: &mut run.this_run,
            views_done: &mut run.views_done,
            rss_trace: &mut run.rss_trace,
        };
        for msg in rx_e {
            w.write(msg)?;
        }
        Ok(())
    });
    result?;
    let t = Instant::now();
    writer.commit()?;
    run.write_busy += t.elapsed();
    run.run_secs = run_started.elapsed().as_secs_f64();
    // This thread wrote (the loop above and the commit); the stages' own
    // threads have ended, so rayon's pool is idle for its reading.
    run.cpu.write_thread_s = report::thread_cpu_s() - write_cpu;
    run.cpu.finish();
    Ok(run)
}

/// The render stage: loads, frames and renders each row of `plan.todo` in
/// turn, sending the views (or why there are none) to the embed stage.
fn render_stage(
    ctx: &StageContext<'_>,
    plan: &Plan,
    tx: &SyncSender<Rendered>,
    render_busy: &mut Duration,
    frame_busy: &mut Duration,
) {
    for &row in &plan.todo {
        let msg = render_model(
            ctx,
            row,
            &plan.models[row as usize],
            &plan.sources[row as usize],
            render_busy,
            frame_busy,
        );
        if tx.send(msg).is_err() {
            return;
        }
    }
}

/// Model `row` (`m`, its file `source`) loaded, framed on every viewpoint
/// and rendered.
fn render_model(
    ctx: &StageContext<'_>,
    row: u32,
    m: &ModelEntry,
    source: &Path,
    render_busy: &mut Duration,
    frame_busy: &mut Duration,
) -> Rendered {
    let opts = ctx.opts;
    let t = Instant::now();
    let model = match crate::mesh::load(source, &opts.load) {
        Err(e) => {
            return Rendered::Failed {
                row,
                reason: e.to_string(),
            }
        }
        Ok(model) => model,
    };
    let cams: Result<Vec<_>, _> = (0..ctx.n_views)
        .map(|v| {
            framing::frame_viewpoint(&model.mesh, &opts.grid.viewpoint(v), ctx.size, opts.margin)
        })
        .collect();
    *frame_busy += t.elapsed();
    let cams = match cams {
        Err(e) => {
            return Rendered::Failed {
                row,
                reason: format!("{}: framing: {e}", m.source_path),
            }
        }
        Ok(cams) => cams,
    };
    let t = Instant::now();
    let r = ctx.renderer.depth(&model.mesh, &cams);
    *render_busy += t.elapsed();
    match r {
        Ok(views) => Rendered::Ok { row, views },
        Err(e) => Rendered::Failed {
            row,
            reason: format!("{}: render: {e}", m.source_path),
        },
    }
}

/// The embed stage: each model's views through the depth network in
/// batches, sending the descriptors (and silhouettes) to the writer.
fn embed_stage(
    ctx: &StageContext<'_>,
    rx: Receiver<Rendered>,
    tx: &SyncSender<Embedded>,
    embed_busy: &mut Duration,
) {
    let s2 = ctx.size as usize * ctx.size as usize;
    let mut input = Vec::with_capacity(ctx.opts.batch * s2);
    for msg in rx {
        let out = match msg {
            Rendered::Failed { row, reason } => Embedded::Failed { row, reason },
            Rendered::Ok { row, views } => {
                let t = Instant::now();
                let r = embed_views(ctx, &views, &mut input);
                *embed_busy += t.elapsed();
                match r {
                    Ok(descriptors) => Embedded::Ok {
                        row,
                        descriptors,
                        silhouettes: ctx.keep_sil.then(|| silhouettes_of(&views)),
                    },
                    Err(reason) => Embedded::Failed { row, reason },
                }
            }
        };
        if tx.send(out).is_err() {
            return;
        }
    }
}

/// The descriptors of one model's `views`, batch by batch through `input`,
/// or why the network gave none.
fn embed_views(
    ctx: &StageContext<'_>,
    views: &[DepthImage],
    input: &mut Vec<f32>,
) -> Result<Vec<f32>, String> {
    let (size, dim) = (ctx.size as usize, ctx.dim);
    let mut descriptors = Vec::with_capacity(views.len() * dim);
    for chunk in views.chunks(ctx.opts.batch.max(1)) {
        input.clear();
        for v in chunk {
            ctx.card.encode_depth(v, input);
        }
        match ctx.net.depth_descriptors(input, chunk.len(), size, dim) {
            Ok(d) => descriptors.extend_from_slice(&d),
            Err(EmbedError::Descriptors { got, n, .. }) => {
                return Err(format!(
                    "network returned {got} values for {n} views of dim {dim}"
                ))
            }
            Err(e) => return Err(e.to_string()),
        }
    }
    Ok(descriptors)
}

/// The writer stage (on the caller's thread) and its counters.
struct WriteStage<'a, 'p> {
    writer: &'a mut IndexWriter,
    skipped: &'a mut Vec<SkippedReport>,
    models: &'a [ModelEntry],
    n_views: usize,
    /// Rows this run writes.
    todo: usize,
    /// Models between two samples of the resident memory.
    trace_every: usize,
    run_started: Instant,
    progress: Progress<'p>,
    write_busy: &'a mut Duration,
    this_run: &'a mut usize,
    views_done: &'a mut u64,
    rss_trace: &'a mut Vec<(usize, f64)>,
}

impl WriteStage<'_, '_> {
    /// Writes (or skips) one model and reports progress.
    fn write(&mut self, msg: Embedded) -> Result<(), BuildError> {
        let t = Instant::now();
        match msg {
            Embedded::Ok {
                row,
                descriptors,
                silhouettes,
            } => {
                self.writer
                    .put_views(row, &descriptors, silhouettes.as_deref())?;
                *self.views_done += self.n_views as u64;
            }
            Embedded::Failed { row, reason } => {
                let m = &self.models[row as usize];
                self.skipped.push(SkippedReport {
                    id: m.id.clone(),
                    path: m.source_path.clone(),
                    reason: reason.clone(),
                });
                self.writer.skip(row, &reason)?;
            }
        }
        *self.write_busy += t.elapsed();
        *self.this_run += 1;
        let done = *self.this_run;
        if done.is_multiple_of(self.trace_every) || done == self.todo {
            self.rss_trace.push((done, rss_mb()));
        }
        let secs = self.run_started.elapsed().as_secs_f64().max(1e-9);
        (self.progress)(done, self.todo, *self.views_done as f64 / secs);
        Ok(())
    }
}
