//! Pascal3D+ viewpoints and their exact bridge to viewdex's OpenCV cameras.
//!
//! # The toolkit's model (`project_3d.m`)
//! World (= object/CAD) frame: +Z up, the object's front facing −Y.
//! For azimuth a, elevation e, in-plane rotation θ, distance d:
//! * camera centre C = d·(cos e·sin a, −cos e·cos a, sin e);
//! * R = Rx(−(π/2 − e))·Rz(−a) (world → a camera looking along its −z, y up);
//! * x = [M·f 0 0; 0 M·f 0; 0 0 −1]·[R | −R·C]·X (M = viewport, f = focal),
//!   perspective divide, rotate the 2-D point by θ, flip y, add (px, py).
//!
//! The rotation Pascal3D+ evaluates (geodesic error) is `Rz(θ)·R`.
//!
//! # The bridge (derivation)
//! With p = R·(X − C), the toolkit's pixel is
//! u − px = Mf·(cos θ·p_x − sin θ·p_y)/(−p_z),
//! v − py = −Mf·(sin θ·p_x + cos θ·p_y)/(−p_z).
//! These are an OpenCV projection (x right, y down, z forward) of
//! x_cv = D·Rz(θ)·p with D = diag(1, −1, −1): the 2-D rotation by θ is a
//! rotation about the optical axis, the y flip and the look-along-−z are
//! together the proper rotation D (det = +1). Hence
//! **R_cv = D·Rz(θ)·R, t = −R_cv·C = (0, 0, d), fx = fy = M·f, cx = px, cy = py**,
//! and `PinholeCamera::project` equals the toolkit's projection exactly.
//! Geodesic distances are the same for R_cv and Rz(θ)·R (D cancels in R1ᵀR2).
//!
//! # Inverse and degenerate cases
//! Rz(θ)·R = Rz(θ)·Rx(e − π/2)·Rz(−a) is a ZXZ Euler product whose
//! row 3 is (cos e·sin a, −cos e·cos a, sin e) and whose column 3 is
//! (−sin θ·cos e, cos θ·cos e, sin e), which give a, e and θ by `atan2`. At elevation ±90° only
//! θ ∓ a is defined: viewdex then reports **θ = 0** and puts the whole
//! in-plane angle into the azimuth, so the *rotation* still round-trips.
//! Azimuths are reported in [0, 2π), θ in (−π, π], elevation in [−π/2, π/2].

use nalgebra::{Matrix3, Vector3};

use super::rotation::{rot_x, rot_z, wrap_2pi, wrap_pi};
use super::{PinholeCamera, Pose, Viewpoint};

/// Pascal3D+'s per-object intrinsics.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PascalIntrinsics {
    /// Normally 1.
    pub focal: f64,
    /// Normally 3000.
    pub viewport: f64,
    /// Principal point (where the object centre projects), pixels.
    pub px: f64,
    pub py: f64,
}

impl Default for PascalIntrinsics {
    fn default() -> Self {
        PascalIntrinsics {
            focal: 1.0,
            viewport: 3000.0,
            px: 0.0,
            py: 0.0,
        }
    }
}

/// D = diag(1, −1, −1): Pascal's camera (looking along −z, y up) → OpenCV's.
fn flip() -> Matrix3<f64> {
    Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0))
}

/// Camera centre in the object frame (toolkit formula).
pub fn camera_centre(v: &Viewpoint) -> Vector3<f64> {
    let (sa, ca) = v.azimuth.sin_cos();
    let (se, ce) = v.elevation.sin_cos();
    v.distance * Vector3::new(ce * sa, -ce * ca, se)
}

/// The toolkit's world → camera rotation R = Rx(−(π/2 − e))·Rz(−a), without θ.
pub fn world_to_camera(azimuth: f64, elevation: f64) -> Matrix3<f64> {
    rot_x(-(std::f64::consts::FRAC_PI_2 - elevation)) * rot_z(-azimuth)
}

/// Rz(θ)·R: the rotation Pascal3D+ compares with the geodesic error.
pub fn rotation(v: &Viewpoint) -> Matrix3<f64> {
    rot_z(v.theta) * world_to_camera(v.azimuth, v.elevation)
}

/// The OpenCV object → camera rotation of a viewpoint: D·Rz(θ)·R.
pub fn opencv_rotation(v: &Viewpoint) -> Matrix3<f64> {
    flip() * rotation(v)
}

