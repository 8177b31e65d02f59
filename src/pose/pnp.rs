//! Perspective-n-Point: recover R, t from 3D–2D correspondences.
//!
//! EPnP (Lepetit, Moreno-Noguer, Fua 2009) gives a closed-form start: the
//! points are written in barycentric coordinates of four control points
//! (centroid + principal axes), the camera-frame control points span the
//! null space of a 2n×12 system, and the null-space coefficients (N = 1…4)
//! come from matching the control points' pairwise distances, polished by
//! Gauss–Newton. Levenberg–Marquardt then minimises the reprojection error
//! over the 6-DoF pose, from several starts (every EPnP solution, and the best
//! one turned half a turn about each of the points' principal axes): with a
//! network's noisy corners the surface has several minima, and the lowest one
//! wins. With `robust`, each leave-one-out fit is tried too, so one badly
//! predicted box corner does not drag the pose away.

use nalgebra::{DMatrix, Matrix3, Matrix4, SMatrix, SVector, Vector3, Vector4, Vector6};

use crate::camera::Pose;

/// Pinhole intrinsics of the image the 2D points live in (pixels).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Intrinsics {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

impl Intrinsics {
    /// These intrinsics seen through a crop (or resize) `frame`
    /// ([`CropTransform::crop_intrinsics`](crate::render::framing::CropTransform::crop_intrinsics)).
    pub fn in_crop(&self, frame: &crate::render::framing::CropTransform) -> Intrinsics {
        let [fx, fy, cx, cy] = frame.crop_intrinsics([self.fx, self.fy, self.cx, self.cy]);
        Intrinsics { fx, fy, cx, cy }
    }
}

/// Why PnP failed.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum PnpError {
    #[error("PnP needs at least {need} correspondences, got {got}")]
    TooFewPoints { need: usize, got: usize },
    #[error("PnP: {0} 3D points and {1} 2D points")]
    LengthMismatch(usize, usize),
    #[error("PnP: non-finite input coordinates")]
    NonFinite,
    #[error("PnP: degenerate 3D points (all on a plane or a line)")]
    Degenerate,
    /// A focal length that is not positive, or intrinsics or coordinates
    /// beyond [`MAX_PIXELS`], where PnP's normal equations would overflow.
    #[error("PnP: a focal length is not positive, or intrinsics or points lie beyond ±{MAX_PIXELS:e} (fx {fx:?} fy {fy:?} cx {cx:?} cy {cy:?})")]
    OutOfRange { fx: f64, fy: f64, cx: f64, cy: f64 },
}

/// Largest magnitude of an intrinsic or an image coordinate PnP takes: the
/// normal equations square products of them, and this keeps those far from
/// overflow (real cameras are under 1e6 pixels).
pub const MAX_PIXELS: f64 = 1e100;

/// Iteration cap of the eigen and singular value decompositions: nalgebra's
/// defaults iterate until convergence, which never comes on non-finite
/// entries; converged decompositions take a few dozen iterations.
const MAX_DECOMPOSITION_ITERATIONS: usize = 10_000;

fn symmetric_eigen<D>(m: nalgebra::OMatrix<f64, D, D>) -> Option<nalgebra::SymmetricEigen<f64, D>>
where
    D: nalgebra::Dim + nalgebra::DimSub<nalgebra::U1>,
    nalgebra::DefaultAllocator: nalgebra::allocator::Allocator<D, D>
        + nalgebra::allocator::Allocator<nalgebra::DimDiff<D, nalgebra::U1>>
        + nalgebra::allocator::Allocator<D>,
{
    if m.iter().any(|v| !v.is_finite()) {
        return None;
    }
    m.try_symmetric_eigen(f64::EPSILON, MAX_DECOMPOSITION_ITERATIONS)
}

