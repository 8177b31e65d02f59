//! `viewdex eval`: MedErr, Acc_π/6 and Top-1 on an annotated query set.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use viewdex::embed::BackendChoice;
use viewdex::eval::{evaluate, markdown, Setup};
use viewdex::index::Index;
use viewdex::pose::estimate::PoseNet;
use viewdex::search::Method;

/// Flags of `viewdex eval`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The index holding the queries' models.
    #[arg(short = 'i', long, value_name = "INDEX")]
    pub index: PathBuf,
    /// Annotated queries (`annotations.jsonl` of `viewdex gen-queries`).
    #[arg(long, value_name = "ANNOTATIONS.jsonl")]
    pub queries: PathBuf,
    /// Retrieval setups (the paper's Table 3; `pred` is not built yet).
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "gt,off,cano,rand"
    )]
    pub setups: Vec<Setup>,
    /// Evaluate at most N queries.
    #[arg(long, value_name = "N")]
    pub limit: Option<usize>,
    /// Search method: exact or hnsw.
    #[arg(long, default_value = "exact")]
    pub search: String,
    /// HNSW beam width.
    #[arg(long, default_value_t = 64)]
    pub ef: usize,
    /// Seed of the Rand setup's viewpoints.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Folder with the networks (`pose.onnx` and its card `pose.json`).
    #[arg(long, value_name = "DIR", default_value = "fixtures/models")]
    pub model_dir: PathBuf,
    /// The pose network itself (overrides --model-dir).
    #[arg(long, value_name = "FILE")]
    pub pose_model: Option<PathBuf>,
    /// Inference engine: ONNX Runtime when found, else pure-Rust tract.
    #[arg(long, value_enum, default_value_t = BackendChoice::Auto)]
    pub backend: BackendChoice,
    /// Print the report as JSON instead of Markdown tables.
    #[arg(long)]
    pub json: bool,
}

pub fn run(a: Args) -> Result<i32> {
    let method = match a.search.as_str() {
        "exact" => Method::Exact,
        "hnsw" => Method::Hnsw { ef: a.ef.max(1) },
        s => bail!("--search {s}: expected exact or hnsw"),
    };
    let model = a
        .pose_model
        .clone()
        .unwrap_or_else(|| a.model_dir.join("pose.onnx"));
    if !model.is_file() {
        bail!(
            "no pose network at {} (pass --model-dir or --pose-model; trained networks are not shipped yet, see README \"Status\")",
            model.display()
        );
    }
    let index =
        Index::open(&a.index).with_context(|| format!("opening index {}", a.index.display()))?;
    let net = PoseNet::load(
        &model,
        a.backend,
        std::thread::available_parallelism().map_or(1, |n| n.get()),
    )
    .with_context(|| format!("loading {}", model.display()))?;
    let report = evaluate(&index, &net, &a.queries, &a.setups, method, a.limit, a.seed)
        .with_context(|| format!("evaluating on {}", a.queries.display()))?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", markdown(&report));
    }
    Ok(0)
}
