"""Box corners, rotations and the geodesic error, shared by data, eval and readers.

Corner order is the one of ``src/pose/mod.rs``: corner i = (sx·dx/2, sy·dy/2,
sz·dz/2), sx = +1 if i & 1 else −1, sy from bit 2, sz from bit 4.
"""

import numpy as np


def box_corners(dims) -> np.ndarray:
    """The 8 corners [8, 3] of a centred box with sides ``dims``, in corner order."""
    d = np.asarray(dims, dtype=np.float64)
    out = np.empty((8, 3))
    for i in range(8):
        s = np.array([1 if i & 1 else -1, 1 if i & 2 else -1, 1 if i & 4 else -1])
        out[i] = 0.5 * s * d
    return out


def project(points, R, t, K) -> np.ndarray:
    """Pixel coordinates [N, 2] of object points under x_cam = R·x + t (OpenCV)."""
    p = np.asarray(points, float) @ np.asarray(R, float).T + np.asarray(t, float)
    uvw = p @ np.asarray(K, float).T
    return uvw[:, :2] / uvw[:, 2:3]


def rot_x(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def rot_z(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def geodesic_deg(R1, R2) -> float:
    """Rotation angle of R1ᵀR2 in degrees, i.e. ‖log(R1ᵀR2)‖_F/√2."""
    M = np.asarray(R1, float).T @ np.asarray(R2, float)
    c = np.clip((np.trace(M) - 1.0) / 2.0, -1.0, 1.0)
    return float(np.degrees(np.arccos(c)))