/// Options of [`solve`].
#[derive(Clone, Copy, Debug)]
pub struct PnpOptions {
    /// Refine the EPnP start with Levenberg–Marquardt.
    pub refine: bool,
    /// Try dropping each point in turn and keep a fit that explains the
    /// others far better (one outlier allowed). Needs ≥ 6 points.
    pub robust: bool,
    /// A dropped point must be off by more than this many pixels…
    pub outlier_min_px: f64,
    /// …and more than this many times the inliers' RMS error.
    pub outlier_ratio: f64,
}

impl Default for PnpOptions {
    fn default() -> Self {
        PnpOptions {
            refine: true,
            robust: true,
            outlier_min_px: 2.0,
            outlier_ratio: 5.0,
        }
    }
}

/// A PnP answer.
#[derive(Clone, Debug)]
pub struct PnpSolution {
    pub pose: Pose,
    /// RMS reprojection error over the points used, in pixels.
    pub rms_px: f64,
    /// The point left out as an outlier, if any.
    pub outlier: Option<usize>,
}

fn check(
    world: &[Vector3<f64>],
    image: &[[f64; 2]],
    k: &Intrinsics,
    need: usize,
) -> Result<(), PnpError> {
    if world.len() != image.len() {
        return Err(PnpError::LengthMismatch(world.len(), image.len()));
    }
    if world.len() < need {
        return Err(PnpError::TooFewPoints {
            need,
            got: world.len(),
        });
    }
    let finite = world.iter().all(|p| p.iter().all(|v| v.is_finite()))
        && image.iter().all(|p| p[0].is_finite() && p[1].is_finite())
        && [k.fx, k.fy, k.cx, k.cy].iter().all(|v| v.is_finite());
    if !finite {
        return Err(PnpError::NonFinite);
    }
    let in_range = |v: f64| v.abs() <= MAX_PIXELS;
    let usable = k.fx > 0.0
        && k.fy > 0.0
        && [k.fx, k.fy, k.cx, k.cy].into_iter().all(in_range)
        && world.iter().all(|p| p.iter().all(|&v| in_range(v)))
        && image.iter().all(|p| in_range(p[0]) && in_range(p[1]));
    if !usable {
        return Err(PnpError::OutOfRange {
            fx: k.fx,
            fy: k.fy,
            cx: k.cx,
            cy: k.cy,
        });
    }
    Ok(())
}

/// Reprojection residuals (pixels) of each point; infinite behind the camera.
pub fn residuals(
    world: &[Vector3<f64>],
    image: &[[f64; 2]],
    k: &Intrinsics,
    pose: &Pose,
) -> Vec<f64> {
    world
        .iter()
        .zip(image)
        .map(|(p, uv)| {
            let c = pose.transform(p);
            if c.z <= 1e-12 {
                return f64::INFINITY;
            }
            let u = k.fx * c.x / c.z + k.cx;
            let v = k.fy * c.y / c.z + k.cy;
            ((u - uv[0]).powi(2) + (v - uv[1]).powi(2)).sqrt()
        })
        .collect()
}

fn rms(r: &[f64]) -> f64 {
    (r.iter().map(|e| e * e).sum::<f64>() / r.len().max(1) as f64).sqrt()
}

/// Rigid transform (no scale) taking `a` onto `b` in the least-squares sense (Kabsch).
fn absolute_orientation(a: &[Vector3<f64>], b: &[Vector3<f64>]) -> Option<Pose> {
    let n = a.len() as f64;
    let ca = a.iter().sum::<Vector3<f64>>() / n;
    let cb = b.iter().sum::<Vector3<f64>>() / n;
    let mut h = Matrix3::zeros();
    for (p, q) in a.iter().zip(b) {
        h += (p - ca) * (q - cb).transpose();
    }
    if h.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let svd = h.try_svd(true, true, f64::EPSILON, MAX_DECOMPOSITION_ITERATIONS)?;
    let (u, v_t) = (svd.u?, svd.v_t?);
    let mut v = v_t.transpose();
    let mut r = v * u.transpose();
    if r.determinant() < 0.0 {
        v.column_mut(2).neg_mut();
        r = v * u.transpose();
    }
    Some(Pose::new(r, cb - r * ca))
}

