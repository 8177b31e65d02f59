"""python -m tools.train from-onnx --pose POSE.onnx --depth DEPTH.onnx --data QUERIES --out DIR

Checkpoints (``DIR/pose.pt``, ``DIR/depth.pt``, the format of ``train.load_pose`` /
``load_depth_net``) from exported networks, so that a network that exists only as ONNX
can be fine-tuned (``tools.train pose --init``, ``descriptor --pose … --init-depth …``).

The export fused every BatchNorm into the convolution before it (weight W, bias b), so
BatchNorm is re-created: W goes into the convolution and the BatchNorm after it gets the
per-channel mean μ and variance σ² of that convolution's output (without b) over
``--samples`` crops of ``--data`` (split train) as running statistics, weight √(σ²+ε) and
bias μ + b. In eval mode that is exactly conv(x) + b, the ONNX function; in training mode
(batch statistics) it stays close to it as long as a batch looks like those crops.

The architecture is the model card's (``POSE.json`` beside ``POSE.onnx``, or ``--pose-card``):
the convolutions and fully connected layers of the graph (those the ``pose``/``descriptor``
outputs depend on; a grafted mask head ``maskhead/…`` is left out) are matched in execution
order with the PyTorch network's, their shapes, strides and paddings checked. Before anything
is written, onnxruntime (the ONNX file) and PyTorch (the checkpoint, eval mode) are compared on
64 crops: exit status 2 when they differ by more than ``--tol``, or when a file is not the
network it is given as.
"""

import argparse
import copy
import json
import os
import sys
import tempfile
from dataclasses import fields

import numpy as np
import torch
from torch import nn

from .card import encode_depth, encode_rgb
from .data import DataError, load_depth, load_rgb, read_jsonl
from .export import file_checksum, run_onnx
from .models import DepthNet, NetConfig, PoseNet
from .train import _save_atomic

VERIFY = 64  # crops (depth images) compared between onnxruntime and PyTorch

KINDS = {
    # kind: (network class, input channels, graph outputs the checkpoint must reproduce)
    "pose": (PoseNet, 3, ("pose", "descriptor")),
    "depth": (DepthNet, 1, ("descriptor",)),
}


class Refused(SystemExit):
    """A file that is not the network it is given as (or unusable data): the message names it."""


# ---------------------------------------------------------------------------- ONNX side


def _attrs(node):
    import onnx

    return {a.name: onnx.helper.get_attribute_value(a) for a in node.attribute}


