//! viewdex's PnP against OpenCV's `solvePnP` on the same noisy points.
//!
//! Needs a Python with `cv2` (tools/requirements-test.txt): `VIEWDEX_PYTHON`
//! names it (default `python3`). Without it the test says SKIP, unless
//! `VIEWDEX_REQUIRE_REAL_DATA=1` (CI), where a missing OpenCV is a failure.

use std::process::Command;

use nalgebra::{Matrix3, Vector3};
use viewdex::camera::Pose;
use viewdex::pose::box_corners;
use viewdex::pose::pnp::{residuals, so3_exp, solve, Intrinsics, PnpOptions};
use viewdex::rng::Rng;

fn python() -> String {
    std::env::var("VIEWDEX_PYTHON").unwrap_or_else(|_| "python3".into())
}

fn require() -> bool {
    std::env::var("VIEWDEX_REQUIRE_REAL_DATA").is_ok_and(|v| v == "1")
}

fn angle_deg(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    (((a.transpose() * b).trace() - 1.0) / 2.0)
        .clamp(-1.0, 1.0)
        .acos()
        .to_degrees()
}

fn has_opencv(test: &str) -> bool {
    let ok = Command::new(python())
        .args(["-c", "import cv2"])
        .status()
        .is_ok_and(|s| s.success());
    if !ok {
        assert!(!require(), "OpenCV (cv2) not importable by {}", python());
        eprintln!("SKIP {test}: no cv2 for {} (set VIEWDEX_PYTHON)", python());
    }
    ok
}

/// Box corners, their (noisy) projections and the camera.
type Case = (Vec<Vector3<f64>>, Vec<[f64; 2]>, Intrinsics);

/// OpenCV's EPnP + LM poses for `cases` (tools/pnp_opencv.py), and its version.
fn opencv(cases: &[Case]) -> (String, Vec<Pose>) {
    let dir = tempfile::tempdir().unwrap();
    let json = serde_json::json!({
        "cases": cases.iter().map(|(w, im, k)| serde_json::json!({
            "world": w.iter().map(|p| [p.x, p.y, p.z]).collect::<Vec<_>>(),
            "image": im,
            "k": [k.fx, k.fy, k.cx, k.cy],
        })).collect::<Vec<_>>()
    });
    let cases_path = dir.path().join("cases.json");
    let out_path = dir.path().join("out.json");
    std::fs::write(&cases_path, serde_json::to_vec(&json).unwrap()).unwrap();
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tools/pnp_opencv.py");
    let st = Command::new(python())
        .arg(script)
        .arg(&cases_path)
        .arg(&out_path)
        .status()
        .unwrap();
    assert!(st.success(), "tools/pnp_opencv.py failed");
    let out: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&out_path).unwrap()).unwrap();
    let poses = out["results"]
        .as_array()
        .unwrap()
        .iter()
        .map(|res| {
            let r = &res["R"];
            let t = &res["t"];
            Pose::new(
                Matrix3::from_fn(|a, b| r[a][b].as_f64().unwrap()),
                Vector3::new(
                    t[0].as_f64().unwrap(),
                    t[1].as_f64().unwrap(),
                    t[2].as_f64().unwrap(),
                ),
            )
        })
        .collect();
    (out["opencv_version"].to_string(), poses)
}

/// A box of `dims` under a random rotation at `t`, its corners projected by `k`
/// with Gaussian pixel noise of `sigma`: (corners, noisy projections, true pose).
fn noisy_box(
    rng: &mut Rng,
    k: &Intrinsics,
    dims: [f64; 3],
    t: Vector3<f64>,
    sigma: f64,
) -> (Vec<Vector3<f64>>, Vec<[f64; 2]>, Pose) {
    let world = box_corners(dims).to_vec();
    let w =
        Vector3::new(rng.normal(), rng.normal(), rng.normal()).normalize() * rng.range(0.0, 3.1);
    let truth = Pose::new(so3_exp(&w), t);
    let image = world
        .iter()
        .map(|p| {
            let c = truth.transform(p);
            [
                k.fx * c.x / c.z + k.cx + sigma * rng.normal(),
                k.fy * c.y / c.z + k.cy + sigma * rng.normal(),
            ]
        })
        .collect();
    (world, image, truth)
}

