//! `viewdex bench --e2e`: query latency per stage against index size, end to
//! end. For each size N it generates a collection of N models (`gen-models`),
//! builds its index with the shipped depth network (`build-index`), writes
//! query crops of it (`gen-queries`), and runs every crop through the real
//! query path (`viewdex::query::query`: crop + pose network, PnP, grid
//! lookup, shard search) with the category given. Collections, indexes and
//! crops are kept under `--out` and reused by later runs.

use std::io::Write;
use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use viewdex::camera::GridLookup;
use viewdex::embed::BackendChoice;
use viewdex::index::{Index, Method};
use viewdex::pose::estimate::PoseNet;
use viewdex::query::{query, QueryOptions};
use viewdex::render::image_io;

use super::{arg as p, run_step as step};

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

/// The `q`-quantile of `v` (sorted in place); every size times its queries.
fn pct(v: &mut [f64], q: f64) -> f64 {
    viewdex::stats::sorted_percentile(v, q).expect("timed queries")
}

/// One row of the table.
#[derive(serde::Serialize)]
struct Row {
    models: u64,
    viewpoints: u32,
    vectors: u64,
    method: String,
    queries: usize,
    network_p50_ms: f64,
    pnp_p50_ms: f64,
    lookup_p50_ms: f64,
    search_p50_ms: f64,
    search_p99_ms: f64,
    verify_candidates: usize,
    verify_p50_ms: f64,
    verify_p99_ms: f64,
    total_p50_ms: f64,
    total_p99_ms: f64,
    top1_off: f64,
}

pub fn run(c: &E2eConfig) -> Result<i32> {
    std::fs::create_dir_all(&c.out).with_context(|| format!("creating {}", c.out.display()))?;
    let pose_model = c.model_dir.join("pose.onnx");
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let net = PoseNet::load(&pose_model, BackendChoice::Auto, threads)
        .with_context(|| format!("loading {}", pose_model.display()))?;
    let mut rows = Vec::new();
    for &n in &c.sizes {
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
                    .with_context(|| format!("removing the partial {}", models.display()))?;
            }
            step(&[
                "gen-models".into(),
                p(&models),
                "--per-category".into(),
                per.to_string(),
                "--seed".into(),
                c.seed.to_string(),
            ])?;
            std::fs::write(&done, b"").with_context(|| format!("writing {}", done.display()))?;
        }
        if !super::reusable_index(&index, &c.model_dir.join("depth.onnx"))? {
            let mut b = vec![
                "build-index".into(),
                p(&models),
                "-o".into(),
                p(&index),
                "--model-dir".into(),
                p(&c.model_dir),
            ];
            if index.exists() {
                b.push("--resume".into());
            }
            if c.hnsw {
                b.push("--hnsw".into());
            }
            step(&b)?;
            super::mark_own_index(&index)?;
        }
        {
            // gen-queries resumes a killed run and refuses changed settings itself.
            step(&[
                "gen-queries".into(),
                p(&models),
                p(&crops),
                "--count".into(),
                c.queries.to_string(),
                "--seed".into(),
                (c.seed + 1).to_string(),
                "--split".into(),
                "test".into(),
                "--quiet".into(),
            ])?;
        }
        let idx = Index::open(&index).with_context(|| format!("opening {}", index.display()))?;
        // Check every data block now, so the timed queries are the steady
        // state a server sees, not the first search's one-off check.
        idx.check_data()
            .with_context(|| format!("checking {}", index.display()))?;
        let lookup = GridLookup::new(&idx.manifest.params.grid, 1)
            .with_context(|| format!("{}: grid", index.display()))?;
        let ann = crops.join("annotations.jsonl");
        let text =
            std::fs::read_to_string(&ann).with_context(|| format!("reading {}", ann.display()))?;
        let methods: Vec<Method> = if c.hnsw {
            vec![Method::Exact, Method::Hnsw { ef: c.ef }]
        } else {
            vec![Method::Exact]
        };
        for method in methods {
            let (mut net_ms, mut pnp, mut look, mut search, mut total) =
                (vec![], vec![], vec![], vec![], vec![]);
            let mut ver = vec![];
            let verify = if c.verify > 0 && net.card.mask.is_some() && idx.silhouettes.is_some() {
                c.verify
            } else {
                0
            };
            let mut hits = 0usize;
            let mut count = 0usize;
            for (n, line) in text
                .lines()
                .enumerate()
                .filter(|(_, l)| !l.trim().is_empty())
                .take(c.queries)
            {
                let a: serde_json::Value = serde_json::from_str(line)
                    .with_context(|| format!("{}:{}: not JSON", ann.display(), n + 1))?;
                let img_path = crops.join(a["image"].as_str().unwrap_or_default());
                let img = image_io::read_rgb_png(&img_path)
                    .with_context(|| format!("reading {}", img_path.display()))?;
                // The crop's own camera, so that PnP sees the true one.
                let kk = |i: usize, j: usize| a["K"][i][j].as_f64();
                let (Some(fx), Some(fy), Some(cx), Some(cy)) =
                    (kk(0, 0), kk(1, 1), kk(0, 2), kk(1, 2))
                else {
                    bail!("{}: a record without a 3×3 K", ann.display());
                };
                let opts = QueryOptions {
                    k: 1,
                    viewpoints: 1,
                    method,
                    category: a["category"].as_str().map(str::to_string),
                    intrinsics: viewdex::pose::pnp::Intrinsics { fx, fy, cx, cy },
                    rerank: 0,
                    verify: viewdex::verify::VerifyOptions {
                        candidates: verify,
                        ..Default::default()
                    },
                    refine: false,
                    refine_min_gain: 0.0,
                };
                let whole = viewdex::pose::estimate::framed_box(img.width, img.height);
                let r = match query(&idx, &lookup, &net, &img, whole, &opts, None) {
                    Ok(r) => r,
                    // A PnP failure is a wrong answer here, not a reason to stop.
                    Err(viewdex::query::QueryError::Pose(
                        viewdex::pose::estimate::PoseError::Pnp(_),
                    )) => {
                        count += 1;
                        continue;
                    }
                    Err(e) => return Err(e).context(format!("querying {}", img_path.display())),
                };
                count += 1;
                hits += r
                    .results
                    .first()
                    .is_some_and(|h| Some(h.model_id.as_str()) == a["model_id"].as_str())
                    as usize;
                let t = &r.timings;
                net_ms.push(t.network_ms);
                pnp.push(t.pnp_ms);
                look.push(t.lookup_ms);
                search.push(t.search_ms);
                ver.push(t.verify_ms);
                total.push(t.total_ms);
            }
            if total.is_empty() {
                bail!("{}: no query could be answered", ann.display());
            }
            rows.push(Row {
                models: idx.manifest.n_models,
                viewpoints: idx.manifest.n_viewpoints,
                vectors: idx.manifest.n_models * idx.manifest.n_viewpoints as u64,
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
            });
        }
    }
    let mut md = String::from(
        "| models | vectors | search | network p50 | PnP p50 | lookup p50 | search p50 / p99 | verify (N) p50 / p99 | total p50 / p99 | Top-1 |\n|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in &rows {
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
    print!("{md}");
    let json = c.out.join("e2e.json");
    std::fs::File::create(&json)
        .and_then(|mut f| f.write_all(serde_json::to_string_pretty(&rows)?.as_bytes()))
        .with_context(|| format!("writing {}", json.display()))?;
    std::fs::write(c.out.join("e2e.md"), &md)
        .with_context(|| format!("writing {}", c.out.join("e2e.md").display()))?;
    eprintln!("wrote {} and e2e.md", json.display());
    Ok(0)
}
