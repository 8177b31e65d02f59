//! The routes of `viewdex serve`, the middleware that counts and guards
//! them, reading bodies within their limit, and running work on the pool.

use std::path::Path;
use std::pin::Pin;
use std::sync::Arc;
use std::time::Instant;

use axum::body::{Body, Bytes, HttpBody};
use axum::extract::{Request, State};
use axum::http::{header, HeaderMap, HeaderValue, Method, StatusCode};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::Router;
use serde_json::{json, Value};

use super::error::ApiError;
use super::{auth, json, params, App};
use crate::index::Index;
use crate::pose::estimate::PoseNet;
use crate::query::QueryOptions;
use crate::render::{image_io, RgbImage};

/// The routes, each with the fixed label its metrics carry.
pub const ROUTES: [&str; 6] = [
    "/healthz",
    "/metrics",
    "/v1/info",
    "/v1/pose",
    "/v1/query",
    "/v1/reload",
];

/// The service: every route, the 404 and 405 answers, and the middleware
/// (API key, metrics) around all of them.
pub fn router(app: Arc<App>) -> Router {
    Router::new()
        .route("/healthz", get(healthz))
        .route("/metrics", get(metrics))
        .route("/v1/info", get(info))
        .route("/v1/pose", post(pose))
        .route("/v1/query", post(query))
        .route("/v1/reload", post(reload))
        .fallback(not_found)
        .method_not_allowed_fallback(method_not_allowed)
        .layer(axum::middleware::from_fn_with_state(app.clone(), guard))
        .with_state(app)
}

/// A JSON body (one line) with `status`.
pub fn json_response(status: StatusCode, v: &Value) -> Response {
    let mut body = serde_json::to_vec(v).unwrap_or_default();
    body.push(b'\n');
    (status, [(header::CONTENT_TYPE, "application/json")], body).into_response()
}

fn route_label(path: &str) -> &'static str {
    ROUTES
        .iter()
        .find(|r| **r == path)
        .copied()
        .unwrap_or("other")
}

/// Checks the API key (every route but `/healthz`, which load balancers
/// probe) and counts each answer by route and status, with its latency.
async fn guard(State(app): State<Arc<App>>, req: Request, next: Next) -> Response {
    let t0 = Instant::now();
    let route = route_label(req.uri().path());
    let method = req.method().clone();
    let resp =
        if route != "/healthz" && !auth::allowed(app.config.api_key.as_deref(), req.headers()) {
            let mut r = ApiError::new(
            StatusCode::UNAUTHORIZED,
            "missing or wrong API key: send it as `api-key: KEY` or `Authorization: Bearer KEY`",
        )
        .into_response();
            r.headers_mut()
                .insert(header::WWW_AUTHENTICATE, HeaderValue::from_static("Bearer"));
            r
        } else {
            next.run(req).await
        };
    let secs = t0.elapsed().as_secs_f64();
    app.metrics.request(route, resp.status().as_u16(), secs);
    let status = resp.status().as_u16();
    if status >= 500 && status != 503 {
        log::warn!("{method} {route} {status} after {:.1} ms", secs * 1e3);
    } else {
        log::debug!("{method} {route} {status} {:.1} ms", secs * 1e3);
    }
    resp
}

async fn not_found(req: Request) -> Response {
    ApiError::new(
        StatusCode::NOT_FOUND,
        format!(
            "no route {} {} (routes: GET /healthz, GET /metrics, GET /v1/info, POST /v1/pose, POST /v1/query, POST /v1/reload)",
            req.method(),
            req.uri().path()
        ),
    )
    .into_response()
}

async fn method_not_allowed(req: Request) -> Response {
    let want = match req.uri().path() {
        "/v1/pose" | "/v1/query" | "/v1/reload" => Method::POST,
        _ => Method::GET,
    };
    let mut r = ApiError::new(
        StatusCode::METHOD_NOT_ALLOWED,
        format!("{} takes {want}, not {}", req.uri().path(), req.method()),
    )
    .into_response();
    r.headers_mut().insert(
        header::ALLOW,
        HeaderValue::from_str(want.as_str()).expect("a method is a header value"),
    );
    r
}

async fn healthz() -> Response {
    json_response(StatusCode::OK, &json!({"status": "ok"}))
}

