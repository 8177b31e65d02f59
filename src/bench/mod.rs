//! `viewdex bench`: synthetic clustered descriptors, index builds at several
//! sizes, latency/recall/size/open-time measurements, CSV/JSON/SVG output.
//! A client of `index` and `search`, as the CLI is; tests and benches build
//! its synthetic indexes too.

pub mod category;
pub mod e2e;
pub mod error;
pub mod networks;
pub mod plot;

use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::camera::grid::GridSpec;
use crate::index::error::Result;
use crate::index::format::{Dtype, Metric};
use crate::index::manifest::{EmbeddingId, IndexParams, ModelEntry};
use crate::index::reader::Index;
use crate::index::shard::Shard;
use crate::index::writer::{IndexSummary, IndexWriter};
use crate::index::{search_shard, IndexError, Method, SearchError};
use crate::rng::Rng;
use crate::search::hnsw::HnswParams;
use crate::search::rows::RowsView;
use crate::search::{exact, Hit, Searcher};
pub use crate::stats::rss_mb;

/// A seeded Gaussian mixture on the unit sphere: point `i` is a function of
/// `(seed, i)` alone, so any point can be generated on its own (streaming
/// builds) and queries are held-out draws of the same mixture.
pub struct Mixture {
    pub dim: usize,
    pub n_clusters: usize,
    pub sigma: f32,
    pub seed: u64,
    centers: Vec<f32>,
}

const QUERY_STREAM: u64 = 0x9e3779b97f4a7c15;

impl Mixture {
    pub fn new(dim: usize, n_clusters: usize, sigma: f32, seed: u64) -> Self {
        let mut rng = Rng::new(seed);
        let centers = (0..dim * n_clusters.max(1))
            .map(|_| rng.normal() as f32)
            .collect();
        Mixture {
            dim,
            n_clusters: n_clusters.max(1),
            sigma,
            seed,
            centers,
        }
    }

    fn draw(&self, mut rng: Rng, out: &mut [f32]) {
        let c = rng.below(self.n_clusters as u64) as usize;
        let center = &self.centers[c * self.dim..(c + 1) * self.dim];
        for (o, &m) in out.iter_mut().zip(center) {
            *o = m + self.sigma * rng.normal() as f32;
        }
        crate::search::kernels::normalize(out);
    }

    /// Index point `i` (unit length).
    pub fn point(&self, i: u64, out: &mut [f32]) {
        self.draw(Rng::derive(self.seed, i), out)
    }

    /// Held-out query `j` (unit length), never equal to an index point.
    pub fn query(&self, j: u64, out: &mut [f32]) {
        self.draw(Rng::derive(self.seed ^ QUERY_STREAM, j), out)
    }
}

/// A grid of `n` azimuths at elevation 0 (bench indexes need only a count).
pub fn ring_grid(n: usize) -> GridSpec {
    GridSpec {
        azimuth_step: 360.0 / n.max(1) as f64,
        elevation_min: 0.0,
        elevation_max: 0.0,
        elevation_step: 10.0,
        theta_min: 0.0,
        theta_max: 0.0,
        theta_step: 10.0,
        distance: 3.0,
    }
}

/// Build parameters of a synthetic index.
pub fn synthetic_params(
    dim: usize,
    n_viewpoints: usize,
    dtype: Dtype,
    metric: Metric,
) -> IndexParams {
    IndexParams {
        grid: ring_grid(n_viewpoints),
        render_size: 128,
        framing_margin: 0.1,
        embedding: EmbeddingId {
            name: "synthetic-gaussian-mixture".into(),
            checksum: "none".into(),
        },
        dim: dim as u32,
        dtype,
        metric,
        source_frame: None,
        silhouette_side: None,
    }
}

/// `n` synthetic models spread over `n_categories` categories (interleaved,
/// so the writer's grouping matters).
pub fn synthetic_models(n: usize, n_categories: usize) -> Vec<ModelEntry> {
    (0..n)
        .map(|i| ModelEntry {
            id: format!("m{i:07}"),
            category: format!("cat{:02}", i % n_categories.max(1)),
            source_path: format!("synthetic/{i}.obj"),
            box_dims: [1.0, 0.5 + (i % 7) as f32 * 0.05, 0.25],
            source_sum: None,
        })
        .collect()
}