/// The EPnP closed-form solution (best of N = 1…4 after Gauss–Newton).
pub fn epnp(world: &[Vector3<f64>], image: &[[f64; 2]], k: &Intrinsics) -> Result<Pose, PnpError> {
    let mut c = epnp_candidates(world, image, k)?;
    Ok(c.swap_remove(0).1)
}

/// Every EPnP solution (N = 1…4), with its RMS reprojection error, best first.
fn epnp_candidates(
    world: &[Vector3<f64>],
    image: &[[f64; 2]],
    k: &Intrinsics,
) -> Result<Vec<(f64, Pose)>, PnpError> {
    check(world, image, k, 4)?;
    let n = world.len();
    // Control points: centroid plus the principal axes scaled by their spread.
    let c0 = world.iter().sum::<Vector3<f64>>() / n as f64;
    let mut cov = Matrix3::zeros();
    for p in world {
        cov += (p - c0) * (p - c0).transpose();
    }
    let eig = symmetric_eigen(cov).ok_or(PnpError::Degenerate)?;
    let scale = eig.eigenvalues.max().max(1e-300);
    if eig.eigenvalues.min() < 1e-10 * scale {
        return Err(PnpError::Degenerate);
    }
    let mut ctrl = [c0; 4];
    for j in 0..3 {
        ctrl[j + 1] = c0 + eig.eigenvectors.column(j) * (eig.eigenvalues[j] / n as f64).sqrt();
    }
    let basis = Matrix3::from_columns(&[ctrl[1] - c0, ctrl[2] - c0, ctrl[3] - c0]);
    let inv = basis.try_inverse().ok_or(PnpError::Degenerate)?;
    let alphas: Vec<[f64; 4]> = world
        .iter()
        .map(|p| {
            let a = inv * (p - c0);
            [1.0 - a.x - a.y - a.z, a.x, a.y, a.z]
        })
        .collect();

    // M x = 0, x = the 4 camera-frame control points stacked (12 unknowns).
    let mut m = DMatrix::<f64>::zeros(2 * n, 12);
    for (i, (a, uv)) in alphas.iter().zip(image).enumerate() {
        for j in 0..4 {
            m[(2 * i, 3 * j)] = a[j] * k.fx;
            m[(2 * i, 3 * j + 2)] = a[j] * (k.cx - uv[0]);
            m[(2 * i + 1, 3 * j + 1)] = a[j] * k.fy;
            m[(2 * i + 1, 3 * j + 2)] = a[j] * (k.cy - uv[1]);
        }
    }
    let mtm: SMatrix<f64, 12, 12> = SMatrix::from_iterator((m.transpose() * &m).iter().copied());
    let e = symmetric_eigen(mtm).ok_or(PnpError::Degenerate)?;
    let mut order: Vec<usize> = (0..12).collect();
    order.sort_by(|&a, &b| e.eigenvalues[a].total_cmp(&e.eigenvalues[b]));
    let v: [SVector<f64, 12>; 4] =
        [0, 1, 2, 3].map(|i| e.eigenvectors.column(order[i]).into_owned());

    // Distance constraints: |Σ β_k (v_k[a] − v_k[b])|² = |c_a − c_b|² for the 6 pairs.
    let pairs = [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)];
    let mut q = [Matrix4::<f64>::zeros(); 6];
    let mut rho = [0.0; 6];
    for (p, &(a, b)) in pairs.iter().enumerate() {
        let dv: [Vector3<f64>; 4] = [0, 1, 2, 3].map(|kk| {
            Vector3::new(
                v[kk][3 * a] - v[kk][3 * b],
                v[kk][3 * a + 1] - v[kk][3 * b + 1],
                v[kk][3 * a + 2] - v[kk][3 * b + 2],
            )
        });
        for r in 0..4 {
            for c in 0..4 {
                q[p][(r, c)] = dv[r].dot(&dv[c]);
            }
        }
        rho[p] = (ctrl[a] - ctrl[b]).norm_squared();
    }

    let mut candidates: Vec<Vector4<f64>> = Vec::new();
    // N = 1: β = Σ|dv||dw| / Σ|dv|².
    {
        let (mut num, mut den) = (0.0, 0.0);
        for p in 0..6 {
            let dv2 = q[p][(0, 0)];
            num += dv2.sqrt() * rho[p].sqrt();
            den += dv2;
        }
        candidates.push(Vector4::new(num / den.max(1e-300), 0.0, 0.0, 0.0));
    }
    // N = 2, 3, 4 by linearisation over the products β_k β_l (as in OpenCV's epnp).
    let lin = |cols: &[(usize, usize)]| -> Option<Vec<f64>> {
        let mut l = DMatrix::<f64>::zeros(6, cols.len());
        for p in 0..6 {
            for (ci, &(r, c)) in cols.iter().enumerate() {
                l[(p, ci)] = if r == c {
                    q[p][(r, c)]
                } else {
                    2.0 * q[p][(r, c)]
                };
            }
        }
        let b = DMatrix::from_column_slice(6, 1, &rho);
        if l.iter().any(|v| !v.is_finite()) {
            return None;
        }
        let svd = l.try_svd(true, true, f64::EPSILON, MAX_DECOMPOSITION_ITERATIONS)?;
        let x = svd.solve(&b, 1e-12).ok()?;
        Some(x.column(0).iter().copied().collect())
    };
    if let Some(x) = lin(&[(0, 0), (0, 1), (1, 1)]) {
        let b1 = x[0].abs().sqrt();
        let b2 = x[2].abs().sqrt() * if x[1] * x[0] < 0.0 { -1.0 } else { 1.0 };
        let s = if x[0] < 0.0 { -1.0 } else { 1.0 };
        candidates.push(Vector4::new(b1 * s, b2 * s, 0.0, 0.0));
    }
    if let Some(x) = lin(&[(0, 0), (0, 1), (1, 1), (0, 2), (1, 2)]) {
        let b1 = x[0].abs().sqrt();
        let b2 = x[2].abs().sqrt() * if x[1] * x[0] < 0.0 { -1.0 } else { 1.0 };
        let b3 = if b1 > 0.0 { x[3] / b1 } else { 0.0 };
        candidates.push(Vector4::new(b1, b2, b3, 0.0));
    }
    if let Some(x) = lin(&[(0, 0), (0, 1), (0, 2), (0, 3)]) {
        let b1 = x[0].abs().sqrt();
        let s = if x[0] < 0.0 { -1.0 } else { 1.0 };
        let d = if b1 > 0.0 { b1 } else { 1.0 };
        candidates.push(Vector4::new(b1, x[1] / d, x[2] / d, x[3] / d) * s);
    }

    let mut out: Vec<(f64, Pose)> = Vec::with_capacity(candidates.len());
    for beta in candidates {
        let beta = gauss_newton_betas(beta, &q, &rho);
        let x: SVector<f64, 12> = v[0] * beta[0] + v[1] * beta[1] + v[2] * beta[2] + v[3] * beta[3];
        let cc: [Vector3<f64>; 4] =
            [0, 1, 2, 3].map(|j| Vector3::new(x[3 * j], x[3 * j + 1], x[3 * j + 2]));
        let mut pc: Vec<Vector3<f64>> = alphas
            .iter()
            .map(|a| cc[0] * a[0] + cc[1] * a[1] + cc[2] * a[2] + cc[3] * a[3])
            .collect();
        if pc.iter().map(|p| p.z).sum::<f64>() < 0.0 {
            pc.iter_mut().for_each(|p| *p = -*p);
        }
        let Some(pose) = absolute_orientation(world, &pc) else {
            continue;
        };
        let err = rms(&residuals(world, image, k, &pose));
        if err.is_finite() {
            out.push((err, pose));
        }
    }
    if out.is_empty() {
        return Err(PnpError::Degenerate);
    }
    out.sort_by(|a, b| a.0.total_cmp(&b.0));
    Ok(out)
}