async fn metrics(State(app): State<Arc<App>>) -> Response {
    let loaded = app.engine.current();
    let p = &app.pool;
    let text = app.metrics.render(&[
        (
            "viewdex_inflight_requests",
            "Inference requests admitted and not yet answered (waiting or running).",
            p.in_flight() as f64,
        ),
        (
            "viewdex_running_requests",
            "Inference requests running on a worker.",
            p.running() as f64,
        ),
        (
            "viewdex_workers",
            "Inference workers (--workers).",
            p.workers as f64,
        ),
        (
            "viewdex_queue_capacity",
            "Requests that may wait for a worker (--queue).",
            p.queue as f64,
        ),
        (
            "viewdex_index_generation",
            "The serving index: 1 at start, +1 per reload.",
            loaded.generation as f64,
        ),
        (
            "viewdex_index_models",
            "Models in the serving index.",
            loaded.index.n_models() as f64,
        ),
        (
            "viewdex_uptime_seconds",
            "Seconds since the server started.",
            app.started.elapsed().as_secs_f64(),
        ),
    ]);
    (
        StatusCode::OK,
        [(header::CONTENT_TYPE, "text/plain; version=0.0.4")],
        text,
    )
        .into_response()
}

async fn info(State(app): State<Arc<App>>) -> Response {
    let loaded = app.engine.current();
    let mut v = json::index_summary(&loaded.index);
    let net = app.engine.pose(0);
    let c = &app.config;
    v["generation"] = json!(loaded.generation);
    v["opened_unix_s"] = json!(loaded
        .opened
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs()));
    v["networks"] = json!({
        "pose": net.model.path(),
        "backend": net.model.backend().to_string(),
        "pose_categories": net.card.categories,
        "descriptor_dim": net.card.descriptor_dim,
        "mask": net.card.mask.is_some(),
        "depth": app.engine.depth().map(|d| &d.path),
        "replicas": app.engine.replicas(),
    });
    v["server"] = json!({
        "workers": app.pool.workers,
        "queue": app.pool.queue,
        "max_body": c.max_body,
        "timeout_s": c.timeout.as_secs_f64(),
        "api_key": c.api_key.is_some(),
        "limits": {
            "k": params::MAX_K,
            "viewpoints": params::MAX_VIEWPOINTS,
            "rerank": params::MAX_RERANK,
            "verify": params::MAX_VERIFY,
            "ef": params::MAX_EF,
        },
        // What `verify=N` and `refine=true` run with (the start-up flags).
        "render_and_compare": {
            "verify_weight": c.verify.weight,
            "verify_azimuth_deg": c.verify.azimuth_span_deg,
            "verify_elevation_deg": c.verify.elevation_span_deg,
            "verify_prior_per_deg": c.verify.prior_per_deg,
            "mask": c.verify.mask,
            "refine": c.refine_with,
        },
    });
    json_response(StatusCode::OK, &v)
}

async fn reload(State(app): State<Arc<App>>) -> Response {
    let a = app.clone();
    let r = tokio::task::spawn_blocking(move || a.engine.reload()).await;
    match r {
        Ok(Ok(loaded)) => {
            app.metrics.reload(true);
            log::info!(
                "reloaded {} (generation {})",
                app.engine.index_path().display(),
                loaded.generation
            );
            let mut v = json::index_summary(&loaded.index);
            v["generation"] = json!(loaded.generation);
            json_response(StatusCode::OK, &v)
        }
        Ok(Err(why)) => {
            app.metrics.reload(false);
            let serving = app.engine.current().generation;
            log::warn!("reload refused: {why}");
            ApiError::new(
                StatusCode::CONFLICT,
                format!("reload refused, still serving generation {serving}: {why}"),
            )
            .into_response()
        }
        Err(e) => {
            app.metrics.reload(false);
            ApiError::internal(format!("reload failed: {e}")).into_response()
        }
    }
}