def read_graph(path, kind):
    """The Conv and Gemm nodes (in node order) that ``kind``'s outputs depend on, with their
    tensors: ({"name", "W", "b", "stride", "pad", "dilation", "group"} …, {"name", "W", "b"} …),
    and the names of the graph's other outputs."""
    import onnx
    from onnx import numpy_helper

    try:
        model = onnx.load(path)
    except Exception as e:  # onnx raises DecodeError, OSError, ValueError, …
        raise Refused(f"{path}: not a readable ONNX model: {e}") from e
    g = model.graph
    outputs = [o.name for o in g.output]
    want = KINDS[kind][2]
    missing = [o for o in want if o not in outputs]
    if missing:
        raise Refused(
            f"{path}: has outputs {outputs}, a {kind} network has {list(want)} "
            f"(missing {missing}): not a {kind} network"
        )
    inits = {i.name: i for i in g.initializer}
    producer = {o: k for k, n in enumerate(g.node) for o in n.output}

    def value(name):
        """The constant tensor called ``name`` (initializer, Constant, Identity of one)."""
        if name in inits:
            return numpy_helper.to_array(inits[name]).astype(np.float64)
        k = producer.get(name)
        if k is None:
            return None
        n = g.node[k]
        if n.op_type == "Constant":
            return numpy_helper.to_array(_attrs(n)["value"]).astype(np.float64)
        if n.op_type == "Identity":
            return value(n.input[0])
        return None

    # Nodes the wanted outputs depend on (the mask head's are not).
    keep, stack = set(), list(want)
    while stack:
        k = producer.get(stack.pop())
        if k is None or k in keep:
            continue
        keep.add(k)
        stack.extend(i for i in g.node[k].input if i)
    convs, gemms = [], []
    for k, n in enumerate(g.node):
        if k not in keep or n.name.startswith("maskhead/"):
            continue
        if n.op_type not in ("Conv", "Gemm"):
            continue
        a = _attrs(n)
        label = n.name or f"node {k}"
        W = value(n.input[1])
        if W is None:
            raise Refused(f"{path}: {n.op_type} {label}: its weight is not a constant")
        b = value(n.input[2]) if len(n.input) > 2 and n.input[2] else None
        if n.op_type == "Conv":
            if a.get("auto_pad", b"NOTSET") not in (b"NOTSET", "NOTSET"):
                raise Refused(f"{path}: Conv {label}: auto_pad {a['auto_pad']!r} unsupported")
            nd = W.ndim - 2
            convs.append(
                {
                    "name": label,
                    "W": W,
                    "b": np.zeros(W.shape[0]) if b is None else b.reshape(-1),
                    "stride": tuple(a.get("strides", [1] * nd)),
                    "pad": tuple(a.get("pads", [0] * 2 * nd)),
                    "dilation": tuple(a.get("dilations", [1] * nd)),
                    "group": int(a.get("group", 1)),
                }
            )
        else:
            if a.get("transA", 0):
                raise Refused(f"{path}: Gemm {label}: transA=1 unsupported")
            # Y = alpha·A·op(B) + beta·C, op(B) = Bᵀ if transB; Linear weight = op(B)ᵀ.
            Wl = a.get("alpha", 1.0) * (W if a.get("transB", 0) else W.T)
            bl = np.zeros(Wl.shape[0]) if b is None else a.get("beta", 1.0) * b
            bl = np.broadcast_to(bl.reshape(-1), (Wl.shape[0],)).copy()
            gemms.append({"name": label, "W": Wl, "b": bl})
    others = [o for o in outputs if o not in want]
    return convs, gemms, others


# ------------------------------------------------------------------------- torch side


def _execution_order(net, channels, size):
    """(conv name, Conv2d, bn name, BatchNorm2d) in the order a forward pass calls them, each
    convolution with the batch norm reading its output (ValueError if the k-th batch norm
    called does not read the k-th convolution's output), and the (name, Linear) called."""
    calls, hooks = [], []
    for name, m in net.named_modules():
        if isinstance(m, (nn.Conv2d, nn.BatchNorm2d, nn.Linear)):
            hooks.append(
                m.register_forward_hook(
                    lambda mod, inp, out, name=name: calls.append((name, mod, inp[0], out))
                )
            )
    net.eval()
    with torch.no_grad():
        net(torch.zeros(1, channels, size, size))
    for h in hooks:
        h.remove()
    names = [c[0] for c in calls]
    if len(set(names)) != len(names):
        raise ValueError("a module is called twice in one forward pass: cannot map layers")
    convs = [c for c in calls if isinstance(c[1], nn.Conv2d)]
    bns = [c for c in calls if isinstance(c[1], nn.BatchNorm2d)]
    linears = [(c[0], c[1]) for c in calls if isinstance(c[1], nn.Linear)]
    if len(convs) != len(bns):
        raise ValueError(f"{len(convs)} convolutions but {len(bns)} batch norms")
    pairs = []
    for (cn, conv, _, cout), (bn_name, bn, bin_, _) in zip(convs, bns):
        # The k-th convolution called pairs with the k-th batch norm called; check that this
        # batch norm reads that convolution's output tensor.
        if bin_ is not cout or bn.num_features != conv.out_channels:
            raise ValueError(f"{bn_name} does not read the output of {cn}")
        pairs.append((cn, conv, bn_name, bn))
    return pairs, linears


