#!/usr/bin/env python3
"""Load test for `viewdex serve` (Python standard library only).

For each concurrency level, that many threads each keep one HTTP/1.1
connection open and send `POST /v1/query` (the same image every time) for
a fixed duration. Per level it reports the requests answered, throughput,
latency percentiles (nearest rank) of the successful ones, the 503s (queue
full) and any other errors.

    # against a running server
    python3 tools/loadtest.py --url http://127.0.0.1:8080 \
        --image fixtures/queries/images/000005.png --params 'framed=1&k=5'

    # or start one for the run (its address is read from its first line)
    python3 tools/loadtest.py --spawn 'target/release/viewdex serve -i IDX --addr 127.0.0.1:0' \
        --image fixtures/queries/images/000005.png --concurrency 1,4,16 --duration 20

Exit status: 0 when every level answered at least one request, 1 otherwise.
"""

import argparse
import http.client
import json
import os
import shlex
import signal
import subprocess
import sys
import threading
import time
import urllib.parse


def percentile(sorted_values, q):
    """Nearest-rank percentile of an ascending list (None when empty)."""
    if not sorted_values:
        return None
    rank = max(1, -(-len(sorted_values) * q // 100))  # ceil(n * q / 100)
    return sorted_values[int(rank) - 1]


class Level:
    """What one concurrency level measured."""

    def __init__(self, concurrency):
        self.concurrency = concurrency
        self.lock = threading.Lock()
        self.latencies_ms = []  # successful (200) requests
        self.busy = 0  # 503 (queue full or no worker in time)
        self.errors = 0  # any other status or a failed connection
        self.statuses = {}
        self.first_error = None
        self.elapsed = 0.0

    def record(self, status, ms, err=None):
        with self.lock:
            self.statuses[status] = self.statuses.get(status, 0) + 1
            if status == 200:
                self.latencies_ms.append(ms)
            elif status == 503:
                self.busy += 1
            else:
                self.errors += 1
                if self.first_error is None:
                    self.first_error = err

    def summary(self):
        lat = sorted(self.latencies_ms)
        answered = sum(self.statuses.values())
        return {
            "concurrency": self.concurrency,
            "seconds": round(self.elapsed, 2),
            "requests": answered,
            "ok": len(lat),
            "busy_503": self.busy,
            "errors": self.errors,
            "throughput_rps": round(len(lat) / self.elapsed, 2) if self.elapsed else 0.0,
            "p50_ms": round(percentile(lat, 50), 1) if lat else None,
            "p90_ms": round(percentile(lat, 90), 1) if lat else None,
            "p99_ms": round(percentile(lat, 99), 1) if lat else None,
            "max_ms": round(lat[-1], 1) if lat else None,
            "statuses": {str(k): v for k, v in sorted(self.statuses.items(), key=lambda kv: str(kv[0]))},
            "first_error": self.first_error,
        }


def client(host, port, path, body, headers, deadline, level, timeout, backoff):
    conn = None
    while time.monotonic() < deadline:
        if conn is None:
            conn = http.client.HTTPConnection(host, port, timeout=timeout)
        t0 = time.perf_counter()
        try:
            conn.request("POST", path, body=body, headers=headers)
            resp = conn.getresponse()
            data = resp.read()
            ms = (time.perf_counter() - t0) * 1e3
            err = None
            if resp.status != 200:
                err = f"{resp.status}: {data[:200].decode('utf-8', 'replace')}"
            level.record(resp.status, ms, err)
            if resp.status == 503 and backoff:
                time.sleep(float(resp.getheader("retry-after", "1") or 1))
            if resp.getheader("connection", "").lower() == "close":
                conn.close()
                conn = None
        except (OSError, http.client.HTTPException) as e:
            level.record("connection", (time.perf_counter() - t0) * 1e3, repr(e))
            conn.close()
            conn = None
            time.sleep(0.05)
    if conn is not None:
        conn.close()


def run_level(host, port, path, body, headers, concurrency, duration, timeout, backoff=False):
    level = Level(concurrency)
    deadline = time.monotonic() + duration
    threads = [
        threading.Thread(
            target=client,
            args=(host, port, path, body, headers, deadline, level, timeout, backoff),
            daemon=True,
        )
        for _ in range(concurrency)
    ]
    t0 = time.monotonic()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    level.elapsed = time.monotonic() - t0
    return level.summary()


def spawn(command):
    """Starts `viewdex serve …`, returning the process and its base URL."""
    proc = subprocess.Popen(shlex.split(command), stdout=subprocess.PIPE, text=True)
    line = proc.stdout.readline().strip()
    prefix = "listening on "
    if not line.startswith(prefix):
        proc.kill()
        sys.exit(f"loadtest: the server did not start (first line {line!r})")
    return proc, line[len(prefix):]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--url", default="http://127.0.0.1:8080", help="the server (default: %(default)s)")
    ap.add_argument("--spawn", metavar="CMD", help="start this `viewdex serve` command for the run instead of --url")
    ap.add_argument("--image", required=True, help="PNG or JPEG sent as every request's body")
    ap.add_argument("--route", default="/v1/query", help="default: %(default)s (or /v1/pose)")
    ap.add_argument("--params", default="framed=1&k=5", help="query string (default: %(default)s)")
    ap.add_argument("--concurrency", default="1,4,16", help="comma-separated levels (default: %(default)s)")
    ap.add_argument("--duration", type=float, default=10.0, help="seconds per level (default: %(default)s)")
    ap.add_argument("--warmup", type=float, default=2.0, help="seconds at concurrency 1 first, not reported")
    ap.add_argument("--timeout", type=float, default=60.0, help="client socket timeout, seconds")
    ap.add_argument("--backoff", action="store_true", help="after a 503, wait its Retry-After before the next request")
    ap.add_argument("--api-key", default=os.environ.get("VIEWDEX_API_KEY"), help="default: $VIEWDEX_API_KEY")
    ap.add_argument("--json", metavar="OUT", help="also write the results as JSON")
    a = ap.parse_args()

    proc = None
    url = a.url
    if a.spawn:
        proc, url = spawn(a.spawn)
    try:
        u = urllib.parse.urlsplit(url)
        host, port = u.hostname, u.port or 80
        path = a.route + ("?" + a.params if a.params else "")
        with open(a.image, "rb") as f:
            body = f.read()
        headers = {"Content-Type": "application/octet-stream"}
        if a.api_key:
            headers["Authorization"] = "Bearer " + a.api_key
        levels = [int(c) for c in a.concurrency.split(",") if c.strip()]
        if a.warmup > 0:
            run_level(host, port, path, body, headers, 1, a.warmup, a.timeout)
        results = []
        print(f"{url}{path}, {len(body)} B body, {a.duration:g} s per level, {os.cpu_count()} client+server cores")
        print(f"{'conc':>4} {'requests':>8} {'ok':>6} {'503':>5} {'errors':>6} {'req/s':>8} {'p50 ms':>8} {'p90 ms':>8} {'p99 ms':>8} {'max ms':>8}")
        for c in levels:
            s = run_level(host, port, path, body, headers, c, a.duration, a.timeout, a.backoff)
            results.append(s)
            fmt = lambda v: "-" if v is None else f"{v:.1f}"
            print(
                f"{c:>4} {s['requests']:>8} {s['ok']:>6} {s['busy_503']:>5} {s['errors']:>6} "
                f"{s['throughput_rps']:>8.2f} {fmt(s['p50_ms']):>8} {fmt(s['p90_ms']):>8} {fmt(s['p99_ms']):>8} {fmt(s['max_ms']):>8}",
                flush=True,
            )
            if s["first_error"]:
                print(f"     first error: {s['first_error']}")
        if a.json:
            with open(a.json, "w") as f:
                json.dump({"url": url, "path": path, "body_bytes": len(body), "levels": results}, f, indent=2)
        return 0 if all(s["ok"] > 0 for s in results) else 1
    finally:
        if proc is not None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                proc.kill()


if __name__ == "__main__":
    sys.exit(main())