fn rms_px(world: &[Vector3<f64>], image: &[[f64; 2]], k: &Intrinsics, p: &Pose) -> f64 {
    let r = residuals(world, image, k, p);
    (r.iter().map(|e| e * e).sum::<f64>() / r.len() as f64).sqrt()
}

/// A pose net's corners of a flat box (an aeroplane's) in a 64 px crop are off by
/// several pixels; there the error surface has several minima and a single LM run
/// from EPnP's best start ended in a worse one than OpenCV's for a fifth of the
/// shipped net's aeroplane crops. Ours must find a minimum at least as low as
/// OpenCV's in (nearly) every case.
#[test]
fn pnp_finds_opencv_minimum_on_flat_boxes_with_network_noise() {
    if !has_opencv("pnp_finds_opencv_minimum") {
        return;
    }
    let mut rng = Rng::new(77);
    // A 64 px crop of an object at ~3 m seen by a ~500 px camera, as gen-queries frames it.
    let k = Intrinsics {
        fx: 160.0,
        fy: 160.0,
        cx: 32.0,
        cy: 32.0,
    };
    let mut cases = Vec::new();
    for _ in 0..400 {
        let dims = [
            rng.range(0.8, 1.0),
            rng.range(0.15, 0.3),
            rng.range(0.8, 1.0),
        ];
        let t = Vector3::new(0.0, 0.0, rng.range(2.5, 3.5));
        let (world, image, _) = noisy_box(&mut rng, &k, dims, t, 4.0);
        cases.push((world, image, k));
    }
    let (version, cv_poses) = opencv(&cases);
    let opts = PnpOptions {
        robust: false,
        ..Default::default()
    };
    let (mut worse, mut ours_sum, mut cv_sum) = (0, 0.0, 0.0);
    for ((world, image, k), cv) in cases.iter().zip(&cv_poses) {
        let ours = solve(world, image, k, &opts).unwrap();
        let (o, c) = (
            rms_px(world, image, k, &ours.pose),
            rms_px(world, image, k, cv),
        );
        worse += usize::from(o > c + 0.01);
        ours_sum += o;
        cv_sum += c;
    }
    let n = cases.len() as f64;
    println!(
        "OpenCV {version}: ours worse in {worse} of {n} cases; mean RMS ours {:.3} px, OpenCV {:.3} px",
        ours_sum / n,
        cv_sum / n
    );
    assert!(
        worse as f64 <= 0.0025 * n,
        "ours in a worse minimum in {worse} of {n} cases"
    );
    assert!(ours_sum <= cv_sum + 1e-6 * n);
}

