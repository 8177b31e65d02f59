//! `viewdex merge INDEX… -o OUT`: one index from several built with the same
//! settings and networks (the partitions of a collection, or an index and
//! its segments), written as one segment.

use anyhow::{Context, Result};
use std::io::IsTerminal;
use std::path::PathBuf;
use std::sync::Mutex;
use std::time::Instant;
use viewdex::index::merge::merge;

/// Flags of `viewdex merge`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The indexes to join (each may hold segments).
    #[arg(required = true, num_args = 1..)]
    pub inputs: Vec<PathBuf>,
    /// The merged index (created; a killed merge there is resumed).
    #[arg(short, long, value_name = "OUT")]
    pub output: PathBuf,
}

pub fn run(a: Args) -> Result<i32> {
    let started = Instant::now();
    let tty = std::io::stderr().is_terminal();
    let last = Mutex::new(Instant::now());
    let progress = |done: usize, total: usize| {
        let mut l = last.lock().unwrap_or_else(|e| e.into_inner());
        if l.elapsed().as_secs_f64() >= 2.0 || done == total {
            *l = Instant::now();
            let s = started.elapsed().as_secs_f64();
            let rate = done as f64 / s.max(1e-9);
            let eta = (total - done) as f64 / rate.max(1e-9);
            let line = format!("{done}/{total} models copied, {rate:.0} models/s, eta {eta:.0} s");
            if tty {
                eprint!("\r{line}");
            } else {
                log::info!("{line}");
            }
        }
    };
    let s = merge(&a.inputs, &a.output, &progress)
        .with_context(|| format!("merging into {}", a.output.display()))?;
    if tty {
        eprintln!();
    }
    println!(
        "merged {} indexes into {}: {} models, {} skipped, {} viewpoints, {:.2} MiB, {:.1} s",
        a.inputs.len(),
        s.dir.display(),
        s.n_models,
        s.n_skipped,
        s.n_viewpoints,
        s.bytes as f64 / (1024.0 * 1024.0),
        started.elapsed().as_secs_f64()
    );
    Ok(0)
}
