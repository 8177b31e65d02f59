//! Azimuthal symmetry of a model about its up axis (+Z), found by rendering.
//!
//! A round table or a bottle looks the same from every azimuth, a
//! rectangular table from azimuth a and a + 180°. For such models the
//! azimuth of a crop cannot be told from its pixels, and a regression target
//! that depends on it (the box corners in their fixed order) becomes an
//! average of several answers. Pascal3D+ annotators resolved this by choosing
//! one canonical azimuth; `gen-queries` does the same: the azimuth of a model
//! with symmetry order n is drawn from [−180/n, 180/n) (a continuous symmetry
//! gets azimuth 0), so every distinct appearance is still drawn and every
//! label is unique.
//!
//! The test compares depth renders (so colours and textures do not count) at
//! four base azimuths against the same views turned by 180°, 90° and three
//! odd angles. Two renders match when their silhouettes overlap by
//! [`MIN_IOU`] and their depths differ by less than [`MAX_MEAN_DZ`] on average.

use crate::camera::{pascal, PinholeCamera, Viewpoint};
use crate::mesh::Mesh;
use crate::render::{CpuRenderer, DepthImage, RenderError, Renderer};

/// Render side of the test views (pixels).
const SIZE: u32 = 64;
/// Silhouette overlap two matching renders must reach.
pub const MIN_IOU: f64 = 0.97;
/// Mean |Δz| (object units; longest side 1) allowed where both are covered.
pub const MAX_MEAN_DZ: f64 = 0.01;

/// Symmetry order about +Z: 1 = none, 2 = half turn, 4 = quarter turn,
/// 0 = continuous (a solid of revolution).
pub type Order = u32;

fn view(mesh: &Mesh, r: &CpuRenderer, az_deg: f64) -> Result<DepthImage, RenderError> {
    let v = Viewpoint {
        azimuth: az_deg.to_radians(),
        elevation: 25f64.to_radians(),
        theta: 0.0,
        distance: 3.0,
    };
    // Fixed intrinsics (no fitting): a normalised model (radius ≤ 0.87) at
    // distance 3 spans at most ±0.3 rad, inside the ±0.36 rad field of view.
    let cam = PinholeCamera {
        pose: pascal::pose(&v),
        fx: 0.5 * SIZE as f64 / 0.36,
        fy: 0.5 * SIZE as f64 / 0.36,
        cx: 0.5 * SIZE as f64,
        cy: 0.5 * SIZE as f64,
        width: SIZE,
        height: SIZE,
    };
    Ok(r.depth(mesh, &[cam])?.remove(0))
}

/// Whether two depth renders of the same camera show the same surface.
pub fn same_view(a: &DepthImage, b: &DepthImage) -> bool {
    let (mut inter, mut union, mut dz) = (0usize, 0usize, 0.0f64);
    for (&za, &zb) in a.data.iter().zip(&b.data) {
        let (ca, cb) = (za > 0.0, zb > 0.0);
        if ca || cb {
            union += 1;
        }
        if ca && cb {
            inter += 1;
            dz += (za - zb).abs() as f64;
        }
    }
    union > 0 && inter as f64 >= MIN_IOU * union as f64 && dz <= MAX_MEAN_DZ * inter as f64
}

/// The model's symmetry order about +Z (see [`Order`]).
pub fn detect(mesh: &Mesh) -> Result<Order, RenderError> {
    let r = CpuRenderer::default();
    let bases = [15.0, 60.0, 105.0, 150.0];
    let matches = |shift: f64| -> Result<bool, RenderError> {
        for a in bases {
            if !same_view(&view(mesh, &r, a)?, &view(mesh, &r, a + shift)?) {
                return Ok(false);
            }
        }
        Ok(true)
    };
    if !matches(180.0)? {
        return Ok(1);
    }
    if !matches(90.0)? {
        return Ok(2);
    }
    for odd in [23.0, 47.0, 131.0] {
        if !matches(odd)? {
            return Ok(4);
        }
    }
    Ok(0)
}

/// Maps an azimuth (degrees) into the canonical range of symmetry `order`,
/// returned in [0, 360): [−180/n, 180/n) for n ≥ 1 (n = 1: unchanged),
/// 0 for a continuous symmetry.
pub fn canonical_azimuth_deg(az: f64, order: Order) -> f64 {
    let a = match order {
        0 => 0.0,
        1 => az,
        n => {
            let p = 360.0 / n as f64;
            (az + 0.5 * p).rem_euclid(p) - 0.5 * p
        }
    };
    a.rem_euclid(360.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::Mesh;

    fn boxy(dx: f32, dy: f32, notch: bool) -> Mesh {
        // An axis-aligned box, optionally with a wedge on +X (breaks the half turn).
        let mut m = Mesh::cuboid([dx, dy, 0.5]);
        if notch {
            let b = m.positions.len() as u32;
            m.positions.extend([
                [dx / 2.0, -0.1, 0.25],
                [dx / 2.0, 0.1, 0.25],
                [dx / 2.0 + 0.3, 0.0, 0.25],
                [dx / 2.0, 0.0, -0.25],
            ]);
            m.triangles
                .extend([[b, b + 1, b + 2], [b, b + 2, b + 3], [b + 1, b + 3, b + 2]]);
        }
        m
    }

    fn cylinder() -> Mesh {
        let n = 96;
        let mut p = vec![[0.0, 0.0, 0.5], [0.0, 0.0, -0.5]];
        let mut t = Vec::new();
        for i in 0..n {
            let a = i as f32 / n as f32 * std::f32::consts::TAU;
            p.push([0.3 * a.cos(), 0.3 * a.sin(), 0.5]);
            p.push([0.3 * a.cos(), 0.3 * a.sin(), -0.5]);
        }
        for i in 0..n as u32 {
            let j = (i + 1) % n as u32;
            let (a0, a1, b0, b1) = (2 + 2 * i, 3 + 2 * i, 2 + 2 * j, 3 + 2 * j);
            t.extend([[0, a0, b0], [1, b1, a1], [a0, a1, b1], [a0, b1, b0]]);
        }
        Mesh::from_triangles(p, t)
    }

    #[test]
    fn orders_of_simple_solids() {
        assert_eq!(
            detect(&boxy(1.0, 0.5, false)).unwrap(),
            2,
            "rectangular box"
        );
        assert_eq!(detect(&boxy(0.8, 0.8, false)).unwrap(), 4, "square box");
        assert_eq!(
            detect(&boxy(1.0, 0.5, true)).unwrap(),
            1,
            "box with a wedge"
        );
        assert_eq!(detect(&cylinder()).unwrap(), 0, "cylinder");
    }

    #[test]
    fn canonical_ranges() {
        let c = canonical_azimuth_deg;
        assert_eq!(c(200.0, 1), 200.0);
        assert_eq!(c(200.0, 0), 0.0);
        assert!((c(200.0, 2) - 20.0).abs() < 1e-9);
        assert!((c(100.0, 2) - 280.0).abs() < 1e-9); // −80°
        assert!((c(350.0, 2) - 350.0).abs() < 1e-9); // −10°
        assert!((c(130.0, 4) - 40.0).abs() < 1e-9);
        assert!((c(44.0, 4) - 44.0).abs() < 1e-9);
        assert!((c(46.0, 4) - 316.0).abs() < 1e-9); // −44°
    }
}