/// Reloads the index on SIGHUP, as `POST /v1/reload` does.
pub async fn reload_on_hangup(app: Arc<App>) {
    use tokio::signal::unix::{signal, SignalKind};
    let Ok(mut hup) = signal(SignalKind::hangup()) else {
        log::warn!("cannot listen for SIGHUP: reload with POST /v1/reload");
        return;
    };
    while hup.recv().await.is_some() {
        let a = app.clone();
        match tokio::task::spawn_blocking(move || a.engine.reload()).await {
            Ok(Ok(l)) => {
                app.metrics.reload(true);
                log::info!(
                    "SIGHUP: reloaded {} (generation {})",
                    app.engine.index_path().display(),
                    l.generation
                );
            }
            Ok(Err(why)) => {
                app.metrics.reload(false);
                log::warn!("SIGHUP: reload refused, still serving the old index: {why}");
            }
            Err(e) => log::error!("SIGHUP: reload failed: {e}"),
        }
    }
}

async fn query(State(app): State<Arc<App>>, req: Request) -> Response {
    let deadline = Instant::now() + app.config.timeout;
    query_inner(app, req, deadline)
        .await
        .unwrap_or_else(IntoResponse::into_response)
}

async fn query_inner(app: Arc<App>, req: Request, deadline: Instant) -> Result<Response, ApiError> {
    let (parts, body) = req.into_parts();
    let bytes = read_body(body, &parts.headers, app.config.max_body, deadline).await?;
    let p = params::parse_query(parts.uri.query())?;
    let (v, generation) = run_job(&app, deadline, move |app, slot| {
        let img = decode(&bytes)?;
        let loaded = app.engine.current();
        let net = app.engine.pose(slot);
        let category = p.crop.category.as_deref();
        check_category(net, Some(&loaded.index), category)?;
        let reranker = loaded.reranker(slot);
        if reranker.is_none() && (p.rerank > 0 || p.refine) {
            return Err(ApiError::bad(format!(
                "{}: this server was started without a depth network (--depth-model)",
                if p.rerank > 0 { "rerank" } else { "refine" }
            )));
        }
        let opts = QueryOptions {
            k: p.k,
            viewpoints: p.viewpoints,
            method: p.method(),
            category: p.crop.category.clone(),
            intrinsics: p.crop.checked_intrinsics(img.width, img.height)?,
            rerank: p.rerank,
            verify: crate::verify::VerifyOptions {
                candidates: p.verify,
                ..app.config.verify
            },
            refine: p.refine,
            refine_with: app.config.refine_with,
        };
        let b = p.crop.checked_box(img.width, img.height)?;
        let r = crate::query::query(&loaded.index, &loaded.lookup, net, &img, b, &opts, reranker)
            .map_err(ApiError::from_query)?;
        app.metrics.stages(&r.timings);
        Ok((json::query(&r), loaded.generation))
    })
    .await?;
    let mut r = json_response(StatusCode::OK, &v);
    r.headers_mut()
        .insert("x-viewdex-index-generation", HeaderValue::from(generation));
    Ok(r)
}

async fn pose(State(app): State<Arc<App>>, req: Request) -> Response {
    let deadline = Instant::now() + app.config.timeout;
    pose_inner(app, req, deadline)
        .await
        .unwrap_or_else(IntoResponse::into_response)
}

async fn pose_inner(app: Arc<App>, req: Request, deadline: Instant) -> Result<Response, ApiError> {
    let (parts, body) = req.into_parts();
    let bytes = read_body(body, &parts.headers, app.config.max_body, deadline).await?;
    let p = params::parse_pose(parts.uri.query())?;
    let v = run_job(&app, deadline, move |app, slot| {
        let img = decode(&bytes)?;
        let net = app.engine.pose(slot);
        let category = p.category.as_deref();
        check_category(net, None, category)?;
        let b = p.checked_box(img.width, img.height)?;
        let k = p.checked_intrinsics(img.width, img.height)?;
        let e = net
            .estimate_with_intrinsics(&img, b, &k, category)
            .map_err(ApiError::from_pose)?;
        Ok(json::pose(&e))
    })
    .await?;
    Ok(json_response(StatusCode::OK, &v))
}

/// Refuses a category the pose network has no head for, or (for queries)
/// the index has no rows of.
fn check_category(
    net: &PoseNet,
    index: Option<&Index>,
    category: Option<&str>,
) -> Result<(), ApiError> {
    let Some(c) = category else { return Ok(()) };
    net.head_of(Some(c))
        .map_err(|e| ApiError::bad(format!("category: {e}")))?;
    if let Some(index) = index {
        if index.category_range(c).is_none() {
            let have: Vec<&str> = index
                .manifest
                .categories
                .iter()
                .map(|c| c.name.as_str())
                .collect();
            return Err(ApiError::bad(format!(
                "category: no category {c:?} in the index (it has: {})",
                have.join(", ")
            )));
        }
    }
    Ok(())
}

