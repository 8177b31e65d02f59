//! Pascal3D+ conventions against independently computed vectors, and the
//! OpenCV bridge over the whole sphere.

use nalgebra::{Matrix3, Vector3};
use serde_json::Value;
use viewdex::camera::pascal::{self, PascalIntrinsics};
use viewdex::camera::rotation::{geodesic, random_rotation, rot_z};
use viewdex::camera::{Pose, Viewpoint};
use viewdex::rng::Rng;

fn vectors() -> Value {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/pascal3d-camera-vectors.json"
    );
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn mat(v: &Value) -> Matrix3<f64> {
    let r: Vec<Vec<f64>> = serde_json::from_value(v.clone()).unwrap();
    Matrix3::from_fn(|i, j| r[i][j])
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap()
}

fn case_viewpoint(c: &Value) -> (Viewpoint, PascalIntrinsics) {
    (
        Viewpoint {
            azimuth: f(&c["azimuth"]).to_radians(),
            elevation: f(&c["elevation"]).to_radians(),
            theta: f(&c["theta"]).to_radians(),
            distance: f(&c["distance"]),
        },
        PascalIntrinsics {
            focal: f(&c["focal"]),
            viewport: f(&c["viewport"]),
            px: f(&c["px"]),
            py: f(&c["py"]),
        },
    )
}

fn max_abs(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    (a - b).abs().max()
}

#[test]
fn rotations_and_centres_match_vectors() {
    let d = vectors();
    let cases = d["cases"].as_array().unwrap();
    assert_eq!(cases.len(), 7);
    for c in cases {
        let (v, _) = case_viewpoint(c);
        let r = pascal::world_to_camera(v.azimuth, v.elevation);
        assert!(max_abs(&r, &mat(&c["R_world_to_camera"])) < 1e-8, "{c}");
        assert!(max_abs(&pascal::rotation(&v), &mat(&c["R_viewpoint_with_theta"])) < 1e-8);
        let cc: Vec<f64> = serde_json::from_value(c["camera_centre"].clone()).unwrap();
        let got = pascal::camera_centre(&v);
        for k in 0..3 {
            assert!((got[k] - cc[k]).abs() < 1e-8);
        }
    }
}

#[test]
fn projection_matches_toolkit_and_pinhole_bridge() {
    let d = vectors();
    let mut n = 0;
    for c in d["cases"].as_array().unwrap() {
        let (v, k) = case_viewpoint(c);
        let cam = pascal::to_pinhole(&v, &k, 640, 480);
        let pts = c["points"].as_array().unwrap();
        let uvs = c["projections_uv"].as_array().unwrap();
        for (p, uv) in pts.iter().zip(uvs) {
            let p: Vec<f64> = serde_json::from_value(p.clone()).unwrap();
            let uv: Vec<f64> = serde_json::from_value(uv.clone()).unwrap();
            let x = Vector3::new(p[0], p[1], p[2]);
            let a = pascal::project(&v, &k, &x).unwrap();
            let b = cam.project(&x).unwrap();
            for i in 0..2 {
                // The vectors are rounded to 6 decimals.
                assert!((a[i] - uv[i]).abs() < 2e-6, "toolkit {a:?} vs {uv:?}");
                assert!((b[i] - uv[i]).abs() < 2e-6, "pinhole {b:?} vs {uv:?}");
                assert!((a[i] - b[i]).abs() < 1e-9);
            }
            n += 1;
        }
    }
    assert_eq!(n, 42);
}

#[test]
fn hand_computed_front_view() {
    // Azimuth 0, elevation 0, d = 5: the camera sits on −Y and looks at the
    // object's front; +X is to the right, +Z up (smaller v), origin at (px, py).
    let v = Viewpoint {
        azimuth: 0.0,
        elevation: 0.0,
        theta: 0.0,
        distance: 5.0,
    };
    let k = PascalIntrinsics {
        focal: 1.0,
        viewport: 100.0,
        px: 50.0,
        py: 40.0,
    };
    let cam = pascal::to_pinhole(&v, &k, 100, 80);
    let c = pascal::camera_centre(&v);
    assert!((c - Vector3::new(0.0, -5.0, 0.0)).norm() < 1e-12);
    let o = cam.project(&Vector3::zeros()).unwrap();
    assert!((o[0] - 50.0).abs() < 1e-12 && (o[1] - 40.0).abs() < 1e-12);
    let r = cam.project(&Vector3::new(1.0, 0.0, 0.0)).unwrap();
    assert!((r[0] - 70.0).abs() < 1e-9 && (r[1] - 40.0).abs() < 1e-9);
    let u = cam.project(&Vector3::new(0.0, 0.0, 1.0)).unwrap();
    assert!((u[0] - 50.0).abs() < 1e-9 && (u[1] - 20.0).abs() < 1e-9);
    // A point on the camera side of the object is nearer (smaller camera z).
    let near = cam.pose.transform(&Vector3::new(0.0, -1.0, 0.0));
    assert!((near.z - 4.0).abs() < 1e-12);
    // θ = 90°: rotate (20, 0) by 90° to (0, 20), then flip y: +X now points up.
    let v90 = Viewpoint {
        theta: 90f64.to_radians(),
        ..v
    };
    let x90 = pascal::project(&v90, &k, &Vector3::new(1.0, 0.0, 0.0)).unwrap();
    let c90 = pascal::to_pinhole(&v90, &k, 100, 80)
        .project(&Vector3::new(1.0, 0.0, 0.0))
        .unwrap();
    assert!((x90[0] - 50.0).abs() < 1e-9 && (x90[1] - 20.0).abs() < 1e-9);
    assert!((c90[0] - x90[0]).abs() < 1e-9 && (c90[1] - x90[1]).abs() < 1e-9);
}

