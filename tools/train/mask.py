"""A silhouette head for an exported pose network, trained on its frozen features.

The pose network's outputs (``pose``, ``descriptor``) stay bit for bit what they
were: the head reads the backbone's feature maps at strides 2, 4, 8 and 16 (the
last ReLU of each resolution, found in the ONNX graph) plus the input pooled to
stride 2, and a small U-Net-style decoder turns them into ``mask`` logits
[N, 1, S/2, S/2] of the object's visible silhouette over the whole crop. The
decoder is exported on its own and grafted onto the pose graph, so the depth
network stays paired (``paired_depth``) and every index built with it stays
valid.

Targets come from ``viewdex gen-queries`` crops: the object's depth render
(> 0) at the crop's camera, 2×2-averaged (a soft target at the output's
resolution); crops with an occluder are skipped (their depth shows hidden
parts too).

With ``--input-size`` (a multiple of the pose network's side) the grafted
graph takes larger crops: the pose backbone sees them average-pooled to its
own side, inside the graph, and the head sees them whole.

    python -m tools.train mask --pose fixtures/models/pose.onnx --data Q1 Q2 \
        --val QVAL --out models/ [--epochs 12] [--input-size 128 --rgb-branch deep]
"""

import argparse
import json
import os
import shutil
import sys
import time

import numpy as np
import onnx
import torch
from onnx import compose, helper, shape_inference
from torch import nn
from torch.nn import functional as F

from . import card as cardlib
from .data import DataError, load_samples
from .export import GOLDEN_BATCH, golden_input, run_onnx, write_golden

FEATURE_STRIDES = (2, 4, 8, 16)
# With `--input-size` above the pose network's own, the grafted graph takes the
# larger crop, the pose backbone sees it average-pooled to its own size (this
# node's output), and the head sees it whole.
POOLED_INPUT = "pose_input"