fn decode(bytes: &[u8]) -> Result<RgbImage, ApiError> {
    if bytes.is_empty() {
        return Err(ApiError::bad(
            "empty body: send the image's bytes (PNG or JPEG) as the request body",
        ));
    }
    image_io::decode_photo(Path::new("body"), bytes).map_err(|e| ApiError::bad(e.to_string()))
}

/// The request body, at most `max` bytes (413 beyond, refused from its
/// `Content-Length` before reading any of it), read by `deadline` (408).
async fn read_body(
    mut body: Body,
    headers: &HeaderMap,
    max: usize,
    deadline: Instant,
) -> Result<Bytes, ApiError> {
    let too_big = |n: String| {
        ApiError::new(
            StatusCode::PAYLOAD_TOO_LARGE,
            format!("body of {n} bytes is over this server's limit of {max} bytes (--max-body)"),
        )
    };
    if let Some(v) = headers.get(header::CONTENT_LENGTH) {
        let n: u64 = v
            .to_str()
            .ok()
            .and_then(|s| s.trim().parse().ok())
            .ok_or_else(|| ApiError::bad("Content-Length: not a whole number"))?;
        if n > max as u64 {
            return Err(too_big(n.to_string()));
        }
    }
    let mut buf = Vec::new();
    let deadline = tokio::time::Instant::from_std(deadline);
    loop {
        let frame = std::future::poll_fn(|cx| Pin::new(&mut body).poll_frame(cx));
        match tokio::time::timeout_at(deadline, frame).await {
            Err(_) => {
                return Err(ApiError::new(
                    StatusCode::REQUEST_TIMEOUT,
                    "the body did not arrive within the request timeout (--timeout)",
                ))
            }
            Ok(None) => break,
            Ok(Some(Err(e))) => return Err(ApiError::bad(format!("reading the body: {e}"))),
            Ok(Some(Ok(f))) => {
                if let Ok(d) = f.into_data() {
                    if buf.len() + d.len() > max {
                        return Err(too_big(format!("more than {max}")));
                    }
                    buf.extend_from_slice(&d);
                }
            }
        }
    }
    Ok(Bytes::from(buf))
}

/// Runs `job` on a worker (a blocking thread, with its slot): admitted at
/// once or refused with 503 when the workers and the queue are full, 503
/// again if no worker frees up before `deadline`, 504 if the job runs past it.
async fn run_job<T: Send + 'static>(
    app: &Arc<App>,
    deadline: Instant,
    job: impl FnOnce(&App, usize) -> Result<T, ApiError> + Send + 'static,
) -> Result<T, ApiError> {
    let timeout_s = app.config.timeout.as_secs_f64();
    let Some(admitted) = app.pool.admit() else {
        return Err(ApiError::busy(format!(
            "busy: {} workers running and {} requests waiting (--workers, --queue); retry shortly",
            app.pool.workers, app.pool.queue
        )));
    };
    let deadline = tokio::time::Instant::from_std(deadline);
    let Ok(turn) = tokio::time::timeout_at(deadline, app.pool.turn()).await else {
        return Err(ApiError::busy(format!(
            "no worker became free within the request timeout of {timeout_s} s (--timeout); retry shortly"
        )));
    };
    let a = app.clone();
    let handle = tokio::task::spawn_blocking(move || {
        let _held = (admitted, &turn);
        if !a.config.test_delay.is_zero() {
            std::thread::sleep(a.config.test_delay);
        }
        job(&a, turn.slot)
    });
    match tokio::time::timeout_at(deadline, handle).await {
        Ok(Ok(r)) => r,
        Ok(Err(e)) => {
            log::error!("a worker failed: {e}");
            Err(ApiError::internal(
                "the worker running this request failed (see the server's log)",
            ))
        }
        Err(_) => Err(ApiError::new(
            StatusCode::GATEWAY_TIMEOUT,
            format!("the request ran past the timeout of {timeout_s} s (--timeout)"),
        )),
    }
}
