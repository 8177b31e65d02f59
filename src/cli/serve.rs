//! `viewdex serve`: the query flow as an HTTP JSON API (`viewdex::serve`).
//! The networks are loaded and the index opened here, once, with the same
//! checks as `viewdex query`.

use std::io::Write;
use std::path::PathBuf;
use std::time::Duration;

use anyhow::{bail, Context, Result};
use viewdex::embed::BackendKind;
use viewdex::index::Index;
use viewdex::serve::{Config, DepthSource, Engine};

use super::network::{DepthNetArgs, PoseNetArgs};

/// Flags of `viewdex serve`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The index to serve (built by `viewdex build-index`); `POST /v1/reload`
    /// or SIGHUP opens this path again.
    #[arg(short = 'i', long, value_name = "INDEX")]
    pub index: PathBuf,
    /// Address to listen on; port 0 picks a free one (printed at start). Any
    /// non-loopback address needs an API key.
    #[arg(long, value_name = "IP:PORT", default_value = "127.0.0.1:8080")]
    pub addr: String,
    /// Inference workers: requests running at once (default: the number of cores).
    #[arg(long, value_name = "N", value_parser = super::bounded::<1, 1024>)]
    pub workers: Option<usize>,
    /// Requests that may wait for a worker; beyond them the answer is 503 with Retry-After.
    #[arg(long, value_name = "N", default_value_t = 64, value_parser = super::bounded::<0, 100_000>)]
    pub queue: usize,
    /// Largest request body in bytes (suffixes KiB, MiB allowed); larger is 413.
    #[arg(long, value_name = "BYTES", default_value = "16MiB", value_parser = parse_size)]
    pub max_body: usize,
    /// Seconds from a request's arrival to its answer (waiting for a worker: 503; running: 504).
    #[arg(long, value_name = "SECONDS", default_value_t = 30.0, value_parser = parse_seconds)]
    pub timeout: f64,
    /// Key every request but /healthz must send (`api-key: KEY` or
    /// `Authorization: Bearer KEY`); default: $VIEWDEX_API_KEY. Needed to listen
    /// on a non-loopback address. Prefer the variable: flags show in `ps`.
    #[arg(long, value_name = "KEY")]
    pub api_key: Option<String>,
    /// Copies of the networks (default: one per worker on ONNX Runtime, whose
    /// session runs one inference at a time; one shared copy on tract).
    #[arg(long, value_name = "N", value_parser = super::bounded::<1, 1024>)]
    pub replicas: Option<usize>,
    /// Re-ranking's framing of online renders (fit or crop), as `query --rerank-framing`.
    #[arg(long, value_enum, default_value_t = super::values::FramingArg::Fit)]
    pub rerank_framing: super::values::FramingArg,
    /// Verification (`verify=N`) and refinement (`refine=1`) settings.
    #[command(flatten)]
    pub sil: super::network::VerifyArgs,
    #[command(flatten)]
    pub net: PoseNetArgs,
    #[command(flatten)]
    pub depth: DepthNetArgs,
    /// Tests only: every job sleeps this long on its worker first.
    #[arg(long, hide = true, default_value_t = 0)]
    pub test_delay_ms: u64,
}

fn parse_size(s: &str) -> Result<usize, String> {
    let t = s.trim();
    let (num, mult) = [("KiB", 1usize << 10), ("MiB", 1 << 20), ("GiB", 1 << 30)]
        .iter()
        .find_map(|(suf, m)| t.strip_suffix(suf).map(|n| (n, *m)))
        .unwrap_or((t, 1));
    num.trim()
        .parse::<usize>()
        .ok()
        .and_then(|n| n.checked_mul(mult))
        .filter(|&n| (1..=1 << 30).contains(&n))
        .ok_or_else(|| format!("{s:?}: expected a size from 1 byte to 1GiB, e.g. 16MiB"))
}

fn parse_seconds(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(x) if x > 0.0 && x <= 86_400.0 => Ok(x),
        _ => Err(format!("{s:?}: expected seconds in (0, 86400]")),
    }
}

fn parse_addr(s: &str) -> Result<std::net::SocketAddr> {
    let t = s
        .strip_prefix("localhost:")
        .map(|p| format!("127.0.0.1:{p}"));
    t.as_deref()
        .unwrap_or(s)
        .parse()
        .with_context(|| format!("--addr {s}: expected IP:PORT, e.g. 127.0.0.1:8080 or [::1]:8080"))
}

pub fn run(a: Args) -> Result<i32> {
    let addr = parse_addr(&a.addr)?;
    let api_key = a.api_key.clone().or_else(|| {
        std::env::var("VIEWDEX_API_KEY")
            .ok()
            .filter(|k| !k.is_empty())
    });
    // Before the networks load: a refused address is refused at once.
    viewdex::serve::auth::check_listen(&addr, api_key.as_deref()).map_err(anyhow::Error::msg)?;
    let verify = a.sil.options(0)?;
    let refine_with = a.sil.refine_options()?;
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let workers = a.workers.unwrap_or(cores);
    let index =
        Index::open(&a.index).with_context(|| format!("opening index {}", a.index.display()))?;
    let mut first = a.net.load()?;
    a.depth.check_index(&a.net, &mut first, &index)?;
    let replicas = a.replicas.unwrap_or(match first.model.backend() {
        BackendKind::OnnxRuntime => workers,
        _ => 1,
    });
    let mut pose = vec![first];
    for _ in 1..replicas {
        let mut net = a.net.load()?;
        net.old_card_partner = pose[0].old_card_partner.clone();
        pose.push(net);
    }
    let depth_path = a.depth.path(&a.net)?;
    let depth = if depth_path.is_file() {
        Some(DepthSource {
            path: depth_path,
            backend: a.net.backend.into(),
            threads: cores,
            framing: a.rerank_framing.into(),
        })
    } else if a.depth.depth_model.is_some() {
        bail!("no depth network at {}", depth_path.display());
    } else {
        log::warn!(
            "no depth network at {}: requests with rerank or refine will be refused (pass --depth-model)",
            depth_path.display()
        );
        None
    };
    let engine = Engine::new(pose, depth, index, &a.index).map_err(anyhow::Error::msg)?;
    let config = Config {
        addr,
        workers,
        queue: a.queue,
        max_body: a.max_body,
        timeout: Duration::from_secs_f64(a.timeout),
        api_key,
        verify,
        refine_with,
        test_delay: Duration::from_millis(a.test_delay_ms),
    };
    log::info!(
        "serving {} with {workers} worker(s), {replicas} network cop{}, queue {}",
        a.index.display(),
        if replicas == 1 { "y" } else { "ies" },
        a.queue
    );
    viewdex::serve::run(config, engine, |bound| {
        println!("listening on http://{bound}");
        let _ = std::io::stdout().flush();
    })?;
    eprintln!("viewdex serve: stopped");
    Ok(0)
}
