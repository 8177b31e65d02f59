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

pub mod reuse;

use std::path::PathBuf;
use std::sync::mpsc::sync_channel;
use std::time::{Duration, Instant};

use rayon::prelude::*;
use serde::Serialize;

use crate::camera::GridSpec;
use crate::dataset::{self, DiscoverOptions};
use crate::embed::card::ModelCard;
use crate::embed::{BackendChoice, EmbedError, OnnxModel};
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
    #[error("{0}")]
    Pipeline(String),
}

/// A build setting that a resume must keep.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Setting {
    Grid,
    Size,
    DepthNetwork,
    SourceAxes,
    Silhouettes,
    Margin,
    Dtype,
    Metric,
}

impl Setting {
    /// Its name in messages.
    pub fn name(self) -> &'static str {
        match self {
            Setting::Grid => "grid",
            Setting::Size => "size",
            Setting::DepthNetwork => "depth network",
            Setting::SourceAxes => "source axes",
            Setting::Silhouettes => "silhouettes",
            Setting::Margin => "margin",
            Setting::Dtype => "dtype",
            Setting::Metric => "metric",
        }
    }
}

/// The message of [`BuildError::ResumeDiffers`] for the settings `d`.
fn resume_differs(finished: bool, d: &str) -> String {
    if finished {
        format!("resuming a finished index built with another {d}; remove it to rebuild")
    } else {
        format!("resuming with another {d} than the interrupted build")
    }
}

/// Everything `build-index` needs.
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
fn index_params(opts: &BuildOptions) -> Result<(ModelCard, IndexParams), BuildError> {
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
        source_frame: (opts.load.frame != crate::mesh::FrameSpec::SHAPENET)
            .then_some(opts.load.frame),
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
    let differs: Vec<Setting> = [
        (had.grid != want.grid, Setting::Grid),
        (had.render_size != want.render_size, Setting::Size),
        (
            had.dim != want.dim || had.embedding != want.embedding,
            Setting::DepthNetwork,
        ),
        (had.frame() != want.frame(), Setting::SourceAxes),
        (
            had.silhouette_side != want.silhouette_side,
            Setting::Silhouettes,
        ),
        (
            (had.framing_margin - want.framing_margin).abs() > 1e-6,
            Setting::Margin,
        ),
        (had.dtype != want.dtype, Setting::Dtype),
        (had.metric != want.metric, Setting::Metric),
    ]
    .into_iter()
    .filter_map(|(d, what)| d.then_some(what))
    .collect();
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
    Ok(Some((index.manifest.n_models, index.manifest.n_viewpoints)))
}

