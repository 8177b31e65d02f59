//! Command-line interface: one file per subcommand. Each parses its flags,
//! calls the library and formats the answer; none of them computes.

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};

mod bench;
mod bench_e2e;
mod bench_net;
mod build_index;
mod demo;
mod eval;
mod gen_models;
mod gen_queries;
mod info;
mod merge;
mod network;
mod pose;
mod query;
mod render;
mod render_annotations;
mod scan;
mod serve;
mod values;
mod verify;
mod words;

/// viewdex: find an object's 3D pose and its best-matching 3D model in a
/// large collection (Grabner, Roth, Lepetit, CVPR 2018).
#[derive(Parser, Debug)]
#[command(name = "viewdex", version, about, long_about = None, propagate_version = true)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Check a model collection before a long build: find, load and report every model.
    Scan(scan::Args),
    /// Write a procedural ShapeNet-v2-layout collection of the 12 Pascal3D+ categories.
    GenModels(gen_models::Args),
    /// Write synthetic query crops (RGB + depth) with full pose annotations.
    GenQueries(gen_queries::Args),
    /// Render one model (depth or RGB) under a viewpoint, or a contact sheet of the pose grid.
    Render(render::Args),
    /// Build the per-viewpoint index of a collection: render, embed, write (resumable).
    BuildIndex(build_index::Args),
    /// Estimate the 3D pose of objects in image crops (pose network + PnP).
    Pose(pose::Args),
    /// Retrieve the best-matching 3D models for image crops from an index.
    Query(query::Args),
    /// Evaluate pose (MedErr, Acc_π/6) and retrieval (Top-1 per setup) on annotated queries.
    Eval(eval::Args),
    /// Benchmark the index: latency, recall, build time, size and open time against index size.
    Bench(bench::Args),
    /// Print an index's manifest and sizes.
    Info(info::Args),
    /// Check every checksum of an index.
    Verify(verify::Args),
    /// Join indexes (partitions, segments) built with the same settings into one.
    Merge(merge::Args),
    /// Serve queries over HTTP: POST /v1/query and /v1/pose, GET /v1/info, /healthz, /metrics.
    Serve(serve::Args),
    /// The quickstart: index the bundled fixture models with the shipped networks, then query and evaluate the bundled crops.
    Demo(demo::Args),
}

/// Runs the parsed command; returns the process exit code.
pub fn run() -> Result<i32> {
    let cli = Cli::parse();
    if !matches!(cli.command, Command::Serve(_)) {
        default_sigpipe();
    }
    dispatch(cli.command)
}

/// A closed pipe (`viewdex info INDEX | head`) ends the process quietly, as
/// it does other Unix tools, instead of panicking in `println!` (Rust
/// ignores SIGPIPE by default). Not for `serve`: a client that hangs up must
/// not kill the server.
fn default_sigpipe() {
    // SAFETY: restores the default disposition of one signal before any
    // thread is started; no handler is installed.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

/// Runs `viewdex ARGS…` in this process, printing the command line first
/// (the steps of `demo` and `bench --e2e`, which users can rerun by hand).
pub(crate) fn run_step(args: &[String]) -> Result<()> {
    eprintln!("\n$ viewdex {}", args.join(" "));
    let cli = Cli::try_parse_from(std::iter::once("viewdex".to_string()).chain(args.to_vec()))
        .with_context(|| format!("`viewdex {}`", args.join(" ")))?;
    let rc = dispatch(cli.command)?;
    if rc != 0 {
        anyhow::bail!("`viewdex {}` exited with status {rc}", args.join(" "));
    }
    Ok(())
}

/// Whether the finished index in `dir` can be reused with `depth_model`
/// (`viewdex::pipeline::reuse`), saying so when a stale one of ours was
/// removed to be rebuilt; anyone else's stale index is refused.
pub(crate) fn reusable_index(dir: &std::path::Path, depth_model: &std::path::Path) -> Result<bool> {
    use viewdex::pipeline::reuse::{self, Reuse};
    match reuse::reusable_index(dir, depth_model) {
        Ok(Reuse::Reusable) => Ok(true),
        Ok(Reuse::Missing) => Ok(false),
        Ok(Reuse::Removed { why }) => {
            say_rebuilding(dir, &why);
            Ok(false)
        }
        Err(e) => Err(reuse_error(e)),
    }
}

/// Says that the stale index in `dir` was removed to be rebuilt.
pub(crate) fn say_rebuilding(dir: &std::path::Path, why: &str) {
    eprintln!("\n(the index {} {why}: rebuilding it)", dir.display());
}

/// A `reuse` error as the CLI words it (someone else's index: what to do).
pub(crate) fn reuse_error(e: viewdex::pipeline::reuse::ReuseError) -> anyhow::Error {
    match e {
        e @ viewdex::pipeline::reuse::ReuseError::NotOurs { .. } => {
            anyhow::anyhow!("{e}: remove it or choose another --out")
        }
        e => e.into(),
    }
}

/// Marks `dir` (a finished index) as built by `demo` / `bench --e2e`.
pub(crate) fn mark_own_index(dir: &std::path::Path) -> Result<()> {
    Ok(viewdex::pipeline::reuse::mark_own_index(dir)?)
}

/// A path as a command-line argument.
pub(crate) fn arg(p: &std::path::Path) -> String {
    p.to_string_lossy().into_owned()
}

/// Runs one subcommand (also used by `run_step`).
pub(crate) fn dispatch(command: Command) -> Result<i32> {
    match command {
        Command::Scan(a) => scan::run(a),
        Command::GenModels(a) => gen_models::run(a),
        Command::GenQueries(a) => gen_queries::run(a),
        Command::Render(a) => render::run(a),
        Command::BuildIndex(a) => build_index::run(a),
        Command::Pose(a) => pose::run(a),
        Command::Query(a) => query::run(a),
        Command::Eval(a) => eval::run(a),
        Command::Bench(a) => bench::run(a),
        Command::Info(a) => info::run(a),
        Command::Verify(a) => verify::run(a),
        Command::Merge(a) => merge::run(a),
        Command::Demo(a) => demo::run(a),
        Command::Serve(a) => serve::run(a),
    }
}

/// A clap value parser for counts in `LO..=HI`, so a flag such as `-k` can
/// never ask for an allocation the machine cannot make.
pub(crate) fn bounded<const LO: usize, const HI: usize>(s: &str) -> Result<usize, String> {
    let n: usize = s
        .parse()
        .map_err(|_| format!("{s:?} is not a whole number"))?;
    if (LO..=HI).contains(&n) {
        Ok(n)
    } else {
        Err(format!("{n} is outside {LO}..={HI}"))
    }
}
