//! `viewdex demo`: the README's quickstart. Runs the real subcommands in
//! order, printing each command line first so that users can run them
//! themselves: build (or resume) an index over the bundled fixture models with
//! the shipped networks, query three bundled crops (with re-ranking and
//! overlays), and evaluate every bundled crop (the paper's Tables 2 and 3).

use std::path::PathBuf;

use super::{arg as s, run_step};
use anyhow::{Context, Result};

/// Flags of `viewdex demo`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Where the index and the overlays are written.
    #[arg(long, value_name = "DIR", default_value = "target/viewdex-demo")]
    pub out: PathBuf,
    /// The model collection to index.
    #[arg(long, value_name = "DIR", default_value = "fixtures/shapenet")]
    pub dataset: PathBuf,
    /// Annotated query crops (a `gen-queries` folder).
    #[arg(long, value_name = "DIR", default_value = "fixtures/queries")]
    pub queries: PathBuf,
    /// The networks (`pose.onnx`, `depth.onnx` and their cards).
    #[arg(long, value_name = "DIR", default_value = "fixtures/models")]
    pub model_dir: PathBuf,
}

pub fn run(a: Args) -> Result<i32> {
    let ann = viewdex::annotation::Annotations::read(&a.queries, None)
        .context("reading the demo queries")?;
    // Three crops of different categories for `query`.
    // (image, category, focal, principal point) of each pick.
    let mut picks: Vec<(String, String, f64, [f64; 2])> = Vec::new();
    for (_, r) in &ann.records {
        if picks.len() < 3 && !picks.iter().any(|p| p.1 == r.category) {
            let k = r.intrinsics();
            picks.push((r.image.clone(), r.category.clone(), k.fx, [k.cx, k.cy]));
        }
    }
    let index = a.out.join("index");
    let mut build = vec![
        "build-index".into(),
        s(&a.dataset),
        "-o".into(),
        s(&index),
        "--model-dir".into(),
        s(&a.model_dir),
    ];
    if super::reusable_index(&index, &a.model_dir.join("depth.onnx"))? {
        eprintln!(
            "\n(the index {} exists from an earlier run: reused; delete it to rebuild)",
            index.display()
        );
    } else {
        if index.exists() {
            // A build that was interrupted: carry on where it stopped.
            build.push("--resume".into());
        }
        run_step(&build)?;
        super::mark_own_index(&index)?;
    }
    for (i, (img, cat, f, [cx, cy])) in picks.iter().enumerate() {
        run_step(&[
            "query".into(),
            "-i".into(),
            s(&index),
            s(&a.queries.join(img)),
            "--framed".into(),
            "--focal".into(),
            format!("{f:.3}"),
            "--principal".into(),
            format!("{cx:.3},{cy:.3}"),
            "--category".into(),
            cat.clone(),
            "-k".into(),
            "3".into(),
            "--rerank".into(),
            "6".into(),
            "--verify".into(),
            "6".into(),
            "--model-dir".into(),
            s(&a.model_dir),
            "--overlay".into(),
            s(&a.out.join(format!("overlay-{i}.png"))),
        ])?;
    }
    run_step(&[
        "eval".into(),
        "-i".into(),
        s(&index),
        "--queries".into(),
        s(&ann.path),
        "--model-dir".into(),
        s(&a.model_dir),
        "--setups".into(),
        "gt,pred,off,cano,rand,off-sil".into(),
    ])?;
    Ok(0)
}
