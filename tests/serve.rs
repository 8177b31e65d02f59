//! `viewdex serve` end to end: the real binary on port 0 with the shipped
//! networks and an index of fixture models, spoken to over raw HTTP/1.1.
//! Answers equal `viewdex query --json` / `pose --json` for the same crop;
//! every bad request gets its 4xx JSON error; a full queue is 503 with
//! Retry-After; the API key, reloads and SIGTERM behave as documented.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::{Duration, Instant};

use serde_json::Value;

use crate::support::{fixture_index_with, root, TINY_DEPTH};

/// The binary, run from the repository root (the tests name fixtures by relative paths).
fn viewdex() -> Command {
    let mut c = crate::support::viewdex();
    c.current_dir(root());
    c
}

/// An index of the fixture chairs and cars on a coarse grid, embedded by the
/// shipped depth network (its pose partner is the shipped pose network);
/// built once per test run.
fn fixture_index() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("serve-index");
        let _ = std::fs::remove_dir_all(&dir);
        fixture_index_with(&dir, GRID, "chair,car", &["--model-dir", "fixtures/models"]);
        dir
    })
}

/// The grid of every index these tests build.
const GRID: &str = "az=90,el=0:30:30";

/// A running `viewdex serve`, killed when dropped unless it already exited.
struct Server {
    child: Child,
    port: u16,
    stderr: Arc<Mutex<String>>,
}

impl Server {
    fn start(index: &Path, extra: &[&str]) -> Server {
        Self::start_env(index, extra, &[])
    }

    fn start_env(index: &Path, extra: &[&str], env: &[(&str, &str)]) -> Server {
        let mut cmd = viewdex();
        cmd.arg("serve").arg("-i").arg(index).args([
            "--backend",
            "tract",
            "--model-dir",
            "fixtures/models",
        ]);
        if !extra.contains(&"--addr") {
            cmd.args(["--addr", "127.0.0.1:0"]);
        }
        cmd.env_remove("VIEWDEX_API_KEY");
        for (k, v) in env {
            cmd.env(k, v);
        }
        let mut child = cmd
            .args(extra)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let stderr = Arc::new(Mutex::new(String::new()));
        let mut err = child.stderr.take().unwrap();
        let sink = stderr.clone();
        std::thread::spawn(move || {
            let mut buf = [0u8; 4096];
            while let Ok(n) = err.read(&mut buf) {
                if n == 0 {
                    break;
                }
                sink.lock()
                    .unwrap()
                    .push_str(&String::from_utf8_lossy(&buf[..n]));
            }
        });
        let mut line = String::new();
        BufReader::new(child.stdout.take().unwrap())
            .read_line(&mut line)
            .unwrap();
        let port = line
            .trim()
            .strip_prefix("listening on http://")
            .and_then(|a| a.rsplit(':').next())
            .and_then(|p| p.parse().ok())
            .unwrap_or_else(|| {
                let _ = child.wait();
                panic!("no address in {line:?}; stderr: {}", stderr.lock().unwrap())
            });
        Server {
            child,
            port,
            stderr,
        }
    }

    fn get(&self, path: &str, headers: &[(&str, &str)]) -> Resp {
        http(self.port, "GET", path, headers, b"")
    }

    fn post(&self, path: &str, body: &[u8]) -> Resp {
        http(self.port, "POST", path, &[], body)
    }

    fn signal(&self, sig: i32) {
        assert_eq!(unsafe { libc::kill(self.child.id() as i32, sig) }, 0);
    }

