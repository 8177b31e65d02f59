"""The annotations.jsonl dataset (written by ``viewdex gen-queries`` or
``tools.train.pascal3d``) and the training augmentations (box jitter, blur).

Every sample is loaded into memory once: at 64 px a sample is ~40 KB, so
10⁴ samples fit easily and epochs are not limited by PNG decoding.
"""

import json
import os
from dataclasses import dataclass

import numpy as np
from PIL import Image
from scipy import ndimage

from . import CATEGORIES


class DataError(Exception):
    """A problem with an annotations file or a file it names."""


def read_jsonl(path):
    """Records of an annotations.jsonl (a folder holding one, or the file)."""
    if os.path.isdir(path):
        path = os.path.join(path, "annotations.jsonl")
    records = []
    try:
        with open(path) as f:
            for n, line in enumerate(f, 1):
                line = line.strip()
                if not line:
                    continue
                try:
                    records.append(json.loads(line))
                except json.JSONDecodeError as e:
                    raise DataError(f"{path}:{n}: invalid JSON: {e}") from e
    except OSError as e:
        raise DataError(f"cannot read annotations {path}: {e}") from e
    return path, records


def load_rgb(path, size):
    try:
        img = Image.open(path).convert("RGB")
    except OSError as e:
        raise DataError(f"cannot read image {path}: {e}") from e
    if img.size != (size, size):
        raise DataError(f"image {path} is {img.size[0]}×{img.size[1]}, expected {size}×{size}")
    return np.asarray(img, dtype=np.uint8)


def load_depth(path, scale, size):
    """16-bit PNG → linear z (value / depth_scale, 0 = background)."""
    try:
        arr = np.asarray(Image.open(path))
    except OSError as e:
        raise DataError(f"cannot read depth image {path}: {e}") from e
    if arr.ndim != 2 or arr.shape != (size, size):
        raise DataError(f"depth image {path} has shape {arr.shape}, expected ({size}, {size})")
    return arr.astype(np.float32) / np.float32(scale)


@dataclass
class Samples:
    """A dataset in memory. Corners are in crop pixels; cat is a head index or −1."""

    size: int
    rgb: np.ndarray  # [N, S, S, 3] uint8
    corners: np.ndarray  # [N, 8, 2] float32
    dims: np.ndarray  # [N, 3] float32
    cat: np.ndarray  # [N] int64
    records: list
    depth: np.ndarray = None  # [N, S, S] float32 z, or None
    neg_depth: np.ndarray = None  # [N, S, S] float32 z of a same-pose negative
    neg_from_file: int = 0  # how many negatives came from "negative_depth"

    def __len__(self):
        return len(self.cat)


def shrink_depth(z, size):
    """A depth image at ``size`` px: the nearest source pixel to each target pixel's centre, so
    z values stay real surface depths and the background stays 0 (a render at ``size`` can
    differ by a pixel along the object's edges)."""
    S = z.shape[0]
    if S == size:
        return z
    idx = np.minimum(((np.arange(size) + 0.5) * S / size).astype(np.int64), S - 1)
    return z[np.ix_(idx, idx)]


def load_samples(path, split=None, need_depth=False, size=None, depth_size=None):
    """Reads the annotations at ``path``; keeps records of ``split`` if given
    (records without a split field are kept for any split). Depth images are given at
    ``depth_size`` (default: the crops' size), resampled by `shrink_depth` where it
    differs: a pose network at 96 px trains against a depth network at 64."""
    jsonl, records = read_jsonl(path)
    base = os.path.dirname(os.path.abspath(jsonl))
    if split is not None:
        records = [r for r in records if r.get("split", split) == split]
    if not records:
        raise DataError(f"{jsonl}: no records" + (f" for split {split!r}" if split else ""))
    S = int(size or records[0].get("image_size", 64))
    n = len(records)
    rgb = np.empty((n, S, S, 3), np.uint8)
    corners = np.empty((n, 8, 2), np.float32)
    dims = np.empty((n, 3), np.float32)
    cat = np.empty(n, np.int64)
    DS = int(depth_size or S)
    depth = np.empty((n, DS, DS), np.float32) if need_depth else None
    neg = np.zeros((n, DS, DS), np.float32) if need_depth else None
    have_neg = np.zeros(n, bool)
    for i, r in enumerate(records):
        try:
            if int(r.get("image_size", S)) != S:
                raise DataError(f"image_size {r['image_size']} differs from {S}")
            rgb[i] = load_rgb(os.path.join(base, r["image"]), S)
            c = np.asarray(r["corners_2d"], np.float32)
            if c.shape != (8, 2):
                raise DataError(f"corners_2d has shape {c.shape}, expected (8, 2)")
            corners[i] = c
            dims[i] = np.asarray(r["dims"], np.float32)
            cat[i] = CATEGORIES.index(r["category"]) if r.get("category") in CATEGORIES else -1
            if need_depth:
                scale = float(r.get("depth_scale", 10000.0))
                if "depth" not in r:
                    raise DataError("no depth image (needed for descriptor training)")
                depth[i] = shrink_depth(load_depth(os.path.join(base, r["depth"]), scale, S), DS)
                if r.get("negative_depth"):
                    z = load_depth(os.path.join(base, r["negative_depth"]), scale, S)
                    neg[i] = shrink_depth(z, DS)
                    have_neg[i] = True
        except (KeyError, ValueError, TypeError, DataError) as e:
            raise DataError(f"{jsonl}: record {i} ({r.get('image', '?')}): {e}") from e
    s = Samples(S, rgb, corners, dims, cat, records, depth, neg, int(have_neg.sum()))
    if need_depth and not have_neg.all():
        _fill_negatives(s, have_neg)
    return s


