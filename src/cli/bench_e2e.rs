//! `viewdex bench --e2e`: runs `viewdex::bench::e2e` with this binary's own
//! subcommands as its steps (each printed, so users can rerun it by hand),
//! prints the table and writes `e2e.json` and `e2e.md`.

use std::io::Write;
use std::path::Path;

use anyhow::{Context, Result};
use viewdex::bench::e2e::{self, E2eConfig, Step, Steps};
use viewdex::bench::error::{BoxError, RunError};
use viewdex::pipeline::reuse::ReuseError;

use super::{arg as p, run_step as step};

/// The steps as `viewdex` command lines.
struct Cli;

impl Steps for Cli {
    fn run(&mut self, s: Step<'_>) -> Result<(), BoxError> {
        let args: Vec<String> = match s {
            Step::GenModels {
                out,
                per_category,
                seed,
            } => vec![
                "gen-models".into(),
                p(out),
                "--per-category".into(),
                per_category.to_string(),
                "--seed".into(),
                seed.to_string(),
            ],
            Step::BuildIndex {
                models,
                index,
                model_dir,
                resume,
                hnsw,
            } => {
                let mut b = vec![
                    "build-index".into(),
                    p(models),
                    "-o".into(),
                    p(index),
                    "--model-dir".into(),
                    p(model_dir),
                ];
                if resume {
                    b.push("--resume".into());
                }
                if hnsw {
                    b.push("--hnsw".into());
                }
                b
            }
            Step::GenQueries {
                models,
                crops,
                count,
                seed,
            } => vec![
                "gen-queries".into(),
                p(models),
                p(crops),
                "--count".into(),
                count.to_string(),
                "--seed".into(),
                seed.to_string(),
                "--split".into(),
                "test".into(),
                "--quiet".into(),
            ],
        };
        Ok(step(&args)?)
    }

    fn rebuilding(&mut self, index: &Path, why: &str) {
        super::say_rebuilding(index, why);
    }
}

pub fn run(c: &E2eConfig) -> Result<i32> {
    let rows = e2e::run(c, &mut Cli).map_err(|e| match e {
        RunError::Other(b) => match b.downcast::<ReuseError>() {
            Ok(r) => super::reuse_error(*r),
            Err(b) => anyhow::Error::from(RunError::Other(b)),
        },
        e => e.into(),
    })?;
    let md = e2e::markdown(&rows);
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
