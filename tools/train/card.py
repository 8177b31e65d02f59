"""Input preprocessing and model cards, exactly as ``src/embed/card.rs`` defines them.

RGB: CHW float, ``(v / 255 − mean[c]) / std[c]`` (``ModelCard::encode_rgb``).
Depth: ``(z − offset) / scale`` where z > 0, else ``background``
(``ModelCard::encode_depth``). Training, export, evaluation and the goldens all
go through these two functions so that Rust inference sees what training saw.
"""

import json

import numpy as np

from . import CATEGORIES

MEAN = [0.485, 0.456, 0.406]
STD = [0.229, 0.224, 0.225]
# Renders are framed at distance 3 with the model inside a unit cube, so
# foreground z lies in about [2.1, 3.9]: (z − 3) / 0.5 ∈ [−1.8, 1.8];
# background −3 sits clearly outside that range.
DEPTH_ENCODING = {"offset": 3.0, "scale": 0.5, "background": -3.0}


def encode_rgb(img, mean=MEAN, std=STD) -> np.ndarray:
    """[..., H, W, 3] uint8 (or float 0..255) → [..., 3, H, W] float32 network input."""
    x = np.asarray(img, dtype=np.float32) / np.float32(255.0)
    m = np.asarray(mean, dtype=np.float32)
    s = np.asarray(std, dtype=np.float32)
    x = (x - m) / s
    return np.ascontiguousarray(np.moveaxis(x, -1, -3))


def encode_depth(z, enc=DEPTH_ENCODING) -> np.ndarray:
    """[..., H, W] linear camera z (0 = background) → [..., 1, H, W] float32 input."""
    z = np.asarray(z, dtype=np.float32)
    x = np.where(
        z > 0,
        (z - np.float32(enc["offset"])) / np.float32(enc["scale"]),
        np.float32(enc["background"]),
    ).astype(np.float32)
    return x[..., None, :, :]


def make_card(kind, input_size, descriptor_dim, outputs, training, validation) -> dict:
    """A dict with exactly the fields of ``ModelCard`` (src/embed/card.rs)."""
    if kind not in ("pose", "depth"):
        raise ValueError(f"unknown model kind {kind!r}")
    rgb = kind == "pose"
    return {
        "kind": kind,
        "input_size": int(input_size),
        "channels": "rgb" if rgb else "depth",
        "mean": list(MEAN) if rgb else [],
        "std": list(STD) if rgb else [],
        "depth": None if rgb else dict(DEPTH_ENCODING),
        "descriptor_dim": int(descriptor_dim),
        "categories": list(CATEGORIES) if rgb else [],
        "outputs": outputs,
        "training": training,
        "validation": validation,
        # Pose cards: the depth network exported with it (set by export.export_all).
        "paired_depth": None,
        # Pose cards with a silhouette output: {"output": "mask", "size": 32} (set by mask.py).
        "mask": None,
    }


def write_card(path, card) -> None:
    with open(path, "w") as f:
        json.dump(card, f, indent=2)
        f.write("\n")