/// Descriptors of the model with id `m{i}`: viewpoint v is mixture point
/// `i·n_viewpoints + v`.
pub fn synthetic_descriptors(mix: &Mixture, i: u64, n_viewpoints: usize, out: &mut [f32]) {
    let d = mix.dim;
    for v in 0..n_viewpoints {
        mix.point(
            i * n_viewpoints as u64 + v as u64,
            &mut out[v * d..(v + 1) * d],
        );
    }
}

/// Parses the number in a synthetic model id.
pub fn synthetic_index_of(id: &str) -> u64 {
    id.trim_start_matches('m').parse().unwrap_or(0)
}

/// Writes a synthetic index into `dir`, streaming one model at a time.
pub fn build_synthetic(
    dir: &Path,
    mix: &Mixture,
    n: usize,
    n_categories: usize,
    params: IndexParams,
    hnsw: Option<HnswParams>,
    sync_every: usize,
) -> Result<IndexSummary> {
    let nv = params.grid.len();
    let mut w = IndexWriter::create(dir, params, synthetic_models(n, n_categories))?;
    w.set_sync_every(sync_every);
    let mut buf = vec![0.0f32; nv * mix.dim];
    for row in w.pending_rows() {
        let i = synthetic_index_of(&w.models()[row as usize].id);
        synthetic_descriptors(mix, i, nv, &mut buf);
        w.put(row, &buf)?;
    }
    w.finish(hnsw)
}

// ---------------------------------------------------------------------------
// The benchmark run.

/// Settings of one `viewdex bench` run.
#[derive(Clone, Debug, serde::Serialize)]
pub struct BenchConfig {
    pub sizes: Vec<usize>,
    pub dim: usize,
    pub queries: usize,
    pub hnsw_max_size: usize,
    pub efs: Vec<usize>,
    pub m: u32,
    pub ef_construction: u32,
    pub dtypes: Vec<Dtype>,
    pub batches: Vec<usize>,
    pub k: usize,
    pub clusters: usize,
    pub sigma: f32,
    pub seed: u64,
    pub out: PathBuf,
    /// Keep the index directories (the reference script reads their shards).
    pub keep: bool,
    /// Clock of the latency figures.
    pub clock: Clock,
    /// If > 0, also time opening a 1000-model index with this many
    /// viewpoints (shards), e.g. 324 for the paper's grid.
    pub open_viewpoints: usize,
}

/// One CSV row (the schema `tools/bench_reference.py` writes too); `read_csvs`
/// deserializes it by column name.
#[derive(Clone, Debug, Default, serde::Serialize, serde::Deserialize, PartialEq)]
pub struct BenchRow {
    pub implementation: String,
    pub method: String,
    pub dtype: String,
    pub n: u64,
    pub dim: u64,
    /// ef for HNSW, else 0.
    pub param: u64,
    /// Queries per call (1 = one at a time).
    pub batch: u64,
    pub queries: u64,
    pub p50_us: f64,
    pub p99_us: f64,
    pub mean_us: f64,
    pub recall1: f64,
    pub recall10: f64,
    pub build_s: f64,
    pub bytes: u64,
    pub open_ms: f64,
    pub rss_mb: f64,
    /// Bytes scanned / single-core read bandwidth (exact rows only).
    pub bw_bound_us: f64,
}

pub const CSV_HEADER: &str = "implementation,method,dtype,n,dim,param,batch,queries,p50_us,p99_us,mean_us,recall1,recall10,build_s,bytes,open_ms,rss_mb,bw_bound_us";

