//! `viewdex bench --e2e`: query latency per stage against index size, end to
//! end. For each size N it has the caller ([`Steps`]) generate a collection
//! of N models ([`Step::GenModels`]), build its index with the shipped depth
//! network ([`Step::BuildIndex`]) and write query crops of it
//! ([`Step::GenQueries`]), then runs every crop through the real query
//! path ([`crate::query::query`]: crop + pose network, PnP, grid lookup,
//! shard search) with the category given. Collections, indexes and crops are
//! kept under [`E2eConfig::out`] and reused by later runs.
//!
//! Each row also carries a projection onto a ShapeNetCore v2-size
//! collection ([`QueryProjection`]): the index's size and (exact search) the
//! query latency at 52,472 models from this row's measurements, and the
//! build time the index's own `build-report.json` projects. Arithmetic on
//! measured rates, labelled as such; not a measurement.

use std::path::{Path, PathBuf};

use super::error::{other, BoxError, Context, RunError};
use crate::annotation::Annotations;
use crate::camera::GridLookup;
use crate::embed::BackendChoice;
use crate::index::{Index, Method};
use crate::pipeline::report::{Projection, SHAPENET_CORE_V2_MODELS};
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
    /// With `verify`: the mask from the crop and its mirror image (`query
    /// --mirror-mask`).
    pub mirror_mask: bool,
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
    /// Queries per second one crop at a time (1000 / `total_p50_ms`).
    pub queries_per_s: f64,
    /// Bytes of this index on disk.
    pub index_bytes: u64,
    pub dtype: String,
    /// This row projected onto a ShapeNetCore v2-size index.
    pub projection: QueryProjection,
}

/// What [`QueryProjection`] says it is.
pub const QUERY_PROJECTION_BASIS: &str = "projection of the measurements on this machine onto ShapeNetCore v2 (52,472 models) at this grid and dtype: not a measurement; index bytes scale with the models; exact search grows with the rows it scans (a category's, at this collection's category shares; see search_projected_by); HNSW search grows sub-linearly and is not projected; the network, PnP and lookup do not depend on the index";

/// One [`E2eRow`] projected onto a collection of `models` models.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct QueryProjection {
    pub basis: String,
    pub models: u64,
    pub viewpoints: u32,
    pub vectors: u64,
    pub index_bytes: u64,
    /// Exact search only (`None` for HNSW).
    pub search_p50_ms: Option<f64>,
    /// How `search_p50_ms` was projected ([`exact_search_at`]).
    pub search_projected_by: Option<String>,
    pub total_p50_ms: Option<f64>,
    /// One crop at a time.
    pub queries_per_s: Option<f64>,
    /// The index's build at its `build-report.json`'s measured rates (that
    /// report's own projection), when the report has one.
    pub build: Option<Projection>,
}

