//! `viewdex eval`: MedErr, Acc_π/6 and Top-1 on an annotated query set.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use viewdex::eval::{evaluate, markdown, Setup};
use viewdex::index::Index;
use viewdex::search::Method;

use super::network::PoseNetArgs;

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
    #[command(flatten)]
    pub net: PoseNetArgs,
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
    let index =
        Index::open(&a.index).with_context(|| format!("opening index {}", a.index.display()))?;
    let net = a.net.load()?;
    let report = evaluate(&index, &net, &a.queries, &a.setups, method, a.limit, a.seed)
        .with_context(|| format!("evaluating on {}", a.queries.display()))?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", markdown(&report));
    }
    Ok(0)
}
