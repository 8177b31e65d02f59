//! Counters and latency histograms of `viewdex serve`, written in the
//! Prometheus text exposition format (`GET /metrics`).

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::sync::Mutex;

use crate::query::Timings;

/// Upper bounds of the latency buckets, seconds.
pub const BUCKETS: [f64; 15] = [
    0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0,
];

/// One latency histogram (cumulative when written).
#[derive(Clone, Debug, Default)]
pub struct Histogram {
    counts: [u64; BUCKETS.len()],
    count: u64,
    sum: f64,
}

impl Histogram {
    pub fn observe(&mut self, seconds: f64) {
        if let Some(i) = BUCKETS.iter().position(|&b| seconds <= b) {
            self.counts[i] += 1;
        }
        self.count += 1;
        self.sum += seconds;
    }

    pub fn count(&self) -> u64 {
        self.count
    }

    fn write(&self, out: &mut String, name: &str, labels: &str) {
        let mut cum = 0;
        for (b, c) in BUCKETS.iter().zip(self.counts) {
            cum += c;
            let _ = writeln!(out, "{name}_bucket{{{labels},le=\"{b}\"}} {cum}");
        }
        let _ = writeln!(out, "{name}_bucket{{{labels},le=\"+Inf\"}} {}", self.count);
        let _ = writeln!(out, "{name}_sum{{{labels}}} {}", self.sum);
        let _ = writeln!(out, "{name}_count{{{labels}}} {}", self.count);
    }
}

/// The query stages timed by `QueryResult::timings`, as metric labels.
pub const STAGES: [&str; 9] = [
    "pose", "network", "pnp", "lookup", "search", "verify", "rerank", "refine", "total",
];

fn stage_ms(t: &Timings) -> [f64; 9] {
    [
        t.pose_ms,
        t.network_ms,
        t.pnp_ms,
        t.lookup_ms,
        t.search_ms,
        t.verify_ms,
        t.rerank_ms,
        t.refine_ms,
        t.total_ms,
    ]
}

#[derive(Default)]
struct Inner {
    /// (route, status) → answered requests.
    requests: BTreeMap<(&'static str, u16), u64>,
    /// route → latency of the whole request.
    latency: BTreeMap<&'static str, Histogram>,
    /// One per entry of [`STAGES`].
    stages: Vec<Histogram>,
    reloads_ok: u64,
    reloads_refused: u64,
}

/// The counters and histograms `/metrics` reports, behind one mutex (a few
/// increments per request); gauges come from their owners at each scrape.
#[derive(Default)]
pub struct Metrics {
    inner: Mutex<Inner>,
}

impl Metrics {
    /// Counts one answered request of `route` (a fixed label, never the raw path).
    pub fn request(&self, route: &'static str, status: u16, seconds: f64) {
        let mut m = self.inner.lock().unwrap_or_else(|p| p.into_inner());
        *m.requests.entry((route, status)).or_default() += 1;
        m.latency.entry(route).or_default().observe(seconds);
    }

    /// Records one query's timings per stage.
    pub fn stages(&self, t: &Timings) {
        let mut m = self.inner.lock().unwrap_or_else(|p| p.into_inner());
        if m.stages.is_empty() {
            m.stages = vec![Histogram::default(); STAGES.len()];
        }
        for (h, ms) in m.stages.iter_mut().zip(stage_ms(t)) {
            h.observe(ms / 1e3);
        }
    }

    pub fn reload(&self, ok: bool) {
        let mut m = self.inner.lock().unwrap_or_else(|p| p.into_inner());
        if ok {
            m.reloads_ok += 1;
        } else {
            m.reloads_refused += 1;
        }
    }

    /// Answered requests of `route` with `status` so far.
    pub fn requests(&self, route: &'static str, status: u16) -> u64 {
        let m = self.inner.lock().unwrap_or_else(|p| p.into_inner());
        m.requests.get(&(route, status)).copied().unwrap_or(0)
    }

