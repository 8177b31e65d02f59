//! `viewdex bench --e2e`: query latency per stage against index size, end to
//! end. For each size N it has the caller ([`Steps`]) generate a collection
//! of N models ([`Step::GenModels`]), build its index with the shipped depth
//! network ([`Step::BuildIndex`]) and write query crops of it
//! ([`Step::GenQueries`]), then runs every crop through the real query
//! path ([`crate::query::query`]: crop + pose network, PnP, grid lookup,
//! shard search) with the category given. Collections, indexes and crops are
//! kept under [`E2eConfig::out`] and reused by later runs.

use std::path::{Path, PathBuf};

use super::error::{other, BoxError, Context, RunError};
use crate::annotation::Annotations;
use crate::camera::GridLookup;
use crate::embed::BackendChoice;
use crate::index::{Index, Method};
use crate::pipeline::reuse::{self, Reuse};
use crate::pose::estimate::PoseNet;
use crate::query::{query, QueryOptions};
use crate::render::image_io;

/// What `bench --e2e` measures.
pub struct E2eConfig {
    pub sizes: Vec<usize>,
    pub queries: usize,
    pub model_dir: PathBuf,
    pub out: PathBuf,
    pub hnsw: bool,
    pub ef: usize,
    pub seed: u64,
    /// Also time silhouette verification of this many candidates (0 = off).
    pub verify: usize,
}

/// A piece of data the benchmark needs made.
#[derive(Clone, Copy, Debug)]
pub enum Step<'a> {
    /// A procedural collection of `per_category` models per category in `out`.
    GenModels {
        out: &'a Path,
        per_category: usize,
        seed: u64,
    },
    /// The index of `models` in `index`, with the networks in `model_dir`,
    /// resuming an interrupted build when `resume`, with HNSW graphs when
    /// `hnsw`.
    BuildIndex {
        models: &'a Path,
        index: &'a Path,
        model_dir: &'a Path,
        resume: bool,
        hnsw: bool,
    },
    /// `count` test-split query crops of `models` in `crops` (resuming a
    /// killed run, refusing changed settings).
    GenQueries {
        models: &'a Path,
        crops: &'a Path,
        count: usize,
        seed: u64,
    },
}