/// Gauss–Newton on the 4 null-space coefficients: minimise Σ (βᵀQβ − ρ)².
fn gauss_newton_betas(
    mut beta: Vector4<f64>,
    q: &[Matrix4<f64>; 6],
    rho: &[f64; 6],
) -> Vector4<f64> {
    for _ in 0..10 {
        let mut jtj = Matrix4::zeros();
        let mut jtr = Vector4::zeros();
        for p in 0..6 {
            let qb = q[p] * beta;
            let r = beta.dot(&qb) - rho[p];
            let j = qb * 2.0;
            jtj += j * j.transpose();
            jtr += j * r;
        }
        let Some(step) = (jtj + Matrix4::identity() * 1e-12 * jtj.trace().max(1e-300))
            .lu()
            .solve(&jtr)
        else {
            break;
        };
        beta -= step;
        if step.norm() < 1e-14 * beta.norm().max(1e-300) {
            break;
        }
    }
    beta
}

fn skew(w: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -w.z, w.y, w.z, 0.0, -w.x, -w.y, w.x, 0.0)
}

/// Rodrigues' formula: exp([w]×).
pub fn so3_exp(w: &Vector3<f64>) -> Matrix3<f64> {
    let th = w.norm();
    let k = skew(w);
    if th < 1e-12 {
        return Matrix3::identity() + k;
    }
    Matrix3::identity() + k * (th.sin() / th) + k * k * ((1.0 - th.cos()) / (th * th))
}

