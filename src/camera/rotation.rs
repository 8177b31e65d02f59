//! Elementary rotations and the geodesic distance between rotations.

use nalgebra::{Matrix3, Quaternion, UnitQuaternion};

use crate::rng::Rng;

/// Rotation about +X by `a` radians (right-handed).
pub fn rot_x(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c)
}

/// Rotation about +Z by `a` radians (right-handed).
pub fn rot_z(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
}

/// Geodesic distance Δ(R1, R2) = ‖log(R1ᵀR2)‖_F / √2, i.e. the angle of the
/// relative rotation, in radians in [0, π].
///
/// Computed as `atan2(sin, cos)` from the skew and trace parts of R1ᵀR2,
/// which stays accurate near 0 and near π (where `acos` of the trace loses
/// half the digits).
pub fn geodesic(r1: &Matrix3<f64>, r2: &Matrix3<f64>) -> f64 {
    let m = r1.transpose() * r2;
    let sx = m[(2, 1)] - m[(1, 2)];
    let sy = m[(0, 2)] - m[(2, 0)];
    let sz = m[(1, 0)] - m[(0, 1)];
    let sin = 0.5 * (sx * sx + sy * sy + sz * sz).sqrt();
    let cos = 0.5 * (m.trace() - 1.0);
    sin.atan2(cos.clamp(-1.0, 1.0))
}

/// A rotation drawn uniformly (Haar measure) from `rng`: a normalised 4-D
/// Gaussian quaternion.
pub fn random_rotation(rng: &mut Rng) -> Matrix3<f64> {
    loop {
        let mut g = [0.0f64; 4];
        for v in &mut g {
            // Box–Muller.
            let u1 = rng.f64().max(1e-300);
            let u2 = rng.f64();
            *v = (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos();
        }
        let n = g.iter().map(|v| v * v).sum::<f64>().sqrt();
        if n > 1e-6 {
            let q = UnitQuaternion::from_quaternion(Quaternion::new(g[0], g[1], g[2], g[3]));
            return *q.to_rotation_matrix().matrix();
        }
    }
}

/// Wraps an angle into [0, 2π).
pub fn wrap_2pi(a: f64) -> f64 {
    let w = a.rem_euclid(std::f64::consts::TAU);
    if w >= std::f64::consts::TAU {
        0.0
    } else {
        w
    }
}

/// Wraps an angle into (−π, π].
pub fn wrap_pi(a: f64) -> f64 {
    let w = wrap_2pi(a);
    if w > std::f64::consts::PI {
        w - std::f64::consts::TAU
    } else {
        w
    }
}
