"""python -m tools.train average --out DIR CKPT_DIR CKPT_DIR… [--val VAL]

Weight averaging of checkpoints along one training run (the networks at the end of
successive stages): the mean of their weights often generalises better than the last of them
(Izmailov et al., *Averaging Weights Leads to Wider Optima and Better Generalization*, 2018).
Both ``pose.pt`` and ``depth.pt`` are averaged over the same checkpoints, so the pair stays a
pair. BatchNorm running statistics are averaged as well (integer buffers are the last
checkpoint's). With ``--val`` the averaged pair is validated (pose loss, corner error, triplet
accuracy); ``export`` puts those figures in the model cards next to the last checkpoint's.
"""

import argparse
import os
import sys

import torch

NETS = ("pose.pt", "depth.pt")


def average_states(states, names):
    """The mean of floating-point tensors of ``states`` (state dicts of one architecture);
    other tensors are the last state's. ``names`` label the states in errors."""
    keys = list(states[0])
    for s, n in zip(states[1:], names[1:]):
        if list(s) != keys:
            raise ValueError(f"{n}: other tensors than {names[0]} (not the same architecture)")
    out = {}
    for k in keys:
        ts = [s[k] for s in states]
        for t, n in zip(ts[1:], names[1:]):
            if t.shape != ts[0].shape:
                raise ValueError(
                    f"{n}: {k} has shape {tuple(t.shape)}, {names[0]} {tuple(ts[0].shape)}"
                )
        if ts[0].is_floating_point():
            acc = torch.zeros(ts[0].shape, dtype=torch.float64)
            for t in ts:
                acc += t.to(torch.float64)
            out[k] = (acc / len(ts)).to(ts[0].dtype)
        else:
            out[k] = ts[-1].clone()
    return out


def average_checkpoints(paths):
    """One checkpoint whose weights are the mean of ``paths``' (the last one's metadata)."""
    cks = [torch.load(p, map_location="cpu", weights_only=False) for p in paths]
    from .models import NetConfig

    # Compared as NetConfigs: a checkpoint written before a field existed has its default.
    norm = [NetConfig(**ck["config"]).to_dict() for ck in cks]
    for ck, p, c in zip(cks[1:], paths[1:], norm[1:]):
        if c != norm[0]:
            raise ValueError(f"{p}: config {ck['config']}, {paths[0]} has {cks[0]['config']}")
    out = dict(cks[-1])
    out["state"] = average_states([ck["state"] for ck in cks], paths)
    out["averaged_from"] = [os.path.abspath(p) for p in paths]
    return out


def validate(pose_ck, depth_ck, val):
    """Validation figures of an averaged pair on ``val`` (as the training stages report)."""
    from .data import load_samples
    from .models import DepthNet, NetConfig, PoseNet
    from .train import evaluate_descriptor, evaluate_pose

    pose = PoseNet(NetConfig(**pose_ck["config"]))
    pose.load_state_dict(pose_ck["state"])
    s = load_samples(val, split="val", need_depth=depth_ck is not None)
    figures = evaluate_pose(pose, s, torch.device("cpu"))
    if depth_ck is not None:
        dnet = DepthNet(NetConfig(**depth_ck["config"]))
        dnet.load_state_dict(depth_ck["state"])
        figures.update(evaluate_descriptor(pose, dnet, s, torch.device("cpu")))
    return figures


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m tools.train average", description=__doc__)
    ap.add_argument("ckpts", nargs="+", help="checkpoint folders (pose.pt, depth.pt)")
    ap.add_argument("--out", required=True, help="folder for the averaged pose.pt, depth.pt")
    ap.add_argument("--val", help="held-out annotations to validate the averaged pair on")
    a = ap.parse_args(argv)
    if len(a.ckpts) < 2:
        ap.error("give at least two checkpoint folders")
    os.makedirs(a.out, exist_ok=True)
    avg = {}
    for net in NETS:
        paths = [os.path.join(d, net) for d in a.ckpts]
        missing = [p for p in paths if not os.path.exists(p)]
        if net == "depth.pt" and len(missing) == len(paths):
            continue
        if missing:
            print(f"error: {missing[0]}: no such checkpoint", file=sys.stderr)
            return 2
        try:
            avg[net] = average_checkpoints(paths)
        except (ValueError, KeyError, RuntimeError) as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
    if a.val:
        figures = validate(avg["pose.pt"], avg.get("depth.pt"), a.val)
        print(f"averaged, on {a.val}: {figures}", flush=True)
        for ck in avg.values():
            ck["averaged_val"] = figures
    from .train import _save_atomic

    for net, ck in avg.items():
        _save_atomic(ck, os.path.join(a.out, net))
        print(f"wrote {os.path.join(a.out, net)} (mean of {len(a.ckpts)} checkpoints)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
