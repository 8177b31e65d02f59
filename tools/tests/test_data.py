import json
import os

import numpy as np
import pytest

from tools.train.data import DataError, jitter, load_samples
from tools.train.eval import pose_from_corners
from tools.train.geometry import box_corners, geodesic_deg, project


def test_jitter_moves_corners_with_the_image():
    rng = np.random.default_rng(3)
    S = 64
    for _ in range(10):
        img = np.zeros((S, S, 3), np.uint8)
        u, v = rng.uniform(20, 44, 2)
        img[int(v), int(u)] = 255  # a dot whose centre is at (int(u)+0.5, int(v)+0.5)
        c = np.array([[int(u) + 0.5, int(v) + 0.5]] * 8, np.float32)
        out, c2 = jitter(img, c, rng, order=1)
        w = out[..., 0].astype(float)
        ys, xs = np.mgrid[0:S, 0:S]
        centroid = np.array([(w * (xs + 0.5)).sum(), (w * (ys + 0.5)).sum()]) / w.sum()
        assert np.abs(centroid - c2[0]).max() < 0.15


def test_synthetic_set_is_consistent(synth_dir):
    s = load_samples(synth_dir, split="train", need_depth=True)
    assert s.neg_from_file == len(s) and s.depth.shape == (len(s), 64, 64)
    for i in range(len(s)):
        r = s.records[i]
        uv = project(box_corners(r["dims"]), r["R"], r["t"], r["K"])
        assert np.allclose(uv, s.corners[i], atol=1e-3)
    # depth foreground at about the render distance, background 0
    fg = s.depth[s.depth > 0]
    assert 2.0 < fg.min() and fg.max() < 4.0 and (s.depth == 0).any()


def test_pnp_from_exact_corners_recovers_rotation(synth_dir):
    s = load_samples(synth_dir, split="test")
    for i in range(len(s)):
        r = s.records[i]
        R, t = pose_from_corners(s.corners[i], s.dims[i], r["K"])
        assert geodesic_deg(R, r["R"]) < 0.5
        assert np.allclose(t, r["t"], atol=0.05)


def test_errors_name_the_file(tmp_path):
    d = tmp_path / "bad"
    d.mkdir()
    rec = {
        "image": "images/missing.png",
        "corners_2d": [[0, 0]] * 8,
        "dims": [1, 1, 1],
        "category": "car",
        "image_size": 64,
    }
    (d / "annotations.jsonl").write_text(json.dumps(rec) + "\n")
    with pytest.raises(DataError, match="missing.png"):
        load_samples(str(d))
    (d / "annotations.jsonl").write_text("{not json\n")
    with pytest.raises(DataError, match="annotations.jsonl:1"):
        load_samples(str(d))
    with pytest.raises(DataError, match="nowhere"):
        load_samples(os.path.join(str(d), "nowhere"))


def test_shrink_depth_takes_the_nearest_pixel_centre():
    from tools.train.data import shrink_depth

    z = np.arange(36, dtype=np.float32).reshape(6, 6)
    assert shrink_depth(z, 6) is z
    # 6 → 4: centres 0.75, 2.25, 3.75, 5.25 source pixels → rows/columns 0, 2, 3, 5.
    want = z[np.ix_([0, 2, 3, 5], [0, 2, 3, 5])]
    assert np.array_equal(shrink_depth(z, 4), want)
    bg = np.zeros((96, 96), np.float32)
    bg[30:60, 40:50] = 2.5
    s = shrink_depth(bg, 64)
    assert s.shape == (64, 64) and set(np.unique(s)) == {0.0, 2.5}