impl BenchRow {
    pub fn to_csv(&self) -> String {
        format!(
            "{},{},{},{},{},{},{},{},{:.3},{:.3},{:.3},{:.4},{:.4},{:.3},{},{:.4},{:.1},{:.3}",
            self.implementation,
            self.method,
            self.dtype,
            self.n,
            self.dim,
            self.param,
            self.batch,
            self.queries,
            self.p50_us,
            self.p99_us,
            self.mean_us,
            self.recall1,
            self.recall10,
            self.build_s,
            self.bytes,
            self.open_ms,
            self.rss_mb,
            self.bw_bound_us
        )
    }
}

/// Everything a run measured.
#[derive(Clone, Debug, serde::Serialize)]
pub struct BenchReport {
    pub config: BenchConfig,
    pub date_unix: u64,
    pub kernels: &'static str,
    pub bandwidth_gb_s: f64,
    pub rows: Vec<BenchRow>,
    pub files: Vec<PathBuf>,
}

/// A clock for per-query latency: this thread's CPU time (immune to the
/// scheduling noise of a shared machine) or wall time.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum Clock {
    ThreadCpu,
    Wall,
}

/// Nanoseconds on `clock` (origin arbitrary).
pub fn now_ns(clock: Clock) -> u64 {
    match clock {
        Clock::Wall => {
            static T0: std::sync::OnceLock<Instant> = std::sync::OnceLock::new();
            T0.get_or_init(Instant::now).elapsed().as_nanos() as u64
        }
        Clock::ThreadCpu => {
            let mut ts = libc::timespec {
                tv_sec: 0,
                tv_nsec: 0,
            };
            // SAFETY: clock_gettime writes one timespec we own.
            let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
            if rc != 0 {
                return 0;
            }
            ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
        }
    }
}

/// Single-core streaming read bandwidth (bytes/s): best of 5 sums over a
/// 512 MiB buffer (well beyond any cache).
pub fn read_bandwidth(clock: Clock) -> f64 {
    let n = 128 << 20; // f32s
    let buf: Vec<f32> = (0..n).map(|i| (i % 7) as f32).collect();
    let mut best = f64::MAX;
    let mut sink = 0.0f32;
    for _ in 0..5 {
        let t = now_ns(clock);
        let mut acc = [0.0f32; 16];
        for c in buf.chunks_exact(16) {
            for i in 0..16 {
                acc[i] += c[i];
            }
        }
        sink += acc.iter().sum::<f32>();
        best = best.min((now_ns(clock) - t) as f64 / 1e9);
    }
    std::hint::black_box(sink);
    (n * 4) as f64 / best
}

fn stats(mut us: Vec<f64>) -> (f64, f64, f64) {
    us.sort_by(|a, b| a.total_cmp(b));
    let mean = us.iter().sum::<f64>() / us.len().max(1) as f64;
    let pct = |p| crate::stats::percentile(&us, p).unwrap_or(0.0);
    (pct(0.5), pct(0.99), mean)
}

fn recall(got: &[crate::search::Hit], truth: &[crate::search::Hit], k: usize) -> f64 {
    let t: Vec<u64> = truth.iter().take(k).map(|h| h.row).collect();
    if t.is_empty() {
        return 1.0;
    }
    got.iter().take(k).filter(|h| t.contains(&h.row)).count() as f64 / t.len() as f64
}

