//! Pose grid: spec parsing and the nearest-viewpoint table against brute force.

use nalgebra::Matrix3;
use viewdex::camera::pascal;
use viewdex::camera::rotation::{geodesic, random_rotation};
use viewdex::camera::{GridLookup, GridSpec, Viewpoint};
use viewdex::rng::Rng;

fn check_against_brute(spec: &GridSpec, k: usize, queries: &[Matrix3<f64>]) {
    let lookup = GridLookup::new(spec, k).unwrap();
    assert!(
        lookup.mean_candidates() < spec.len() as f64 / 2.0,
        "table does not prune: {} of {}",
        lookup.mean_candidates(),
        spec.len()
    );
    for q in queries {
        for kk in [1, k] {
            let fast = lookup.nearest(q, kk);
            let slow = spec.nearest_brute(q, kk);
            assert_eq!(fast.len(), kk);
            for (f, s) in fast.iter().zip(&slow) {
                assert!((f.1 - s.1).abs() < 1e-9, "{fast:?} vs {slow:?}");
                // Same viewpoint unless two are tied in distance.
                if f.0 != s.0 {
                    let df = geodesic(q, &spec.rotation(f.0));
                    assert!((df - s.1).abs() < 1e-9, "{fast:?} vs {slow:?}");
                }
            }
        }
    }
}

fn random_queries(seed: u64, n: usize) -> Vec<Matrix3<f64>> {
    let mut rng = Rng::new(seed);
    let mut q: Vec<Matrix3<f64>> = (0..n).map(|_| random_rotation(&mut rng)).collect();
    // Near the grid: small theta, elevations in and just outside the range.
    for _ in 0..n {
        let v = Viewpoint {
            azimuth: rng.range(-0.5, 7.0),
            elevation: rng.range(-40f64.to_radians(), 89f64.to_radians()),
            theta: rng.range(-0.4, 0.4),
            distance: 1.0,
        };
        q.push(pascal::opencv_rotation(&v));
    }
    // Exactly on grid viewpoints, cell borders and the poles.
    for deg in [0.0f64, 10.0, 45.0, 355.0, 360.0] {
        for el in [-90.0f64, -20.0, 0.0, 60.0, 90.0] {
            q.push(pascal::opencv_rotation(&Viewpoint {
                azimuth: deg.to_radians(),
                elevation: el.to_radians(),
                theta: 0.0,
                distance: 1.0,
            }));
        }
    }
    q
}

#[test]
fn lookup_equals_brute_force_default_grid() {
    check_against_brute(&GridSpec::default(), 5, &random_queries(1, 2000));
}

#[test]
fn lookup_equals_brute_force_uneven_and_theta_grids() {
    // 360 is not a multiple of 25: the table spans all azimuths.
    let uneven = GridSpec::parse("az=25,el=-10:50:15,theta=0").unwrap();
    check_against_brute(&uneven, 3, &random_queries(2, 500));
    // A grid with in-plane rotations.
    let th = GridSpec::parse("az=30,el=-20:60:20,theta=-30:30:15").unwrap();
    check_against_brute(&th, 4, &random_queries(3, 500));
}

#[test]
fn nearest_of_a_grid_viewpoint_is_itself() {
    let g = GridSpec::default();
    let lookup = GridLookup::new(&g, 1).unwrap();
    for i in 0..g.len() {
        let hit = lookup.nearest(&g.rotation(i), 1);
        assert_eq!(hit[0].0, i);
        assert!(hit[0].1 < 1e-7);
    }
    // Larger k than built for falls back to a scan and stays correct.
    let q = g.rotation(40);
    assert_eq!(lookup.nearest(&q, 7), g.nearest_brute(&q, 7));
}

#[test]
fn parse_display_and_validation() {
    let g = GridSpec::parse("az=10,el=-20:60:10,theta=0").unwrap();
    assert_eq!(g, GridSpec::default());
    assert_eq!(g.to_string(), "az=10,el=-20:60:10,theta=0,dist=3");
    let h: GridSpec = "elevation=0:30:5, azimuth=15, theta=-10:10:5, distance=2.5"
        .parse()
        .unwrap();
    assert_eq!((h.n_azimuth(), h.n_elevation(), h.n_theta()), (24, 7, 5));
    assert_eq!(h.distance, 2.5);
    let back = GridSpec::parse(&h.to_string()).unwrap();
    assert_eq!(back, h);
    assert_eq!(GridSpec::parse("").unwrap(), GridSpec::default());
    assert_eq!(GridSpec::parse("el=15").unwrap().n_elevation(), 1);
    for bad in [
        "az=0",
        "az=-10",
        "az=400",
        "el=60:-20:10",
        "el=-20:60:0",
        "el=-100:0:10",
        "theta=0:10:-1",
        "theta=-200:0:10",
        "dist=0",
        "dist=nan",
        "az=x",
        "foo=1",
        "az",
        "el=1:2:3:4",
    ] {
        let e = GridSpec::parse(bad).unwrap_err().to_string();
        assert!(e.contains(bad), "{bad}: {e}");
    }
}

#[test]
fn grid_indices_enumerate_theta_fastest() {
    let g = GridSpec::parse("az=90,el=0:30:30,theta=-10:10:10").unwrap();
    assert_eq!(g.len(), 4 * 2 * 3);
    let i = g.index(1, 2, 0);
    let v = g.viewpoint(i);
    assert!((v.elevation.to_degrees() - 30.0).abs() < 1e-9);
    assert!((v.azimuth.to_degrees() - 180.0).abs() < 1e-9);
    assert!((v.theta.to_degrees() + 10.0).abs() < 1e-9);
}
