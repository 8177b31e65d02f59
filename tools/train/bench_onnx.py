"""Throughput of the exported depth network under onnxruntime (Python, CPU):
2 intra-op threads, no spinning, batch 64, for several backbone sizes.

Usage: python -m tools.train bench [--configs 64:16:10,64:16:18,…] [--seconds 5] [--json F]
A config is SIZE:WIDTH:DEPTH; weights are random (speed does not depend on them).
"""

import argparse
import json
import os
import tempfile
import time

import numpy as np
import torch

from .export import export_onnx
from .models import DepthNet, NetConfig

DEFAULT_CONFIGS = "64:16:10,64:16:18,64:32:18,96:32:18,128:64:18"


def bench_one(cfg, seconds=5.0, batch=64, threads=2):
    import onnxruntime as ort

    torch.manual_seed(0)
    net = DepthNet(cfg).eval()
    params = sum(p.numel() for p in net.parameters())
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "depth.onnx")
        export_onnx(net, path, 1, ["descriptor"])
        size = os.path.getsize(path)
        so = ort.SessionOptions()
        so.intra_op_num_threads = threads
        so.inter_op_num_threads = 1
        so.add_session_config_entry("session.intra_op.allow_spinning", "0")
        sess = ort.InferenceSession(path, so, providers=["CPUExecutionProvider"])
        x = np.random.default_rng(0).normal(size=(batch, 1, cfg.input_size, cfg.input_size))
        x = x.astype(np.float32)
        sess.run(None, {"input": x})
        n, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds or n < 2:
            sess.run(None, {"input": x})
            n += 1
        dt = time.perf_counter() - t0
    return {
        "input_size": cfg.input_size,
        "width": cfg.width,
        "depth": cfg.depth,
        "descriptor_dim": cfg.descriptor_dim,
        "params": params,
        "onnx_bytes": size,
        "images_per_s": n * batch / dt,
        "batch": batch,
        "threads": threads,
    }


def markdown(rows):
    out = [
        "| input | width | depth | params | ONNX MB | depth images/s |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        out.append(
            f"| {r['input_size']} | {r['width']} | ResNet-{r['depth']} | "
            f"{r['params'] / 1e6:.2f} M | {r['onnx_bytes'] / 1e6:.1f} | "
            f"{r['images_per_s']:.0f} |"
        )
    return "\n".join(out)


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m tools.train bench", description=__doc__)
    ap.add_argument("--configs", default=DEFAULT_CONFIGS)
    ap.add_argument("--dim", type=int, default=128)
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--json")
    a = ap.parse_args(argv)
    rows = []
    for c in a.configs.split(","):
        s, w, d = (int(v) for v in c.split(":"))
        rows.append(bench_one(NetConfig(s, w, d, a.dim), a.seconds, threads=a.threads))
        print(json.dumps(rows[-1]), flush=True)
    print(markdown(rows))
    if a.json:
        with open(a.json, "w") as f:
            json.dump(rows, f, indent=2)
    return rows


if __name__ == "__main__":
    main()