/// Runs the benchmark, writing `bench.csv`, `bench.json`, `latency.svg`,
/// `queries.f32`, `gt-N.u32` and `dataset.json` into `cfg.out`.
/// `log` receives progress lines.
pub fn run_bench(cfg: &BenchConfig, mut log: impl FnMut(&str)) -> Result<BenchReport> {
    let log: &mut dyn FnMut(&str) = &mut log;
    std::fs::create_dir_all(&cfg.out).map_err(io_err(&cfg.out))?;
    log("measuring single-core read bandwidth (512 MiB streaming sum)");
    let bw = read_bandwidth(cfg.clock);
    log(&format!(
        "  {:.2} GB/s; kernels: {}",
        bw / 1e9,
        crate::search::kernels::kernels().name
    ));
    let mix = Mixture::new(cfg.dim, cfg.clusters, cfg.sigma, cfg.seed);
    let (queries, qpath) = export_queries(cfg, &mix)?;
    let mut dtypes = vec![Dtype::F32];
    dtypes.extend(cfg.dtypes.iter().copied().filter(|d| *d != Dtype::F32));
    let run = Run {
        cfg,
        mix,
        queries,
        bw,
        hnsw: HnswParams {
            m: cfg.m,
            ef_construction: cfg.ef_construction,
            seed: cfg.seed,
        },
    };
    let mut out = Collected {
        files: vec![qpath.clone()],
        ..Default::default()
    };
    for &n in &cfg.sizes {
        // Exact f32 search's hits, the recall reference of every dtype.
        let mut truth: Vec<Vec<Hit>> = Vec::new();
        for &dtype in &dtypes {
            run.bench_index(n, dtype, &mut truth, &mut out, log)?;
        }
    }
    if cfg.open_viewpoints > 0 {
        out.rows.push(run.bench_open(log)?);
    }
    let dp = write_dataset(cfg, &qpath, run.queries.len(), out.dataset_sizes)?;
    out.files.push(dp);
    let mut report = BenchReport {
        config: cfg.clone(),
        date_unix: std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs()),
        kernels: crate::search::kernels::kernels().name,
        bandwidth_gb_s: bw / 1e9,
        rows: out.rows,
        files: out.files,
    };
    report
        .files
        .extend(write_outputs(&cfg.out, &report.rows, Some(&report))?);
    Ok(report)
}

/// The I/O error of `p`, as a `map_err` argument.
fn io_err(p: &Path) -> impl FnOnce(std::io::Error) -> IndexError {
    let p = p.to_path_buf();
    move |e| IndexError::io(p, e)
}

/// The held-out queries, also written to `queries.f32` (returned with its path).
fn export_queries(cfg: &BenchConfig, mix: &Mixture) -> Result<(Vec<Vec<f32>>, PathBuf)> {
    let queries: Vec<Vec<f32>> = (0..cfg.queries as u64)
        .map(|j| {
            let mut q = vec![0.0; cfg.dim];
            mix.query(j, &mut q);
            q
        })
        .collect();
    let qflat: Vec<f32> = queries.iter().flatten().copied().collect();
    let qpath = cfg.out.join("queries.f32");
    std::fs::write(&qpath, bytemuck::cast_slice::<f32, u8>(&qflat)).map_err(io_err(&qpath))?;
    Ok((queries, qpath))
}

/// Writes `dataset.json`: what `tools/bench_reference.py` reads.
fn write_dataset(
    cfg: &BenchConfig,
    qpath: &Path,
    n_queries: usize,
    sizes: Vec<serde_json::Value>,
) -> Result<PathBuf> {
    let ds = serde_json::json!({
        "dim": cfg.dim,
        "k": cfg.k,
        "m": cfg.m,
        "ef_construction": cfg.ef_construction,
        "efs": cfg.efs,
        "queries": qpath,
        "n_queries": n_queries,
        "clock": if cfg.clock == Clock::ThreadCpu { "cpu" } else { "wall" },
        "sizes": sizes,
        "note": "shard matrices are little-endian f32, row-major, n × dim, at byte `offset` of `shard`; gt files hold k u32 row ids per query",
    });
    let dp = cfg.out.join("dataset.json");
    std::fs::write(&dp, serde_json::to_vec_pretty(&ds).unwrap_or_default()).map_err(io_err(&dp))?;
    Ok(dp)
}

/// What every measurement of one run shares.
struct Run<'a> {
    cfg: &'a BenchConfig,
    mix: Mixture,
    queries: Vec<Vec<f32>>,
    /// Single-core read bandwidth, bytes/s.
    bw: f64,
    hnsw: HnswParams,
}

/// What a run has produced so far.
#[derive(Default)]
struct Collected {
    rows: Vec<BenchRow>,
    files: Vec<PathBuf>,
    /// `dataset.json`'s `sizes`: one entry per f32 index.
    dataset_sizes: Vec<serde_json::Value>,
}

