//! The discretised pose grid the index is built on.
//!
//! Viewpoint `i` enumerates theta fastest, then azimuth, then elevation:
//! `i = (e_idx * n_az + a_idx) * n_theta + t_idx`.

use super::Viewpoint;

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