def _own_side(pose_path, card_path, tmp):
    """A pose network whose graph takes larger crops than its backbone (a
    silhouette head at ``pose_input_size``×k, `mask.with_pooled_input`): its
    graph without the head and the pool, and its card at the backbone's side,
    written under ``tmp``; other networks are returned as they are."""
    card_path = _card_path(pose_path, card_path)
    try:
        with open(card_path) as f:
            card = json.load(f)
    except (OSError, ValueError):
        return pose_path, card_path  # _load_card says what is wrong
    own = card.get("pose_input_size")
    if not own:
        return pose_path, card_path
    import onnx

    from .mask import strip_mask_head

    try:
        m = strip_mask_head(onnx.load(pose_path))
    except (OSError, ValueError, onnx.checker.ValidationError) as e:
        raise Refused(f"{pose_path}: cannot take its silhouette head off: {e}") from e
    card = {k: v for k, v in card.items() if k not in ("pose_input_size", "mask")}
    card["input_size"] = own
    os.makedirs(tmp, exist_ok=True)
    out = os.path.join(tmp, "pose.onnx")
    onnx.save(m, out)
    with open(os.path.join(tmp, "pose.json"), "w") as f:
        json.dump(card, f)
    return out, os.path.join(tmp, "pose.json")


def _card_path(onnx_path, card_path=None):
    """The model card given, else the ``.json`` beside the ONNX file."""
    return card_path or os.path.splitext(onnx_path)[0] + ".json"


def _load_card(card_path, onnx_path, kind):
    if not os.path.exists(card_path):
        raise Refused(f"{onnx_path}: no model card {card_path} (give it with --{kind}-card)")
    try:
        with open(card_path) as f:
            card = json.load(f)
    except (OSError, ValueError) as e:
        raise Refused(f"{card_path}: not a readable model card: {e}") from e
    if card.get("kind") != kind:
        raise Refused(
            f"{onnx_path}: its card {card_path} is of a {card.get('kind')!r} network, "
            f"not a {kind} network"
        )
    training = card.get("training") if isinstance(card.get("training"), dict) else {}
    c = training.get("config")
    if not isinstance(c, dict):
        raise Refused(f"{card_path}: no training.config (input size, width, depth, descriptor)")
    known = {f.name for f in fields(NetConfig)}
    cfg = NetConfig(**{k: v for k, v in c.items() if k in known})
    for key in ("input_size", "descriptor_dim"):
        if key in card and card[key] != getattr(cfg, key):
            raise Refused(f"{card_path}: {key} {card[key]} but training.config has {c}")
    return card, cfg


def build_net(onnx_path, kind, card_path=None):
    """The PyTorch network of ``onnx_path``'s card with the graph's weights; BatchNorm not yet
    set (see ``recreate_batchnorm``). Returns (net, conv/bn pairs, fused biases, card, card
    path, the graph's other outputs)."""
    card_path = _card_path(onnx_path, card_path)
    card, cfg = _load_card(card_path, onnx_path, kind)
    cls, channels, _ = KINDS[kind]
    try:
        net = cls(cfg)
        pairs, linears = _execution_order(net, channels, cfg.input_size)
    except ValueError as e:
        raise Refused(f"{card_path}: config {cfg.to_dict()}: {e}") from e
    convs, gemms, others = read_graph(onnx_path, kind)
    what = f"the {kind} network of {os.path.basename(card_path)} ({cfg.to_dict()})"
    if len(convs) != len(pairs) or len(gemms) != len(linears):
        raise Refused(
            f"{onnx_path}: {len(convs)} convolutions and {len(gemms)} fully connected layers, "
            f"{what} has {len(pairs)} and {len(linears)}: not that network"
        )
    biases = []
    with torch.no_grad():
        for c, (name, conv, _, _) in zip(convs, pairs):
            want = {
                "weight": tuple(conv.weight.shape),
                "stride": tuple(conv.stride),
                "pad": tuple(conv.padding) * 2,
                "dilation": tuple(conv.dilation),
                "group": conv.groups,
            }
            got = {
                "weight": c["W"].shape,
                "stride": c["stride"],
                "pad": c["pad"],
                "dilation": c["dilation"],
                "group": c["group"],
            }
            if got != want:
                bad = {k: (got[k], want[k]) for k in want if got[k] != want[k]}
                raise Refused(
                    f"{onnx_path}: Conv {c['name']} does not fit {name} of {what}: "
                    + ", ".join(f"{k} {g} (expected {w})" for k, (g, w) in bad.items())
                )
            conv.weight.copy_(torch.from_numpy(c["W"]))
            biases.append(torch.from_numpy(c["b"].copy()))
        for gm, (name, lin) in zip(gemms, linears):
            if gm["W"].shape != tuple(lin.weight.shape):
                raise Refused(
                    f"{onnx_path}: Gemm {gm['name']} has weight {gm['W'].shape}, {name} of "
                    f"{what} {tuple(lin.weight.shape)}: not that network"
                )
            lin.weight.copy_(torch.from_numpy(np.ascontiguousarray(gm["W"])))
            lin.bias.copy_(torch.from_numpy(np.ascontiguousarray(gm["b"])))
    return net, pairs, biases, card, card_path, others


