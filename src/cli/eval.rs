//! `viewdex eval`: MedErr, Acc_π/6 and Top-1 on an annotated query set.

use std::path::PathBuf;

use anyhow::{Context, Result};
use viewdex::eval::{evaluate, markdown, EvalOptions, PredOptions, Setup};
use viewdex::index::Index;

use super::network::{DepthNetArgs, PoseNetArgs, VerifyArgs};
use super::values::{FramingArg, SearchArg, SetupArg};

/// Flags of `viewdex eval`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The index holding the queries' models.
    #[arg(short = 'i', long, value_name = "INDEX")]
    pub index: PathBuf,
    /// Annotated queries (`annotations.jsonl` of `viewdex gen-queries`): crops framed
    /// as gen-queries writes them (the object's box plus a 5 % margin), used as they are.
    #[arg(long, value_name = "ANNOTATIONS.jsonl")]
    pub queries: PathBuf,
    /// Retrieval setups (the paper's Table 3); `pred` renders candidates online
    /// under the predicted pose with the depth network.
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "gt,pred,off,cano,rand"
    )]
    pub setups: Vec<SetupArg>,
    /// Pred: re-render every model of the category when it has at most N, else
    /// the N best of the Off search (0: always every model).
    #[arg(long, value_name = "N", default_value_t = 100)]
    pub pred_candidates: usize,
    /// Pred: frame each online render by the model's own box (fit) or use the
    /// crop's camera with the full predicted translation (crop).
    #[arg(long, value_enum, default_value_t = FramingArg::Fit)]
    pub pred_framing: FramingArg,
    /// Off+Sil / GT+Sil: verify the N best candidates (0: every model of the category).
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub verify_candidates: usize,
    /// Refine each pose by the silhouettes of the top model of Off+Sil (of Off
    /// without it): a Table 2 row of its own.
    #[arg(long)]
    pub refine: bool,
    #[command(flatten)]
    pub sil: VerifyArgs,
    /// A diagnostic: verify and refine with each crop's true silhouette (from
    /// its depth image) instead of the network's mask, for the headroom a
    /// perfect mask would give (the mask IoU row is still the network's).
    #[arg(long)]
    pub true_mask: bool,
    /// Evaluate at most N queries.
    #[arg(long, value_name = "N")]
    pub limit: Option<usize>,
    /// Off (and Pred's candidate search): search the K grid viewpoints nearest the
    /// predicted pose, each model scoring its best (the paper's Off: 1).
    #[arg(long, value_name = "K", default_value_t = 1)]
    pub viewpoints: usize,
    /// Search method: exact or hnsw.
    #[arg(long, value_enum, default_value = "exact")]
    pub search: SearchArg,
    /// HNSW beam width.
    #[arg(long, default_value_t = 64)]
    pub ef: usize,
    /// Seed of the Rand setup's viewpoints.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    #[command(flatten)]
    pub net: PoseNetArgs,
    #[command(flatten)]
    pub depth: DepthNetArgs,
    /// Print the report as JSON instead of Markdown tables.
    #[arg(long)]
    pub json: bool,
    /// Also write the JSON report to this file (written whole, then renamed
    /// into place), so one run gives both the tables and the JSON.
    #[arg(long, value_name = "FILE")]
    pub json_out: Option<std::path::PathBuf>,
    /// Write one JSON line per query to this file (errors, mask IoU, each
    /// setup's top model, the refinement), to look at failures one by one.
    #[arg(long, value_name = "FILE.jsonl")]
    pub per_query: Option<std::path::PathBuf>,
}

pub fn run(a: Args) -> Result<i32> {
    let method = a.search.method(a.ef.max(1));
    let index =
        Index::open(&a.index).with_context(|| format!("opening index {}", a.index.display()))?;
    let mut net = a.net.load()?;
    a.depth.check_index(&a.net, &mut net, &index)?;
    let setups: Vec<Setup> = a.setups.iter().map(|&s| s.into()).collect();
    let reranker = if setups.contains(&Setup::Pred) || a.refine {
        let mut r = a.depth.load(&a.net, &net)?;
        r.framing = a.pred_framing.into();
        Some(r)
    } else {
        None
    };
    if a.sil.reverify {
        anyhow::bail!(
            "--reverify is for query and serve; eval measures it as the Ref+Sil setup (--setups …,ref-sil --refine)"
        );
    }
    let opts = EvalOptions {
        setups,
        method,
        limit: a.limit,
        seed: a.seed,
        pred: PredOptions {
            max_candidates: a.pred_candidates,
        },
        off_viewpoints: a.viewpoints,
        verify: a.sil.options(a.verify_candidates)?,
        refine: a.refine,
        refine_with: a.sil.refine_options()?,
        true_mask: a.true_mask,
    };
    let report = evaluate(&index, &net, &a.queries, &opts, reranker.as_ref())
        .map_err(super::words::eval)
        .with_context(|| format!("evaluating on {}", a.queries.display()))?;
    if let Some(path) = &a.json_out {
        let tmp = path.with_extension("json.tmp");
        std::fs::write(&tmp, serde_json::to_string_pretty(&report)? + "\n")
            .and_then(|_| std::fs::rename(&tmp, path))
            .with_context(|| format!("writing {}", path.display()))?;
    }
    if let Some(path) = &a.per_query {
        let mut text = String::new();
        for r in &report.per_query {
            text += &serde_json::to_string(r)?;
            text.push('\n');
        }
        let tmp = path.with_extension("jsonl.tmp");
        std::fs::write(&tmp, text)
            .and_then(|_| std::fs::rename(&tmp, path))
            .with_context(|| format!("writing {}", path.display()))?;
    }
    if a.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", markdown(&report));
    }
    Ok(0)
}