/// Runs a whole build (or the rest of one, with `resume`).
pub fn build_index(
    opts: &BuildOptions,
    renderer: &dyn Renderer,
    progress: Progress<'_>,
) -> Result<BuildReport, BuildError> {
    let started = Instant::now();
    let mut stages = StageSeconds::default();
    let (card, params) = index_params(opts)?;
    let size = params.render_size;
    let net = OnnxModel::load(&opts.depth_model, opts.backend, opts.threads)?;

    // The writer: resumed, or created after a pre-pass that learns box dimensions.
    let t = Instant::now();
    let resuming = opts.resume && opts.out.join(crate::index::writer::BUILD_DIR).exists();
    let mut skipped = Vec::new();
    let mut writer = if resuming {
        let w = IndexWriter::resume(&opts.out)?;
        refuse_differences(opts, w.params(), &params, false)?;
        if let Some(planned) = w.planned_hnsw() {
            if planned != opts.hnsw {
                return Err(BuildError::ResumeHnsw {
                    path: opts.out.clone(),
                    planned,
                    asked: opts.hnsw,
                });
            }
        }
        stages.discover = t.elapsed().as_secs_f64();
        w
    } else {
        let found = dataset::discover(&opts.dataset, &opts.discover)?;
        stages.discover = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let loaded: Vec<(dataset::ModelEntry, Result<[f32; 3], String>)> = found
            .models
            .into_par_iter()
            .map(|e| {
                let r = dataset::scan::load_entry(&e, &opts.load)
                    .map(|m| m.dims)
                    .map_err(|p| p.to_string());
                (e, r)
            })
            .collect();
        stages.prepass_load = t.elapsed().as_secs_f64();
        let entries: Vec<ModelEntry> = loaded
            .iter()
            .map(|(e, r)| ModelEntry {
                id: e.id.clone(),
                category: e.category.clone(),
                source_path: e.path.to_string_lossy().into_owned(),
                box_dims: *r.as_ref().unwrap_or(&[0.0; 3]),
            })
            .collect();
        let mut w =
            IndexWriter::create_planned(&opts.out, params.clone(), entries, Some(opts.hnsw))?;
        let failed: std::collections::HashMap<&str, &String> = loaded
            .iter()
            .filter_map(|(e, r)| {
                r.as_ref()
                    .err()
                    .map(|why| (e.path.to_str().unwrap_or(""), why))
            })
            .collect();
        let rows: Vec<(u32, String)> = w
            .models()
            .iter()
            .enumerate()
            .filter_map(|(i, m)| {
                failed
                    .get(m.source_path.as_str())
                    .map(|why| (i as u32, (*why).clone()))
            })
            .collect();
        for (row, why) in rows {
            let m = &w.models()[row as usize];
            skipped.push(SkippedReport {
                id: m.id.clone(),
                path: m.source_path.clone(),
                reason: why.clone(),
            });
            w.skip(row, &why)?;
        }
        w.commit()?;
        w
    };
    if let Some(n) = opts.sync_every {
        writer.set_sync_every(n);
    }
    let models: Vec<ModelEntry> = writer.models().to_vec();
    // Source files as the creating run saw them, whatever this run's cwd.
    let sources: Vec<PathBuf> = (0..models.len() as u32)
        .map(|r| writer.source_path(r))
        .collect();
    let redone_rows = writer.redone_rows().len();
    let pending = writer.pending_rows();
    let resumed = models.len() - pending.len();
    let todo: Vec<u32> = match opts.stop_after {
        Some(n) => pending.iter().copied().take(n).collect(),
        None => pending.clone(),
    };
    let n_views = opts.grid.len();
    let dim = card.descriptor_dim;
    let keep_sil = writer.params().silhouette_side.is_some();

    // Stage threads.
    let run_started = Instant::now();
    let (tx_r, rx_r) = sync_channel::<Rendered>(2);
    let (tx_e, rx_e) = sync_channel::<Embedded>(2);
    let mut render_busy = Duration::ZERO;
    let mut frame_busy = Duration::ZERO;
    let mut embed_busy = Duration::ZERO;
    let mut write_busy = Duration::ZERO;
    let mut this_run = 0usize;
    let mut views_done = 0u64;
    let mut rss_trace = vec![(0usize, rss_mb())];
    let trace_every = (todo.len() / 20).max(1);
    let result: Result<(), BuildError> = std::thread::scope(|s| {
        let todo = &todo;
        let models = &models;
        let sources = &sources;
        let render_busy = &mut render_busy;
        let frame_busy = &mut frame_busy;
        let embed_busy = &mut embed_busy;
        let card = &card;
        let net = &net;
        s.spawn(move || {
            for &row in todo {
                let m = &models[row as usize];
                let t = Instant::now();
                let loaded = crate::mesh::load(&sources[row as usize], &opts.load);
                let msg = match loaded {
                    Err(e) => Rendered::Failed {
                        row,
                        reason: e.to_string(),
                    },
                    Ok(model) => {
                        let cams: Result<Vec<_>, _> = (0..n_views)
                            .map(|v| {
                                framing::frame_viewpoint(
                                    &model.mesh,
                                    &opts.grid.viewpoint(v),
                                    size,
                                    opts.margin,
                                )
                            })
                            .collect();
                        *frame_busy += t.elapsed();
                        match cams {
                            Err(e) => Rendered::Failed {
                                row,
                                reason: format!("{}: framing: {e}", m.source_path),
                            },
                            Ok(cams) => {
                                let t = Instant::now();
                                let r = renderer.depth(&model.mesh, &cams);
                                *render_busy += t.elapsed();
                                match r {
                                    Ok(views) => Rendered::Ok { row, views },
                                    Err(e) => Rendered::Failed {
                                        row,
                                        reason: format!("{}: render: {e}", m.source_path),
                                    },
                                }
                            }
                        }
                    }
                };
                if tx_r.send(msg).is_err() {
                    return;
                }
            }
        });
        s.spawn(move || {
            let s2 = size as usize * size as usize;
            let mut input = Vec::with_capacity(opts.batch * s2);
            for msg in rx_r {
                let out = match msg {
                    Rendered::Failed { row, reason } => Embedded::Failed { row, reason },
                    Rendered::Ok { row, views } => {
                        let t = Instant::now();
                        let mut descriptors = Vec::with_capacity(views.len() * dim);
                        let mut err = None;
                        for chunk in views.chunks(opts.batch.max(1)) {
                            input.clear();
                            for v in chunk {
                                card.encode_depth(v, &mut input);
                            }
                            match net.depth_descriptors(&input, chunk.len(), size as usize, dim) {
                                Ok(d) => descriptors.extend_from_slice(&d),
                                Err(EmbedError::Descriptors { got, n, .. }) => {
                                    err = Some(format!(
                                        "network returned {got} values for {n} views of dim {dim}"
                                    ));
                                    break;
                                }
                                Err(e) => {
                                    err = Some(e.to_string());
                                    break;
                                }
                            }
                        }
                        *embed_busy += t.elapsed();
                        match err {
                            None => Embedded::Ok {
                                row,
                                descriptors,
                                silhouettes: keep_sil.then(|| silhouettes_of(&views)),
                            },
                            Some(reason) => Embedded::Failed { row, reason },
                        }
                    }
                };
                if tx_e.send(out).is_err() {
                    return;
                }
            }
        });
        for msg in rx_e {
            let t = Instant::now();
            match msg {
                Embedded::Ok {
                    row,
                    descriptors,
                    silhouettes,
                } => {
                    writer.put_views(row, &descriptors, silhouettes.as_deref())?;
                    views_done += n_views as u64;
                }
                Embedded::Failed { row, reason } => {
                    let m = &models[row as usize];
                    skipped.push(SkippedReport {
                        id: m.id.clone(),
                        path: m.source_path.clone(),
                        reason: reason.clone(),
                    });
                    writer.skip(row, &reason)?;
                }
            }
            write_busy += t.elapsed();
            this_run += 1;
            if this_run.is_multiple_of(trace_every) || this_run == todo.len() {
                rss_trace.push((this_run, rss_mb()));
            }
            let secs = run_started.elapsed().as_secs_f64().max(1e-9);
            progress(this_run, todo.len(), views_done as f64 / secs);
        }
        Ok(())
    });
    result?;
    let t = Instant::now();
    writer.commit()?;
    write_busy += t.elapsed();
    let run_secs = run_started.elapsed().as_secs_f64();

    let complete = writer.pending_rows().is_empty();
    let (indexed, bytes) = if complete {
        let t = Instant::now();
        let summary = writer.finish(opts.hnsw)?;
        stages.finish = t.elapsed().as_secs_f64();
        (summary.n_models, summary.bytes)
    } else {
        ((models.len() - writer.pending_rows().len()) as u64, 0)
    };
    stages.load_and_frame = frame_busy.as_secs_f64();
    stages.render = render_busy.as_secs_f64();
    stages.embed = embed_busy.as_secs_f64();
    stages.write = write_busy.as_secs_f64();
    let report = BuildReport {
        index: opts.out.clone(),
        dataset: opts.dataset.clone(),
        models_total: models.len(),
        models_indexed: indexed,
        models_resumed: resumed,
        rows_redone: redone_rows,
        models_this_run: this_run,
        skipped,
        viewpoints: n_views,
        render_size: size,
        views_this_run: views_done,
        wall_seconds: started.elapsed().as_secs_f64(),
        views_per_s: views_done as f64 / run_secs.max(1e-9),
        render_views_per_s: views_done as f64 / stages.render.max(1e-9),
        embed_views_per_s: views_done as f64 / stages.embed.max(1e-9),
        stage_seconds: stages,
        renderer: renderer.name(),
        backend: net.backend().to_string(),
        threads: opts.threads,
        peak_rss_mb: peak_rss_mb(),
        rss_trace_mb: rss_trace,
        bytes_on_disk: bytes,
        complete,
    };
    let path = opts.out.join("build-report.json");
    let json =
        serde_json::to_vec_pretty(&report).map_err(|e| BuildError::Pipeline(e.to_string()))?;
    let tmp = opts.out.join(".build-report.json.tmp");
    std::fs::write(&tmp, json)
        .and_then(|_| std::fs::rename(&tmp, &path))
        .map_err(|e| BuildError::Config {
            path: path.clone(),
            message: format!("cannot write build report: {e}"),
        })?;
    Ok(report)
}