    /// Waits for the process to exit (at most `limit`), returning its status code.
    fn wait(&mut self, limit: Duration) -> Option<i32> {
        let t0 = Instant::now();
        while t0.elapsed() < limit {
            if let Some(s) = self.child.try_wait().unwrap() {
                return s.code();
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        panic!(
            "server still running after {limit:?}; stderr: {}",
            self.stderr.lock().unwrap()
        );
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

#[derive(Debug)]
struct Resp {
    status: u16,
    headers: Vec<(String, String)>,
    body: Vec<u8>,
}

impl Resp {
    fn json(&self) -> Value {
        serde_json::from_slice(&self.body)
            .unwrap_or_else(|e| panic!("{e}: {:?}", String::from_utf8_lossy(&self.body)))
    }

    fn header(&self, name: &str) -> Option<&str> {
        self.headers
            .iter()
            .find(|(k, _)| k.eq_ignore_ascii_case(name))
            .map(|(_, v)| v.as_str())
    }

    /// The `error` message of a JSON error answer.
    fn error(&self) -> String {
        assert_eq!(self.header("content-type"), Some("application/json"));
        self.json()["error"].as_str().unwrap().to_string()
    }
}

/// One HTTP/1.1 exchange on a fresh connection (`Connection: close`).
fn http(port: u16, method: &str, path: &str, headers: &[(&str, &str)], body: &[u8]) -> Resp {
    let mut s = TcpStream::connect(("127.0.0.1", port)).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(60))).unwrap();
    let mut req = format!("{method} {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n");
    for (k, v) in headers {
        req.push_str(&format!("{k}: {v}\r\n"));
    }
    if !headers
        .iter()
        .any(|(k, _)| k.eq_ignore_ascii_case("content-length"))
    {
        req.push_str(&format!("Content-Length: {}\r\n", body.len()));
    }
    req.push_str("\r\n");
    s.write_all(req.as_bytes()).unwrap();
    s.write_all(body).unwrap();
    let mut raw = Vec::new();
    s.read_to_end(&mut raw).unwrap();
    let split = raw
        .windows(4)
        .position(|w| w == b"\r\n\r\n")
        .unwrap_or_else(|| panic!("no header end in {:?}", String::from_utf8_lossy(&raw)));
    let head = String::from_utf8_lossy(&raw[..split]).into_owned();
    let mut lines = head.split("\r\n");
    let status = lines
        .next()
        .unwrap()
        .split(' ')
        .nth(1)
        .unwrap()
        .parse()
        .unwrap();
    let headers = lines
        .filter_map(|l| l.split_once(':'))
        .map(|(k, v)| (k.trim().to_string(), v.trim().to_string()))
        .collect();
    Resp {
        status,
        headers,
        body: raw[split + 4..].to_vec(),
    }
}

/// Equal JSON, numbers to a relative 1e-9 (timings left out).
fn assert_same(a: &Value, b: &Value, at: &str) {
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            let keys = |m: &serde_json::Map<String, Value>| {
                m.keys()
                    .filter(|k| *k != "timings_ms" && *k != "image")
                    .cloned()
                    .collect::<Vec<_>>()
            };
            assert_eq!(keys(x), keys(y), "keys at {at}");
            for k in keys(x) {
                assert_same(&x[&k], &y[&k], &format!("{at}.{k}"));
            }
        }
        (Value::Array(x), Value::Array(y)) => {
            assert_eq!(x.len(), y.len(), "length at {at}");
            for (i, (p, q)) in x.iter().zip(y).enumerate() {
                assert_same(p, q, &format!("{at}[{i}]"));
            }
        }
        (Value::Number(p), Value::Number(q)) => {
            let (p, q) = (p.as_f64().unwrap(), q.as_f64().unwrap());
            assert!(
                (p - q).abs() <= 1e-9 * p.abs().max(q.abs()).max(1.0),
                "{at}: {p} vs {q}"
            );
        }
        _ => assert_eq!(a, b, "at {at}"),
    }
}

fn cli_json(sub: &str, image: &str, extra: &[&str]) -> Value {
    let o = viewdex()
        .arg(sub)
        .args(if sub == "query" {
            vec!["-i", fixture_index().to_str().unwrap()]
        } else {
            vec![]
        })
        .arg(image)
        .args([
            "--json",
            "--backend",
            "tract",
            "--model-dir",
            "fixtures/models",
        ])
        .args(extra)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    v[0].clone()
}

fn read(p: &str) -> Vec<u8> {
    std::fs::read(root().join(p)).unwrap()
}

const CAR: &str = "fixtures/queries/images/000005.png";
const JPEG: &str = "tests/data/crop-000005.jpg";

