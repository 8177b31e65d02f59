//! `viewdex serve`: queries over HTTP. The networks are loaded once and the
//! index mapped once, all shared by `Arc`; requests run on a bounded pool of
//! inference workers (blocking threads) behind a bounded queue, and are
//! turned away with 503 + `Retry-After` when both are full rather than left
//! waiting. Routes (JSON unless said otherwise; errors are
//! `{"error": "..."}` with a 4xx or 5xx status):
//!
//! | route | answer |
//! |---|---|
//! | `POST /v1/query` | image bytes (PNG/JPEG) in, `viewdex query --json`'s object out |
//! | `POST /v1/pose` | image bytes in, `viewdex pose --json`'s object out |
//! | `GET /v1/info` | the index's manifest summary, the networks, the limits |
//! | `POST /v1/reload` | reopen the index and swap it in (also on SIGHUP) |
//! | `GET /healthz` | `{"status": "ok"}`, without the API key |
//! | `GET /metrics` | Prometheus text: requests per route and status, latencies, stages |
//!
//! Parameters are query-string ones ([`params`]). Listening on anything but
//! a loopback address needs an API key ([`auth`]). SIGTERM and SIGINT stop
//! accepting and finish what is in flight.

pub mod auth;
pub mod error;
pub mod http;
pub mod json;
pub mod metrics;
pub mod params;
pub mod state;

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::{Duration, Instant};

pub use error::ApiError;
pub use state::{DepthSource, Engine, Loaded, Pool};

/// How the server runs.
#[derive(Clone, Debug)]
pub struct Config {
    pub addr: SocketAddr,
    /// Inference workers (queries running at once).
    pub workers: usize,
    /// Requests that may wait for a worker; more are answered 503.
    pub queue: usize,
    /// Largest request body, bytes (413 beyond).
    pub max_body: usize,
    /// From a request's arrival to its answer: reading the body (408),
    /// waiting for a worker (503), running (504).
    pub timeout: Duration,
    /// Required of every request but `/healthz` when set.
    pub api_key: Option<String>,
    /// Silhouette verification's weights; each request sets `candidates`.
    pub verify: crate::verify::VerifyOptions,
    pub refine_with: crate::verify::RefineOptions,
    /// Tests only: each job sleeps this long on its worker first (so that
    /// the queue fills and timeouts fire deterministically).
    pub test_delay: Duration,
}

impl Default for Config {
    fn default() -> Self {
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        Config {
            addr: SocketAddr::from(([127, 0, 0, 1], 8080)),
            workers: cores,
            queue: 64,
            max_body: 16 << 20,
            timeout: Duration::from_secs(30),
            api_key: None,
            verify: crate::verify::VerifyOptions::default(),
            refine_with: crate::verify::RefineOptions::default(),
            test_delay: Duration::ZERO,
        }
    }
}

/// Everything the handlers share.
pub struct App {
    pub engine: Engine,
    pub pool: Pool,
    pub metrics: metrics::Metrics,
    pub config: Config,
    pub started: Instant,
}

/// Why the server could not run.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    #[error("{0}")]
    Refused(String),
    #[error("listening on {addr}: {source}")]
    Bind {
        addr: SocketAddr,
        source: std::io::Error,
    },
    #[error("{0}")]
    Io(#[from] std::io::Error),
}

/// Serves until SIGTERM or SIGINT, then finishes the requests in flight and
/// returns. `listening` is told the bound address (port 0 picks a free one)
/// once connections are accepted.
pub fn run(
    config: Config,
    engine: Engine,
    listening: impl FnOnce(SocketAddr),
) -> Result<(), ServeError> {
    auth::check_listen(&config.addr, config.api_key.as_deref()).map_err(ServeError::Refused)?;
    let listener = std::net::TcpListener::bind(config.addr).map_err(|source| ServeError::Bind {
        addr: config.addr,
        source,
    })?;
    listener.set_nonblocking(true)?;
    let bound = listener.local_addr()?;
    let workers = config.workers.max(1);
    let app = Arc::new(App {
        engine,
        pool: Pool::new(workers, config.queue),
        metrics: metrics::Metrics::default(),
        started: Instant::now(),
        config: Config { workers, ..config },
    });
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .max_blocking_threads(workers + 2)
        .thread_name("viewdex-serve")
        .enable_io()
        .enable_time()
        .build()?;
    let timeout = app.config.timeout;
    let result = rt.block_on(async {
        let listener = tokio::net::TcpListener::from_std(listener)?;
        tokio::spawn(http::reload_on_hangup(app.clone()));
        let stop = shutdown_signal()?;
        listening(bound);
        let a = app.clone();
        axum::serve(listener, http::router(app.clone()))
            .with_graceful_shutdown(async move {
                let which = stop.await;
                log::info!(
                    "{which}: no new connections; finishing {} request(s) in flight",
                    a.pool.in_flight()
                );
            })
            .await?;
        Ok::<(), ServeError>(())
    });
    // A job that outlived its request's timeout may still be running.
    rt.shutdown_timeout(timeout);
    result
}

/// Resolves on the first SIGTERM or SIGINT, naming it.
fn shutdown_signal() -> std::io::Result<impl std::future::Future<Output = &'static str>> {
    use tokio::signal::unix::{signal, SignalKind};
    let mut term = signal(SignalKind::terminate())?;
    let mut int = signal(SignalKind::interrupt())?;
    let (tx, rx) = tokio::sync::oneshot::channel::<&'static str>();
    let tx = Arc::new(std::sync::Mutex::new(Some(tx)));
    let fire = |tx: Arc<std::sync::Mutex<Option<tokio::sync::oneshot::Sender<&'static str>>>>,
                name: &'static str| {
        if let Some(s) = tx.lock().unwrap_or_else(|p| p.into_inner()).take() {
            let _ = s.send(name);
        }
    };
    let t = tx.clone();
    tokio::spawn(async move {
        if term.recv().await.is_some() {
            fire(t, "SIGTERM");
        }
    });
    tokio::spawn(async move {
        if int.recv().await.is_some() {
            fire(tx, "SIGINT");
        }
    });
    Ok(async move { rx.await.unwrap_or("shutdown") })
}