/// (azimuth, elevation, theta) of a Pascal rotation Rz(θ)·R (see the module
/// docs for ranges and the ±90° convention θ = 0).
pub fn angles_from_rotation(r: &Matrix3<f64>) -> (f64, f64, f64) {
    let ce = r[(2, 0)].hypot(r[(2, 1)]);
    let e = r[(2, 2)].atan2(ce);
    if ce > 1e-9 {
        let a = r[(2, 0)].atan2(-r[(2, 1)]);
        let th = (-r[(0, 2)]).atan2(r[(1, 2)]);
        (wrap_2pi(a), e, wrap_pi(th))
    } else {
        // e = ±90°: Rz(θ)·Rx(0 or −π)·Rz(−a); with θ = 0 the top-left block
        // is [cos a, sin a; ∓sin a, ±cos a] in both cases.
        let a = r[(0, 1)].atan2(r[(0, 0)]);
        let e = if r[(2, 2)] > 0.0 {
            std::f64::consts::FRAC_PI_2
        } else {
            -std::f64::consts::FRAC_PI_2
        };
        (wrap_2pi(a), e, 0.0)
    }
}

/// Viewpoint (with the given distance) of a Pascal rotation Rz(θ)·R.
pub fn viewpoint_from_rotation(r: &Matrix3<f64>, distance: f64) -> Viewpoint {
    let (azimuth, elevation, theta) = angles_from_rotation(r);
    Viewpoint {
        azimuth,
        elevation,
        theta,
        distance,
    }
}

/// Viewpoint of an OpenCV object → camera rotation.
pub fn viewpoint_from_opencv_rotation(r_cv: &Matrix3<f64>, distance: f64) -> Viewpoint {
    viewpoint_from_rotation(&(flip() * r_cv), distance)
}

/// Projects an object point exactly as the toolkit does; `None` when the
/// point is not in front of the camera.
pub fn project(v: &Viewpoint, k: &PascalIntrinsics, x: &Vector3<f64>) -> Option<[f64; 2]> {
    let p = world_to_camera(v.azimuth, v.elevation) * (x - camera_centre(v));
    let w = -p.z;
    if w <= 0.0 {
        return None;
    }
    let m = k.viewport * k.focal;
    let (u, vv) = (m * p.x / w, m * p.y / w);
    let (s, c) = v.theta.sin_cos();
    let (u2, v2) = (c * u - s * vv, s * u + c * vv);
    Some([u2 + k.px, -v2 + k.py])
}

/// The OpenCV pose of a viewpoint: R = D·Rz(θ)·R, t = (0, 0, d).
pub fn pose(v: &Viewpoint) -> Pose {
    Pose::new(opencv_rotation(v), Vector3::new(0.0, 0.0, v.distance))
}

/// A `PinholeCamera` whose `project` equals `project(v, k, ·)`.
pub fn to_pinhole(v: &Viewpoint, k: &PascalIntrinsics, width: u32, height: u32) -> PinholeCamera {
    let m = k.viewport * k.focal;
    PinholeCamera {
        pose: pose(v),
        fx: m,
        fy: m,
        cx: k.px,
        cy: k.py,
        width,
        height,
    }
}

/// A general pose as a viewpoint, a distance and a 2-D offset.
///
/// The viewpoint's angles come from the rotation alone (what Pascal3D+
/// compares); `distance` is |t| (camera centre to object origin, as the
/// toolkit's d); `offset` is where the object origin projects relative to
/// the principal point, in pixels: (fx·tx/tz, fy·ty/tz). A Pascal3D+
/// annotation puts that point at (px, py), so px = cx + offset.x. This is
/// exact for an on-axis translation (offset 0) and the usual first-order
/// reading otherwise; `pose_from_viewpoint` inverts it exactly.
/// `None` when the object origin is not in front of the camera.
pub fn viewpoint_from_pose(pose: &Pose, fx: f64, fy: f64) -> Option<(Viewpoint, [f64; 2])> {
    let t = pose.translation;
    if t.z <= 0.0 {
        return None;
    }
    let v = viewpoint_from_opencv_rotation(&pose.rotation, t.norm());
    Some((v, [fx * t.x / t.z, fy * t.y / t.z]))
}

/// Inverse of `viewpoint_from_pose`: t points along the ray through the
/// offset pixel with |t| = distance.
pub fn pose_from_viewpoint(v: &Viewpoint, offset: [f64; 2], fx: f64, fy: f64) -> Pose {
    let dir = Vector3::new(offset[0] / fx, offset[1] / fy, 1.0);
    Pose::new(opencv_rotation(v), dir * (v.distance / dir.norm()))
}