#[test]
fn answers_as_the_cli_does_and_names_every_bad_request() {
    let mut s = Server::start(fixture_index(), &["--max-body", "200000"]);
    let h = s.get("/healthz", &[]);
    assert_eq!((h.status, h.json()["status"].as_str()), (200, Some("ok")));

    let info = s.get("/v1/info", &[]).json();
    assert_eq!(info["models"], 12);
    assert_eq!(info["viewpoints"], 8);
    assert_eq!(info["dim"], 128);
    assert_eq!(info["dtype"], "f32");
    assert_eq!(info["metric"], "l2");
    assert_eq!(info["embedding"]["name"], "depth.onnx");
    assert_eq!(info["silhouettes"], true);
    assert_eq!(info["generation"], 1);
    // The render-and-compare settings the server runs with: the defaults here.
    let rc = &info["server"]["render_and_compare"];
    assert_eq!(rc["mask"]["colour_weight"], 1.0);
    assert_eq!(rc["mask"]["mirror"], false);
    assert_eq!(rc["refine"]["models"], 1);
    assert_eq!(rc["verify_weight"], 0.05f32 as f64);
    let cats: Vec<&str> = info["categories"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["name"].as_str().unwrap())
        .collect();
    assert_eq!(cats, ["car", "chair"]);

    // The same crop, the same answer as `viewdex query --json`: a framed PNG,
    // and a JPEG with a box, a camera, a category, verification and re-ranking.
    let r = s.post("/v1/query?framed=1&k=5", &read(CAR));
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
    assert_eq!(r.header("x-viewdex-index-generation"), Some("1"));
    let served = r.json();
    assert_eq!(served["results"].as_array().unwrap().len(), 5);
    assert!(served["timings_ms"]["total_ms"].as_f64().unwrap() > 0.0);
    assert_same(
        &served,
        &cli_json("query", CAR, &["--framed", "-k", "5"]),
        "query",
    );

    let q = "box=2,3,60,62&fx=80&cx=31&cy=33&category=car&k=3&viewpoints=2&verify=6&rerank=4";
    let r = s.post(&format!("/v1/query?{q}"), &read(JPEG));
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
    let served = r.json();
    assert!(served["results"][0]["iou"].is_number());
    assert!(served["results"][0]["rerank_distance"].is_number());
    let cli = cli_json(
        "query",
        JPEG,
        &[
            "--bbox",
            "2,3,60,62",
            "--focal",
            "80",
            "--principal",
            "31,33",
            "--category",
            "car",
            "-k",
            "3",
            "--viewpoints",
            "2",
            "--verify",
            "6",
            "--rerank",
            "4",
        ],
    );
    assert_same(&served, &cli, "query with box");

    let r = s.post("/v1/pose?framed=1&category=car", &read(CAR));
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
    assert_same(
        &r.json(),
        &cli_json("pose", CAR, &["--framed", "--category", "car"]),
        "pose",
    );

    // Bad requests: 4xx with a JSON error naming the problem.
    let png = read(CAR);
    for (path, body, status, want) in [
        (
            "/v1/query",
            &b"GIF89a not an image"[..],
            400,
            "not a PNG or JPEG",
        ),
        ("/v1/query", &png[..png.len() / 2], 400, "body"),
        ("/v1/query", b"", 400, "empty body"),
        ("/v1/pose", b"<html>", 400, "not a PNG or JPEG"),
        ("/v1/query?box=1,2,3", &png, 400, "box=1,2,3"),
        ("/v1/query?box=10,10,5,5", &png, 400, "x1 > x0"),
        ("/v1/query?box=0,0,1e-300,1e-300", &png, 400, "box"),
        (
            "/v1/query?category=bus",
            &png,
            400,
            "no category \"bus\" in the index",
        ),
        (
            "/v1/query?category=spaceship",
            &png,
            400,
            "unknown category",
        ),
        ("/v1/pose?category=spaceship", &png, 400, "unknown category"),
        ("/v1/query?k=0", &png, 400, "k=0"),
        ("/v1/query?k=lots", &png, 400, "k=lots"),
        ("/v1/query?rerank=1000000", &png, 400, "rerank=1000000"),
        ("/v1/query?fx=-3", &png, 400, "fx=-3"),
        ("/v1/query?search=hnsw", &png, 400, "no HNSW graphs"),
        ("/v1/query?kk=3", &png, 400, "unknown parameter \"kk\""),
        ("/v1/query?k=1&k=2", &png, 400, "twice"),
        ("/v1/pose?k=3", &png, 400, "unknown parameter \"k\""),
        ("/v1/nothing", b"", 404, "no route POST /v1/nothing"),
    ] {
        let r = s.post(path, body);
        assert_eq!(
            r.status,
            status,
            "{path}: {}",
            String::from_utf8_lossy(&r.body)
        );
        let e = r.error();
        assert!(e.contains(want), "{path}: {e}");
    }
    let r = s.get("/", &[]);
    assert_eq!(r.status, 404);
    let r = s.get("/v1/query", &[]);
    assert_eq!((r.status, r.header("allow")), (405, Some("POST")));
    assert!(r.error().contains("takes POST"));

    // Over the body limit: refused from Content-Length, before the body is sent.
    let r = http(
        s.port,
        "POST",
        "/v1/query",
        &[("Content-Length", "200001"), ("Expect", "100-continue")],
        b"",
    );
    assert_eq!(r.status, 413);
    assert!(r.error().contains("limit of 200000 bytes"), "{}", r.error());

    // Still answering after all of that, and counted.
    assert_eq!(s.post("/v1/pose?framed", &png).status, 200);
    let m = String::from_utf8(s.get("/metrics", &[]).body).unwrap();
    for want in [
        "viewdex_http_requests_total{route=\"/v1/query\",status=\"200\"} 2\n",
        "viewdex_http_requests_total{route=\"/v1/query\",status=\"413\"} 1\n",
        "viewdex_http_request_errors_total{route=\"other\",status=\"404\"} 2\n",
        "viewdex_http_requests_total{route=\"/v1/pose\",status=\"200\"} 2\n",
        "viewdex_query_stage_seconds_count{stage=\"search\"} 2\n",
        "viewdex_query_stage_seconds_bucket{stage=\"total\",le=\"+Inf\"} 2\n",
        "# TYPE viewdex_http_request_duration_seconds histogram\n",
        "viewdex_index_generation 1\n",
    ] {
        assert!(m.contains(want), "{want:?} not in\n{m}");
    }

    s.signal(libc::SIGTERM);
    assert_eq!(s.wait(Duration::from_secs(20)), Some(0));
}

