//! `viewdex bench`: benchmark the index on synthetic clustered descriptors
//! (see `viewdex::bench`), or re-plot merged CSVs with `--plot-only`.

use anyhow::{bail, Context, Result};
use std::path::PathBuf;
use viewdex::bench::{self, BenchConfig};
use viewdex::index::Dtype;

use super::values::{ClockArg, DtypeArg};

/// Flags of `viewdex bench`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Models per shard to benchmark (default 1000,10000,100000); with --e2e,
    /// models per generated collection (default 120,1008).
    #[arg(long, value_delimiter = ',')]
    pub sizes: Option<Vec<usize>>,
    /// Descriptor dimension.
    #[arg(long, default_value_t = 128)]
    pub dim: usize,
    /// Held-out queries per measurement.
    #[arg(long, default_value_t = 200)]
    pub queries: usize,
    /// Largest size that gets an HNSW graph (graphs of 1e6 take long on 2 cores).
    #[arg(long, default_value_t = 100_000)]
    pub hnsw_max_size: usize,
    /// HNSW beam widths to measure.
    #[arg(long, value_delimiter = ',', default_value = "16,32,64,128,256")]
    pub ef: Vec<usize>,
    /// HNSW links per node (upper levels; level 0 gets 2·M).
    #[arg(long, default_value_t = 16)]
    pub m: u32,
    /// HNSW candidate list size while building.
    #[arg(long, default_value_t = 200)]
    pub ef_construction: u32,
    /// Element types: f32, f16, i8 (per-row scale), i8-shard.
    #[arg(long, value_enum, value_delimiter = ',', default_value = "f32,f16,i8")]
    pub dtype: Vec<DtypeArg>,
    /// Batch sizes for exact search (queries per call, one thread).
    #[arg(long, value_delimiter = ',', default_value = "8,64")]
    pub batch: Vec<usize>,
    /// Gaussian mixture components of the synthetic descriptors.
    #[arg(long, default_value_t = 100)]
    pub clusters: usize,
    /// Spread (per coordinate) of each mixture component around its centre.
    #[arg(long, default_value_t = 0.6)]
    pub sigma: f32,
    /// Seed of the synthetic data (same seed, same vectors).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output directory (indexes, CSV, JSON, SVG, exported queries).
    #[arg(long, default_value = "bench-out")]
    pub out: PathBuf,
    /// Keep the f16/i8 index directories too (f32 ones are always kept for
    /// tools/bench_reference.py).
    #[arg(long)]
    pub keep: bool,
    /// Latency clock: `cpu` (this thread's CPU time; robust on a shared
    /// machine) or `wall`.
    #[arg(long, value_enum, default_value = "cpu")]
    pub clock: ClockArg,
    /// Also time opening a 1000-model index with this many viewpoints
    /// (324 = the paper's 10° grid); 0 = skip.
    #[arg(long, default_value_t = 0)]
    pub open_viewpoints: usize,
    /// Only merge these CSVs (comma-separated) and re-plot into --out.
    #[arg(long, value_delimiter = ',')]
    pub plot_only: Vec<PathBuf>,
    /// End to end instead: for each --sizes N, a generated collection of N models,
    /// its index built with the shipped depth network, and --queries crops run
    /// through the whole query path (pose network, PnP, lookup, search); latency per stage.
    #[arg(long)]
    pub e2e: bool,
    /// Throughput of the networks in --model-dir instead (depth net in batches, pose net per crop).
    #[arg(long)]
    pub networks: bool,
    /// --e2e / --networks: the networks.
    #[arg(long, value_name = "DIR", default_value = "fixtures/models")]
    pub model_dir: PathBuf,
    /// --e2e: also build HNSW graphs and time HNSW search (at the first --ef).
    #[arg(long)]
    pub hnsw: bool,
    /// --e2e: verify the N best candidates by silhouette (query --verify N) and time it.
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub verify: usize,
    /// --e2e --verify: the mask from the crop and its mirror image, as `query --mirror-mask`.
    #[arg(long)]
    pub mirror_mask: bool,
    /// Search within a category instead: one shard of the first --sizes rows
    /// (default 100000) with categories holding these shares of its rows;
    /// unfiltered HNSW, the filtered graph walk and the planned search
    /// (`search_shard`) at each --ef, with recall@10 within the category.
    #[arg(long, value_delimiter = ',', value_name = "SHARES")]
    pub category_shares: Vec<f64>,
}