/// One opened index under measurement.
struct Measured<'a> {
    dir: &'a Path,
    shard: &'a Shard,
    view: &'a RowsView<'a>,
    qrefs: &'a [&'a [f32]],
    truth: &'a [Vec<Hit>],
    /// The fields every row of this index shares.
    base: BenchRow,
    /// Resident memory before the index was opened.
    rss0: f64,
    bw_bound_us: f64,
}

/// Latencies (µs) and summed recalls of a series of searches.
#[derive(Default)]
struct Tally {
    lat: Vec<f64>,
    r1: f64,
    r10: f64,
}

impl Tally {
    fn add(&mut self, us: f64, got: &[Hit], truth: &[Hit]) {
        self.lat.push(us);
        self.r1 += recall(got, truth, 1);
        self.r10 += recall(got, truth, 10);
    }
}

impl Run<'_> {
    /// Builds the `n`-model index of `dtype`, times opening it and measures
    /// its exact (and, for f32 up to `hnsw_max_size`, HNSW) search. The f32
    /// index (always first) sets `truth` and exports it as `gt-n.u32`.
    fn bench_index(
        &self,
        n: usize,
        dtype: Dtype,
        truth: &mut Vec<Vec<Hit>>,
        out: &mut Collected,
        log: &mut dyn FnMut(&str),
    ) -> Result<()> {
        let cfg = self.cfg;
        let with_hnsw = dtype == Dtype::F32 && n <= cfg.hnsw_max_size;
        let dir = cfg.out.join(format!("index-{n}-{}", dtype.name()));
        if dir.exists() {
            std::fs::remove_dir_all(&dir).map_err(io_err(&dir))?;
        }
        log(&format!(
            "n={n} {}: building{}",
            dtype.name(),
            if with_hnsw { " (with HNSW)" } else { "" }
        ));
        let t = Instant::now();
        let params = synthetic_params(cfg.dim, 1, dtype, Metric::L2);
        let summary = build_synthetic(
            &dir,
            &self.mix,
            n,
            1,
            params,
            with_hnsw.then_some(self.hnsw),
            1 << 16,
        )?;
        let build_s = t.elapsed().as_secs_f64();
        let rss0 = rss_mb();
        let mut opens = Vec::new();
        for _ in 0..21 {
            let t = Instant::now();
            let idx = Index::open(&dir)?;
            opens.push(t.elapsed().as_secs_f64() * 1e3);
            drop(idx);
        }
        let open_ms = stats(opens).0;
        let idx = Index::open(&dir)?;
        let shard = &idx.segments[0].shards[0];
        let view = shard.rows()?;
        let qrefs: Vec<&[f32]> = self.queries.iter().map(|q| q.as_slice()).collect();
        if dtype == Dtype::F32 {
            *truth = exact::search_batch(&view, Metric::L2, &qrefs, cfg.k, None, true);
            let gp = self.export_truth(n, truth)?;
            out.files.push(gp.clone());
            out.dataset_sizes.push(serde_json::json!({
                "n": n,
                "shard": dir.join("shard-00000.vdx"),
                "offset": shard.meta.matrix_offset,
                "gt": gp,
                "hnsw": with_hnsw,
            }));
        }
        let m = Measured {
            dir: &dir,
            shard,
            view: &view,
            qrefs: &qrefs,
            truth: truth.as_slice(),
            base: BenchRow {
                implementation: "viewdex".into(),
                dtype: dtype.name().into(),
                n: n as u64,
                dim: cfg.dim as u64,
                queries: self.queries.len() as u64,
                build_s,
                bytes: summary.bytes,
                open_ms,
                ..Default::default()
            },
            rss0,
            bw_bound_us: (n * cfg.dim * dtype.elem_size()) as f64 / self.bw * 1e6,
        };
        let mut s = Searcher::new();
        out.rows.push(self.exact_one_at_a_time(&m, &mut s, log)?);
        out.rows.extend(self.exact_batched(&m, log));
        if with_hnsw {
            out.rows.extend(self.hnsw_rows(&m, &mut s, log)?);
        }
        drop(idx);
        if !cfg.keep && dtype != Dtype::F32 {
            std::fs::remove_dir_all(&dir).map_err(io_err(&dir))?;
        }
        Ok(())
    }

    /// Writes `gt-n.u32`: `k` row ids per query, `u32::MAX` past the hits.
    fn export_truth(&self, n: usize, truth: &[Vec<Hit>]) -> Result<PathBuf> {
        let k = self.cfg.k;
        let gt: Vec<u32> = truth
            .iter()
            .flat_map(|h| {
                let mut r: Vec<u32> = h.iter().map(|x| x.row as u32).collect();
                r.resize(k, u32::MAX);
                r
            })
            .collect();
        let gp = self.cfg.out.join(format!("gt-{n}.u32"));
        std::fs::write(&gp, bytemuck::cast_slice::<u32, u8>(&gt)).map_err(io_err(&gp))?;
        Ok(gp)
    }

    /// Times `method` one query at a time (after `warm` warm-up searches).
    fn one_at_a_time(
        &self,
        m: &Measured,
        method: Method,
        warm: usize,
        s: &mut Searcher,
    ) -> Result<Tally> {
        let (cfg, queries) = (self.cfg, &self.queries);
        for q in queries.iter().take(warm) {
            search_shard(m.shard, q, cfg.k, method, None, s).map_err(search_err(m.dir))?;
        }
        let mut tally = Tally::default();
        for (j, q) in queries.iter().enumerate() {
            let t = now_ns(cfg.clock);
            let h = search_shard(m.shard, q, cfg.k, method, None, s).map_err(search_err(m.dir))?;
            tally.add((now_ns(cfg.clock) - t) as f64 / 1e3, &h, &m.truth[j]);
        }
        Ok(tally)
    }

    /// Exact search, one query per call: the `batch = 1` row.
    fn exact_one_at_a_time(
        &self,
        m: &Measured,
        s: &mut Searcher,
        log: &mut dyn FnMut(&str),
    ) -> Result<BenchRow> {
        // Warm the page cache and the branch predictors.
        let tally = self.one_at_a_time(m, Method::Exact, 3, s)?;
        let nq = self.queries.len().max(1) as f64;
        let (p50, p99, mean) = stats(tally.lat);
        let rss = rss_mb();
        let bw_bound_us = m.bw_bound_us;
        log(&format!(
            "  exact 1-at-a-time: p50 {p50:.1} µs, p99 {p99:.1} µs (bandwidth bound {bw_bound_us:.1} µs), recall@10 {:.4}",
            tally.r10 / nq
        ));
        Ok(BenchRow {
            method: "exact".into(),
            batch: 1,
            p50_us: p50,
            p99_us: p99,
            mean_us: mean,
            recall1: tally.r1 / nq,
            recall10: tally.r10 / nq,
            rss_mb: rss - m.rss0.min(rss),
            bw_bound_us,
            ..m.base.clone()
        })
    }

    /// Exact search, `b` queries per call: one row per `--batch` size.
    fn exact_batched(&self, m: &Measured, log: &mut dyn FnMut(&str)) -> Vec<BenchRow> {
        let cfg = self.cfg;
        let nq = self.queries.len().max(1) as f64;
        let mut rows = Vec::new();
        for &b in &cfg.batches {
            let mut tally = Tally::default();
            for (c, chunk) in m.qrefs.chunks(b).enumerate() {
                let t = now_ns(cfg.clock);
                let hs = exact::search_batch(m.view, Metric::L2, chunk, cfg.k, None, false);
                let per = (now_ns(cfg.clock) - t) as f64 / 1e3 / chunk.len() as f64;
                for (i, h) in hs.iter().enumerate() {
                    tally.add(per, h, &m.truth[c * b + i]);
                }
            }
            let (p50, p99, mean) = stats(tally.lat);
            log(&format!("  exact batch {b}: {p50:.1} µs per query"));
            rows.push(BenchRow {
                method: "exact".into(),
                batch: b as u64,
                p50_us: p50,
                p99_us: p99,
                mean_us: mean,
                recall1: tally.r1 / nq,
                recall10: tally.r10 / nq,
                bw_bound_us: m.bw_bound_us / b as f64,
                ..m.base.clone()
            });
        }
        rows
    }

    /// HNSW search one query at a time: one row per `--ef`.
    fn hnsw_rows(
        &self,
        m: &Measured,
        s: &mut Searcher,
        log: &mut dyn FnMut(&str),
    ) -> Result<Vec<BenchRow>> {
        let nq = self.queries.len().max(1) as f64;
        let mut rows = Vec::new();
        for &ef in &self.cfg.efs {
            let tally = self.one_at_a_time(m, Method::Hnsw { ef }, 10, s)?;
            let (p50, p99, mean) = stats(tally.lat);
            log(&format!(
                "  hnsw ef={ef}: p50 {p50:.1} µs, p99 {p99:.1} µs, recall@1 {:.4}, recall@10 {:.4}",
                tally.r1 / nq,
                tally.r10 / nq
            ));
            rows.push(BenchRow {
                method: "hnsw".into(),
                param: ef as u64,
                batch: 1,
                p50_us: p50,
                p99_us: p99,
                mean_us: mean,
                recall1: tally.r1 / nq,
                recall10: tally.r10 / nq,
                rss_mb: rss_mb() - m.rss0.min(rss_mb()),
                ..m.base.clone()
            });
        }
        Ok(rows)
    }

    /// Times opening a 1000-model index of `open_viewpoints` shards.
    fn bench_open(&self, log: &mut dyn FnMut(&str)) -> Result<BenchRow> {
        let cfg = self.cfg;
        let nv = cfg.open_viewpoints;
        let dir = cfg.out.join(format!("index-open-{nv}vp"));
        if dir.exists() {
            std::fs::remove_dir_all(&dir).map_err(io_err(&dir))?;
        }
        log(&format!(
            "building a 1000-model index with {nv} viewpoints to time open"
        ));
        let params = synthetic_params(cfg.dim, nv, Dtype::F32, Metric::L2);
        let t = Instant::now();
        let summary = build_synthetic(&dir, &self.mix, 1000, 12, params, None, 1000)?;
        let build_s = t.elapsed().as_secs_f64();
        let mut opens = Vec::new();
        for _ in 0..21 {
            let t = Instant::now();
            drop(Index::open(&dir)?);
            opens.push(t.elapsed().as_secs_f64() * 1e3);
        }
        let open_ms = stats(opens).0;
        log(&format!(
            "  open: {open_ms:.3} ms (median of 21, wall clock)"
        ));
        let row = BenchRow {
            implementation: "viewdex".into(),
            method: format!("open-{nv}-shards"),
            dtype: "f32".into(),
            n: 1000,
            dim: cfg.dim as u64,
            build_s,
            bytes: summary.bytes,
            open_ms,
            ..Default::default()
        };
        if !cfg.keep {
            std::fs::remove_dir_all(&dir).map_err(io_err(&dir))?;
        }
        Ok(row)
    }
}