/// Waits until `/metrics` shows `n` inference requests admitted.
fn wait_in_flight(s: &Server, n: usize) {
    let want = format!("\nviewdex_inflight_requests {n}\n");
    let t0 = Instant::now();
    while !String::from_utf8(s.get("/metrics", &[]).body)
        .unwrap()
        .contains(&want)
    {
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "never {n} in flight"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn a_full_queue_is_503_with_retry_after_and_sigterm_finishes_what_runs() {
    // One worker, one waiting place, each job 2 s: with one running and one
    // waiting, a third request is turned away at once.
    let delay = Duration::from_millis(2000);
    let mut s = Server::start(
        fixture_index(),
        &["--workers", "1", "--queue", "1", "--test-delay-ms", "2000"],
    );
    let png = read(CAR);
    let port = s.port;
    let spawn = || {
        let png = png.clone();
        std::thread::spawn(move || http(port, "POST", "/v1/query?framed", &[], &png))
    };
    let a = spawn();
    let b = spawn();
    wait_in_flight(&s, 2);
    let t0 = Instant::now();
    let c = s.post("/v1/query?framed", &png);
    let took = t0.elapsed();
    assert_eq!(c.status, 503, "{}", String::from_utf8_lossy(&c.body));
    assert_eq!(c.header("retry-after"), Some("1"));
    assert!(c.error().contains("--queue"), "{}", c.error());
    assert!(took < delay, "refused at once, not after {took:?}");
    assert_eq!(a.join().unwrap().status, 200);
    assert_eq!(b.join().unwrap().status, 200);
    let m = String::from_utf8(s.get("/metrics", &[]).body).unwrap();
    assert!(
        m.contains("viewdex_http_requests_total{route=\"/v1/query\",status=\"503\"} 1\n"),
        "{m}"
    );

    // SIGTERM while a query runs: it is answered, then the server exits 0.
    let running = spawn();
    wait_in_flight(&s, 1);
    s.signal(libc::SIGTERM);
    let r = running.join().unwrap();
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
    assert_eq!(s.wait(Duration::from_secs(30)), Some(0));
    assert!(s.stderr.lock().unwrap().contains("SIGTERM"));
}

#[test]
fn a_request_past_its_timeout_is_504() {
    let s = Server::start(
        fixture_index(),
        &[
            "--workers",
            "1",
            "--timeout",
            "0.3",
            "--test-delay-ms",
            "1000",
        ],
    );
    let r = s.post("/v1/pose?framed", &read(CAR));
    assert_eq!(r.status, 504, "{}", String::from_utf8_lossy(&r.body));
    assert!(r.error().contains("timeout"), "{}", r.error());
}

#[test]
fn an_api_key_guards_every_route_but_healthz_and_public_addresses_need_one() {
    // Not on 0.0.0.0 without a key: refused at start, naming the way out.
    let o = viewdex()
        .args(["serve", "-i"])
        .arg(fixture_index())
        .args(["--addr", "0.0.0.0:0", "--backend", "tract"])
        .env_remove("VIEWDEX_API_KEY")
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("refusing to listen on 0.0.0.0:0 without an API key"),
        "{err}"
    );
    assert!(err.contains("VIEWDEX_API_KEY"), "{err}");

    // With a key (here from the environment) it listens there, and asks for it.
    let s = Server::start_env(
        fixture_index(),
        &["--addr", "0.0.0.0:0"],
        &[("VIEWDEX_API_KEY", "s3cret-key")],
    );
    assert_eq!(s.get("/healthz", &[]).status, 200);
    for headers in [
        &[][..],
        &[("api-key", "wrong")][..],
        &[("Authorization", "Bearer s3cret-kex")][..],
        &[("Authorization", "Basic s3cret-key")][..],
    ] {
        let r = s.get("/v1/info", headers);
        assert_eq!(r.status, 401, "{headers:?}");
        assert_eq!(r.header("www-authenticate"), Some("Bearer"));
        assert!(r.error().contains("API key"));
    }
    assert_eq!(s.get("/v1/info", &[("api-key", "s3cret-key")]).status, 200);
    assert_eq!(
        s.get("/metrics", &[("Authorization", "Bearer s3cret-key")])
            .status,
        200
    );
    let r = http(s.port, "POST", "/v1/query", &[], b"x");
    assert_eq!(r.status, 401);
}

#[test]
fn reload_swaps_the_index_or_refuses_and_keeps_serving_the_old_one() {
    let tmp = tempfile::tempdir().unwrap();
    let idx = tmp.path().join("idx");
    std::fs::create_dir(&idx).unwrap();
    for e in std::fs::read_dir(fixture_index()).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), idx.join(e.file_name())).unwrap();
    }
    let s = Server::start(&idx, &[]);
    let png = read(CAR);
    let query = |want_generation: &str| {
        let r = s.post("/v1/query?framed", &png);
        assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
        assert_eq!(
            r.header("x-viewdex-index-generation"),
            Some(want_generation)
        );
    };
    query("1");
    let r = s.post("/v1/reload", b"");
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
    assert_eq!(r.json()["generation"], 2);
    query("2");

    // Gone: refused; the mapped old index keeps answering.
    let old = tmp.path().join("idx-old");
    std::fs::rename(&idx, &old).unwrap();
    let r = s.post("/v1/reload", b"");
    assert_eq!(r.status, 409);
    let e = r.error();
    assert!(
        e.contains("still serving generation 2") && e.contains("opening"),
        "{e}"
    );
    query("2");

    // Embedded by another depth network than the pose network's partner: refused.
    fixture_index_with(&idx, GRID, "chair", &["--depth-model", TINY_DEPTH]);
    let r = s.post("/v1/reload", b"");
    assert_eq!(r.status, 409);
    let e = r.error();
    assert!(e.contains("another depth network"), "{e}");
    query("2");
    assert_eq!(s.get("/v1/info", &[]).json()["models"], 12);

    // Back in place, reloaded by SIGHUP.
    std::fs::remove_dir_all(&idx).unwrap();
    std::fs::rename(&old, &idx).unwrap();
    s.signal(libc::SIGHUP);
    let t0 = Instant::now();
    while s.get("/v1/info", &[]).json()["generation"] != 3 {
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "no reload on SIGHUP"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    query("3");
    let m = String::from_utf8(s.get("/metrics", &[]).body).unwrap();
    assert!(
        m.contains("viewdex_index_reloads_total{result=\"ok\"} 2\n"),
        "{m}"
    );
    assert!(
        m.contains("viewdex_index_reloads_total{result=\"refused\"} 2\n"),
        "{m}"
    );
}