/// The exact search p50 (ms) at `models` models from the exact rows among
/// `rows`, and how it was found: a straight line `a + b·n` through the
/// measured sizes (least squares) when there are two sizes or more and it
/// rises; else proportional to the largest size's, an upper bound (its
/// fixed costs are scaled too). `None` without an exact row.
pub fn exact_search_at(rows: &[E2eRow], models: u64) -> Option<(f64, String)> {
    let pts: Vec<(f64, f64)> = rows
        .iter()
        .filter(|r| r.method == "exact" && r.models > 0)
        .map(|r| (r.models as f64, r.search_p50_ms))
        .collect();
    let &(n_max, s_max) = pts.iter().max_by(|a, b| a.0.total_cmp(&b.0))?;
    let sizes = || {
        pts.iter()
            .map(|p| p.0.to_string())
            .collect::<Vec<_>>()
            .join(", ")
    };
    let n = pts.len() as f64;
    let (mx, my) = (
        pts.iter().map(|p| p.0).sum::<f64>() / n,
        pts.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    if sxx > 0.0 && sxy > 0.0 {
        let b = sxy / sxx;
        let a = (my - b * mx).max(0.0);
        return Some((
            a + b * models as f64,
            format!("line a + b·n fitted to {} models", sizes()),
        ));
    }
    Some((
        s_max * models as f64 / n_max,
        format!("proportional to {n_max} models (one size, or no rise: an upper bound)"),
    ))
}

/// `row` (measured against an index of `row.models` models taking
/// `row.index_bytes`) projected onto `models` models, with exact search at
/// `exact_search` ([`exact_search_at`]); `build` is the index's build
/// projection.
pub fn project_row(
    row: &E2eRow,
    models: u64,
    exact_search: Option<&(f64, String)>,
    build: Option<Projection>,
) -> QueryProjection {
    let ratio = models as f64 / row.models.max(1) as f64;
    let search = exact_search.filter(|_| row.method == "exact");
    let total = search.map(|(s, _)| row.total_p50_ms - row.search_p50_ms + s);
    QueryProjection {
        basis: QUERY_PROJECTION_BASIS.to_string(),
        models,
        viewpoints: row.viewpoints,
        vectors: models * row.viewpoints as u64,
        index_bytes: (row.index_bytes as f64 * ratio).round() as u64,
        search_p50_ms: search.map(|s| s.0),
        search_projected_by: search.map(|s| s.1.clone()),
        total_p50_ms: total,
        queries_per_s: total.map(per_second),
        build,
    }
}

/// Queries per second at `ms` each, one at a time.
fn per_second(ms: f64) -> f64 {
    if ms > 0.0 {
        1000.0 / ms
    } else {
        0.0
    }
}

/// The projection in `index`'s `build-report.json`, if it has one (reports
/// from before projections, or of a resumed run that embedded nothing, do
/// not).
fn build_projection(index: &Path) -> Option<Projection> {
    let text = std::fs::read(index.join("build-report.json")).ok()?;
    let v: serde_json::Value = serde_json::from_slice(&text).ok()?;
    serde_json::from_value(v.get("projection")?.clone()).ok()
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
            let mut row = measure(c, &net, &idx, &lookup, &ann, method)?;
            row.projection.build = build_projection(&index);
            rows.push(row);
        }
    }
    let search = exact_search_at(&rows, SHAPENET_CORE_V2_MODELS);
    for r in &mut rows {
        let build = r.projection.build.take();
        r.projection = project_row(r, SHAPENET_CORE_V2_MODELS, search.as_ref(), build);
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
                mask: crate::pose::mask::MaskOptions {
                    mirror: c.mirror_mask,
                    ..crate::verify::VerifyOptions::default().mask
                },
                ..Default::default()
            },
            refine: false,
            refine_with: crate::verify::RefineOptions::default(),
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
    let total_p50_ms = pct(&mut total, 0.5);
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
        total_p50_ms,
        total_p99_ms: pct(&mut total, 0.99),
        top1_off: hits as f64 / count.max(1) as f64,
        queries_per_s: per_second(total_p50_ms),
        index_bytes: idx.info().bytes_total,
        dtype: idx.manifest.params.dtype.name().to_string(),
        // Filled by `run`, which knows the index's folder.
        projection: QueryProjection::default(),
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
    md + &projection_markdown(rows)
}

