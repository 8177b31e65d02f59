import json
import os

import numpy as np
import pytest
from PIL import Image

from tools.train.geometry import box_corners, geodesic_deg, project, rot_z
from tools.train.pascal3d import D_FLIP, convert, pascal_camera, pascal_K, project_toolkit

_HERE = os.path.dirname(os.path.abspath(__file__))
_CANDIDATES = [
    os.environ.get("VIEWDEX_SHARED", ""),
    os.path.join(_HERE, "..", "..", "shared"),  # shared/ inside the checkout
    os.path.join(_HERE, "..", "..", "..", "shared"),  # shared/ beside the checkout
    "/work/shared",
]
VECTORS = next(
    (
        os.path.join(d, "pascal3d-camera-vectors.json")
        for d in _CANDIDATES
        if d and os.path.exists(os.path.join(d, "pascal3d-camera-vectors.json"))
    ),
    "/work/shared/pascal3d-camera-vectors.json",
)


@pytest.fixture(scope="module")
def vectors():
    if not os.path.exists(VECTORS):
        pytest.skip(f"{VECTORS} not present")
    with open(VECTORS) as f:
        return json.load(f)


def test_every_camera_vector(vectors):
    assert len(vectors["cases"]) >= 3
    for c in vectors["cases"]:
        R, C, R_cv, t_cv = pascal_camera(c["azimuth"], c["elevation"], c["theta"], c["distance"])
        assert np.allclose(C, c["camera_centre"], atol=1e-7)
        assert np.allclose(R, c["R_world_to_camera"], atol=1e-7)
        assert np.allclose(D_FLIP @ R_cv, c["R_viewpoint_with_theta"], atol=1e-7)
        assert np.allclose(
            rot_z(np.radians(c["theta"])) @ R, c["R_viewpoint_with_theta"], atol=1e-7
        )
        uv = np.asarray(c["projections_uv"])
        assert np.allclose(project_toolkit(c["points"], c), uv, atol=1e-4)
        # the OpenCV form (R_cv, t_cv, K) gives the same pixels
        assert np.allclose(project(c["points"], R_cv, t_cv, pascal_K(c)), uv, atol=1e-4)


def test_geodesic_pairs(vectors):
    for p in vectors["geodesic_pairs"]:
        R1 = pascal_camera(*p["v1"], 5.0)[2]
        R2 = pascal_camera(*p["v2"], 5.0)[2]
        assert abs(geodesic_deg(R1, R2) - p["geodesic_deg"]) < 1e-4


def _make_tree(root):
    from scipy.io import savemat

    lo, hi = np.array([-0.4, -0.2, 0.0]), np.array([0.6, 0.2, 0.3])
    os.makedirs(os.path.join(root, "CAD", "car"))
    with open(os.path.join(root, "CAD", "car", "01.off"), "w") as f:
        v = box_corners(hi - lo) + (hi + lo) / 2
        f.write("OFF\n8 0 0\n" + "".join(f"{a} {b} {c}\n" for a, b, c in v))
    vp = {
        "azimuth": 40.0,
        "elevation": 15.0,
        "theta": 5.0,
        "distance": 12.0,
        "focal": 1.0,
        "px": 320.0,
        "py": 240.0,
        "viewport": 3000.0,
    }
    world = box_corners(hi - lo) + (hi + lo) / 2
    uv = project_toolkit(world, vp)
    bbox = np.array([uv[:, 0].min(), uv[:, 1].min(), uv[:, 0].max(), uv[:, 1].max()])
    img = np.full((480, 640, 3), 20, np.uint8)
    x1, y1, x2, y2 = bbox
    img[int(np.ceil(y1 - 1)) : int(y2), int(np.ceil(x1 - 1)) : int(x2)] = [200, 100, 50]
    os.makedirs(os.path.join(root, "Images", "car_imagenet"))
    Image.fromarray(img).save(os.path.join(root, "Images", "car_imagenet", "n01.png"))
    dt = [
        ("class", "O"),
        ("bbox", "O"),
        ("viewpoint", "O"),
        ("cad_index", "O"),
        ("truncated", "O"),
        ("occluded", "O"),
    ]
    objs = np.zeros((1, 3), dtype=dt)
    coarse = dict(vp, distance=0.0)
    for k, (cls, v) in enumerate([("car", vp), ("car", coarse), ("person", vp)]):
        objs[0, k] = (cls, bbox, v, 1.0, 0.0, 0.0)
    os.makedirs(os.path.join(root, "Annotations", "car_imagenet"))
    savemat(
        os.path.join(root, "Annotations", "car_imagenet", "n01.mat"),
        {"record": {"filename": "n01.png", "objects": objs}},
    )
    return vp, world, bbox


def test_convert_tiny_mat(tmp_path):
    root, out = str(tmp_path / "p3d"), str(tmp_path / "out")
    vp, world, bbox = _make_tree(root)
    counts = convert(root, out, size=64, classes=["car"])
    assert counts["written"] == 1 and counts["coarse_skipped"] == 1 and counts["objects"] == 2
    rec = _json_line(os.path.join(out, "annotations.jsonl"))
    assert rec["category"] == "car" and rec["image_size"] == 64
    assert np.isclose(max(rec["dims"]), 1.0)
    # corners: toolkit projection → our pixel convention → crop coordinates
    x1, y1, x2, y2 = bbox
    L = max(x2 - x1 + 1, y2 - y1 + 1)
    x0, y0 = (x1 - 1 + x2) / 2 - L / 2, (y1 - 1 + y2) / 2 - L / 2
    want = (project_toolkit(world, vp) - 0.5 - [x0, y0]) * 64 / L
    assert np.allclose(rec["corners_2d"], want, atol=1e-6)
    # and R, t, K of the normalised model reproduce them
    got = project(box_corners(rec["dims"]), rec["R"], rec["t"], rec["K"])
    assert np.allclose(got, want, atol=1e-6)
    # R is the viewpoint's rotation (up to the OpenCV axis flip)
    R_pascal = pascal_camera(vp["azimuth"], vp["elevation"], 0.0, 1.0)[0]
    assert geodesic_deg(D_FLIP @ np.asarray(rec["R"]), rot_z(np.radians(5.0)) @ R_pascal) < 1e-6
    crop = np.asarray(Image.open(os.path.join(out, rec["image"])))
    assert crop.shape == (64, 64, 3)
    assert np.abs(crop[32, 32].astype(int) - [200, 100, 50]).max() <= 2
    # the box is wider than tall: the top rows of the square crop are background
    assert (x2 - x1) > (y2 - y1) and np.abs(crop[1, 32].astype(int) - 20).max() <= 2


def _json_line(path):
    with open(path) as f:
        return json.loads(f.readline())
