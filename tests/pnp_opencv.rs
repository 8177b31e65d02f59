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

#[test]
fn pnp_matches_opencv_on_noisy_box_corners() {
    let has_cv = Command::new(python())
        .args(["-c", "import cv2"])
        .status()
        .is_ok_and(|s| s.success());
    if !has_cv {
        assert!(!require(), "OpenCV (cv2) not importable by {}", python());
        eprintln!(
            "SKIP pnp_matches_opencv: no cv2 for {} (set VIEWDEX_PYTHON)",
            python()
        );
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
        let world = box_corners(dims).to_vec();
        let w = Vector3::new(rng.normal(), rng.normal(), rng.normal()).normalize()
            * rng.range(0.0, 3.1);
        let truth = Pose::new(
            so3_exp(&w),
            Vector3::new(
                rng.range(-0.5, 0.5),
                rng.range(-0.4, 0.4),
                rng.range(2.5, 8.0),
            ),
        );
        let image: Vec<[f64; 2]> = world
            .iter()
            .map(|p| {
                let c = truth.transform(p);
                [
                    k.fx * c.x / c.z + k.cx + 2.0 * rng.normal(),
                    k.fy * c.y / c.z + k.cy + 2.0 * rng.normal(),
                ]
            })
            .collect();
        cases.push((world, image));
        truths.push(truth);
    }
    let dir = tempfile::tempdir().unwrap();
    let json = serde_json::json!({
        "cases": cases.iter().map(|(w, im)| serde_json::json!({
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
    let results = out["results"].as_array().unwrap();

    let opts = PnpOptions {
        robust: false,
        ..Default::default()
    };
    let (mut ours_rot, mut cv_rot, mut ours_rep, mut cv_rep) = (0.0, 0.0, 0.0, 0.0);
    for (i, ((world, image), truth)) in cases.iter().zip(&truths).enumerate() {
        let ours = solve(world, image, &k, &opts).unwrap();
        let r = &results[i]["R"];
        let r = Matrix3::from_fn(|a, b| r[a][b].as_f64().unwrap());
        let t = &results[i]["t"];
        let cv = Pose::new(
            r,
            Vector3::new(
                t[0].as_f64().unwrap(),
                t[1].as_f64().unwrap(),
                t[2].as_f64().unwrap(),
            ),
        );
        ours_rot += angle_deg(&ours.pose.rotation, &truth.rotation);
        cv_rot += angle_deg(&cv.rotation, &truth.rotation);
        let rms = |p: &Pose| {
            let r = residuals(world, image, &k, p);
            (r.iter().map(|e| e * e).sum::<f64>() / r.len() as f64).sqrt()
        };
        ours_rep += rms(&ours.pose);
        cv_rep += rms(&cv);
    }
    let n = cases.len() as f64;
    let (ours_rot, cv_rot, ours_rep, cv_rep) = (ours_rot / n, cv_rot / n, ours_rep / n, cv_rep / n);
    println!(
        "OpenCV {}: mean rotation error ours {ours_rot:.4}° vs OpenCV {cv_rot:.4}°; mean RMS reprojection ours {ours_rep:.4} px vs OpenCV {cv_rep:.4} px",
        out["opencv_version"]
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