fn search_err(dir: &Path) -> impl Fn(SearchError) -> IndexError + '_ {
    move |e| IndexError::Usage {
        path: dir.into(),
        what: e.to_string(),
    }
}

/// Writes `bench.csv`, `latency.svg` and (with a report) `bench.json`.
pub fn write_outputs(
    out: &Path,
    rows: &[BenchRow],
    report: Option<&BenchReport>,
) -> Result<Vec<PathBuf>> {
    let mut files = Vec::new();
    let csv = out.join("bench.csv");
    let mut s = String::from(CSV_HEADER);
    s.push('\n');
    for r in rows {
        s.push_str(&r.to_csv());
        s.push('\n');
    }
    std::fs::write(&csv, s).map_err(io_err(&csv))?;
    files.push(csv);
    if let Some(rep) = report {
        let j = out.join("bench.json");
        std::fs::write(&j, serde_json::to_vec_pretty(rep).unwrap_or_default())
            .map_err(io_err(&j))?;
        files.push(j);
    }
    let svg = out.join("latency.svg");
    std::fs::write(&svg, plot::svg(rows)).map_err(io_err(&svg))?;
    files.push(svg);
    Ok(files)
}

/// Reads CSVs in the bench schema, by column name: a header line (one with
/// an `implementation` column, in any order; repeated ones, as in
/// concatenated files, are skipped) names the columns of the lines after
/// it, and lines before any header are in [`CSV_HEADER`]'s order. Blank
/// lines are skipped.
pub fn read_csvs(paths: &[PathBuf]) -> Result<Vec<BenchRow>> {
    let mut rows = Vec::new();
    for p in paths {
        let s = std::fs::read_to_string(p).map_err(|e| IndexError::io(p, e))?;
        read_csv(p, &s, &mut rows)?;
    }
    Ok(rows)
}

