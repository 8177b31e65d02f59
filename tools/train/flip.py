"""A front–back check: which of two pose hypotheses (a pose and its twin turned
180° about the object's up axis) explains a crop better.

Silhouettes cannot tell a left–right symmetric object's front view from its back
view (README, "Where the rest is"); the crop's appearance can. The check reads
the crop through the exported pose network's frozen feature maps (strides 8 and
16, as the silhouette head does) and the hypothesis as our renderer's depth of
the model under the crop's camera, and scores their agreement; a pair of
hypotheses is ranked by the difference of the scores.

The exported ``flip.onnx`` has one input [N, 4, S, S]: channels 0–2 the pose
network's input (its card's RGB encoding), channel 3 the hypothesis' linear
camera depth in object units (0 = background; the mesh stretched to the
predicted box, under the crop's camera). Its one output ``score`` [N] is larger
for the better hypothesis. The pose graph inside it is the pose network's, so
the check is tied to that network (``pose_checksum`` in its card).

Training pairs come from crop folders (``gen-queries`` or Blender) and, for each,
our renderer's depth of every record at object turns δ and 180°+δ
(``viewdex render --annotations A --object-turn T --size 64 -o DIR/tT``):

    python -m tools.train flip --pose fixtures/models/pose.onnx \
        --data Q1:R1 Q2:R2 --val QV:RV --turns 0 15 --out models/
"""

import argparse
import json
import os
import sys
import time
import zlib

import numpy as np
import onnx
import torch
from onnx import compose, helper
from PIL import Image
from torch import nn
from torch.nn import functional as F

from . import card as cardlib
from .data import DataError, read_jsonl
from .export import run_onnx
from .mask import feature_tensors, strip_mask_head, with_feature_outputs

STRIDES = (8, 16)
DEPTH_PNG_SCALE = 10000.0
# The text chunk viewdex writes the depth PNG's scale into (render::image_io).
DEPTH_SCALE_KEY = "viewdex-depth-scale"


def shrink_rgb(img, size):
    """The crop as the pose network sees it in ``viewdex eval`` (the whole crop
    resampled bilinearly at pixel centres): an exact k×k block mean for a side
    k times the network's."""
    s = img.shape[0]
    if s == size:
        return img
    if s % size:
        raise DataError(f"crop side {s} is not a multiple of {size}")
    k = s // size
    x = img.reshape(size, k, size, k, 3).astype(np.float64).mean(axis=(1, 3))
    return np.clip(np.round(x), 0, 255).astype(np.uint8)


def load_folder(folder, renders, turns, size):
    """RGB crops [n, S, S, 3] and depths [n, T, 2, S, S] (turn δ, 180+δ for each δ of
    ``turns``), with the records kept (skipped: symmetric models of even order,
    whose twin is the same view, and missing renders)."""
    jsonl, records = read_jsonl(folder)
    base = os.path.dirname(os.path.abspath(jsonl))
    rgbs, depths, kept = [], [], []
    for line, r in enumerate(records):
        sym = int(r.get("symmetry", 1))
        if sym == 0 or sym % 2 == 0:
            continue
        pair = []
        try:
            for d in turns:
                for t in (d, 180 + d):
                    p = os.path.join(renders, f"t{t:g}", f"{line:06d}.png")
                    im = Image.open(p)
                    scale = float(im.info.get(DEPTH_SCALE_KEY, DEPTH_PNG_SCALE))
                    z = np.asarray(im, dtype=np.float32) / scale
                    if z.shape != (size, size):
                        raise DataError(f"{p} is {z.shape}, expected {size}×{size}")
                    pair.append(z)
        except FileNotFoundError:
            continue
        if not (pair[0] > 0).any():
            continue
        img = np.asarray(Image.open(os.path.join(base, r["image"])).convert("RGB"))
        rgbs.append(shrink_rgb(img, size))
        depths.append(np.stack(pair).reshape(len(turns), 2, size, size))
        kept.append(r)
    if not kept:
        raise DataError(f"{jsonl}: no usable records with renders under {renders}")
    return np.stack(rgbs), np.stack(depths).astype(np.float16), kept


