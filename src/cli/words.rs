//! Library errors in the CLI's words: where a message names what the user
//! can change, this names the flag (`--verify`, `--hnsw`, `--bbox`, …);
//! every other error passes as it is.

use anyhow::anyhow;
use viewdex::eval::EvalError;
use viewdex::index::SearchError;
use viewdex::pose::estimate::PoseError;
use viewdex::query::QueryError;

fn search(e: SearchError) -> anyhow::Error {
    match e {
        SearchError::NoGraph { file } => anyhow!(
            "{}: no HNSW graph in this shard (index built without --hnsw); use exact search",
            file.display()
        ),
        e => e.into(),
    }
}

pub fn pose(e: PoseError) -> anyhow::Error {
    match e {
        PoseError::Box(m) => anyhow!("--bbox: {m}"),
        e => e.into(),
    }
}

pub fn query(e: QueryError) -> anyhow::Error {
    match e {
        QueryError::Pose(e) => pose(e),
        QueryError::Search(e) => search(e),
        QueryError::NoSilhouettes { index } => anyhow!(
            "{} has no silhouettes (built before them or with --no-silhouettes): rebuild it to --verify",
            index.display()
        ),
        QueryError::NoMask { model, refine } => anyhow!(
            "{} has no mask output (or saw no object): {} needs a pose network with one",
            model.display(),
            if refine { "--refine" } else { "--verify" }
        ),
        QueryError::NoReranker => {
            anyhow!("--refine renders online: it needs the depth network's re-ranker")
        }
        e => e.into(),
    }
}

pub fn eval(e: EvalError) -> anyhow::Error {
    match e {
        EvalError::Pose(e) => pose(e),
        EvalError::Search(e) => search(e),
        EvalError::NoReranker => anyhow!(
            "the Pred setup and --refine need the depth network (online renders); pass it or drop them"
        ),
        EvalError::NoMask { model } => anyhow!(
            "{} has no mask output: Off+Sil, GT+Sil and --refine need a pose network with one",
            model.display()
        ),
        EvalError::NoSilhouettes { index } => anyhow!(
            "{} has no silhouettes (built before them or with --no-silhouettes): rebuild it for Off+Sil / GT+Sil",
            index.display()
        ),
        e => e.into(),
    }
}
