"""Training: ``pose`` (stage 1, pose loss) and ``descriptor`` (stage 2, triplet
loss between the pose net's descriptor of an RGB crop and the depth net's
descriptors of the matching and a non-matching model's depth image, same pose).

In stage 2 the pose network stays trainable and keeps its pose loss (weight
``--pose-weight``), so its descriptor layer moves towards the depth network's
space without its heads — which read that layer — drifting away.
"""

import collections
import json
import os
import time

import numpy as np
import torch

from . import CATEGORIES
from .card import encode_depth, encode_rgb
from .data import augment_pose_batch, load_samples
from .losses import batch_triplet_loss, pose_loss, triplet_loss
from .models import DepthNet, NetConfig, PoseNet


def pick_device(name="auto"):
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def _targets(s, idx, corners=None, device="cpu"):
    c = s.corners[idx] if corners is None else corners
    return (
        torch.from_numpy((c / s.size).reshape(len(idx), 16).astype(np.float32)).to(device),
        torch.from_numpy(s.dims[idx]).to(device),
        torch.from_numpy(s.cat[idx]).to(device),
    )


def _rgb_tensor(rgb, device):
    return _fmt(torch.from_numpy(encode_rgb(rgb)).to(device))


def _depth_tensor(z, device):
    return _fmt(torch.from_numpy(encode_depth(z)).to(device))


def _fmt(x):
    """NHWC on the CPU: ~20 % faster convolutions there (measured on this 2-core VM)."""
    return x.contiguous(memory_format=torch.channels_last) if x.device.type == "cpu" else x


def _prep(net, device):
    net = net.to(device)
    return net.to(memory_format=torch.channels_last) if device.type == "cpu" else net


def _save_atomic(obj, path):
    """Written after every epoch (atomically), so a killed run keeps its last epoch."""
    torch.save(obj, path + ".tmp")
    os.replace(path + ".tmp", path)


def _schedule(opt, args, step, total):
    """Learning rate at `step` of `total`: ``step`` is the paper's (÷10 after 50 % and
    90 %); ``cosine`` warms up linearly over ``--warmup-steps`` then decays to 0, which
    learns faster from scratch within a CPU budget."""
    t = step / max(total, 1)
    if args.schedule == "step":
        f = 1.0 if t < 0.5 else (0.1 if t < 0.9 else 0.01)
    else:
        w = max(args.warmup_steps, 1)
        f = min(1.0, (step + 1) / w) * 0.5 * (1.0 + np.cos(np.pi * min(t, 1.0)))
    for g in opt.param_groups:
        g["lr"] = args.lr * f


@torch.no_grad()
def evaluate_pose(net, s, device, batch=200):
    """Validation loss and mean corner error in pixels (agnostic and GT head); the net is
    left in the mode it came in (a frozen net stays in eval mode)."""
    was = net.training
    net.eval()
    losses, err_spec, err_agn = [], [], []
    for i in range(0, len(s), batch):
        idx = np.arange(i, min(i + batch, len(s)))
        pred, _ = net(_rgb_tensor(s.rgb[idx], device))
        c, d, cat = _targets(s, idx, device=device)
        losses.append(pose_loss(pred, c, d, cat).item() * len(idx))
        p = pred.cpu().numpy()
        gt = s.corners[idx]
        agn = p[:, -1, :16].reshape(-1, 8, 2) * s.size
        err_agn.append(np.linalg.norm(agn - gt, axis=2).mean(1))
        k = np.where(s.cat[idx] >= 0, s.cat[idx], len(CATEGORIES))
        spec = p[np.arange(len(idx)), k, :16].reshape(-1, 8, 2) * s.size
        err_spec.append(np.linalg.norm(spec - gt, axis=2).mean(1))
    net.train(was)
    return {
        "loss": float(np.sum(losses) / len(s)),
        "corner_px_specific": float(np.concatenate(err_spec).mean()),
        "corner_px_agnostic": float(np.concatenate(err_agn).mean()),
    }