    /// The exposition text; `gauges` are (name, help, value) written as they are.
    pub fn render(&self, gauges: &[(&str, &str, f64)]) -> String {
        let m = self.inner.lock().unwrap_or_else(|p| p.into_inner());
        let mut out = String::new();
        out.push_str(
            "# HELP viewdex_http_requests_total HTTP requests answered, by route and status.\n",
        );
        out.push_str("# TYPE viewdex_http_requests_total counter\n");
        for ((route, status), n) in &m.requests {
            let _ = writeln!(
                out,
                "viewdex_http_requests_total{{route=\"{route}\",status=\"{status}\"}} {n}"
            );
        }
        out.push_str("# HELP viewdex_http_request_errors_total HTTP requests answered with a 4xx or 5xx status, by route and status.\n");
        out.push_str("# TYPE viewdex_http_request_errors_total counter\n");
        for ((route, status), n) in m.requests.iter().filter(|((_, s), _)| *s >= 400) {
            let _ = writeln!(
                out,
                "viewdex_http_request_errors_total{{route=\"{route}\",status=\"{status}\"}} {n}"
            );
        }
        out.push_str("# HELP viewdex_http_request_duration_seconds Time from the request's arrival to its answer, by route.\n");
        out.push_str("# TYPE viewdex_http_request_duration_seconds histogram\n");
        for (route, h) in &m.latency {
            h.write(
                &mut out,
                "viewdex_http_request_duration_seconds",
                &format!("route=\"{route}\""),
            );
        }
        out.push_str("# HELP viewdex_query_stage_seconds Time per stage of the answered queries (QueryResult.timings).\n");
        out.push_str("# TYPE viewdex_query_stage_seconds histogram\n");
        for (stage, h) in STAGES.iter().zip(&m.stages) {
            h.write(
                &mut out,
                "viewdex_query_stage_seconds",
                &format!("stage=\"{stage}\""),
            );
        }
        out.push_str("# HELP viewdex_index_reloads_total Index reloads (POST /v1/reload, SIGHUP), by result.\n");
        out.push_str("# TYPE viewdex_index_reloads_total counter\n");
        let _ = writeln!(
            out,
            "viewdex_index_reloads_total{{result=\"ok\"}} {}",
            m.reloads_ok
        );
        let _ = writeln!(
            out,
            "viewdex_index_reloads_total{{result=\"refused\"}} {}",
            m.reloads_refused
        );
        for (name, help, v) in gauges {
            let _ = writeln!(out, "# HELP {name} {help}\n# TYPE {name} gauge\n{name} {v}");
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exposition_is_cumulative_and_labelled() {
        let m = Metrics::default();
        m.request("/v1/query", 200, 0.003);
        m.request("/v1/query", 200, 0.2);
        m.request("/v1/query", 503, 0.0001);
        m.stages(&Timings {
            pose_ms: 2.0,
            total_ms: 3.0,
            ..Timings::default()
        });
        let t = m.render(&[("viewdex_workers", "Inference workers.", 2.0)]);
        assert!(t.contains("viewdex_http_requests_total{route=\"/v1/query\",status=\"200\"} 2\n"));
        assert!(
            t.contains("viewdex_http_request_errors_total{route=\"/v1/query\",status=\"503\"} 1\n")
        );
        assert!(
            !t.contains("viewdex_http_request_errors_total{route=\"/v1/query\",status=\"200\"}")
        );
        assert!(t.contains(
            "viewdex_http_request_duration_seconds_bucket{route=\"/v1/query\",le=\"0.005\"} 2\n"
        ));
        assert!(t.contains(
            "viewdex_http_request_duration_seconds_bucket{route=\"/v1/query\",le=\"+Inf\"} 3\n"
        ));
        assert!(t.contains("viewdex_query_stage_seconds_bucket{stage=\"pose\",le=\"0.0025\"} 1\n"));
        assert!(t.contains("viewdex_query_stage_seconds_count{stage=\"total\"} 1\n"));
        assert!(t.contains("# TYPE viewdex_workers gauge\nviewdex_workers 2\n"));
        assert_eq!(m.requests("/v1/query", 503), 1);
    }
}