def feature_tensors(model):
    """Names and channels of the last ReLU output of each resolution before pooling."""
    inferred = shape_inference.infer_shapes(model)
    shapes = {
        v.name: [d.dim_value for d in v.type.tensor_type.shape.dim]
        for v in inferred.graph.value_info
    }
    size = input_side(model)
    last = {}
    for n in model.graph.node:
        if n.op_type == "GlobalAveragePool":
            break
        if n.op_type == "Relu" and n.output[0] in shapes:
            s = shapes[n.output[0]]
            if len(s) == 4 and s[2] > 0:
                last[size // s[2]] = (n.output[0], s[1])
    missing = [st for st in FEATURE_STRIDES if st not in last]
    if missing:
        raise ValueError(f"pose graph has no ReLU feature map at stride(s) {missing}")
    return [last[st] for st in FEATURE_STRIDES], size


def input_side(model):
    return model.graph.input[0].type.tensor_type.shape.dim[2].dim_value


def with_pooled_input(model, size):
    """The pose graph taking ``size`` px crops, average-pooled in the graph to
    the side it was trained at (a whole multiple of it), so that a head can see
    the crop at ``size`` while pose and descriptor see what they always saw."""
    own = input_side(model)
    if size == own:
        return model
    if size < own or size % own:
        raise ValueError(f"--input-size {size}: a whole multiple of the pose network's {own} px")
    f = size // own
    m = onnx.ModelProto()
    m.CopyFrom(model)
    name = m.graph.input[0].name
    for n in m.graph.node:
        for i, x in enumerate(n.input):
            if x == name:
                n.input[i] = POOLED_INPUT
    pool = helper.make_node(
        "AveragePool", [name], [POOLED_INPUT], kernel_shape=[f, f], strides=[f, f],
        name="pose_input_pool",
    )
    m.graph.node.insert(0, pool)
    dims = m.graph.input[0].type.tensor_type.shape.dim
    dims[2].dim_value = size
    dims[3].dim_value = size
    onnx.checker.check_model(m)
    return m


def _without_pooled_input(m):
    """Undoes `with_pooled_input` in place (a graph without the pool is left as is)."""
    pools = [n for n in m.graph.node if POOLED_INPUT in n.output]
    if not pools:
        return m
    f = int(next(a for a in pools[0].attribute if a.name == "kernel_shape").ints[0])
    name = m.graph.input[0].name
    keep = [n for n in m.graph.node if POOLED_INPUT not in n.output]
    for n in keep:
        for i, x in enumerate(n.input):
            if x == POOLED_INPUT:
                n.input[i] = name
    del m.graph.node[:]
    m.graph.node.extend(keep)
    dims = m.graph.input[0].type.tensor_type.shape.dim
    dims[2].dim_value //= f
    dims[3].dim_value //= f
    return m


def strip_mask_head(model):
    """The pose graph without a silhouette head grafted earlier (its "mask"
    output, the maskhead/ nodes and weights, the input copy, the input pool of
    a head that saw a larger crop), so that a shipped network can get a new
    head; a graph without one is returned as is."""
    if not any(o.name == "mask" for o in model.graph.output):
        return model
    m = onnx.ModelProto()
    m.CopyFrom(model)
    drop = {"mask", "mask_input_copy"}
    keep = [
        n for n in m.graph.node if not any(o in drop or o.startswith("maskhead/") for o in n.output)
    ]
    del m.graph.node[:]
    m.graph.node.extend(keep)
    outs = [o for o in m.graph.output if o.name not in drop]
    del m.graph.output[:]
    m.graph.output.extend(outs)
    inits = [i for i in m.graph.initializer if not i.name.startswith("maskhead/")]
    del m.graph.initializer[:]
    m.graph.initializer.extend(inits)
    dropped = lambda v: v.name.startswith("maskhead/") or v.name == POOLED_INPUT
    vis = [v for v in m.graph.value_info if not dropped(v)]
    del m.graph.value_info[:]
    m.graph.value_info.extend(vis)
    _without_pooled_input(m)
    onnx.checker.check_model(m)
    return m


def with_feature_outputs(model, feats):
    """A copy of the pose graph that also outputs the feature maps and its input."""
    m = onnx.ModelProto()
    m.CopyFrom(model)
    for name, c in feats:
        m.graph.output.append(
            helper.make_tensor_value_info(name, onnx.TensorProto.FLOAT, ["batch", c, None, None])
        )
    m.graph.node.append(helper.make_node("Identity", ["input"], ["mask_input_copy"]))
    m.graph.output.append(
        helper.make_tensor_value_info("mask_input_copy", onnx.TensorProto.FLOAT, None)
    )
    return m


def cbr(cin, cout):
    return nn.Sequential(
        nn.Conv2d(cin, cout, 3, 1, 1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True)
    )


RGB_BRANCHES = ("small", "deep")


def down(cin, cout):
    """A stride-2 3×3 conv, batch norm, ReLU."""
    return nn.Sequential(
        nn.Conv2d(cin, cout, 3, 2, 1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True)
    )


class MaskDecoder(nn.Module):
    """Feature maps at strides 2/4/8/16 + the input → mask logits at stride 2
    (of the pose network's side; ``scale`` 2: the input is twice that side).

    A trainable branch on the full-resolution input brings the edges that the
    frozen pose features keep only coarsely: ``small`` is two 3×3 convs to
    stride 2; ``deep`` is an encoder of its own (strides 2, 4 and 8) whose
    maps join the decoder at every level, so thin parts (wings, chair legs)
    are learnt for the silhouette rather than for the pose.
    """

    def __init__(self, chans, rgb="small", scale=1):
        super().__init__()
        if rgb not in RGB_BRANCHES:
            raise ValueError(f"rgb branch {rgb!r}: one of {', '.join(RGB_BRANCHES)}")
        if scale not in (1, 2) or (scale == 2 and rgb != "deep"):
            raise ValueError(f"input scale {scale}: 1, or 2 with the deep branch")
        self.rgb_kind = rgb
        c1, c2, c3, c4 = chans
        e = (24, 0, 0) if rgb == "small" else (24, 32, 48)
        self.l4 = cbr(c4, 96)
        self.l3 = cbr(96 + c3 + e[2], 64)
        self.l2 = cbr(64 + c2 + e[1], 48)
        if rgb == "small":
            # `down`'s layers unpacked: the parameter names older mask.pt files have.
            self.rgb = nn.Sequential(cbr(3, 16), *down(16, 24))
        else:
            if scale == 1:
                self.rgb = nn.Sequential(cbr(3, 16), down(16, 24), cbr(24, 24))
            else:
                # The crop at twice the pose network's side: one more stride-2 stage.
                self.rgb = nn.Sequential(cbr(3, 16), down(16, 16), down(16, 24), cbr(24, 24))
            self.rgb4 = nn.Sequential(down(24, 32), cbr(32, 32))
            self.rgb8 = nn.Sequential(down(32, 48), cbr(48, 48))
        self.l1 = cbr(48 + c1 + e[0], 32)
        self.l0 = cbr(32, 24)
        self.out = nn.Conv2d(24, 1, 1)

    def forward(self, f1, f2, f3, f4, image):
        up = lambda x: F.interpolate(x, scale_factor=2.0, mode="nearest")
        r2 = self.rgb(image)
        x = self.l4(f4)
        if self.rgb_kind == "small":
            x = self.l3(torch.cat([up(x), f3], 1))
            x = self.l2(torch.cat([up(x), f2], 1))
        else:
            r4 = self.rgb4(r2)
            r8 = self.rgb8(r4)
            x = self.l3(torch.cat([up(x), f3, r8], 1))
            x = self.l2(torch.cat([up(x), f2, r4], 1))
        x = self.l1(torch.cat([up(x), f1, r2], 1))
        return self.out(self.l0(x))


def targets(depth, occlusion, f=2):
    """[N, S, S] depth → [N, 1, S/f, S/f] soft coverage; rows with occluders dropped."""
    cover = (depth > 0).astype(np.float32)
    n, s, _ = cover.shape
    t = cover.reshape(n, s // f, f, s // f, f).mean(axis=(2, 4))
    keep = occlusion <= 0.0
    return t[:, None], keep


def halve_and_double(x):
    """[N, C, S, S] → the same at half the detail: 2×2-averaged, then bilinearly
    upsampled back, as a crop of a photo smaller than the input is."""
    n, c, s, _ = x.shape
    small = torch.from_numpy(x.reshape(n, c, s // 2, 2, s // 2, 2).mean(axis=(3, 5)))
    return F.interpolate(small, size=(s, s), mode="bilinear", align_corners=False).numpy()


def load_set(
    paths, split, feat_model_path, names, limit=None, mirror=False, size=None, n=None,
    lowres=0.0, seed=0,
):
    """Feature maps ``names`` (float16), the input, and targets (``n``×``n``) of
    every unoccluded crop of ``paths``, read at ``size`` px (default: their
    own); with ``mirror`` also of each crop's mirror image (the network's own
    features of it, so twice the crops); with ``lowres`` that share of the
    inputs at half their detail (`halve_and_double`)."""
    feats, tgts = [[] for _ in range(len(names) + 1)], []
    rng = np.random.default_rng(seed)
    for p in paths:
        s = load_samples(p, split=split, need_depth=True, size=size)
        occ = np.array([float(r.get("occlusion", 0.0)) for r in s.records])
        t, keep = targets(s.depth, occ, s.size // n if n else 2)
        idx = np.nonzero(keep)[0]
        if limit:
            idx = idx[:limit]
        for flip in (False, True) if mirror else (False,):
            for a in range(0, len(idx), 256):
                b = idx[a : a + 256]
                x = cardlib.encode_rgb(s.rgb[b])
                if flip:
                    x = np.ascontiguousarray(x[..., ::-1])
                if lowres > 0:
                    pick = rng.random(len(x)) < lowres
                    if pick.any():
                        x[pick] = halve_and_double(x[pick])
                out = run_onnx(feat_model_path, x)
                for k, name in enumerate(names):
                    feats[k].append(out[name].astype(np.float16))
                feats[-1].append(x.astype(np.float16))
            tgts.append(t[idx][..., ::-1] if flip else t[idx])
    return [np.concatenate(f) for f in feats], np.concatenate(tgts)



def loss_fn(logits, t):
    bce = F.binary_cross_entropy_with_logits(logits, t)
    p = torch.sigmoid(logits)
    inter = (p * t).sum((1, 2, 3))
    dice = 1 - (2 * inter + 1) / (p.sum((1, 2, 3)) + t.sum((1, 2, 3)) + 1)
    return bce + dice.mean()


def iou(logits, t):
    a, b = logits > 0, t > 0.5
    inter = (a & b).sum((1, 2, 3)).float()
    union = (a | b).sum((1, 2, 3)).float().clamp(min=1)
    return (inter / union).mean().item()


def evaluate(dec, feats, t, bs=512):
    dec.eval()
    outs = []
    with torch.no_grad():
        for a in range(0, len(t), bs):
            xs = [torch.from_numpy(f[a : a + bs].astype(np.float32)) for f in feats]
            outs.append(dec(*xs))
    lg = torch.cat(outs)
    tt = torch.from_numpy(t)
    return {"iou": iou(lg, tt), "loss": loss_fn(lg, tt).item()}


def graft(pose_path, dec, feats, size, out_path, input_size=None):
    """The pose graph with the decoder's ``mask`` output appended; with
    ``input_size`` the graph takes crops of that side (`with_pooled_input`)."""
    input_size = input_size or size
    model = with_pooled_input(strip_mask_head(onnx.load(pose_path)), input_size)
    fm = with_feature_outputs(model, feats)
    dec = dec.cpu().eval()
    n = GOLDEN_BATCH
    dummy = [
        torch.zeros(n, c, size // st, size // st) for (_, c), st in zip(feats, FEATURE_STRIDES)
    ] + [torch.zeros(n, 3, input_size, input_size)]
    names = ["f1", "f2", "f3", "f4", "image"]
    tmp = out_path + ".decoder.onnx"
    torch.onnx.export(
        dec,
        tuple(dummy),
        tmp,
        dynamo=False,
        opset_version=17,
        input_names=names,
        output_names=["mask"],
        dynamic_axes={k: {0: "batch"} for k in names + ["mask"]},
    )
    dm = compose.add_prefix(onnx.load(tmp), "maskhead/")
    os.remove(tmp)
    io_map = [(name, "maskhead/" + k) for (name, _), k in zip(feats, names)]
    io_map.append(("mask_input_copy", "maskhead/image"))
    merged = compose.merge_models(
        fm, dm, io_map=io_map, outputs=["pose", "descriptor", "maskhead/mask"]
    )
    # The public name of the output is "mask".
    merged.graph.node.append(helper.make_node("Identity", ["maskhead/mask"], ["mask"]))
    out = merged.graph.output[2]
    out.name = "mask"
    onnx.checker.check_model(merged)
    onnx.save(merged, out_path)
    return merged


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m tools.train mask", description=__doc__)
    ap.add_argument("--pose", required=True, help="the exported pose network (its card beside it)")
    ap.add_argument("--data", nargs="+", required=True, help="gen-queries folders (train split)")
    ap.add_argument("--val", required=True, help="gen-queries folder (val split)")
    ap.add_argument("--out", required=True)
    ap.add_argument("--epochs", type=int, default=12)
    ap.add_argument("--lr", type=float, default=2e-3)
    ap.add_argument("--batch", type=int, default=128)
    ap.add_argument("--limit", type=int, default=None, help="crops per folder (testing)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--decoder", help="graft this trained decoder (mask.pt of an earlier run) without training"
    )
    ap.add_argument(
        "--mirror",
        action="store_true",
        help="train on each crop and on its mirror image as well",
    )
    ap.add_argument(
        "--rgb-branch",
        choices=RGB_BRANCHES,
        default="small",
        help="the trainable branch on the input: small (two convs) or deep (an encoder of its own)",
    )
    ap.add_argument(
        "--input-size",
        type=int,
        default=None,
        help="crop side the head sees (a multiple of the pose network's; the pose backbone "
        "sees it average-pooled to its own side; default: the pose network's)",
    )
    ap.add_argument(
        "--lowres",
        type=float,
        default=0.0,
        help="share of training inputs seen at half their detail (2×2-averaged and "
        "upsampled back), as small crops are",
    )
    a = ap.parse_args(argv)
    if not 0.0 <= a.lowres <= 1.0:
        ap.error("--lowres: a share in [0, 1]")
    torch.set_num_threads(a.threads)
    torch.manual_seed(a.seed)
    t0 = time.time()
    try:
        model = strip_mask_head(onnx.load(a.pose))
        feats, size = feature_tensors(model)
        names = [n for n, _ in feats]
        if a.decoder:
            prev = torch.load(a.decoder, map_location="cpu")
            a.input_size = int(prev.get("input_size", size))
        in_size = a.input_size or size
        scale = in_size // size
        hires = with_pooled_input(model, in_size)
        os.makedirs(a.out, exist_ok=True)
        fpath = os.path.join(a.out, "features.onnx")
        onnx.save(with_feature_outputs(hires, feats), fpath)
        n_out = size // 2
        if a.decoder:
            a.epochs = 0
            ftr, ttr = None, np.zeros((0, 1, n_out, n_out), np.float32)
        else:
            ftr, ttr = load_set(
                a.data, "train", fpath, names, a.limit, a.mirror, in_size, n_out, a.lowres, a.seed
            )
        fva, tva = load_set([a.val], "val", fpath, names, a.limit, False, in_size, n_out)
        os.remove(fpath)
    except (DataError, OSError, ValueError) as e:
        print(f"mask: {e}", file=sys.stderr)
        return 2
    print(f"features: {len(ttr)} train / {len(tva)} val crops in {time.time() - t0:.0f} s")
    if a.decoder:
        a.rgb_branch = prev.get("rgb_branch", "small")
        a.mirror = bool(prev.get("mirror", False))
    try:
        dec = MaskDecoder([c for _, c in feats], a.rgb_branch, scale)
    except ValueError as e:
        print(f"mask: {e}", file=sys.stderr)
        return 2
    opt = torch.optim.AdamW(dec.parameters(), lr=a.lr, weight_decay=1e-4)
    steps = a.epochs * ((len(ttr) + a.batch - 1) // a.batch)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, a.lr, total_steps=max(steps, 1))
    rng = np.random.default_rng(a.seed)
    history, best, best_state = [], -1.0, None
    n_train, t_prev = len(ttr), 0.0
    if a.decoder:
        dec.load_state_dict(prev["decoder"])
        best_state = prev["decoder"]
        best = evaluate(dec, fva, tva)["iou"]
        history = prev.get("history", [])
        n_train = int(prev.get("train_crops", 0))
        t_prev = float(prev.get("seconds", 0.0))
    for ep in range(a.epochs):
        dec.train()
        order = rng.permutation(len(ttr))
        tl, nb = 0.0, 0
        for s in range(0, len(order), a.batch):
            b = np.sort(order[s : s + a.batch])
            xs = [torch.from_numpy(f[b].astype(np.float32)) for f in ftr]
            loss = loss_fn(dec(*xs), torch.from_numpy(ttr[b]))
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
            tl, nb = tl + loss.item(), nb + 1
        v = evaluate(dec, fva, tva)
        history.append({"epoch": ep + 1, "train_loss": tl / max(nb, 1), "val": v})
        print(
            f"epoch {ep + 1}/{a.epochs}: train loss {tl / max(nb, 1):.4f}, "
            f"val loss {v['loss']:.4f}, val IoU@{size // 2} {v['iou']:.4f} "
            f"({time.time() - t0:.0f} s)",
            flush=True,
        )
        if v["iou"] > best:
            best = v["iou"]
            best_state = {k: x.clone() for k, x in dec.state_dict().items()}
    dec.load_state_dict(best_state)
    torch.save(
        {
            "decoder": best_state,
            "chans": [c for _, c in feats],
            "rgb_branch": a.rgb_branch,
            "mirror": a.mirror,
            "input_size": in_size,
            "history": history,
            "train_crops": n_train,
            "seconds": t_prev + time.time() - t0,
        },
        os.path.join(a.out, "mask.pt"),
    )
    out = os.path.join(a.out, "pose.onnx")
    graft(a.pose, dec, feats, size, out, in_size)
    # The grafted graph must answer exactly as the original on pose and descriptor
    # (given the crop pooled to the original's side, where the head sees more).
    x = golden_input((GOLDEN_BATCH, 3, in_size, in_size))
    x_own = x.reshape(GOLDEN_BATCH, 3, size, scale, size, scale).mean(axis=(3, 5))
    own = out + ".own.onnx"
    onnx.save(model, own)
    try:
        before, after = run_onnx(own, x_own), run_onnx(out, x)
    finally:
        os.remove(own)
    worst = max(float(np.abs(before[k] - after[k]).max()) for k in ("pose", "descriptor"))
    if worst > 1e-5:
        print(f"mask: grafted graph changed pose/descriptor by {worst}", file=sys.stderr)
        return 2
    with torch.no_grad():
        ref = dec(
            *[
                torch.from_numpy(after_feat)
                for after_feat in _feature_inputs(hires, feats, x, out)
            ]
        ).numpy()
    mask_diff = float(np.abs(after["mask"] - ref).max())
    # The golden holds every output; its recorded difference is the mask's (pose and
    # descriptor are the original graph's, checked above).
    write_golden(out, 3, in_size, {"mask": ref})
    src_card = os.path.splitext(a.pose)[0] + ".json"
    with open(src_card) as f:
        card = json.load(f)
    card["mask"] = {"output": "mask", "size": n_out}
    # The crop the graph takes; with a larger one the pose backbone sees it
    # pooled to `pose_input_size`.
    card["input_size"] = in_size
    card.pop("pose_input_size", None)
    if in_size != size:
        card["pose_input_size"] = size
    card.setdefault("outputs", {})
    if isinstance(card["outputs"], dict):
        card["outputs"]["mask"] = (
            f"[N,1,{size // 2},{size // 2}] logits of the object's visible silhouette over "
            "the whole crop (object where > 0); a decoder on the frozen backbone's "
            "stride-2/4/8/16 features"
            + (" and a trainable encoder of the input" if a.rgb_branch == "deep" else "")
            + (f" at {in_size} px" if in_size != size else "")
            + " (tools/train/mask.py)"
        )
    card.setdefault("training", {})
    if isinstance(card["training"], dict):
        card["training"]["mask_head"] = {
            "data": [os.path.abspath(p) for p in a.data],
            "train_crops": n_train,
            "val_crops": len(tva),
            "epochs": len(history),
            "rgb_branch": a.rgb_branch,
            "mirror": a.mirror,
            "input_size": in_size,
            "lowres": a.lowres,
            "lr": a.lr,
            "batch": a.batch,
            "seconds": round(t_prev + time.time() - t0, 1),
            "device": "cpu",
            "history": history,
            "onnxruntime_vs_pytorch_max_abs_diff": mask_diff,
        }
    card.setdefault("validation", {})
    if isinstance(card["validation"], dict):
        card["validation"]["mask_iou_val"] = best
    cardlib.write_card(os.path.join(a.out, "pose.json"), card)
    # The depth partner is unchanged: copy it so the folder is a complete model dir.
    pd = card.get("paired_depth") or {}
    src_dir = os.path.dirname(os.path.abspath(a.pose))
    for name in (pd.get("file", "depth.onnx"),):
        stem = os.path.splitext(name)[0]
        for ext in (".onnx", ".json", ".golden.json"):
            src = os.path.join(src_dir, stem + ext)
            if os.path.exists(src) and os.path.abspath(a.out) != src_dir:
                shutil.copy(src, os.path.join(a.out, stem + ext))
    print(f"wrote {out} (best val IoU {best:.4f}; grafted pose/descriptor diff {worst:.1e})")
    return 0


def _feature_inputs(model, feats, x, near):
    """What the head reads for input ``x`` (its feature maps, then ``x``): ``model``
    is the pose graph it is grafted on; a temporary file is written beside ``near``."""
    tmp = near + ".features.tmp.onnx"
    onnx.save(with_feature_outputs(model, feats), tmp)
    try:
        out = run_onnx(tmp, x)
    finally:
        os.remove(tmp)
    return [out[n] for n, _ in feats] + [x]


if __name__ == "__main__":
    sys.exit(main())
