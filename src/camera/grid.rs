//! The discretised pose grid the index is built on.
//!
//! Viewpoint `i` enumerates theta fastest, then azimuth, then elevation:
//! `i = (e_idx * n_az + a_idx) * n_theta + t_idx`.
//!
//! # Spec syntax (`--grid-spec`, `Display`)
//! Comma-separated `key=value`, any order, omitted keys keep the default
//! (`az=10,el=-20:60:10,theta=0,dist=3`):
//! * `az=STEP`: azimuths 0, STEP, 2·STEP, … below 360 (degrees, 0 < STEP ≤ 360);
//! * `el=MIN:MAX:STEP` or `el=VALUE` (degrees, within −90..90);
//! * `theta=MIN:MAX:STEP` or `theta=VALUE` (degrees, within −180..180);
//! * `dist=D`: camera distance in object units (> 0).
//!
//! Long names `azimuth`, `elevation`, `distance` are accepted too.
//!
//! # Nearest-viewpoint lookup
//! `GridLookup` answers "which k grid viewpoints are geodesically nearest to
//! this rotation" from a precomputed table over (azimuth, elevation, theta)
//! cells, so a query computes a handful of distances instead of one per
//! viewpoint. See `GridLookup` for why the table is exact.

use std::fmt;
use std::str::FromStr;

use nalgebra::Matrix3;

use super::rotation::{geodesic, rot_z};
use super::{pascal, Viewpoint};

/// Most viewpoints a grid may have (`GridSpec::validate`).
pub const MAX_VIEWPOINTS: usize = 10_000_000;

/// Grid parameters, in degrees (as users write them and the manifest stores them).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct GridSpec {
    /// Azimuth step; azimuths are 0, step, 2·step, … below 360.
    pub azimuth_step: f64,
    pub elevation_min: f64,
    pub elevation_max: f64,
    pub elevation_step: f64,
    pub theta_min: f64,
    pub theta_max: f64,
    pub theta_step: f64,
    /// Camera distance (object units) of grid renders.
    pub distance: f64,
}

impl Default for GridSpec {
    /// The paper's 10° grid over Pascal3D+'s usual range: azimuth 0–350°,
    /// elevation −20–60°, theta 0.
    fn default() -> Self {
        GridSpec {
            azimuth_step: 10.0,
            elevation_min: -20.0,
            elevation_max: 60.0,
            elevation_step: 10.0,
            theta_min: 0.0,
            theta_max: 0.0,
            theta_step: 10.0,
            distance: 3.0,
        }
    }
}

fn steps(min: f64, max: f64, step: f64) -> usize {
    if step <= 0.0 || max < min {
        return 1;
    }
    ((max - min) / step + 1e-9).floor() as usize + 1
}