/// Levenberg–Marquardt on the reprojection error (left-multiplied rotation update).
pub fn refine_lm(world: &[Vector3<f64>], image: &[[f64; 2]], k: &Intrinsics, start: &Pose) -> Pose {
    let cost = |pose: &Pose| -> f64 {
        let r = residuals(world, image, k, pose);
        r.iter().map(|e| e * e).sum()
    };
    let mut pose = *start;
    let mut c = cost(&pose);
    if !c.is_finite() {
        return pose;
    }
    let mut lambda = 1e-3;
    for _ in 0..100 {
        let mut jtj = SMatrix::<f64, 6, 6>::zeros();
        let mut jtr = Vector6::zeros();
        for (p, uv) in world.iter().zip(image) {
            let rx = pose.rotation * p;
            let pc = rx + pose.translation;
            let (x, y, z) = (pc.x, pc.y, pc.z);
            let du = SMatrix::<f64, 1, 3>::new(k.fx / z, 0.0, -k.fx * x / (z * z));
            let dv = SMatrix::<f64, 1, 3>::new(0.0, k.fy / z, -k.fy * y / (z * z));
            let dw = -skew(&rx); // ∂pc/∂ω for pc = exp([ω]×)·R·p + t
            let mut ju = SMatrix::<f64, 1, 6>::zeros();
            let mut jv = SMatrix::<f64, 1, 6>::zeros();
            ju.fixed_view_mut::<1, 3>(0, 0).copy_from(&(du * dw));
            ju.fixed_view_mut::<1, 3>(0, 3).copy_from(&du);
            jv.fixed_view_mut::<1, 3>(0, 0).copy_from(&(dv * dw));
            jv.fixed_view_mut::<1, 3>(0, 3).copy_from(&dv);
            let ru = k.fx * x / z + k.cx - uv[0];
            let rv = k.fy * y / z + k.cy - uv[1];
            jtj += ju.transpose() * ju + jv.transpose() * jv;
            jtr += ju.transpose() * ru + jv.transpose() * rv;
        }
        let mut improved = false;
        for _ in 0..10 {
            let mut a = jtj;
            for d in 0..6 {
                a[(d, d)] += lambda * jtj[(d, d)].max(1e-12);
            }
            let Some(step) = a.lu().solve(&(-jtr)) else {
                break;
            };
            let w = Vector3::new(step[0], step[1], step[2]);
            let cand = Pose::new(
                so3_exp(&w) * pose.rotation,
                pose.translation + Vector3::new(step[3], step[4], step[5]),
            );
            let cc = cost(&cand);
            if cc < c {
                let rel = (c - cc) / c.max(1e-300);
                pose = cand;
                c = cc;
                lambda = (lambda * 0.3).max(1e-12);
                improved = true;
                if rel < 1e-15 || step.norm() < 1e-15 {
                    return pose;
                }
                break;
            }
            lambda *= 10.0;
        }
        if !improved || c < 1e-24 {
            break;
        }
    }
    pose
}

