"""Training, export and evaluation of viewdex's two networks (Grabner et al. 2018).

Run as ``python -m tools.train <command>`` from the repository root; see
``docs/training.md``.
"""

CATEGORIES = [
    "aeroplane",
    "bicycle",
    "boat",
    "bottle",
    "bus",
    "car",
    "chair",
    "diningtable",
    "motorbike",
    "sofa",
    "train",
    "tvmonitor",
]
"""Head order of the pose network; head ``len(CATEGORIES)`` is category-agnostic."""

AGNOSTIC = len(CATEGORIES)
NUM_HEADS = len(CATEGORIES) + 1
HEAD_OUTPUTS = 19  # 8 corners × (u, v) / S, then 3 box dimensions