@torch.no_grad()
def recreate_batchnorm(net, pairs, biases, x, batch=64):
    """Sets every BatchNorm from its convolution's output statistics over ``x`` (see the
    module docstring). The statistics are taken with each BatchNorm replaced by "+ b", i.e.
    with the ONNX function itself feeding every layer, which is what the converted network
    computes in eval mode."""
    net.eval()
    n_ch = [conv.out_channels for _, conv, _, _ in pairs]
    s = [torch.zeros(c, dtype=torch.float64) for c in n_ch]
    q = [torch.zeros(c, dtype=torch.float64) for c in n_ch]
    cnt = [0] * len(pairs)
    hooks = []
    for k, ((_, conv, _, bn), b) in enumerate(zip(pairs, biases)):
        bb = b.to(torch.float32).view(1, -1, 1, 1)
        hooks.append(bn.register_forward_hook(lambda m, inp, out, bb=bb: inp[0] + bb))

        def record(m, inp, out, k=k):
            y = out.to(torch.float64)
            s[k] += y.sum((0, 2, 3))
            q[k] += (y * y).sum((0, 2, 3))
            cnt[k] += y.numel() // y.shape[1]

        hooks.append(conv.register_forward_hook(record))
    try:
        for i in range(0, len(x), batch):
            net(x[i : i + batch])
    finally:
        for h in hooks:
            h.remove()
    for k, ((_, _, _, bn), b) in enumerate(zip(pairs, biases)):
        mu = s[k] / cnt[k]
        var = (q[k] / cnt[k] - mu * mu).clamp_min(0.0)
        bn.running_mean.copy_(mu)
        bn.running_var.copy_(var)
        bn.weight.copy_(torch.sqrt(var + bn.eps))
        bn.bias.copy_(mu + b)
        bn.num_batches_tracked.zero_()


# ------------------------------------------------------------------------------ data


def load_inputs(data, size, n, seed=0, depth=False, rgb=True):
    """Network inputs of up to ``n`` train records of ``data`` (statistics) and of up to
    ``VERIFY`` others (verification; the same records when there are too few): encoded RGB
    crops when ``rgb``, encoded depth images when ``depth``."""
    try:
        jsonl, recs = read_jsonl(data)
    except DataError as e:
        raise Refused(str(e)) from e
    base = os.path.dirname(os.path.abspath(jsonl))
    recs = [r for r in recs if r.get("split", "train") == "train"]
    if not recs:
        raise Refused(f"{jsonl}: no records of split 'train'")
    order = np.random.default_rng(seed).permutation(len(recs))
    stats = order[: min(n, len(order))]
    rest = order[len(stats) :]
    verify = rest[:VERIFY] if len(rest) >= VERIFY else order[-min(VERIFY, len(order)) :]
    out = {}
    for part, idx in (("stats", stats), ("verify", verify)):
        crops, z = [], []
        for i in idx:
            r = recs[i]
            try:
                if int(r.get("image_size", size)) != size:
                    raise DataError(f"image_size {r['image_size']}, the networks take {size}")
                if rgb:
                    crops.append(load_rgb(os.path.join(base, r["image"]), size))
                if depth:
                    if "depth" not in r:
                        raise DataError("no depth image (needed for the depth network)")
                    scale = float(r.get("depth_scale", 10000.0))
                    z.append(load_depth(os.path.join(base, r["depth"]), scale, size))
            except (KeyError, ValueError, TypeError, DataError) as e:
                raise Refused(f"{jsonl}: record {r.get('image', '?')}: {e}") from e
        out[part] = {}
        if rgb:
            out[part]["rgb"] = torch.from_numpy(encode_rgb(np.stack(crops)))
        if depth:
            out[part]["depth"] = torch.from_numpy(encode_depth(np.stack(z)))
    out["records"] = len(recs)
    return out