def _warn_unused_splits(args):
    """Training reads only split "train" of --data (and records without a split), and
    validates on its "val" records when --val is not given; say how many records of other
    splits are left out, which would otherwise go unnoticed (a mix that relabels val crops
    as training crops needs `tools/merge_queries.py --split train`)."""
    from .data import read_jsonl

    used = {"train"} if args.val else {"train", "val"}
    other = collections.Counter(
        r["split"] for r in read_jsonl(args.data)[1] if r.get("split", "train") not in used
    )
    if other:
        parts = ", ".join(f"{n} of split {k!r}" for k, n in sorted(other.items(), key=str))
        print(f"note: {args.data}: {parts} not trained on (only split 'train' is)", flush=True)


def train_pose(args):
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    device = pick_device(args.device)
    _warn_unused_splits(args)
    tr = load_samples(args.data, split="train")
    va = load_samples(args.val, split="val") if args.val else _maybe_split(args.data, "val")
    cfg = NetConfig(tr.size, args.width, args.depth, args.dim, arch=args.arch)
    net = PoseNet(cfg)
    if args.pretrained:
        net.backbone.load_imagenet(args.pretrained)
    net = net.to(device)
    if getattr(args, "init", None):
        # Continue from an earlier checkpoint (its architecture wins over the flags).
        net, _ = load_pose(args.init, device)
        cfg = net.cfg
        if cfg.input_size != tr.size:
            raise SystemExit(f"{args.init}: expects {cfg.input_size} px crops, data has {tr.size}")
    net = _prep(net, device)
    opt = torch.optim.Adam(net.parameters(), lr=args.lr, weight_decay=args.weight_decay)
    history, step, t0 = [], 0, time.time()

    def save():
        info = _run_info(args, tr, va, history, step, t0, device, cfg)
        info.update(
            alpha=args.alpha,
            jitter=not args.no_jitter,
            blur=not args.no_blur,
            init=os.path.abspath(args.init) if getattr(args, "init", None) else None,
        )
        os.makedirs(args.out, exist_ok=True)
        path = os.path.join(args.out, "pose.pt")
        ck = {"config": cfg.to_dict(), "state": net.state_dict(), "history": history}
        ck["training"] = info
        _save_atomic(ck, path)
        return path, info

    total = _total_steps(args, len(tr))
    out_of_time = False

    def done():
        return out_of_time or bool(args.max_steps and step >= args.max_steps)

    for epoch in range(args.epochs):
        order = rng.permutation(len(tr))
        run = []
        for i in range(0, len(order), args.batch):
            _schedule(opt, args, step, total)
            idx = order[i : i + args.batch]
            img, cor = augment_pose_batch(
                tr.rgb[idx],
                tr.corners[idx],
                rng,
                do_jitter=not args.no_jitter,
                do_blur=not args.no_blur,
            )
            c, d, cat = _targets(tr, idx, cor, device)
            pred, _ = net(_rgb_tensor(img, device))
            loss = pose_loss(pred, c, d, cat, alpha=args.alpha)
            opt.zero_grad()
            loss.backward()
            opt.step()
            run.append(loss.item())
            step += 1
            if args.max_minutes:
                spent = time.time() - t0
                if step >= 20:
                    # Equal-budget runs: the cosine schedule ends when the budget does, its
                    # length re-estimated every step from the speed so far (a machine whose
                    # load changes would otherwise end the schedule early or late).
                    total = max(int(step / spent * args.max_minutes * 60), step + 1)
                out_of_time = spent >= args.max_minutes * 60
            if done():
                break
        h = {
            "epoch": epoch + 1,
            "steps": step,
            "train_loss": float(np.mean(run)),
            "seconds": round(time.time() - t0, 1),
        }
        if va is not None:
            h["val"] = evaluate_pose(net, va, device)
        history.append(h)
        print(json.dumps(h), flush=True)
        save()
        if done():
            break
    path, info = save()
    print(f"wrote {path} ({info['seconds']} s on {device})")
    return path