fn fit(
    world: &[Vector3<f64>],
    image: &[[f64; 2]],
    k: &Intrinsics,
    refine: bool,
) -> Result<Pose, PnpError> {
    let starts = epnp_candidates(world, image, k)?;
    if !refine {
        return Ok(starts[0].1);
    }
    // Noisy corners (a network's) leave several local minima, and the best EPnP
    // start is not always in the basin of the lowest one: on the shipped pose
    // net's aeroplane boxes (flat) it was not for a fifth of the crops. So LM runs
    // from every EPnP solution and from the best one turned half a turn about
    // each object axis through the points' centroid, and the lowest error wins.
    let best = starts[0].1;
    let c = world.iter().sum::<Vector3<f64>>() / world.len() as f64;
    let flips = [
        Vector3::new(1.0, -1.0, -1.0),
        Vector3::new(-1.0, 1.0, -1.0),
        Vector3::new(-1.0, -1.0, 1.0),
    ]
    .map(|d| {
        // x ↦ R·(F·(x − c) + c) + t: the same centroid in the camera frame.
        let f = Matrix3::from_diagonal(&d);
        let r = best.rotation * f;
        Pose::new(r, best.translation + best.rotation * c - r * c)
    });
    let all: Vec<Pose> = starts.iter().map(|(_, p)| *p).chain(flips).collect();
    lowest(world, image, k, &all)
}

/// LM from each start; the result with the lowest reprojection error (the
/// first of equals).
fn lowest(
    world: &[Vector3<f64>],
    image: &[[f64; 2]],
    k: &Intrinsics,
    starts: &[Pose],
) -> Result<Pose, PnpError> {
    let mut out: Option<(f64, Pose)> = None;
    for start in starts {
        let p = refine_lm(world, image, k, start);
        let e = rms(&residuals(world, image, k, &p));
        if e.is_finite() && out.as_ref().is_none_or(|(b, _)| e < *b - 1e-12) {
            out = Some((e, p));
        }
    }
    out.map(|(_, p)| p).ok_or(PnpError::Degenerate)
}