def normalise_depth(z):
    """Raw depth [N, 1, S, S] → [N, 2, S, S]: the silhouette and the depth less
    its mean over the object, in object units (the model's longest side is 1)."""
    m = (z > 0).to(z.dtype)
    n = m.sum(dim=(2, 3), keepdim=True).clamp(min=1.0)
    mean = (z * m).sum(dim=(2, 3), keepdim=True) / n
    rel = ((z - mean) * m * 4.0).clamp(-3.0, 3.0)
    return torch.cat([m, rel], dim=1)


def cbr(cin, cout, stride=1):
    return nn.Sequential(
        nn.Conv2d(cin, cout, 3, stride, 1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True)
    )


class FlipHead(nn.Module):
    """Pose features at strides 8 and 16 + the hypothesis depth → a score."""

    def __init__(self, c8, c16):
        super().__init__()
        self.depth = nn.Sequential(
            cbr(2, 16, 2), cbr(16, 16), cbr(16, 32, 2), cbr(32, 32), cbr(32, 64, 2)
        )
        self.fuse8 = nn.Sequential(cbr(c8 + 64, 96), cbr(96, 96, 2))
        self.fuse16 = nn.Sequential(cbr(96 + c16, 128), cbr(128, 128))
        self.out = nn.Sequential(nn.Linear(256, 64), nn.ReLU(inplace=True), nn.Linear(64, 1))

    def forward(self, f8, f16, z):
        d = self.depth(normalise_depth(z))
        x = self.fuse8(torch.cat([f8, d], 1))
        x = self.fuse16(torch.cat([x, f16], 1))
        x = torch.cat([x.mean(dim=(2, 3)), x.amax(dim=(2, 3))], 1)
        return self.out(x)[:, 0]


def features(pose_path, rgb, names, bs=256):
    model = with_feature_outputs(strip_mask_head(onnx.load(pose_path)), feature_list(pose_path))
    tmp = pose_path + ".flipfeatures.tmp.onnx"
    onnx.save(model, tmp)
    try:
        outs = [[] for _ in names]
        for a in range(0, len(rgb), bs):
            o = run_onnx(tmp, cardlib.encode_rgb(rgb[a : a + bs]))
            for k, n in enumerate(names):
                outs[k].append(o[n].astype(np.float16))
    finally:
        os.remove(tmp)
    return [np.concatenate(o) for o in outs]


def feature_list(pose_path):
    feats, _ = feature_tensors(strip_mask_head(onnx.load(pose_path)))
    return feats


def shifted(z, dx, dy):
    """Depth images moved by whole pixels (zeros enter): PnP's error in the
    object's image position, which both hypotheses of a pair share."""
    return torch.roll(z, shifts=(dy, dx), dims=(2, 3)) * 1.0


def pair_scores(head, f8, f16, zp, zn):
    n = len(zp)
    s = head(torch.cat([f8, f8]), torch.cat([f16, f16]), torch.cat([zp, zn]))
    return s[:n], s[n:]


def evaluate(head, data, cats, bs=512):
    """Share of pairs (turn 0 against 180) ranked right, overall and per category."""
    f8, f16, z = data
    head.eval()
    right = []
    with torch.no_grad():
        for a in range(0, len(z), bs):
            zz = torch.from_numpy(z[a : a + bs, 0].astype(np.float32))
            sp, sn = pair_scores(
                head,
                torch.from_numpy(f8[a : a + bs].astype(np.float32)),
                torch.from_numpy(f16[a : a + bs].astype(np.float32)),
                zz[:, 0:1],
                zz[:, 1:2],
            )
            right.append((sp > sn).numpy())
    right = np.concatenate(right)
    per = {c: float(right[cats == c].mean()) for c in sorted(set(cats))}
    return float(right.mean()), per