#[test]
fn opencv_rotation_is_flip_times_pascal() {
    let mut rng = Rng::new(7);
    for _ in 0..200 {
        let v = Viewpoint {
            azimuth: rng.range(-7.0, 7.0),
            elevation: rng.range(-1.5, 1.5),
            theta: rng.range(-4.0, 4.0),
            distance: 2.0,
        };
        let r = pascal::opencv_rotation(&v);
        assert!((r.determinant() - 1.0).abs() < 1e-12);
        assert!((r.transpose() * r - Matrix3::identity()).abs().max() < 1e-12);
        let flip = Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0));
        assert!(
            max_abs(
                &r,
                &(flip * rot_z(v.theta) * pascal::world_to_camera(v.azimuth, v.elevation))
            ) < 1e-12
        );
        // The camera looks at the object origin from distance d.
        let p = pascal::pose(&v);
        let c = -p.rotation.transpose() * p.translation;
        assert!((c - pascal::camera_centre(&v)).norm() < 1e-9);
    }
}

#[test]
fn geodesic_pairs_match_vectors() {
    let d = vectors();
    let pairs = d["geodesic_pairs"].as_array().unwrap();
    assert_eq!(pairs.len(), 6);
    for p in pairs {
        let mk = |k: &str| {
            let a: Vec<f64> = serde_json::from_value(p[k].clone()).unwrap();
            pascal::rotation(&Viewpoint {
                azimuth: a[0].to_radians(),
                elevation: a[1].to_radians(),
                theta: a[2].to_radians(),
                distance: 1.0,
            })
        };
        let want = f(&p["geodesic_deg"]);
        let got = geodesic(&mk("v1"), &mk("v2")).to_degrees();
        assert!((got - want).abs() < 1e-7, "{p}: {got}");
    }
}

#[test]
fn geodesic_is_the_rotation_angle_near_0_and_pi() {
    let mut rng = Rng::new(3);
    for &angle in &[
        0.0,
        1e-9,
        1e-6,
        0.3,
        2.0,
        std::f64::consts::PI - 1e-7,
        std::f64::consts::PI,
    ] {
        for _ in 0..20 {
            let base = random_rotation(&mut rng);
            let axis = nalgebra::Unit::new_normalize(Vector3::new(
                rng.range(-1.0, 1.0),
                rng.range(-1.0, 1.0),
                rng.range(-1.0, 1.0),
            ));
            let d = *nalgebra::Rotation3::from_axis_angle(&axis, angle).matrix();
            let got = geodesic(&base, &(base * d));
            assert!((got - angle).abs() < 1e-8, "angle {angle}: {got}");
        }
    }
}

#[test]
fn rotation_round_trips_over_the_whole_sphere() {
    let mut rng = Rng::new(11);
    for _ in 0..5000 {
        let r = random_rotation(&mut rng);
        let v = pascal::viewpoint_from_opencv_rotation(&r, 3.0);
        assert!((0.0..std::f64::consts::TAU).contains(&v.azimuth));
        assert!(v.elevation.abs() <= std::f64::consts::FRAC_PI_2 + 1e-12);
        assert!(v.theta > -std::f64::consts::PI - 1e-12 && v.theta <= std::f64::consts::PI);
        assert!(geodesic(&r, &pascal::opencv_rotation(&v)) < 1e-9);
    }
    // Viewpoint → rotation → viewpoint, away from the poles.
    for _ in 0..2000 {
        let v = Viewpoint {
            azimuth: rng.range(0.0, std::f64::consts::TAU),
            elevation: rng.range(-1.55, 1.55),
            theta: rng.range(-3.1, 3.1),
            distance: 4.0,
        };
        let w = pascal::viewpoint_from_opencv_rotation(&pascal::opencv_rotation(&v), 4.0);
        assert!((w.azimuth - v.azimuth).abs() < 1e-9);
        assert!((w.elevation - v.elevation).abs() < 1e-9);
        assert!((w.theta - v.theta).abs() < 1e-9);
    }
}