/// EPnP + Levenberg–Marquardt, optionally robust to one outlier.
pub fn solve(
    world: &[Vector3<f64>],
    image: &[[f64; 2]],
    k: &Intrinsics,
    opts: &PnpOptions,
) -> Result<PnpSolution, PnpError> {
    check(world, image, k, 4)?;
    let pose = fit(world, image, k, opts.refine)?;
    let best_all = pose;
    let r_all = residuals(world, image, k, &pose);
    let mut best = PnpSolution {
        pose,
        rms_px: rms(&r_all),
        outlier: None,
    };
    if !opts.robust || world.len() < 6 {
        return Ok(best);
    }
    let mut best_inlier_rms = f64::INFINITY;
    for drop in 0..world.len() {
        let w: Vec<_> = (0..world.len())
            .filter(|&i| i != drop)
            .map(|i| world[i])
            .collect();
        let im: Vec<_> = (0..world.len())
            .filter(|&i| i != drop)
            .map(|i| image[i])
            .collect();
        // Leave-one-out: LM from the all-points pose and from this subset's own
        // EPnP start (the multi-start above already explored the minima).
        let p = if opts.refine {
            let mut starts = vec![best_all];
            if let Ok(e) = epnp(&w, &im, k) {
                starts.push(e);
            }
            lowest(&w, &im, k, &starts)
        } else {
            epnp(&w, &im, k)
        };
        let Ok(p) = p else {
            continue;
        };
        let r = residuals(world, image, k, &p);
        let inl: Vec<f64> = (0..r.len()).filter(|&i| i != drop).map(|i| r[i]).collect();
        let inlier_rms = rms(&inl);
        let is_outlier = r[drop] > opts.outlier_min_px && r[drop] > opts.outlier_ratio * inlier_rms;
        // Dropping a point is worth it only if the rest then fit clearly better.
        if is_outlier && inlier_rms < best_inlier_rms && inlier_rms < 0.5 * best.rms_px {
            best_inlier_rms = inlier_rms;
            best = PnpSolution {
                pose: p,
                rms_px: inlier_rms,
                outlier: Some(drop),
            };
        }
    }
    Ok(best)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    fn random_rotation(rng: &mut Rng) -> Matrix3<f64> {
        let w = Vector3::new(rng.normal(), rng.normal(), rng.normal());
        so3_exp(&(w.normalize() * rng.range(0.0, std::f64::consts::PI)))
    }

    fn angle(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
        (((a.transpose() * b).trace() - 1.0) / 2.0)
            .clamp(-1.0, 1.0)
            .acos()
    }

    fn scene(rng: &mut Rng) -> (Vec<Vector3<f64>>, Pose, Intrinsics) {
        let dims = [
            rng.range(0.3, 1.0),
            rng.range(0.3, 1.0),
            rng.range(0.3, 1.0),
        ];
        let world = crate::pose::box_corners(dims).to_vec();
        let pose = Pose::new(
            random_rotation(rng),
            Vector3::new(
                rng.range(-0.3, 0.3),
                rng.range(-0.3, 0.3),
                rng.range(2.0, 6.0),
            ),
        );
        let k = Intrinsics {
            fx: 500.0,
            fy: 500.0,
            cx: 320.0,
            cy: 240.0,
        };
        (world, pose, k)
    }

    fn project(world: &[Vector3<f64>], pose: &Pose, k: &Intrinsics) -> Vec<[f64; 2]> {
        world
            .iter()
            .map(|p| {
                let c = pose.transform(p);
                [k.fx * c.x / c.z + k.cx, k.fy * c.y / c.z + k.cy]
            })
            .collect()
    }

    #[test]
    fn exact_correspondences_recover_pose_to_1e6() {
        let mut rng = Rng::new(3);
        for _ in 0..200 {
            let (world, truth, k) = scene(&mut rng);
            let image = project(&world, &truth, &k);
            let s = solve(&world, &image, &k, &PnpOptions::default()).unwrap();
            assert!(angle(&s.pose.rotation, &truth.rotation) < 1e-6);
            assert!((s.pose.translation - truth.translation).norm() < 1e-6);
            assert_eq!(s.outlier, None);
            // EPnP alone is already close on exact data.
            let e = epnp(&world, &image, &k).unwrap();
            assert!(angle(&e.rotation, &truth.rotation) < 1e-4);
        }
    }

    #[test]
    fn noisy_correspondences_stay_close_and_one_bad_corner_is_dropped() {
        let mut rng = Rng::new(11);
        let (mut err_plain, mut err_bad) = (0.0, 0.0);
        for _ in 0..100 {
            let (world, truth, k) = scene(&mut rng);
            let mut image = project(&world, &truth, &k);
            for p in image.iter_mut() {
                p[0] += rng.normal();
                p[1] += rng.normal();
            }
            let s = solve(&world, &image, &k, &PnpOptions::default()).unwrap();
            err_plain += angle(&s.pose.rotation, &truth.rotation).to_degrees();
            let bad = rng.below(8) as usize;
            image[bad][0] += 60.0;
            image[bad][1] -= 45.0;
            let s = solve(&world, &image, &k, &PnpOptions::default()).unwrap();
            assert_eq!(s.outlier, Some(bad));
            err_bad += angle(&s.pose.rotation, &truth.rotation).to_degrees();
            let naive = solve(
                &world,
                &image,
                &k,
                &PnpOptions {
                    robust: false,
                    ..Default::default()
                },
            )
            .unwrap();
            assert!(naive.rms_px > s.rms_px);
        }
        let (err_plain, err_bad) = (err_plain / 100.0, err_bad / 100.0);
        assert!(
            err_plain < 2.0,
            "mean rotation error with 1 px noise: {err_plain}°"
        );
        assert!(
            err_bad < 3.0,
            "mean rotation error with one bad corner: {err_bad}°"
        );
    }

    #[test]
    fn bad_input_is_an_error_not_a_panic() {
        let k = Intrinsics {
            fx: 1.0,
            fy: 1.0,
            cx: 0.0,
            cy: 0.0,
        };
        let w = vec![Vector3::zeros(); 3];
        assert!(matches!(
            solve(&w, &[[0.0; 2]; 3], &k, &PnpOptions::default()),
            Err(PnpError::TooFewPoints { .. })
        ));
        let w = vec![Vector3::new(1.0, 2.0, 3.0); 8];
        assert_eq!(
            epnp(&w, &[[0.0; 2]; 8], &k).unwrap_err(),
            PnpError::Degenerate
        );
        let mut w = crate::pose::box_corners([1.0, 1.0, 1.0]).to_vec();
        w[0].x = f64::NAN;
        assert_eq!(
            epnp(&w, &[[0.0; 2]; 8], &k).unwrap_err(),
            PnpError::NonFinite
        );
    }

    #[test]
    fn extreme_intrinsics_and_points_end_in_an_error_not_a_hang() {
        let mut rng = Rng::new(7);
        let (world, truth, k) = scene(&mut rng);
        let image = project(&world, &truth, &k);
        let with = |fx: f64, cx: f64| Intrinsics {
            fx,
            fy: fx,
            cx,
            cy: 240.0,
        };
        // Focal lengths and principal points whose products overflow (the
        // crop's camera for a 1e-300 px box: fx ≈ 1e303), non-finite ones and
        // non-positive focal lengths are refused before any decomposition.
        for k in [
            with(1e303, 320.0),
            with(500.0, 1e300),
            with(f64::INFINITY, 320.0),
            with(500.0, f64::NAN),
            with(0.0, 320.0),
            with(-500.0, 320.0),
        ] {
            let e = solve(&world, &image, &k, &PnpOptions::default()).unwrap_err();
            assert!(
                matches!(e, PnpError::OutOfRange { .. } | PnpError::NonFinite),
                "{k:?}: {e}"
            );
        }
        let mut far = image.clone();
        far[3][0] = 1e300;
        assert!(matches!(
            solve(&world, &far, &k, &PnpOptions::default()),
            Err(PnpError::OutOfRange { .. })
        ));
        // Large but in range: the sums stay finite and PnP returns (whatever
        // it finds); the decompositions are capped, so nothing spins.
        let big = with(1e99, 320.0);
        let _ = solve(&world, &image, &big, &PnpOptions::default());
        // Non-finite matrices never reach nalgebra's unbounded iterations.
        let mut m = Matrix3::identity();
        m[(1, 1)] = f64::NAN;
        assert!(symmetric_eigen(m).is_none());
        let inf = vec![Vector3::new(f64::INFINITY, 0.0, 1.0); 4];
        assert!(absolute_orientation(&world[..4], &inf).is_none());
    }
}