#[test]
fn pnp_matches_opencv_on_noisy_box_corners() {
    if !has_opencv("pnp_matches_opencv") {
        return;
    }
    let mut rng = Rng::new(2024);
    let k = Intrinsics {
        fx: 600.0,
        fy: 600.0,
        cx: 320.0,
        cy: 240.0,
    };
    let mut cases = Vec::new();
    let mut truths = Vec::new();
    for _ in 0..300 {
        let dims = [
            rng.range(0.3, 1.0),
            rng.range(0.3, 1.0),
            rng.range(0.3, 1.0),
        ];
        let t = Vector3::new(
            rng.range(-0.5, 0.5),
            rng.range(-0.4, 0.4),
            rng.range(2.5, 8.0),
        );
        let (world, image, truth) = noisy_box(&mut rng, &k, dims, t, 2.0);
        cases.push((world, image, k));
        truths.push(truth);
    }
    let (version, cv_poses) = opencv(&cases);

    let opts = PnpOptions {
        robust: false,
        ..Default::default()
    };
    let (mut ours_rot, mut cv_rot, mut ours_rep, mut cv_rep) = (0.0, 0.0, 0.0, 0.0);
    for (i, ((world, image, _), truth)) in cases.iter().zip(&truths).enumerate() {
        let ours = solve(world, image, &k, &opts).unwrap();
        let cv = cv_poses[i];
        ours_rot += angle_deg(&ours.pose.rotation, &truth.rotation);
        cv_rot += angle_deg(&cv.rotation, &truth.rotation);
        ours_rep += rms_px(world, image, &k, &ours.pose);
        cv_rep += rms_px(world, image, &k, &cv);
    }
    let n = cases.len() as f64;
    let (ours_rot, cv_rot, ours_rep, cv_rep) = (ours_rot / n, cv_rot / n, ours_rep / n, cv_rep / n);
    println!(
        "OpenCV {}: mean rotation error ours {ours_rot:.4}° vs OpenCV {cv_rot:.4}°; mean RMS reprojection ours {ours_rep:.4} px vs OpenCV {cv_rep:.4} px",
        version
    );
    assert!(
        ours_rot <= 1.10 * cv_rot,
        "rotation error {ours_rot} vs OpenCV {cv_rot}"
    );
    assert!(
        ours_rep <= 1.10 * cv_rep,
        "reprojection error {ours_rep} vs OpenCV {cv_rep}"
    );
}

/// The same on real network noise: the shipped (session-2) pose net's corners and
/// dims for 100 held-out aeroplane crops (tests/data/pnp_network_aeroplanes.json),
/// solved as `viewdex eval` does (robust, dims clamped like `solve_box`). A single
/// LM run from EPnP's best start gave a median error of 54.8° here against
/// OpenCV's 41.1°.
#[test]
fn pnp_matches_opencv_on_a_pose_nets_aeroplane_corners() {
    if !has_opencv("pnp_network_aeroplanes") {
        return;
    }
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/pnp_network_aeroplanes.json"
    );
    let data: serde_json::Value = serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap();
    let f = |v: &serde_json::Value| v.as_f64().unwrap();
    let mut cases = Vec::new();
    let mut truths = Vec::new();
    for c in data["cases"].as_array().unwrap() {
        let d = &c["dims"];
        let dims = [f(&d[0]), f(&d[1]), f(&d[2])].map(|x| x.clamp(0.02, 2.0));
        let image: Vec<[f64; 2]> = c["corners"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| [f(&p[0]), f(&p[1])])
            .collect();
        let kk = &c["k"];
        let k = Intrinsics {
            fx: f(&kk[0]),
            fy: f(&kk[1]),
            cx: f(&kk[2]),
            cy: f(&kk[3]),
        };
        let r = &c["R"];
        truths.push(Matrix3::from_fn(|a, b| f(&r[a][b])));
        cases.push((box_corners(dims).to_vec(), image, k));
    }
    let (version, cv_poses) = opencv(&cases);
    let (mut ours_err, mut cv_err, mut worse) = (Vec::new(), Vec::new(), 0);
    for (((world, image, k), cv), truth) in cases.iter().zip(&cv_poses).zip(&truths) {
        let ours = solve(world, image, k, &PnpOptions::default()).unwrap();
        // Robust mode may drop a corner; compare minima on all 8 only without one.
        if ours.outlier.is_none() {
            worse += usize::from(
                rms_px(world, image, k, &ours.pose) > rms_px(world, image, k, cv) + 0.01,
            );
        }
        ours_err.push(angle_deg(&ours.pose.rotation, truth));
        cv_err.push(angle_deg(&cv.rotation, truth));
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        0.5 * (v[v.len() / 2 - 1] + v[v.len() / 2])
    };
    let (o, c) = (median(&mut ours_err), median(&mut cv_err));
    println!("OpenCV {version}: median rotation error ours {o:.2}° vs OpenCV {c:.2}°; ours in a worse minimum in {worse} cases");
    assert_eq!(worse, 0);
    assert!(o <= 1.05 * c, "median {o}° vs OpenCV {c}°");
}
