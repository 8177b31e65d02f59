//! `viewdex eval` end to end on generated queries of fixture models with the
//! untrained test networks: the tables' shape and bounds, not accuracy.

use std::path::Path;
use std::process::Command;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn viewdex() -> Command {
    Command::new(env!("CARGO_BIN_EXE_viewdex"))
}

#[test]
fn eval_reports_pose_and_top1_tables() {
    let dir = tempfile::tempdir().unwrap();
    let idx = dir.path().join("idx");
    let cats = "chair,car,sofa";
    let o = viewdex()
        .arg("build-index")
        .arg(root().join("fixtures/shapenet"))
        .arg("-o")
        .arg(&idx)
        .args([
            "--grid",
            "az=30,el=0:30:30",
            "--renderer",
            "cpu",
            "--backend",
            "tract",
            "--categories",
            cats,
            "--depth-model",
        ])
        .arg(root().join("tests/data/tiny_depth.onnx"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let q = dir.path().join("q");
    let o = viewdex()
        .arg("gen-queries")
        .arg(root().join("fixtures/shapenet"))
        .arg(&q)
        .args([
            "--count",
            "12",
            "--seed",
            "3",
            "--categories",
            cats,
            "--split",
            "test",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // `viewdex eval` of the tiny pose network on the 12 crops, plus `extra`.
    let eval = |extra: &[&str]| {
        viewdex()
            .arg("eval")
            .arg("-i")
            .arg(&idx)
            .arg("--queries")
            .arg(q.join("annotations.jsonl"))
            .args(["--backend", "tract", "--pose-model"])
            .arg(root().join("tests/data/tiny_pose.onnx"))
            .args(extra)
            .output()
            .unwrap()
    };
    let tiny_depth = root().join("tests/data/tiny_depth.onnx");
    let o = eval(&["--json", "--depth-model", tiny_depth.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(r["queries"], 12);
    for t in ["pose_specific", "pose_agnostic"] {
        for c in ["chair", "car", "sofa", "mean"] {
            let e = r[t][c]["med_err_deg"].as_f64().unwrap();
            let a = r[t][c]["acc_pi_6"].as_f64().unwrap();
            assert!(
                (0.0..=180.0).contains(&e) && (0.0..=1.0).contains(&a),
                "{t} {c}: {e} {a}"
            );
        }
    }
    for s in ["GT", "Pred", "Off", "Cano", "Rand"] {
        let m = r["top1"][s]["mean"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&m), "{s}: {m}");
    }
    // Pred re-rendered every model of the query's category (six per category).
    assert_eq!(r["pred_candidates_mean"].as_f64().unwrap(), 6.0);
    for stage in ["network", "pnp", "search", "pred"] {
        let [p50, p99] = [0, 1].map(|i| r["stage_latency_ms"][stage][i].as_f64().unwrap());
        assert!(p50 >= 0.0 && p99 >= p50, "{stage}: {p50} {p99}");
    }
    assert_eq!(r["off_viewpoints"], 1, "the paper's Off: one viewpoint");
    let o = eval(&["--json", "--setups", "off", "--viewpoints", "3"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(r["off_viewpoints"], 3);
    assert!(r["top1"]["Off"]["mean"].as_f64().is_some());
    // Markdown tables by default.
    let o = eval(&["--setups", "gt,cano"]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("| category-specific |")
            && text.contains("| GT |")
            && text.contains("| Cano |"),
        "{text}"
    );
    assert!(!text.contains("| Off |"));
    // Pred without a depth network says what is missing.
    let o = eval(&[
        "--setups",
        "pred",
        "--depth-model",
        "/nonexistent/depth.onnx",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("/nonexistent/depth.onnx"));
    // A camera the pose path refuses (fx = 1e300 on line 2) names the
    // annotation file and line, exit 2, no hang.
    let text = std::fs::read_to_string(q.join("annotations.jsonl")).unwrap();
    let mut lines: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    lines[1]["K"][0][0] = serde_json::json!(1e300);
    let bad = q.join("bad-camera.jsonl");
    let body: Vec<String> = lines.iter().map(|v| v.to_string()).collect();
    std::fs::write(&bad, body.join("\n") + "\n").unwrap();
    let o = viewdex()
        .arg("eval")
        .arg("-i")
        .arg(&idx)
        .arg("--queries")
        .arg(&bad)
        .args(["--backend", "tract", "--setups", "off", "--pose-model"])
        .arg(root().join("tests/data/tiny_pose.onnx"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("bad-camera.jsonl") && e.contains("line 2") && e.contains("fx"),
        "{e}"
    );
}