impl GridSpec {
    pub fn n_azimuth(&self) -> usize {
        if self.azimuth_step <= 0.0 {
            return 1;
        }
        ((360.0 - 1e-9) / self.azimuth_step).floor() as usize + 1
    }
    pub fn n_elevation(&self) -> usize {
        steps(self.elevation_min, self.elevation_max, self.elevation_step)
    }
    pub fn n_theta(&self) -> usize {
        steps(self.theta_min, self.theta_max, self.theta_step)
    }
    /// Number of viewpoints (= number of shards of an index).
    pub fn len(&self) -> usize {
        self.n_azimuth() * self.n_elevation() * self.n_theta()
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Index of the viewpoint with these per-axis indices.
    pub fn index(&self, e_idx: usize, a_idx: usize, t_idx: usize) -> usize {
        (e_idx * self.n_azimuth() + a_idx) * self.n_theta() + t_idx
    }

    /// OpenCV object → camera rotation of viewpoint `i`.
    pub fn rotation(&self, i: usize) -> Matrix3<f64> {
        pascal::opencv_rotation(&self.viewpoint(i))
    }

    /// Checks steps, ranges and the distance; the message says which is wrong.
    pub fn validate(&self) -> Result<(), GridError> {
        let bad = |m: String| Err(GridError::Invalid(m));
        let all = [
            self.azimuth_step,
            self.elevation_min,
            self.elevation_max,
            self.elevation_step,
            self.theta_min,
            self.theta_max,
            self.theta_step,
            self.distance,
        ];
        if all.iter().any(|v| !v.is_finite()) {
            return bad(format!("non-finite value in {self}"));
        }
        if !(self.azimuth_step > 0.0 && self.azimuth_step <= 360.0) {
            return bad(format!(
                "azimuth step {} must be in (0, 360]",
                self.azimuth_step
            ));
        }
        if self.elevation_step <= 0.0 || self.theta_step <= 0.0 {
            return bad(format!(
                "elevation and theta steps must be positive (got {} and {})",
                self.elevation_step, self.theta_step
            ));
        }
        if self.elevation_min > self.elevation_max
            || self.elevation_min < -90.0
            || self.elevation_max > 90.0
        {
            return bad(format!(
                "elevation range {}..{} must be ordered and within -90..90",
                self.elevation_min, self.elevation_max
            ));
        }
        if self.theta_min > self.theta_max || self.theta_min < -180.0 || self.theta_max > 180.0 {
            return bad(format!(
                "theta range {}..{} must be ordered and within -180..180",
                self.theta_min, self.theta_max
            ));
        }
        if self.distance <= 0.0 {
            return bad(format!("distance {} must be positive", self.distance));
        }
        // Count in f64 before any integer count: a tiny step (say 1e-300,
        // from a hand-made manifest) would overflow `n_azimuth()`/`len()`,
        // which then wrap to 0 viewpoints in a release build.
        let per_axis = [
            (360.0 - 1e-9) / self.azimuth_step,
            (self.elevation_max - self.elevation_min) / self.elevation_step,
            (self.theta_max - self.theta_min) / self.theta_step,
        ];
        let total = per_axis.iter().map(|n| n.floor() + 1.0).product::<f64>();
        if total > MAX_VIEWPOINTS as f64 {
            return bad(format!(
                "steps (azimuth {:e}, elevation {:e}, theta {:e}) give about {total:.3e} viewpoints, more than {MAX_VIEWPOINTS}",
                self.azimuth_step, self.elevation_step, self.theta_step
            ));
        }
        if self.len() > MAX_VIEWPOINTS {
            return bad(format!(
                "{} viewpoints is more than {MAX_VIEWPOINTS}",
                self.len()
            ));
        }
        Ok(())
    }

    /// Parses the spec syntax of the module docs, then validates.
    pub fn parse(spec: &str) -> Result<GridSpec, GridError> {
        let err = |m: String| GridError::Parse {
            spec: spec.to_string(),
            message: m,
        };
        let num = |v: &str| -> Result<f64, GridError> {
            v.trim()
                .parse::<f64>()
                .map_err(|_| err(format!("`{v}` is not a number")))
        };
        let range = |v: &str, step: f64| -> Result<(f64, f64, f64), GridError> {
            let parts: Vec<&str> = v.split(':').collect();
            match parts.as_slice() {
                [x] => {
                    let x = num(x)?;
                    Ok((x, x, step))
                }
                [a, b] => Ok((num(a)?, num(b)?, step)),
                [a, b, c] => Ok((num(a)?, num(b)?, num(c)?)),
                _ => Err(err(format!("`{v}` is not VALUE or MIN:MAX:STEP"))),
            }
        };
        let mut g = GridSpec::default();
        for item in spec.split(',').map(str::trim).filter(|s| !s.is_empty()) {
            let (k, v) = item
                .split_once('=')
                .ok_or_else(|| err(format!("`{item}` is not key=value")))?;
            match k.trim() {
                "az" | "azimuth" => g.azimuth_step = num(v)?,
                "el" | "elevation" => {
                    (g.elevation_min, g.elevation_max, g.elevation_step) =
                        range(v, g.elevation_step)?
                }
                "theta" => (g.theta_min, g.theta_max, g.theta_step) = range(v, g.theta_step)?,
                "dist" | "distance" => g.distance = num(v)?,
                other => {
                    return Err(err(format!(
                        "unknown key `{other}` (expected az, el, theta, dist)"
                    )))
                }
            }
        }
        g.validate().map_err(|e| err(e.to_string()))?;
        Ok(g)
    }

    /// The `k` grid viewpoints nearest to an OpenCV rotation by scanning all
    /// of them: (index, geodesic distance in radians), nearest first, ties by index.
    pub fn nearest_brute(&self, r_cv: &Matrix3<f64>, k: usize) -> Vec<(usize, f64)> {
        let mut all: Vec<(usize, f64)> = (0..self.len())
            .map(|i| (i, geodesic(r_cv, &self.rotation(i))))
            .collect();
        sort_hits(&mut all);
        all.truncate(k);
        all
    }

    /// Viewpoint `i` (angles in radians), `i < len()`.
    pub fn viewpoint(&self, i: usize) -> Viewpoint {
        let nt = self.n_theta();
        let na = self.n_azimuth();
        let t = i % nt;
        let a = (i / nt) % na;
        let e = i / (nt * na);
        Viewpoint {
            azimuth: (a as f64 * self.azimuth_step).to_radians(),
            elevation: (self.elevation_min + e as f64 * self.elevation_step).to_radians(),
            theta: (self.theta_min + t as f64 * self.theta_step).to_radians(),
            distance: self.distance,
        }
    }
}

fn sort_hits(v: &mut [(usize, f64)]) {
    v.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
}

/// Why a grid spec was refused.
#[derive(Debug, thiserror::Error)]
pub enum GridError {
    #[error("invalid grid spec `{spec}`: {message}")]
    Parse { spec: String, message: String },
    #[error("invalid grid: {0}")]
    Invalid(String),
}

fn fmt_range(f: &mut fmt::Formatter<'_>, min: f64, max: f64, step: f64) -> fmt::Result {
    if min == max {
        write!(f, "{min}")
    } else {
        write!(f, "{min}:{max}:{step}")
    }
}

impl fmt::Display for GridSpec {
    /// The spec syntax, e.g. `az=10,el=-20:60:10,theta=0,dist=3`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "az={},el=", self.azimuth_step)?;
        fmt_range(
            f,
            self.elevation_min,
            self.elevation_max,
            self.elevation_step,
        )?;
        write!(f, ",theta=")?;
        fmt_range(f, self.theta_min, self.theta_max, self.theta_step)?;
        write!(f, ",dist={}", self.distance)
    }
}