/// The rows of one bench CSV's text (`p` names it in errors).
fn read_csv(p: &Path, text: &str, rows: &mut Vec<BenchRow>) -> Result<()> {
    let schema = |line: u64| {
        IndexError::inconsistent(p, format!("line {line}: not in the bench CSV schema"))
    };
    let mut header = csv::StringRecord::from(CSV_HEADER.split(',').collect::<Vec<_>>());
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .trim(csv::Trim::All)
        .from_reader(text.as_bytes());
    let mut record = csv::StringRecord::new();
    loop {
        match reader.read_record(&mut record) {
            Ok(true) => {}
            Ok(false) => return Ok(()),
            Err(e) => return Err(schema(e.position().map_or(0, |at| at.line()))),
        }
        let line = record.position().map_or(0, |at| at.line());
        if record.iter().all(str::is_empty) {
            continue;
        }
        if record.iter().any(|f| f == "implementation") {
            header = record.clone();
            continue;
        }
        if record.len() != header.len() {
            return Err(schema(line));
        }
        rows.push(
            record
                .deserialize::<BenchRow>(Some(&header))
                .map_err(|_| schema(line))?,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(implementation: &str, n: u64, p50_us: f64) -> BenchRow {
        BenchRow {
            implementation: implementation.into(),
            method: "exact".into(),
            dtype: "f32".into(),
            n,
            dim: 16,
            batch: 1,
            queries: 20,
            p50_us,
            recall10: 1.0,
            ..Default::default()
        }
    }

    fn read(text: &str) -> Result<Vec<BenchRow>> {
        let mut rows = Vec::new();
        read_csv(Path::new("t.csv"), text, &mut rows).map(|()| rows)
    }

    #[test]
    fn csv_rows_round_trip_and_headers_name_the_columns() {
        let a = row("viewdex", 1000, 3.5);
        let b = row("faiss", 10, 0.25);
        // Concatenated files: a header repeated, blank lines, CRLF.
        let text = format!(
            "{CSV_HEADER}\n{}\n\n{CSV_HEADER}\r\n{}\r\n",
            a.to_csv(),
            b.to_csv()
        );
        assert_eq!(read(&text).unwrap(), [a.clone(), b]);
        // Without a header: CSV_HEADER's order.
        assert_eq!(read(&a.to_csv()).unwrap(), std::slice::from_ref(&a));
        // Columns in another order are read by name.
        let mut names: Vec<&str> = CSV_HEADER.split(',').collect();
        let line = a.to_csv();
        let mut values: Vec<&str> = line.split(',').collect();
        names.reverse();
        values.reverse();
        let text = format!("{}\n{}\n", names.join(","), values.join(","));
        assert_eq!(read(&text).unwrap(), [a]);
    }

    #[test]
    fn csv_lines_outside_the_schema_are_named() {
        let good = row("viewdex", 1000, 3.5).to_csv();
        let bad_number = good.replacen("3.500", "x", 1);
        for (text, line) in [
            (format!("{CSV_HEADER}\n{good}\n{bad_number}\n"), 3),
            (format!("{CSV_HEADER}\nviewdex,exact,f32\n"), 2),
            (format!("implementation,method\n{good}\n"), 2),
        ] {
            let e = read(&text).unwrap_err().to_string();
            assert!(
                e.contains(&format!("line {line}: not in the bench CSV schema")),
                "{e}"
            );
        }
    }
}