def _run_info(args, tr, va, history, step, t0, device, cfg):
    """What both stages record about a run (model cards' `training`)."""
    return {
        "data": os.path.abspath(args.data),
        "train_samples": len(tr),
        "val_samples": 0 if va is None else len(va),
        "epochs": len(history),
        "steps": step,
        "batch": args.batch,
        "lr": args.lr,
        "schedule": args.schedule,
        "warmup_steps": args.warmup_steps,
        "weight_decay": args.weight_decay,
        "seconds": round(time.time() - t0, 1),
        "device": str(device),
        "torch_threads": torch.get_num_threads(),
        "config": cfg.to_dict(),
    }


def _total_steps(args, n):
    per_epoch = (n + args.batch - 1) // args.batch
    total = per_epoch * args.epochs
    return min(total, args.max_steps) if args.max_steps else total


def _batch_order(cat, batch, k, rng):
    """The epoch's sample order, cut into batches by the caller. k > 0: each batch holds
    runs of batch/k crops of one category each (k categories a batch), so that a crop meets
    several other models of its own category in the batch (--category-batches); every
    sample still comes once an epoch."""
    n = len(cat)
    if k <= 0 or batch < k:
        return rng.permutation(n)
    run = max(1, batch // k)
    chunks = []
    for c in np.unique(cat):
        members = rng.permutation(np.flatnonzero(cat == c))
        chunks += [members[i : i + run] for i in range(0, len(members), run)]
    chunks = [chunks[i] for i in rng.permutation(len(chunks))]
    return np.concatenate(chunks) if chunks else np.zeros(0, dtype=np.int64)


def _maybe_split(path, split):
    from .data import DataError, read_jsonl

    _, recs = read_jsonl(path)
    if not any(r.get("split") == split for r in recs):
        return None
    try:
        return load_samples(path, split=split)
    except DataError:
        return None


def load_pose(path, device="cpu"):
    ck = torch.load(path, map_location=device, weights_only=False)
    net = PoseNet(NetConfig(**ck["config"])).to(device)
    net.load_state_dict(ck["state"])
    return net, ck


def load_depth_net(path, device="cpu"):
    ck = torch.load(path, map_location=device, weights_only=False)
    net = DepthNet(NetConfig(**ck["config"])).to(device)
    net.load_state_dict(ck["state"])
    return net, ck


@torch.no_grad()
def evaluate_descriptor(pose, dnet, s, device, batch=200):
    """Triplet loss and the fraction of samples whose positive is nearer than the negative;
    both nets are left in the mode they came in."""
    modes = pose.training, dnet.training
    pose.eval()
    dnet.eval()
    losses, ok = [], []
    for i in range(0, len(s), batch):
        idx = np.arange(i, min(i + batch, len(s)))
        _, a = pose(_rgb_tensor(s.rgb[idx], device))
        p = dnet(_depth_tensor(s.depth[idx], device))
        n = dnet(_depth_tensor(s.neg_depth[idx], device))
        losses.append(triplet_loss(a, p, n).item() * len(idx))
        ok.append(((a - p).norm(dim=1) < (a - n).norm(dim=1)).cpu().numpy())
    pose.train(modes[0])
    dnet.train(modes[1])
    return {
        "triplet_loss": float(np.sum(losses) / len(s)),
        "triplet_accuracy": float(np.concatenate(ok).mean()),
    }


def train_descriptor(args):
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed + 1)
    device = pick_device(args.device)
    pose, pck = load_pose(args.pose, device)
    pose = _prep(pose, device)
    _warn_unused_splits(args)
    # The depth net's input size: --init-depth's, else the crops'.
    depth_size = None
    resize = getattr(args, "resize_pose", False)
    if resize and (args.freeze_pose or not getattr(args, "init_depth", None)):
        raise SystemExit(
            "--resize-pose trains the pose net at the crops' size against an --init-depth depth "
            "net at its own size: it needs --init-depth and cannot take --freeze-pose"
        )
    dnet = None
    if getattr(args, "init_depth", None):
        # Continue from an earlier depth net (its architecture wins over the flags).
        dnet, _ = load_depth_net(args.init_depth, device)
        depth_size = dnet.cfg.input_size
        if dnet.cfg.descriptor_dim != pose.cfg.descriptor_dim:
            raise SystemExit(
                f"{args.init_depth}: descriptor {dnet.cfg.descriptor_dim}; "
                f"pose net has {pose.cfg.descriptor_dim}"
            )
    tr = load_samples(args.data, split="train", need_depth=True, depth_size=depth_size)
    if depth_size is not None and depth_size != tr.size and not resize:
        raise SystemExit(
            f"{args.init_depth}: takes {depth_size} px depth images, the crops are {tr.size} px "
            "(--resize-pose trains a pose net at the crops' size against it)"
        )
    if tr.size != pose.cfg.input_size:
        if not resize or pose.cfg.arch != "resnet":
            raise SystemExit(
                f"{args.data}: crops are {tr.size} px, pose net {args.pose} expects "
                f"{pose.cfg.input_size}"
                + (
                    f" (--resize-pose works on ResNet pose nets only, this one is {pose.cfg.arch})"
                    if resize
                    else " (--resize-pose takes a ResNet pose net's weights to the crops' size)"
                )
            )
        # Same modules, so the same weights: only the size, and the stem it was built with.
        old = pose.cfg
        stem = old.stem_kind()
        pose.cfg = NetConfig(**{**old.to_dict(), "input_size": tr.size, "stem": stem})
        print(f"pose net: {old.input_size} px → {tr.size} px ({stem} stem)", flush=True)
    va = None
    if args.val:
        va = load_samples(args.val, split="val", need_depth=True, depth_size=depth_size)
    else:
        from .data import read_jsonl

        if any(r.get("split") == "val" for r in read_jsonl(args.data)[1]):
            va = load_samples(args.data, split="val", need_depth=True, depth_size=depth_size)
    if va is not None and va.size != tr.size:
        raise SystemExit(f"{args.val or args.data}: val crops are {va.size} px, training {tr.size}")
    if dnet is None:
        dnet = DepthNet(NetConfig(tr.size, args.width, args.depth, pose.cfg.descriptor_dim))
    cfg = dnet.cfg
    dnet = _prep(dnet, device)
    freeze_depth = getattr(args, "freeze_depth", False)
    if args.freeze_pose and freeze_depth:
        raise SystemExit("--freeze-pose and --freeze-depth together leave nothing to train")
    params = ([] if freeze_depth else list(dnet.parameters())) + (
        [] if args.freeze_pose else list(pose.parameters())
    )
    if args.freeze_pose:
        pose.requires_grad_(False)
    if freeze_depth:
        dnet.requires_grad_(False)
        dnet.eval()  # its batch-norm statistics stay the start's too
    opt = torch.optim.Adam(params, lr=args.lr, weight_decay=args.weight_decay)
    history, step, t0 = [], 0, time.time()
    print(
        f"negatives: {tr.neg_from_file} of {len(tr)} from negative_depth, the rest from "
        "another model of the same category",
        flush=True,
    )

    def save():
        info = _run_info(args, tr, va, history, step, t0, device, cfg)
        info.update(
            margin=args.margin,
            batch_negatives=args.batch_negatives,
            pose_weight=0.0 if args.freeze_pose else args.pose_weight,
            negatives_from_file=tr.neg_from_file,
            jitter=getattr(args, "jitter", False),
            hard_negatives=getattr(args, "hard_negatives", False),
            category_batches=getattr(args, "category_batches", 0),
            freeze_depth=freeze_depth,
            resize_pose=resize,
            init_depth=os.path.abspath(args.init_depth)
            if getattr(args, "init_depth", None)
            else None,
        )
        os.makedirs(args.out, exist_ok=True)
        dpath = os.path.join(args.out, "depth.pt")
        dck = {"config": cfg.to_dict(), "state": dnet.state_dict(), "history": history}
        dck["training"] = info
        _save_atomic(dck, dpath)
        if not args.freeze_pose:
            ck = dict(pck)
            ck["config"] = pose.cfg.to_dict()
            if resize:
                # The card's training.config must be the net's own, or from-onnx refuses it.
                ck["training"] = {**pck.get("training", {}), "config": pose.cfg.to_dict()}
            ck["state"] = pose.state_dict()
            ck["descriptor_training"] = info
            ck["descriptor_history"] = history
            _save_atomic(ck, os.path.join(args.out, "pose.pt"))
        return dpath, info

    # Model ids as integers, for the in-batch negatives (--batch-negatives).
    ids = {}
    pos_model = np.array(
        [ids.setdefault(_model_key(r, j), len(ids)) for j, r in enumerate(tr.records)]
    )
    neg_model = np.array(
        [
            ids.setdefault(r.get("negative_model_id", f"neg:{j}"), len(ids))
            for j, r in enumerate(tr.records)
        ]
    )
    total = _total_steps(args, len(tr))
    for epoch in range(args.epochs):
        order = _batch_order(tr.cat, args.batch, getattr(args, "category_batches", 0), rng)
        run = []
        for i in range(0, len(order), args.batch):
            _schedule(opt, args, step, total)
            idx = order[i : i + args.batch]
            # Blur on the anchor; box jitter only with --jitter (it cost triplet accuracy
            # in a first try: 0.77 against 0.81 after one epoch, docs/training.md).
            img, cor = augment_pose_batch(
                tr.rgb[idx],
                tr.corners[idx],
                rng,
                do_jitter=getattr(args, "jitter", False),
                do_blur=not args.no_blur,
            )
            pred, a = pose(_rgb_tensor(img, device))
            both = dnet(_depth_tensor(np.concatenate([tr.depth[idx], tr.neg_depth[idx]]), device))
            p, n = both[: len(idx)], both[len(idx) :]
            loss = triplet_loss(a, p, n, margin=args.margin)
            if args.batch_negatives > 0:
                # `both` holds the positives then the negatives: their categories and models.
                cats = np.concatenate([tr.cat[idx], tr.cat[idx]])
                models = np.concatenate([pos_model[idx], neg_model[idx]])
                allowed = (tr.cat[idx][:, None] == cats[None, :]) & (
                    pos_model[idx][:, None] != models[None, :]
                )
                allowed = torch.from_numpy(allowed.astype(np.float32)).to(device)
                loss = loss + args.batch_negatives * batch_triplet_loss(
                    a, p, both, allowed, margin=args.margin,
                    hardest=getattr(args, "hard_negatives", False),
                )
            if not args.freeze_pose and args.pose_weight > 0:
                c, d, cat = _targets(tr, idx, cor, device)
                loss = loss + args.pose_weight * pose_loss(pred, c, d, cat)
            opt.zero_grad()
            loss.backward()
            opt.step()
            run.append(loss.item())
            step += 1
            if args.max_steps and step >= args.max_steps:
                break
        h = {
            "epoch": epoch + 1,
            "steps": step,
            "train_loss": float(np.mean(run)),
            "seconds": round(time.time() - t0, 1),
        }
        if va is not None:
            h["val"] = evaluate_descriptor(pose, dnet, va, device)
            h["val"].update(evaluate_pose(pose, va, device))
        history.append(h)
        print(json.dumps(h), flush=True)
        save()
        if args.max_steps and step >= args.max_steps:
            break
    dpath, info = save()
    print(f"wrote {dpath} ({info['seconds']} s on {device})")
    return dpath