/// The rows' projections as a Markdown table, headed by what they are.
fn projection_markdown(rows: &[E2eRow]) -> String {
    let Some(first) = rows.first() else {
        return String::new();
    };
    let p = &first.projection;
    let mut md = format!(
        "\n**Projected, not measured**: ShapeNetCore v2 ({} models × {} viewpoints = {} vectors) from the measurements above, on this machine. Index bytes scale with the models; exact search with the rows it scans (a category's, at this collection's category shares): {}; HNSW search is not projected (it grows sub-linearly); the network, PnP and lookup do not depend on the index. Build: the index's `build-report.json` projection (its end-to-end views/s).\n\n",
        p.models,
        p.viewpoints,
        p.vectors,
        rows.iter()
            .find_map(|r| r.projection.search_projected_by.as_deref())
            .unwrap_or("no exact row")
    );
    md += "| measured at | search | dtype | index size | search p50 | total p50 | queries/s (one at a time) | build |\n|---|---|---|---|---|---|---|---|\n";
    let ms = |v: Option<f64>, digits: usize| {
        v.map_or("not projected".into(), |v| format!("{v:.digits$} ms"))
    };
    for r in rows {
        let p = &r.projection;
        md += &format!(
            "| {} models | {} | {} | {:.2} GB | {} | {} | {} | {} |\n",
            r.models,
            r.method,
            r.dtype,
            p.index_bytes as f64 / 1e9,
            ms(p.search_p50_ms, 3),
            ms(p.total_p50_ms, 2),
            p.queries_per_s
                .map_or("not projected".into(), |q| format!("{q:.0}")),
            p.build
                .as_ref()
                .map_or("no projection in its build report".into(), |b| format!(
                    "{} at {:.0} views/s",
                    crate::pipeline::report::human_duration(b.wall_s),
                    b.views_per_s
                )),
        );
    }
    md
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(method: &str) -> E2eRow {
        E2eRow {
            models: 1008,
            viewpoints: 324,
            vectors: 1008 * 324,
            method: method.into(),
            queries: 200,
            network_p50_ms: 1.55,
            pnp_p50_ms: 0.96,
            lookup_p50_ms: 0.002,
            search_p50_ms: 0.013,
            search_p99_ms: 0.03,
            verify_candidates: 0,
            verify_p50_ms: 0.0,
            verify_p99_ms: 0.0,
            total_p50_ms: 2.5,
            total_p99_ms: 3.1,
            top1_off: 0.04,
            queries_per_s: 400.0,
            index_bytes: 12_000_000,
            dtype: "f32".into(),
            projection: QueryProjection::default(),
        }
    }

    fn sized(models: u64, search_p50_ms: f64) -> E2eRow {
        E2eRow {
            models,
            vectors: models * 324,
            search_p50_ms,
            ..row("exact")
        }
    }

    #[test]
    fn exact_search_is_fitted_to_the_sizes_or_scaled_from_one() {
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * b.abs();
        // Two sizes: the line through them (README's 120 and 1,008 models).
        let rows = [sized(120, 0.005), sized(1008, 0.013), row("hnsw ef=64")];
        let (ms, how) = exact_search_at(&rows, 52_472).unwrap();
        let b = 0.008 / 888.0;
        assert!(close(ms, 0.005 - b * 120.0 + b * 52_472.0), "{ms}");
        assert_eq!(how, "line a + b·n fitted to 120, 1008 models");
        // One size, or sizes whose search did not rise: proportional to the
        // largest, said to be an upper bound.
        for rows in [
            vec![sized(1008, 0.013)],
            vec![sized(120, 0.02), sized(1008, 0.013)],
        ] {
            let (ms, how) = exact_search_at(&rows, 52_472).unwrap();
            assert!(close(ms, 0.013 * 52_472.0 / 1008.0), "{ms}");
            assert!(how.contains("upper bound"), "{how}");
        }
        assert_eq!(exact_search_at(&[row("hnsw ef=64")], 52_472), None);
    }

    #[test]
    fn exact_rows_project_the_query_and_hnsw_rows_only_the_index() {
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * b.abs();
        let search = (0.5, "line".to_string());
        let p = project_row(&row("exact"), SHAPENET_CORE_V2_MODELS, Some(&search), None);
        let ratio: f64 = 52_472.0 / 1008.0;
        assert_eq!(p.models, 52_472);
        assert_eq!(p.vectors, 52_472 * 324);
        assert_eq!(p.index_bytes, (12e6 * ratio).round() as u64);
        assert_eq!(p.search_p50_ms, Some(0.5));
        assert_eq!(p.search_projected_by.as_deref(), Some("line"));
        // Only the search changes: the network, PnP and lookup stay.
        let total = p.total_p50_ms.unwrap();
        assert!(close(total, 2.5 - 0.013 + 0.5), "{total}");
        assert!(close(p.queries_per_s.unwrap(), 1000.0 / total));
        assert!(p.basis.contains("not a measurement"));
        let h = project_row(
            &row("hnsw ef=64"),
            SHAPENET_CORE_V2_MODELS,
            Some(&search),
            None,
        );
        assert_eq!(
            (h.search_p50_ms, h.total_p50_ms, h.queries_per_s),
            (None, None, None)
        );
        assert_eq!(h.index_bytes, p.index_bytes);
        // The table says what it is, row by row.
        let mut rows = vec![row("exact"), row("hnsw ef=64")];
        rows[0].projection = p;
        rows[1].projection = h;
        let md = markdown(&rows);
        assert!(md.contains(
            "**Projected, not measured**: ShapeNetCore v2 (52472 models × 324 viewpoints"
        ));
        assert!(
            md.contains("a category's, at this collection's category shares): line;"),
            "{md}"
        );
        assert!(md.contains("| 1008 models | exact | f32 | 0.62 GB | 0.500 ms | 2.99 ms | 335 | no projection in its build report |"), "{md}");
        assert!(md.contains("| 1008 models | hnsw ef=64 | f32 | 0.62 GB | not projected | not projected | not projected |"), "{md}");
    }

    #[test]
    fn the_build_projection_is_read_from_the_index_s_report() {
        let dir = tempfile::tempdir().unwrap();
        assert_eq!(build_projection(dir.path()), None);
        let m = crate::pipeline::report::Measured {
            viewpoints: 324,
            views: 72 * 324,
            stages_s: 17.0,
            load_and_frame_s: 1.0,
            render_s: 3.0,
            embed_s: 16.0,
            write_s: 0.2,
            prepass: None,
        };
        let p = crate::pipeline::report::project(&m, SHAPENET_CORE_V2_MODELS).unwrap();
        let report = serde_json::json!({"models_indexed": 72, "projection": p});
        std::fs::write(dir.path().join("build-report.json"), report.to_string()).unwrap();
        // (JSON keeps floats to within an ulp.)
        let got = build_projection(dir.path()).unwrap();
        assert_eq!(
            (got.models, got.views, &got.basis),
            (p.models, p.views, &p.basis)
        );
        assert!((got.wall_s - p.wall_s).abs() < 1e-6 * p.wall_s);
        assert!((got.embed_only_s - p.embed_only_s).abs() < 1e-6 * p.embed_only_s);
        // A report from before projections.
        std::fs::write(
            dir.path().join("build-report.json"),
            r#"{"models_indexed": 72}"#,
        )
        .unwrap();
        assert_eq!(build_projection(dir.path()), None);
    }
}