pub fn run(a: Args) -> Result<i32> {
    if a.networks {
        return super::bench_net::run(&a.model_dir, &a.out);
    }
    let sizes = a.sizes.clone().unwrap_or_else(|| {
        if a.e2e {
            vec![120, 1008]
        } else {
            vec![1000, 10000, 100000]
        }
    });
    if a.e2e {
        if sizes.contains(&0) || a.queries == 0 {
            bail!("--sizes and --queries must be positive");
        }
        if a.mirror_mask && a.verify == 0 {
            bail!("--mirror-mask changes only verification's mask: give --verify N too");
        }
        return super::bench_e2e::run(&viewdex::bench::e2e::E2eConfig {
            sizes,
            queries: a.queries,
            model_dir: a.model_dir,
            out: a.out,
            hnsw: a.hnsw,
            ef: a.ef.first().copied().unwrap_or(64),
            seed: a.seed,
            verify: a.verify,
            mirror_mask: a.mirror_mask,
        });
    }
    if !a.category_shares.is_empty() {
        return run_category(a, sizes);
    }
    if !a.plot_only.is_empty() {
        let rows = bench::read_csvs(&a.plot_only).context("reading bench CSVs")?;
        std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
        let files = bench::write_outputs(&a.out, &rows, None).context("writing plot")?;
        for f in files {
            println!("wrote {}", f.display());
        }
        return Ok(0);
    }
    let dtypes: Vec<Dtype> = a.dtype.iter().map(|&d| d.into()).collect();
    if a.dim == 0 || a.queries == 0 || sizes.contains(&0) || a.batch.contains(&0) {
        bail!("--dim, --queries, --sizes and --batch must be positive");
    }
    let clock: bench::Clock = a.clock.into();
    let cfg = BenchConfig {
        clock,
        open_viewpoints: a.open_viewpoints,
        sizes,
        dim: a.dim,
        queries: a.queries,
        hnsw_max_size: a.hnsw_max_size,
        efs: a.ef,
        m: a.m,
        ef_construction: a.ef_construction,
        dtypes,
        batches: a.batch,
        k: 10,
        clusters: a.clusters,
        sigma: a.sigma,
        seed: a.seed,
        out: a.out,
        keep: a.keep,
    };
    let rep = bench::run_bench(&cfg, |l| eprintln!("{l}")).context("running the benchmark")?;
    println!(
        "{:<8} {:<7} {:<6} {:>8} {:>5} {:>10} {:>10} {:>10} {:>8} {:>8} {:>9} {:>9} {:>8}",
        "method",
        "dtype",
        "n",
        "param",
        "batch",
        "p50 µs",
        "p99 µs",
        "bound µs",
        "R@1",
        "R@10",
        "build s",
        "MiB",
        "open ms"
    );
    for r in &rep.rows {
        println!(
            "{:<8} {:<7} {:<6} {:>8} {:>5} {:>10.1} {:>10.1} {:>10.1} {:>8.4} {:>8.4} {:>9.2} {:>9.1} {:>8.3}",
            r.method,
            r.dtype,
            r.n,
            r.param,
            r.batch,
            r.p50_us,
            r.p99_us,
            r.bw_bound_us,
            r.recall1,
            r.recall10,
            r.build_s,
            r.bytes as f64 / 1048576.0,
            r.open_ms
        );
    }
    println!(
        "read bandwidth {:.2} GB/s (one core), kernels {}",
        rep.bandwidth_gb_s, rep.kernels
    );
    for f in &rep.files {
        println!("wrote {}", f.display());
    }
    Ok(0)
}

fn run_category(a: Args, sizes: Vec<usize>) -> Result<i32> {
    let rows = a.sizes.as_ref().map_or(100_000, |_| sizes[0]);
    let total: f64 = a.category_shares.iter().sum();
    if a.category_shares.iter().any(|s| !(*s > 0.0 && *s < 1.0)) || total >= 1.0 {
        bail!("--category-shares must lie in (0, 1) and sum to less than 1");
    }
    if rows == 0 || a.dim == 0 || a.queries == 0 || a.ef.contains(&0) {
        bail!("--sizes, --dim, --queries and --ef must be positive");
    }
    let cfg = viewdex::bench::category::CategoryConfig {
        rows,
        dim: a.dim,
        shares: a.category_shares.clone(),
        efs: a.ef.clone(),
        k: 10,
        queries: a.queries,
        clusters: a.clusters,
        sigma: a.sigma,
        seed: a.seed,
        m: a.m,
        ef_construction: a.ef_construction,
        clock: a.clock.into(),
    };
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let dir = a.out.join(format!("category-{rows}"));
    let out = viewdex::bench::category::run(&dir, &cfg, |l| eprintln!("{l}"))
        .context("running the category benchmark")?;
    let md = viewdex::bench::category::markdown(&out, cfg.k);
    print!("{md}");
    let json = serde_json::json!({ "config": cfg, "rows": out });
    for (name, text) in [
        ("category.md", md),
        ("category.json", serde_json::to_string_pretty(&json)?),
    ] {
        let p = a.out.join(name);
        std::fs::write(&p, text).with_context(|| format!("writing {}", p.display()))?;
        println!("wrote {}", p.display());
    }
    Ok(0)
}
