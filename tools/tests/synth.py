"""A tiny synthetic gen-queries folder for the tests: ray-cast boxes and
ellipsoids (numpy), written in the annotations.jsonl contract with RGB crops,
16-bit depth PNGs, same-pose negatives and exact corners_2d / R / t / K.

Independent of tools.train on purpose (its own rotation and projection code).
"""

import json
import os

import numpy as np
from PIL import Image

DEPTH_SCALE = 10000.0


def _rot(az, el, th):
    """Object → camera for a camera at azimuth az, elevation el (degrees) around
    +Z up, looking at the origin, rolled by th; OpenCV axes."""
    a, e, t = np.radians([az, el, th])
    # camera centre on a sphere; front of the object faces −Y (azimuth 0 sees it)
    c = np.array([np.sin(a) * np.cos(e), -np.cos(a) * np.cos(e), np.sin(e)])
    f = -c  # forward (camera z)
    right = np.cross(f, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    down = np.cross(f, right)
    R = np.stack([right, down, f])
    roll = np.array([[np.cos(t), -np.sin(t), 0], [np.sin(t), np.cos(t), 0], [0, 0, 1]])
    return roll @ R, c


def _cast(shape, half, R, t, K, S):
    """Depth (camera z) and normal map of one shape by ray casting."""
    j, i = np.mgrid[0:S, 0:S]
    pix = np.stack([i + 0.5, j + 0.5, np.ones_like(i, float)], -1).reshape(-1, 3)
    d_cam = pix @ np.linalg.inv(K).T  # ray directions with z = 1
    o = -R.T @ t  # camera centre in object frame
    d = d_cam @ R  # = (Rᵀ d_cam)ᵀ
    if shape == "box":
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = (-half - o) / d
            t2 = (half - o) / d
        tn = np.max(np.minimum(t1, t2), 1)
        tf = np.min(np.maximum(t1, t2), 1)
        hit = (tn <= tf) & (tn > 0)
        p = o + tn[:, None] * d
        q = p / half
        ax = np.argmax(np.abs(q), 1)
        nrm = np.zeros_like(p)
        nrm[np.arange(len(p)), ax] = np.sign(q[np.arange(len(p)), ax])
    else:
        oo, dd = o / half, d / half
        a = (dd * dd).sum(1)
        b = 2 * (oo * dd).sum(1)
        c = (oo * oo).sum() - 1
        disc = b * b - 4 * a * c
        hit = disc > 0
        tn = (-b - np.sqrt(np.where(hit, disc, 0))) / (2 * a)
        hit &= tn > 0
        p = o + tn[:, None] * d
        nrm = p / half**2
    z = np.where(hit, tn, 0.0)  # ray z component is 1 in camera frame → tn = camera z
    nrm = nrm / np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-9)
    return z.reshape(S, S), (nrm @ R.T).reshape(S, S, 3)


def make_models(categories=("car", "chair"), per_category=3, seed=0):
    rng = np.random.default_rng(seed)
    models = []
    for c in categories:
        for k in range(per_category):
            ext = rng.uniform(0.3, 1.0, 3)
            ext /= ext.max()
            models.append(
                {
                    "category": c,
                    "model_id": f"{c}_{k}",
                    "shape": "box" if (k % 2 == 0) else "ellipsoid",
                    "dims": ext,
                    "colour": rng.uniform(60, 230, 3),
                }
            )
    return models


def generate(
    out,
    n_views=12,
    size=64,
    distance=3.0,
    seed=0,
    categories=("car", "chair"),
    per_category=3,
    splits=("train", "val", "test"),
):
    """Writes out/annotations.jsonl, images/, depth/. Returns the records."""
    rng = np.random.default_rng(seed + 100)
    os.makedirs(os.path.join(out, "images"), exist_ok=True)
    os.makedirs(os.path.join(out, "depth"), exist_ok=True)
    models = make_models(categories, per_category, seed)
    f = size * distance / 1.3
    K = np.array([[f, 0, size / 2], [0, f, size / 2], [0, 0, 1.0]])
    light = np.array([0.3, -0.5, -0.8])
    light /= np.linalg.norm(light)
    recs = []
    n = 0
    for mi, m in enumerate(models):
        same = [j for j, o in enumerate(models) if o["category"] == m["category"] and j != mi]
        for v in range(n_views):
            az, el, th = rng.uniform(0, 360), rng.uniform(-10, 40), rng.uniform(-10, 10)
            R, _ = _rot(az, el, th)
            t = np.array([0.0, 0.0, distance])
            z, nrm = _cast(m["shape"], m["dims"] / 2, R, t, K, size)
            shade = 0.45 + 0.55 * np.clip(nrm @ light, 0, 1)
            # tint by the object-frame normal so that faces differ (no box symmetry)
            tint = 0.5 * m["colour"] + 0.5 * 255 * (nrm @ R + 1) / 2
            img = np.where((z > 0)[..., None], shade[..., None] * tint, 40.0)
            name = f"{n:06d}"
            Image.fromarray(np.clip(img, 0, 255).astype(np.uint8)).save(
                os.path.join(out, "images", name + ".png")
            )
            _save_depth(os.path.join(out, "depth", name + ".png"), z)
            neg = models[same[v % len(same)]]
            zn, _ = _cast(neg["shape"], neg["dims"] / 2, R, t, K, size)
            _save_depth(os.path.join(out, "depth", name + "_neg.png"), zn)
            corners = (
                np.array(
                    [
                        [(1 if i & 1 else -1), (1 if i & 2 else -1), (1 if i & 4 else -1)]
                        for i in range(8)
                    ]
                )
                * m["dims"]
                / 2
            )
            pc = (corners @ R.T + t) @ K.T
            uv = pc[:, :2] / pc[:, 2:]
            ys, xs = np.nonzero(z > 0)
            rec = {
                "image": f"images/{name}.png",
                "depth": f"depth/{name}.png",
                "depth_scale": DEPTH_SCALE,
                "negative_depth": f"depth/{name}_neg.png",
                "category": m["category"],
                "model_id": m["model_id"],
                "model_path": f"synthetic/{m['model_id']}.obj",
                "viewpoint": {"azimuth": az, "elevation": el, "theta": th, "distance": distance},
                "R": R.tolist(),
                "t": t.tolist(),
                "K": K.tolist(),
                "image_size": size,
                "box": [int(xs.min()), int(ys.min()), int(xs.max()) + 1, int(ys.max()) + 1],
                "corners_2d": uv.tolist(),
                "dims": m["dims"].tolist(),
                "split": splits[n % len(splits)] if v >= 2 else "train",
            }
            recs.append(rec)
            n += 1
    with open(os.path.join(out, "annotations.jsonl"), "w") as fo:
        fo.writelines(json.dumps(r) + "\n" for r in recs)
    return recs


def _save_depth(path, z):
    v = np.clip(np.round(z * DEPTH_SCALE), 0, 65535).astype(np.uint16)
    Image.fromarray(v).save(path)