impl FromStr for GridSpec {
    type Err = GridError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        GridSpec::parse(s)
    }
}

/// Exact k-nearest grid viewpoints from a precomputed table.
///
/// A query rotation is split into Pascal angles (a, e, θ) and falls into one
/// cell of a table over (a, e, θ). Every rotation in a cell is within
/// r = (half-widths summed) of the cell centre c, because rotations about
/// axes compose: Δ(Rz(θ)Rx(β)Rz(α), Rz(θ')Rx(β')Rz(α')) ≤ |Δθ| + |Δβ| + |Δα|.
/// So for a query q in the cell, Δ(q, g) ∈ [Δ(c, g) − r, Δ(c, g) + r], and
/// the k nearest of q lie among the g with Δ(c, g) ≤ d_k(c) + 2r, where d_k(c)
/// is the k-th smallest Δ(c, ·). Each cell stores that candidate set; a query
/// computes distances to it only. When the azimuths cover 360° evenly the
/// table spans one azimuth step (a right rotation Rz(−step) shifts the
/// query and the grid alike), otherwise all 360°.
#[derive(Clone, Debug)]
pub struct GridLookup {
    spec: GridSpec,
    k_max: usize,
    rotations: Vec<Matrix3<f64>>,
    /// Azimuth period of the table (radians) and whether it is one step.
    period: f64,
    periodic: bool,
    cell: f64,
    n_cells: [usize; 3],
    offsets: Vec<u32>,
    candidates: Vec<u32>,
}

impl GridLookup {
    /// Table side of a cell, degrees.
    const CELL_DEG: f64 = 2.5;

    /// Builds the table for queries of up to `k_max` neighbours (larger `k`
    /// falls back to a scan). Cost: cells × viewpoints traces (≈ 41k × 324
    /// for the default grid).
    pub fn new(spec: &GridSpec, k_max: usize) -> Result<GridLookup, GridError> {
        use rayon::prelude::*;
        spec.validate()?;
        let k_max = k_max.clamp(1, spec.len());
        let n_az = spec.n_azimuth();
        let periodic = (n_az as f64 * spec.azimuth_step - 360.0).abs() < 1e-9;
        let period_deg = if periodic { spec.azimuth_step } else { 360.0 };
        let cell = Self::CELL_DEG;
        let n_cells = [
            (period_deg / cell).ceil().max(1.0) as usize,
            (180.0 / cell).ceil() as usize,
            (360.0 / cell).ceil() as usize,
        ];
        let rotations: Vec<Matrix3<f64>> = (0..spec.len()).map(|i| spec.rotation(i)).collect();
        let cell_rad = cell.to_radians();
        // Half-widths summed, plus slack for rounding.
        let r = 1.5 * cell_rad + 1e-9;
        let total = n_cells[0] * n_cells[1] * n_cells[2];
        let lists: Vec<Vec<u32>> = (0..total)
            .into_par_iter()
            .map(|c| {
                let (ia, ie, it) = (
                    c / (n_cells[1] * n_cells[2]),
                    (c / n_cells[2]) % n_cells[1],
                    c % n_cells[2],
                );
                let v = Viewpoint {
                    azimuth: (ia as f64 + 0.5) * cell_rad,
                    elevation: -std::f64::consts::FRAC_PI_2 + (ie as f64 + 0.5) * cell_rad,
                    theta: -std::f64::consts::PI + (it as f64 + 0.5) * cell_rad,
                    distance: 1.0,
                };
                let centre = pascal::opencv_rotation(&v);
                // trace(CᵀG) = 1 + 2·cos Δ(C, G): monotone in Δ, 9 products.
                let tr: Vec<f64> = rotations
                    .iter()
                    .map(|g| centre.component_mul(g).sum())
                    .collect();
                let mut sel = tr.clone();
                let (_, kth, _) = sel.select_nth_unstable_by(k_max - 1, |a, b| b.total_cmp(a));
                let d_k = (0.5 * (*kth - 1.0)).clamp(-1.0, 1.0).acos();
                // 1e-6 covers acos's loss of digits near Δ = 0.
                let limit = d_k + 2.0 * r + 1e-6;
                if limit >= std::f64::consts::PI {
                    return (0..tr.len() as u32).collect();
                }
                let t_min = 1.0 + 2.0 * limit.cos();
                (0..tr.len())
                    .filter(|&i| tr[i] >= t_min)
                    .map(|i| i as u32)
                    .collect()
            })
            .collect();
        let mut offsets = Vec::with_capacity(total + 1);
        let mut candidates = Vec::new();
        offsets.push(0u32);
        for l in lists {
            candidates.extend_from_slice(&l);
            offsets.push(candidates.len() as u32);
        }
        Ok(GridLookup {
            spec: *spec,
            k_max,
            rotations,
            period: period_deg.to_radians(),
            periodic,
            cell: cell_rad,
            n_cells,
            offsets,
            candidates,
        })
    }