# ----------------------------------------------------------------------------- driver


@torch.no_grad()
def _compare(net, onnx_path, x, names, threads):
    """max |onnxruntime − PyTorch| per output, eval mode and training mode (batch stats)."""
    ref = run_onnx(onnx_path, x.numpy(), threads=threads)

    def outs(m):
        o = m(x)
        return dict(zip(names, o if isinstance(o, tuple) else (o,)))

    net.eval()
    ev = outs(net)
    tr_net = copy.deepcopy(net).train()  # training mode updates the running statistics
    tr = outs(tr_net)
    diff = {k: float(np.abs(ref[k] - ev[k].numpy()).max()) for k in names}
    diff_train = {k: float(np.abs(ref[k] - tr[k].numpy()).max()) for k in names}
    scale = {k: float(np.abs(ref[k]).max()) for k in names}
    return diff, diff_train, scale


def convert(kind, onnx_path, inputs, data, threads, tol, card_path=None, seed=0):
    """Builds, fills and verifies the network of ``onnx_path``; returns (checkpoint, report)."""
    net, pairs, biases, card, card_path, others = build_net(onnx_path, kind, card_path)
    key = "rgb" if kind == "pose" else "depth"
    x_stats, x_verify = inputs["stats"][key], inputs["verify"][key]
    recreate_batchnorm(net, pairs, biases, x_stats)
    names = KINDS[kind][2]
    diff, diff_train, scale = _compare(net, onnx_path, x_verify, names, threads)
    report = {
        "max_abs_diff": diff,
        "train_mode_bn_max_abs_diff": diff_train,
        "onnx_max_abs_output": scale,
        "samples": len(x_verify),
        "tolerance": tol,
    }
    old = dict(card.get("training") or {})
    # Not in the checkpoint: the grafted mask head, and export's own figure.
    for k in ("mask_head", "golden_max_abs_diff_vs_pytorch"):
        old.pop(k, None)
    cfg = net.cfg
    info = {
        "from_onnx": {
            "file": os.path.abspath(onnx_path),
            "checksum": file_checksum(onnx_path),
            "card": os.path.abspath(card_path),
            "ignored_outputs": others,
            "batchnorm": "re-created from the fused convolutions: running mean/var = the "
            "per-channel statistics of each convolution's output (fused bias excluded) on "
            "`bn_statistics`, weight = sqrt(var + eps), bias = mean + fused bias",
            "bn_statistics": {
                "data": os.path.abspath(data),
                "split": "train",
                "samples": len(x_stats),
                "seed": seed,
            },
            "verification": report,
            "onnx_card_training": old,
            "onnx_card_validation": card.get("validation"),
        },
        "data": os.path.abspath(data),
        "train_samples": 0,
        "val_samples": 0,
        "epochs": 0,
        "steps": 0,
        "seconds": 0.0,
        "device": "cpu",
        "torch_threads": torch.get_num_threads(),
        "config": cfg.to_dict(),
    }
    ck = {"config": cfg.to_dict(), "state": net.state_dict(), "history": [], "training": info}
    return ck, report


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m tools.train from-onnx", description=__doc__)
    ap.add_argument("--pose", help="pose network (pose.onnx; its card pose.json beside it)")
    ap.add_argument("--depth", help="depth network (depth.onnx; its card depth.json beside it)")
    ap.add_argument("--pose-card", help="the pose network's card (default: POSE.json)")
    ap.add_argument("--depth-card", help="the depth network's card (default: DEPTH.json)")
    ap.add_argument("--data", required=True, help="gen-queries folder or annotations.jsonl")
    ap.add_argument("--out", required=True, help="folder for pose.pt and depth.pt")
    ap.add_argument("--samples", type=int, default=512, help="crops for BatchNorm statistics")
    ap.add_argument("--seed", type=int, default=0, help="which train records are used")
    ap.add_argument("--tol", type=float, default=1e-3, help="max |onnxruntime − PyTorch|")
    ap.add_argument("--threads", type=int, default=0, help="CPU threads (0: library default)")
    a = ap.parse_args(argv)
    if not a.pose and not a.depth:
        ap.error("give --pose and/or --depth")
    if a.samples < 2:
        ap.error("--samples must be at least 2")
    if a.threads > 0:
        torch.set_num_threads(a.threads)
    with tempfile.TemporaryDirectory(prefix="from-onnx-") as tmp:
        return _run(a, tmp)