def export(pose_path, head, feats, size, out_path):
    """flip.onnx: one [N, 4, S, S] input split into the pose graph's RGB input
    and the head's depth; output ``score``."""
    pose = with_feature_outputs(strip_mask_head(onnx.load(pose_path)), feats)
    head = head.cpu().eval()
    (n8, c8), (n16, c16) = feats
    tmp = out_path + ".head.onnx"
    dummy = (
        torch.zeros(2, c8, size // 8, size // 8),
        torch.zeros(2, c16, size // 16, size // 16),
        torch.zeros(2, 1, size, size),
    )
    torch.onnx.export(
        head,
        dummy,
        tmp,
        dynamo=False,
        opset_version=17,
        input_names=["f8", "f16", "z"],
        output_names=["score"],
        dynamic_axes={k: {0: "batch"} for k in ["f8", "f16", "z", "score"]},
    )
    hm = compose.add_prefix(onnx.load(tmp), "fliphead/")
    os.remove(tmp)
    split = helper.make_graph(
        [
            helper.make_node(
                "Split",
                ["input4", "split_sizes"],
                ["input", "split_depth"],
                axis=1,
            )
        ],
        "split",
        [helper.make_tensor_value_info("input4", onnx.TensorProto.FLOAT, ["batch", 4, size, size])],
        [
            helper.make_tensor_value_info("input", onnx.TensorProto.FLOAT, ["batch", 3, size, size]),
            helper.make_tensor_value_info(
                "split_depth", onnx.TensorProto.FLOAT, ["batch", 1, size, size]
            ),
        ],
        [helper.make_tensor("split_sizes", onnx.TensorProto.INT64, [2], [3, 1])],
    )
    opset = [o for o in pose.opset_import if o.domain in ("", "ai.onnx")][0].version
    sm = helper.make_model(split, opset_imports=[helper.make_opsetid("", opset)])
    sm.ir_version = pose.ir_version
    # Rename the pose graph's input so the split feeds it.
    pose_in = compose.add_prefix(pose, "pose/", rename_inputs=True)
    first = compose.merge_models(
        sm,
        pose_in,
        io_map=[("input", "pose/input")],
        outputs=["split_depth", "pose/" + n8, "pose/" + n16],
    )
    hm.ir_version = first.ir_version
    merged = compose.merge_models(
        first,
        hm,
        io_map=[
            ("pose/" + n8, "fliphead/f8"),
            ("pose/" + n16, "fliphead/f16"),
            ("split_depth", "fliphead/z"),
        ],
        outputs=["fliphead/score"],
    )
    merged.graph.node.append(helper.make_node("Identity", ["fliphead/score"], ["score"]))
    merged.graph.output[0].name = "score"
    # The public input name is "input" (OnnxModel feeds the first input).
    onnx.checker.check_model(merged)
    onnx.save(merged, out_path)


def file_checksum(path):
    """viewdex's ``embed::file_checksum``: ``crc32:<hex>:<bytes>``."""
    with open(path, "rb") as f:
        b = f.read()
    return f"crc32:{zlib.crc32(b) & 0xFFFFFFFF:08x}:{len(b)}"


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m tools.train flip", description=__doc__)
    ap.add_argument("--pose", required=True, help="the exported pose network")
    ap.add_argument("--data", nargs="+", required=True, help="CROPS:RENDERS folder pairs")
    ap.add_argument("--val", nargs="+", required=True, help="CROPS:RENDERS folder pairs")
    ap.add_argument("--turns", nargs="+", type=float, default=[0.0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--epochs", type=int, default=8)
    ap.add_argument("--lr", type=float, default=2e-3)
    ap.add_argument("--batch", type=int, default=128)
    ap.add_argument("--shift", type=int, default=3, help="largest random shift of the depths (px)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)
    torch.manual_seed(a.seed)
    rng = np.random.default_rng(a.seed)
    t0 = time.time()
    os.makedirs(a.out, exist_ok=True)
    size = json.load(open(os.path.splitext(a.pose)[0] + ".json"))["input_size"]
    feats = feature_list(a.pose)
    f8n, f16n = [f for f, st in zip(feats, (2, 4, 8, 16)) if st in STRIDES]
    names = [f8n[0], f16n[0]]

    def load(specs, turns):
        F8, F16, Z, C = [], [], [], []
        for spec in specs:
            crops, renders = spec.split(":")
            rgb, z, recs = load_folder(crops, renders, turns, size)
            f8, f16 = features(a.pose, rgb, names)
            F8.append(f8), F16.append(f16), Z.append(z)
            C += [r.get("category", "?") for r in recs]
            print(f"{crops}: {len(recs)} crops", flush=True)
        return (np.concatenate(F8), np.concatenate(F16), np.concatenate(Z)), np.array(C)

    train, _ = load(a.data, a.turns)
    vals = [(spec.split(":")[0], *load([spec], [0.0])) for spec in a.val]
    print(f"loaded in {time.time() - t0:.0f} s: {len(train[2])} train crops", flush=True)
    head = FlipHead(f8n[1], f16n[1])
    opt = torch.optim.AdamW(head.parameters(), lr=a.lr, weight_decay=1e-4)
    n = len(train[2])
    steps = a.epochs * (n // a.batch)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=a.lr, total_steps=max(steps, 1))
    best = (-1.0, None)
    log = []
    for ep in range(a.epochs):
        head.train()
        perm = rng.permutation(n)
        tot = 0.0
        for s in range(n // a.batch):
            b = perm[s * a.batch : (s + 1) * a.batch]
            k = rng.integers(0, len(a.turns), len(b))
            z = torch.from_numpy(train[2][b, k].astype(np.float32))
            dx, dy = (int(v) for v in rng.integers(-a.shift, a.shift + 1, 2))
            zp, zn = shifted(z[:, 0:1], dx, dy), shifted(z[:, 1:2], dx, dy)
            sp, sn = pair_scores(
                head,
                torch.from_numpy(train[0][b].astype(np.float32)),
                torch.from_numpy(train[1][b].astype(np.float32)),
                zp,
                zn,
            )
            loss = F.softplus(sn - sp).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
            tot += loss.item()
        res = [(name, *evaluate(head, v, c)) for name, v, c in vals]
        # Chosen on the mean over the val folders (each a share of its pairs).
        acc = float(np.mean([r[1] for r in res]))
        log.append(
            {
                "epoch": ep + 1,
                "loss": tot / max(1, n // a.batch),
                "val_acc": acc,
                "val": {name: {"right": r, "per": per} for name, r, per in res},
            }
        )
        print(f"epoch {ep + 1}: loss {log[-1]['loss']:.4f} ({time.time() - t0:.0f} s)", flush=True)
        for name, r, per in res:
            print(
                f"  {name}: pairs right {r:.3f} "
                + " ".join(f"{c[:5]} {v:.2f}" for c, v in per.items()),
                flush=True,
            )
        if acc > best[0]:
            best = (acc, {k: v.clone() for k, v in head.state_dict().items()})
    head.load_state_dict(best[1])
    torch.save(head.state_dict(), os.path.join(a.out, "flip.pt"))
    path = os.path.join(a.out, "flip.onnx")
    export(a.pose, head, [f8n, f16n], size, path)
    # The exported graph must agree with the head it was made from.
    x = np.concatenate(
        [cardlib.encode_rgb(np.zeros((2, size, size, 3), np.uint8)), np.full((2, 1, size, size), 3.0, np.float32)],
        axis=1,
    )
    import onnxruntime as ort

    sess = ort.InferenceSession(path, providers=["CPUExecutionProvider"])
    got = sess.run(None, {sess.get_inputs()[0].name: x})[0]
    card = {
        "kind": "flip",
        "input_size": size,
        "channels": "rgb+depth",
        "pose_checksum": file_checksum(a.pose),
        "turns": a.turns,
        "data": a.data,
        "val": a.val,
        "val_pairs_right": best[0],
        "epochs": a.epochs,
        "seconds": round(time.time() - t0),
        "log": log,
        "golden": {"input": "rgb of zeros, depth 3.0", "score": got.tolist()},
    }
    with open(os.path.join(a.out, "flip.json"), "w") as f:
        json.dump(card, f, indent=2)
    print(f"wrote {path} (val pairs right {best[0]:.3f}, {time.time() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