    pub fn spec(&self) -> &GridSpec {
        &self.spec
    }

    /// Mean candidates per cell (how much work a query does).
    pub fn mean_candidates(&self) -> f64 {
        self.candidates.len() as f64 / (self.offsets.len() - 1) as f64
    }

    /// The `k` grid viewpoints nearest to an OpenCV object → camera rotation:
    /// (index, geodesic distance in radians), nearest first, ties by index.
    /// Identical to `GridSpec::nearest_brute` (up to rounding in the distances).
    pub fn nearest(&self, r_cv: &Matrix3<f64>, k: usize) -> Vec<(usize, f64)> {
        if k > self.k_max {
            return self.spec.nearest_brute(r_cv, k);
        }
        let v = pascal::viewpoint_from_opencv_rotation(r_cv, 1.0);
        // Reduce the azimuth into the table's period: q = q0·Rz(−m·step).
        let (a0, shift) = if self.periodic {
            let m = (v.azimuth / self.period).floor();
            let a0 = (v.azimuth - m * self.period).clamp(0.0, self.period);
            (a0, m as i64)
        } else {
            (v.azimuth, 0)
        };
        let q0 = if shift != 0 {
            r_cv * rot_z(shift as f64 * self.period)
        } else {
            *r_cv
        };
        let idx = |x: f64, n: usize| ((x / self.cell).floor().max(0.0) as usize).min(n - 1);
        let ia = idx(a0, self.n_cells[0]);
        let ie = idx(v.elevation + std::f64::consts::FRAC_PI_2, self.n_cells[1]);
        let it = idx(v.theta + std::f64::consts::PI, self.n_cells[2]);
        let c = (ia * self.n_cells[1] + ie) * self.n_cells[2] + it;
        let list = &self.candidates[self.offsets[c] as usize..self.offsets[c + 1] as usize];
        let n_az = self.spec.n_azimuth() as i64;
        let nt = self.spec.n_theta();
        let mut hits: Vec<(usize, f64)> = list
            .iter()
            .map(|&g| {
                let g = g as usize;
                let d = geodesic(&q0, &self.rotations[g]);
                if shift == 0 {
                    (g, d)
                } else {
                    let t = g % nt;
                    let a = (g / nt) as i64 % n_az;
                    let e = g / (nt * n_az as usize);
                    let a2 = (a + shift).rem_euclid(n_az) as usize;
                    (self.spec.index(e, a2, t), d)
                }
            })
            .collect();
        sort_hits(&mut hits);
        hits.truncate(k);
        hits
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_grid_is_36_by_9() {
        let g = GridSpec::default();
        assert_eq!((g.n_azimuth(), g.n_elevation(), g.n_theta()), (36, 9, 1));
        assert_eq!(g.len(), 324);
        let v = g.viewpoint(37);
        assert!((v.azimuth.to_degrees() - 10.0).abs() < 1e-9);
        assert!((v.elevation.to_degrees() + 10.0).abs() < 1e-9);
    }
}