#[test]
fn azimuth_wraps_around() {
    let a = Viewpoint {
        azimuth: (-10f64).to_radians(),
        elevation: 0.2,
        theta: 0.0,
        distance: 1.0,
    };
    let b = Viewpoint {
        azimuth: 350f64.to_radians(),
        ..a
    };
    let c = Viewpoint {
        azimuth: 710f64.to_radians(),
        ..a
    };
    assert!(max_abs(&pascal::rotation(&a), &pascal::rotation(&b)) < 1e-12);
    assert!(max_abs(&pascal::rotation(&a), &pascal::rotation(&c)) < 1e-12);
    let w = pascal::viewpoint_from_rotation(&pascal::rotation(&a), 1.0);
    assert!((w.azimuth.to_degrees() - 350.0).abs() < 1e-9);
    // 359.5° and 0.5° are 1° apart.
    let p = |deg: f64| {
        pascal::rotation(&Viewpoint {
            azimuth: deg.to_radians(),
            elevation: 0.0,
            theta: 0.0,
            distance: 1.0,
        })
    };
    assert!((geodesic(&p(359.5), &p(0.5)).to_degrees() - 1.0).abs() < 1e-9);
}

#[test]
fn degenerate_elevations_pick_theta_zero_and_keep_the_rotation() {
    for &e in &[90.0f64, -90.0] {
        for &(a, th) in &[
            (30.0f64, 0.0f64),
            (30.0, 25.0),
            (200.0, -70.0),
            (0.0, 180.0),
        ] {
            let v = Viewpoint {
                azimuth: a.to_radians(),
                elevation: e.to_radians(),
                theta: th.to_radians(),
                distance: 2.0,
            };
            let r = pascal::opencv_rotation(&v);
            let w = pascal::viewpoint_from_opencv_rotation(&r, 2.0);
            assert_eq!(w.theta, 0.0, "e={e} a={a} th={th}");
            assert!((w.elevation.to_degrees() - e).abs() < 1e-9);
            assert!(geodesic(&r, &pascal::opencv_rotation(&w)) < 1e-9);
            // Only θ ∓ a is defined at the poles.
            let expect = if e > 0.0 { a - th } else { a + th };
            let diff = (w.azimuth.to_degrees() - expect).rem_euclid(360.0);
            assert!(
                !(1e-6..=360.0 - 1e-6).contains(&diff),
                "e={e} a={a} th={th}: {}",
                w.azimuth.to_degrees()
            );
        }
    }
    // Just off the pole the general branch is used and still round-trips.
    let v = Viewpoint {
        azimuth: 1.0,
        elevation: std::f64::consts::FRAC_PI_2 - 1e-10,
        theta: 0.5,
        distance: 1.0,
    };
    let r = pascal::opencv_rotation(&v);
    assert!(
        geodesic(
            &r,
            &pascal::opencv_rotation(&pascal::viewpoint_from_opencv_rotation(&r, 1.0))
        ) < 1e-8
    );
}

#[test]
fn pose_bridge_round_trips_with_offsets() {
    let mut rng = Rng::new(5);
    let (fx, fy) = (500.0, 480.0);
    for _ in 0..3000 {
        let r = random_rotation(&mut rng);
        let t = Vector3::new(
            rng.range(-1.0, 1.0),
            rng.range(-1.0, 1.0),
            rng.range(2.0, 9.0),
        );
        let pose = Pose::new(r, t);
        let (v, off) = pascal::viewpoint_from_pose(&pose, fx, fy).unwrap();
        assert!((v.distance - t.norm()).abs() < 1e-12);
        // The offset is where the object origin lands relative to (cx, cy).
        let cam = viewdex::camera::PinholeCamera {
            pose,
            fx,
            fy,
            cx: 0.0,
            cy: 0.0,
            width: 10,
            height: 10,
        };
        let o = cam.project(&Vector3::zeros()).unwrap();
        assert!((o[0] - off[0]).abs() < 1e-9 && (o[1] - off[1]).abs() < 1e-9);
        let back = pascal::pose_from_viewpoint(&v, off, fx, fy);
        assert!(geodesic(&back.rotation, &r) < 1e-9);
        assert!((back.translation - t).norm() < 1e-9);
    }
    // Zero offset is Pascal3D+'s own pose exactly.
    let v = Viewpoint {
        azimuth: 0.7,
        elevation: 0.3,
        theta: -0.2,
        distance: 4.0,
    };
    let p = pascal::pose_from_viewpoint(&v, [0.0, 0.0], fx, fy);
    assert!((p.translation - Vector3::new(0.0, 0.0, 4.0)).norm() < 1e-12);
    assert!(pascal::viewpoint_from_pose(
        &Pose::new(Matrix3::identity(), Vector3::new(0.0, 0.0, -1.0)),
        fx,
        fy
    )
    .is_none());
}
