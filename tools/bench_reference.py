#!/usr/bin/env python3
"""Runs FAISS (IndexFlatL2, IndexHNSWFlat) and hnswlib on the same vectors
and queries as `viewdex bench`, single-threaded, one query at a time, and
writes the results in the bench CSV schema.

    viewdex bench --out bench-out ...            # writes dataset.json + shards
    /tmp/benchvenv/bin/python tools/bench_reference.py bench-out
    viewdex bench --plot-only bench-out/bench.csv,bench-out/reference.csv --out bench-out/merged

The vectors are read straight from the viewdex shard files (little-endian
f32 matrix at the byte offset given in dataset.json), so all three libraries
search identical data. Recall uses the ground truth exported by the bench
(viewdex exact search, equal to brute force).
"""

import argparse
import json
import os
import sys
import time

import numpy as np

HEADER = ("implementation,method,dtype,n,dim,param,batch,queries,p50_us,p99_us,mean_us,"
          "recall1,recall10,build_s,bytes,open_ms,rss_mb,bw_bound_us")


def rss_mb():
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return 0.0


def stats(us):
    us = np.sort(np.asarray(us))
    i50 = int(round((len(us) - 1) * 0.5))
    i99 = int(round((len(us) - 1) * 0.99))
    return us[i50], us[i99], us.mean()


def recall(got, truth, k):
    t = [x for x in truth[:k] if x != 0xFFFFFFFF]
    if not t:
        return 1.0
    return len(set(int(g) for g in got[:k]) & set(int(x) for x in t)) / len(t)


def row(impl, method, n, dim, param, nq, lat, r1, r10, build_s=0.0, nbytes=0, rss=0.0):
    p50, p99, mean = stats(lat)
    return (f"{impl},{method},f32,{n},{dim},{param},1,{nq},{p50:.3f},{p99:.3f},{mean:.3f},"
            f"{r1:.4f},{r10:.4f},{build_s:.3f},{nbytes},0.0000,{rss:.1f},0.000")


CLOCK = time.perf_counter_ns


def timed_queries(search, queries, gt, k):
    lat, r1, r10 = [], 0.0, 0.0
    for j in range(len(queries)):
        q = queries[j:j + 1]
        t = CLOCK()
        ids = search(q)
        lat.append((CLOCK() - t) / 1e3)
        r1 += recall(ids, gt[j], 1)
        r10 += recall(ids, gt[j], 10)
    nq = len(queries)
    return lat, r1 / nq, r10 / nq


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("bench_dir", help="--out directory of a `viewdex bench` run")
    ap.add_argument("--out", help="CSV to write (default BENCH_DIR/reference.csv)")
    ap.add_argument("--skip-flat-above", type=int, default=10**7, help="skip IndexFlatL2 above this size")
    ap.add_argument("--libs", default="faiss,hnswlib",
                    help="comma-separated: faiss (IndexFlatL2 and IndexHNSWFlat), hnswlib")
    args = ap.parse_args()
    libs = set(args.libs.split(","))

    import faiss
    import hnswlib

    faiss.omp_set_num_threads(1)
    d = json.load(open(os.path.join(args.bench_dir, "dataset.json")))
    global CLOCK
    # Same clock as the Rust bench: this thread's CPU time, or wall time.
    CLOCK = time.thread_time_ns if d.get("clock", "cpu") == "cpu" else time.perf_counter_ns
    dim, k, m, efc, efs = d["dim"], d["k"], d["m"], d["ef_construction"], d["efs"]
    nq = d["n_queries"]
    queries = np.fromfile(d["queries"], dtype="<f4").reshape(nq, dim)
    lines = [HEADER]
    for s in d["sizes"]:
        n = s["n"]
        data = np.memmap(s["shard"], dtype="<f4", mode="r", offset=s["offset"], shape=(n, dim))
        data = np.ascontiguousarray(data)
        gt = np.fromfile(s["gt"], dtype="<u4").reshape(nq, k)
        if "faiss" in libs and n <= args.skip_flat_above:
            flat = faiss.IndexFlatL2(dim)
            flat.add(data)
            search = lambda q: flat.search(q, k)[1][0]
            timed_queries(search, queries[:3], gt[:3], k)
            lat, r1, r10 = timed_queries(search, queries, gt, k)
            print(f"n={n} faiss flat: p50 {stats(lat)[0]:.1f} us, recall@10 {r10:.4f}", file=sys.stderr)
            lines.append(row("faiss", "exact", n, dim, 0, nq, lat, r1, r10, nbytes=data.nbytes))
            del flat
        if not s["hnsw"]:
            continue
        if "faiss" in libs:
            rss0 = rss_mb()
            t = time.perf_counter()
            fh = faiss.IndexHNSWFlat(dim, m)
            fh.hnsw.efConstruction = efc
            fh.add(data)
            fbuild = time.perf_counter() - t
            frss = rss_mb() - rss0
            fbytes = int(faiss.serialize_index(fh).nbytes)  # as faiss.write_index would store it
            print(f"n={n} faiss hnsw built in {fbuild:.1f} s, {fbytes} bytes", file=sys.stderr)
            for ef in efs:
                fh.hnsw.efSearch = max(ef, k)
                search = lambda q: fh.search(q, k)[1][0]
                timed_queries(search, queries[:10], gt[:10], k)
                lat, r1, r10 = timed_queries(search, queries, gt, k)
                print(f"  faiss hnsw ef={ef}: p50 {stats(lat)[0]:.1f} us, recall@10 {r10:.4f}", file=sys.stderr)
                lines.append(row("faiss", "hnsw", n, dim, ef, nq, lat, r1, r10, fbuild, fbytes, frss))
            del fh
        if "hnswlib" in libs:
            rss0 = rss_mb()
            t = time.perf_counter()
            h = hnswlib.Index(space="l2", dim=dim)
            h.init_index(max_elements=n, M=m, ef_construction=efc, random_seed=100)
            h.set_num_threads(1)
            h.add_items(data, np.arange(n), num_threads=1)
            hbuild = time.perf_counter() - t
            hrss = rss_mb() - rss0
            hbytes = int(h.index_file_size())  # as save_index would store it
            print(f"n={n} hnswlib built in {hbuild:.1f} s, {hbytes} bytes", file=sys.stderr)
            for ef in efs:
                h.set_ef(max(ef, k))
                search = lambda q: h.knn_query(q, k=k, num_threads=1)[0][0]
                timed_queries(search, queries[:10], gt[:10], k)
                lat, r1, r10 = timed_queries(search, queries, gt, k)
                print(f"  hnswlib ef={ef}: p50 {stats(lat)[0]:.1f} us, recall@10 {r10:.4f}", file=sys.stderr)
                lines.append(row("hnswlib", "hnsw", n, dim, ef, nq, lat, r1, r10, hbuild, hbytes, hrss))
            del h
    out = args.out or os.path.join(args.bench_dir, "reference.csv")
    with open(out, "w") as f:
        f.write("\n".join(lines) + "\n")
    print(f"wrote {out}", file=sys.stderr)


if __name__ == "__main__":
    main()