/// The caller, who makes the data (the CLI runs its own subcommands, which
/// users can rerun by hand).
pub trait Steps {
    /// Makes `step`'s data.
    fn run(&mut self, step: Step<'_>) -> Result<(), BoxError>;
    /// A stale index of ours was removed to be rebuilt; `why` completes
    /// "the index … ".
    fn rebuilding(&mut self, index: &Path, why: &str);
}

/// The `q`-quantile of `v` (sorted in place); every size times its queries.
fn pct(v: &mut [f64], q: f64) -> f64 {
    crate::stats::sorted_percentile(v, q).expect("timed queries")
}

/// One row of the table (and of `e2e.json`).
#[derive(Debug, Clone, serde::Serialize)]
pub struct E2eRow {
    pub models: u64,
    pub viewpoints: u32,
    pub vectors: u64,
    pub method: String,
    pub queries: usize,
    pub network_p50_ms: f64,
    pub pnp_p50_ms: f64,
    pub lookup_p50_ms: f64,
    pub search_p50_ms: f64,
    pub search_p99_ms: f64,
    pub verify_candidates: usize,
    pub verify_p50_ms: f64,
    pub verify_p99_ms: f64,
    pub total_p50_ms: f64,
    pub total_p99_ms: f64,
    pub top1_off: f64,
}

/// Runs the benchmark: one row per size and search method.
pub fn run(c: &E2eConfig, steps: &mut dyn Steps) -> Result<Vec<E2eRow>, RunError> {
    std::fs::create_dir_all(&c.out).context_with(|| format!("creating {}", c.out.display()))?;
    let pose_model = c.model_dir.join("pose.onnx");
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let net = PoseNet::load(&pose_model, BackendChoice::Auto, threads)
        .context_with(|| format!("loading {}", pose_model.display()))?;
    let mut rows = Vec::new();
    for &n in &c.sizes {
        let (index, crops) = prepare(c, n, steps)?;
        let idx = Index::open(&index).context_with(|| format!("opening {}", index.display()))?;
        // Check every data block now, so the timed queries are the steady
        // state a server sees, not the first search's one-off check.
        idx.check_data()
            .context_with(|| format!("checking {}", index.display()))?;
        let lookup = GridLookup::new(&idx.manifest.params.grid, 1)
            .context_with(|| format!("{}: grid", index.display()))?;
        let ann = Annotations::read(&crops, Some(c.queries))
            .context_with(|| format!("reading the queries of {}", crops.display()))?;
        let methods: Vec<Method> = if c.hnsw {
            vec![Method::Exact, Method::Hnsw { ef: c.ef }]
        } else {
            vec![Method::Exact]
        };
        for method in methods {
            rows.push(measure(c, &net, &idx, &lookup, &ann, method)?);
        }
    }
    Ok(rows)
}

/// Makes (or reuses) the collection, index and crops of size `n`; returns
/// the index and crop folders.
fn prepare(c: &E2eConfig, n: usize, steps: &mut dyn Steps) -> Result<(PathBuf, PathBuf), RunError> {
    let per = n.div_ceil(12).max(1);
    let models = c.out.join(format!("models-{per}"));
    let index = c
        .out
        .join(format!("index-{per}{}", if c.hnsw { "-hnsw" } else { "" }));
    let crops = c.out.join(format!("queries-{per}"));
    // A marker written after gen-models succeeded: a half-written
    // collection from a killed run is generated again, not reused.
    let done = models.join(".viewdex-bench-complete");
    if !done.is_file() {
        if models.exists() {
            std::fs::remove_dir_all(&models)
                .context_with(|| format!("removing the partial {}", models.display()))?;
        }
        steps
            .run(Step::GenModels {
                out: &models,
                per_category: per,
                seed: c.seed,
            })
            .map_err(RunError::Other)?;
        std::fs::write(&done, b"").context_with(|| format!("writing {}", done.display()))?;
    }
    let reusable =
        match reuse::reusable_index(&index, &c.model_dir.join("depth.onnx")).map_err(other)? {
            Reuse::Reusable => true,
            Reuse::Missing => false,
            Reuse::Removed { why } => {
                steps.rebuilding(&index, &why);
                false
            }
        };
    if !reusable {
        steps
            .run(Step::BuildIndex {
                models: &models,
                index: &index,
                model_dir: &c.model_dir,
                resume: index.exists(),
                hnsw: c.hnsw,
            })
            .map_err(RunError::Other)?;
        reuse::mark_own_index(&index).map_err(other)?;
    }
    // gen-queries resumes a killed run and refuses changed settings itself.
    steps
        .run(Step::GenQueries {
            models: &models,
            crops: &crops,
            count: c.queries,
            seed: c.seed + 1,
        })
        .map_err(RunError::Other)?;
    Ok((index, crops))
}

/// Runs every crop of `ann` through [`query`] with `method`: one row.
fn measure(
    c: &E2eConfig,
    net: &PoseNet,
    idx: &Index,
    lookup: &GridLookup,
    ann: &Annotations,
    method: Method,
) -> Result<E2eRow, RunError> {
    let (mut net_ms, mut pnp, mut look, mut search, mut total) =
        (vec![], vec![], vec![], vec![], vec![]);
    let mut ver = vec![];
    let verify = if c.verify > 0 && net.card.mask.is_some() && idx.has_silhouettes() {
        c.verify
    } else {
        0
    };
    let mut hits = 0usize;
    let mut count = 0usize;
    for (_, rec) in &ann.records {
        let img_path = ann.resolve(&rec.image);
        let img = image_io::read_rgb_png(&img_path)
            .context_with(|| format!("reading {}", img_path.display()))?;
        let opts = QueryOptions {
            k: 1,
            viewpoints: 1,
            method,
            category: Some(rec.category.clone()),
            // The crop's own camera, so that PnP sees the true one.
            intrinsics: rec.intrinsics(),
            rerank: 0,
            verify: crate::verify::VerifyOptions {
                candidates: verify,
                ..Default::default()
            },
            refine: false,
            refine_min_gain: 0.0,
        };
        let whole = crate::pose::estimate::framed_box(img.width, img.height);
        let r = match query(idx, lookup, net, &img, whole, &opts, None) {
            Ok(r) => r,
            // A PnP failure is a wrong answer here, not a reason to stop.
            Err(crate::query::QueryError::Pose(crate::pose::estimate::PoseError::Pnp(_))) => {
                count += 1;
                continue;
            }
            Err(e) => return Err(e).context_with(|| format!("querying {}", img_path.display())),
        };
        count += 1;
        hits += r
            .results
            .first()
            .is_some_and(|h| h.model_id == rec.model_id) as usize;
        let t = &r.timings;
        net_ms.push(t.network_ms);
        pnp.push(t.pnp_ms);
        look.push(t.lookup_ms);
        search.push(t.search_ms);
        ver.push(t.verify_ms);
        total.push(t.total_ms);
    }
    if total.is_empty() {
        return Err(RunError::Failed(format!(
            "{}: no query could be answered",
            ann.path.display()
        )));
    }
    Ok(E2eRow {
        models: idx.n_models(),
        viewpoints: idx.manifest.n_viewpoints,
        vectors: idx.n_models() * idx.manifest.n_viewpoints as u64,
        method: match method {
            Method::Exact => "exact".into(),
            Method::Hnsw { ef } => format!("hnsw ef={ef}"),
        },
        queries: count,
        network_p50_ms: pct(&mut net_ms, 0.5),
        pnp_p50_ms: pct(&mut pnp, 0.5),
        lookup_p50_ms: pct(&mut look, 0.5),
        search_p50_ms: pct(&mut search, 0.5),
        search_p99_ms: pct(&mut search, 0.99),
        verify_candidates: verify,
        verify_p50_ms: pct(&mut ver, 0.5),
        verify_p99_ms: pct(&mut ver, 0.99),
        total_p50_ms: pct(&mut total, 0.5),
        total_p99_ms: pct(&mut total, 0.99),
        top1_off: hits as f64 / count.max(1) as f64,
    })
}

/// The Markdown table of `rows` (printed, and written as `e2e.md`).
pub fn markdown(rows: &[E2eRow]) -> String {
    let mut md = String::from(
        "| models | vectors | search | network p50 | PnP p50 | lookup p50 | search p50 / p99 | verify (N) p50 / p99 | total p50 / p99 | Top-1 |\n|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        md += &format!(
            "| {} | {} | {} | {:.2} ms | {:.2} ms | {:.3} ms | {:.3} / {:.3} ms | {} | {:.1} / {:.1} ms | {:.2} |\n",
            r.models,
            r.vectors,
            r.method,
            r.network_p50_ms,
            r.pnp_p50_ms,
            r.lookup_p50_ms,
            r.search_p50_ms,
            r.search_p99_ms,
            if r.verify_candidates > 0 {
                format!(
                    "{:.3} / {:.3} ms ({})",
                    r.verify_p50_ms, r.verify_p99_ms, r.verify_candidates
                )
            } else {
                "—".into()
            },
            r.total_p50_ms,
            r.total_p99_ms,
            r.top1_off
        );
    }
    md
}