def _model_key(r, j):
    return r.get("model_id", r.get("model_path", f"pos:{j}"))


def add_common(p):
    p.add_argument("--data", required=True, help="gen-queries folder or annotations.jsonl")
    p.add_argument("--val", help="held-out annotations (default: split 'val' of --data)")
    p.add_argument("--out", required=True, help="output folder for checkpoints")
    p.add_argument("--epochs", type=int, default=30)
    p.add_argument("--batch", type=int, default=50)
    p.add_argument("--lr", type=float, default=1e-3, help="peak learning rate")
    p.add_argument("--schedule", default="cosine", choices=["cosine", "step"])
    p.add_argument("--warmup-steps", type=int, default=200, help="cosine: linear warm-up")
    p.add_argument("--weight-decay", type=float, default=1e-5)
    p.add_argument("--max-steps", type=int, default=0, help="stop after N steps (0: no limit)")
    p.add_argument(
        "--max-minutes",
        type=float,
        default=0,
        help="pose stage: stop after N minutes of training, the cosine schedule fitted to it "
        "from the speed so far (equal-budget comparisons; 0: no limit)",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device", default="auto", help="auto (CUDA if available), cpu, cuda")
    p.add_argument("--no-blur", action="store_true")
    p.add_argument("--width", type=int, default=16, help="backbone base width")
    p.add_argument("--depth", type=int, default=18, choices=[10, 18, 34])


def add_pose_args(p):
    add_common(p)
    p.add_argument("--dim", type=int, default=128, help="descriptor dimension D")
    p.add_argument("--alpha", type=float, default=1.0, help="weight of the dimension loss")
    p.add_argument("--no-jitter", action="store_true")
    p.add_argument("--init", help="start from this pose.pt (continue training) instead of random")
    p.add_argument("--arch", default="resnet", choices=["resnet", "effnet-lite0"], help="backbone")
    p.add_argument(
        "--pretrained",
        help="ImageNet weights for the backbone (effnet-lite0: efficientnet-lite0-57934424.pth)",
    )


def add_descriptor_args(p):
    add_common(p)
    # ResNet-10 at width 16 is the depth net that meets ≥ 300 images/s (bench_onnx.py)
    p.set_defaults(depth=10)
    p.add_argument("--pose", required=True, help="pose.pt from the pose stage")
    p.add_argument("--margin", type=float, default=1.0)
    p.add_argument("--init-depth", help="start from this depth.pt instead of a fresh depth net")
    p.add_argument("--jitter", action="store_true", help="box jitter on the RGB anchor too")
    p.add_argument(
        "--batch-negatives",
        type=float,
        default=0.0,
        help="weight of the triplet loss against the batch's other same-category models",
    )
    p.add_argument(
        "--hard-negatives",
        action="store_true",
        help="with --batch-negatives: each crop's hardest same-category negative only",
    )
    p.add_argument(
        "--category-batches",
        type=int,
        default=0,
        help="draw each batch from this many categories (more same-category negatives "
        "in a batch); 0: batches drawn at random",
    )
    p.add_argument(
        "--pose-weight",
        type=float,
        default=1.0,
        help="weight of the pose loss kept during the descriptor stage",
    )
    p.add_argument(
        "--freeze-pose",
        action="store_true",
        help="train only the depth network (pose descriptor fixed)",
    )
    p.add_argument(
        "--resize-pose",
        action="store_true",
        help="crops of another size than the pose net's (e.g. 96 px for a 64-px net): train "
        "its weights at the crops' size, keeping its stem, against the --init-depth depth net "
        "at its own size (needs --init-depth)",
    )
    p.add_argument(
        "--freeze-depth",
        action="store_true",
        help="train only the pose network: the depth network, and so every index built "
        "with it, stays as it is (the crops' descriptors move to meet it)",
    )
