//! `viewdex bench --e2e` and `--networks` with the untrained test networks:
//! the table's shape and sanity (sizes, stage latencies, Top-1 in range),
//! not speed (tests never check wall-clock times).

use std::path::Path;

use crate::support::{root, viewdex};

/// A model folder holding the tiny test networks under the shipped names.
fn tiny_models(dir: &Path) -> std::path::PathBuf {
    let m = dir.join("models");
    std::fs::create_dir_all(&m).unwrap();
    for (from, to) in [("tiny_pose", "pose"), ("tiny_depth", "depth")] {
        for ext in ["onnx", "json"] {
            std::fs::copy(
                root().join(format!("tests/data/{from}.{ext}")),
                m.join(format!("{to}.{ext}")),
            )
            .unwrap();
        }
    }
    m
}

#[test]
fn e2e_bench_builds_indexes_of_each_size_and_times_every_stage() {
    let dir = tempfile::tempdir().unwrap();
    let models = tiny_models(dir.path());
    let out = dir.path().join("e2e");
    let run = || {
        viewdex()
            .args(["bench", "--e2e", "--sizes", "12,24", "--queries", "6"])
            .arg("--model-dir")
            .arg(&models)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap()
    };
    let o = run();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rows: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("e2e.json")).unwrap()).unwrap();
    let rows = rows.as_array().unwrap();
    assert_eq!(rows.len(), 2);
    for (r, n) in rows.iter().zip([12u64, 24]) {
        assert_eq!(r["models"].as_u64().unwrap(), n);
        assert_eq!(
            r["vectors"].as_u64().unwrap(),
            n * r["viewpoints"].as_u64().unwrap()
        );
        assert_eq!(r["queries"].as_u64().unwrap(), 6);
        for k in [
            "network_p50_ms",
            "pnp_p50_ms",
            "lookup_p50_ms",
            "search_p50_ms",
        ] {
            let v = r[k].as_f64().unwrap();
            assert!(
                v >= 0.0 && v <= r["total_p50_ms"].as_f64().unwrap() * 10.0,
                "{k} {v}"
            );
        }
        let t = r["top1_off"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&t));
    }
    // A second run reuses the collections and indexes (no build step runs).
    let o = run();
    assert!(o.status.success());
    assert!(!String::from_utf8_lossy(&o.stderr).contains("$ viewdex build-index"));
}

#[test]
fn network_bench_measures_the_depth_net_in_batches_and_the_pose_net() {
    let dir = tempfile::tempdir().unwrap();
    let models = tiny_models(dir.path());
    let o = viewdex()
        .args(["bench", "--networks"])
        .arg("--model-dir")
        .arg(&models)
        .arg("--out")
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rows: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("networks.json")).unwrap()).unwrap();
    let rows = rows.as_array().unwrap();
    let depth: Vec<_> = rows.iter().filter(|r| r["network"] == "depth").collect();
    let pose: Vec<_> = rows.iter().filter(|r| r["network"] == "pose").collect();
    assert!(!depth.is_empty() && !pose.is_empty());
    assert!(depth.iter().any(|r| r["batch"] == 108));
    for r in rows {
        assert!(r["images_per_s"].as_f64().unwrap() > 0.0);
    }
}