def _run(a, tmp):
    ort_threads = a.threads or 2
    try:
        for p in (a.pose, a.depth):
            if p and not os.path.isfile(p):
                raise Refused(f"{p}: no such file")
        given = a.pose
        if a.pose:
            a.pose, a.pose_card = _own_side(a.pose, a.pose_card, tmp)
        size = None
        for kind, path, card in (("pose", a.pose, a.pose_card), ("depth", a.depth, a.depth_card)):
            if path:
                _, cfg = _load_card(_card_path(path, card), path, kind)
                if size is not None and cfg.input_size != size:
                    raise Refused(f"{path}: takes {cfg.input_size} px, the pose network {size}")
                size = cfg.input_size
        inputs = load_inputs(a.data, size, a.samples, a.seed, bool(a.depth), bool(a.pose))
        done, failed = {}, False
        for kind, path, card in (("pose", a.pose, a.pose_card), ("depth", a.depth, a.depth_card)):
            if not path:
                continue
            ck, rep = convert(kind, path, inputs, a.data, ort_threads, a.tol, card, a.seed)
            if kind == "pose" and path != given:
                # Converted from the graph without its head and input pool: name the file given.
                fo = ck["training"]["from_onnx"]
                fo["converted"] = {"file": fo["file"], "checksum": fo["checksum"]}
                fo["file"], fo["checksum"] = os.path.abspath(given), file_checksum(given)
            ok = all(v < a.tol for v in rep["max_abs_diff"].values())
            failed |= not ok
            print(
                f"{kind}: {path}: {rep['samples']} inputs, max |onnxruntime − pytorch| "
                + ", ".join(f"{k} {v:.2e}" for k, v in rep["max_abs_diff"].items())
                + (" OK" if ok else f" > {a.tol:g}: FAILED")
                + "; training-mode BatchNorm (batch statistics): "
                + ", ".join(f"{k} {v:.2e}" for k, v in rep["train_mode_bn_max_abs_diff"].items())
                + " (outputs up to "
                + ", ".join(f"{k} {v:.2f}" for k, v in rep["onnx_max_abs_output"].items())
                + ")",
                flush=True,
            )
            done[kind] = ck
    except Refused as e:
        print(f"error: {e.code}", file=sys.stderr)
        return 2
    if failed:
        print("error: verification failed, nothing written", file=sys.stderr)
        return 2
    if a.pose and a.depth:
        with open(_card_path(a.pose, a.pose_card)) as f:
            paired = (json.load(f).get("paired_depth") or {}).get("checksum")
        if paired and paired != file_checksum(a.depth):
            print(
                f"warning: {a.depth} ({file_checksum(a.depth)}) is not the depth network the "
                f"pose card names ({paired})",
                file=sys.stderr,
            )
    os.makedirs(a.out, exist_ok=True)
    for kind, ck in done.items():
        path = os.path.join(a.out, f"{kind}.pt")
        _save_atomic(ck, path)
        print(f"wrote {path} (from {ck['training']['from_onnx']['checksum']})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