def _fill_negatives(s, have_neg):
    """Records without "negative_depth": take the depth of a sample of the same
    category, another model and (if any) the nearest viewpoint."""

    def key(r):
        v = r.get("viewpoint", {})
        return np.array([v.get("azimuth", 0.0), v.get("elevation", 0.0), v.get("theta", 0.0)])

    keys = np.stack([key(r) for r in s.records])
    models = [r.get("model_id", r.get("model_path", str(i))) for i, r in enumerate(s.records)]
    for i in np.flatnonzero(~have_neg):
        cand = [j for j in range(len(s)) if s.cat[j] == s.cat[i] and models[j] != models[i]]
        if not cand:
            cand = [j for j in range(len(s)) if models[j] != models[i]]
        if not cand:
            raise DataError("descriptor training needs at least two different models")
        diff = np.abs((keys[cand] - keys[i] + 180.0) % 360.0 - 180.0).sum(1)
        s.neg_depth[i] = s.depth[cand[int(np.argmin(diff))]]


def jitter(img, corners, rng, max_shift=0.1, max_scale=0.1, order=1):
    """Random re-crop of an S×S image (the paper's box jitter): the new crop has
    centre S/2 + U(±max_shift·S) and side S·U(1 ± max_scale) in old pixels.

    Returns the resampled image and the corners mapped the same way (pixel
    centres at i + 0.5). Pixels from outside the old crop are 0.
    """
    S = img.shape[0]
    c = S / 2 + rng.uniform(-max_shift, max_shift, 2) * S  # (x, y)
    s = 1.0 + rng.uniform(-max_scale, max_scale)
    return resample(img, c, s, order), ((corners - c) / s + S / 2).astype(np.float32)


def resample(img, centre, scale, order=1):
    """The square of side S·scale centred at ``centre`` (x, y, continuous pixel
    coords) of ``img``, resampled to S×S."""
    S = img.shape[0]
    off_y = centre[1] + (0.5 - S / 2) * scale - 0.5
    off_x = centre[0] + (0.5 - S / 2) * scale - 0.5
    if img.ndim == 3:
        return ndimage.affine_transform(
            img, [scale, scale, 1.0], [off_y, off_x, 0.0], order=order, mode="constant", cval=0
        )
    return ndimage.affine_transform(
        img, [scale, scale], [off_y, off_x], order=order, mode="constant", cval=0
    )


def blur(img, rng, p=0.5, sigma=(0.5, 1.5)):
    """Gaussian blur with probability p (the paper's blur augmentation)."""
    if rng.random() >= p:
        return img
    sg = rng.uniform(*sigma)
    out = ndimage.gaussian_filter(img.astype(np.float32), (sg, sg, 0))
    return np.clip(out + 0.5, 0, 255).astype(np.uint8)


def augment_pose_batch(rgb, corners, rng, do_jitter=True, do_blur=True):
    """Augmented copies of a batch of RGB crops [B,S,S,3] and corners [B,8,2]."""
    out_img = np.empty_like(rgb)
    out_c = np.empty_like(corners)
    for b in range(len(rgb)):
        img, c = rgb[b], corners[b]
        if do_jitter:
            img, c = jitter(img, c, rng)
        if do_blur:
            img = blur(img, rng)
        out_img[b], out_c[b] = img, c
    return out_img, out_c
