//! `viewdex eval` end to end on generated queries of fixture models with the
//! untrained test networks: the tables' shape and bounds, not accuracy.
//! Dining tables are among the categories for their symmetric models (order
//! 2 and 4 about the up axis).

use std::path::Path;

use crate::support::{fixture_index, root, viewdex, TINY_DEPTH, TINY_POSE};

#[test]
fn eval_reports_pose_and_top1_tables() {
    let dir = tempfile::tempdir().unwrap();
    let idx = dir.path().join("idx");
    let cats = "chair,car,diningtable";
    fixture_index(&idx, "az=30,el=0:30:30", cats);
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
            .arg(root().join(TINY_POSE))
            .args(extra)
            .output()
            .unwrap()
    };
    let tiny_depth = root().join(TINY_DEPTH);
    let o = eval(&["--json", "--depth-model", tiny_depth.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(r["queries"], 12);
    let names = ["chair", "car", "diningtable"];
    for t in [
        "pose_specific",
        "pose_agnostic",
        "pose_specific_sym",
        "pose_agnostic_sym",
    ] {
        for c in ["chair", "car", "diningtable", "mean"] {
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
    check_test_set_fields(&r, &idx, &names);
    // Without the annotations' `symmetry` the orders are found by rendering
    // the index's meshes, and agree with gen-queries'; a model the index
    // lacks falls back to none and is counted.
    let text = std::fs::read_to_string(q.join("annotations.jsonl")).unwrap();
    let mut lines: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let mut want = r["symmetry"]["orders"].clone();
    let gone = &lines[0];
    let (cat, order) = (
        gone["category"].as_str().unwrap().to_string(),
        gone["symmetry"].to_string(),
    );
    let n = want[&cat][&order].as_u64().unwrap();
    if n == 1 {
        want[&cat].as_object_mut().unwrap().remove(&order);
    } else {
        want[&cat][&order] = serde_json::json!(n - 1);
    }
    let ones = want[&cat]["1"].as_u64().unwrap_or(0);
    want[&cat]["1"] = serde_json::json!(ones + 1);
    lines[0]["model_id"] = serde_json::json!("not-in-index");
    for l in &mut lines {
        l.as_object_mut().unwrap().remove("symmetry");
    }
    let plain = q.join("no-symmetry.jsonl");
    let body: Vec<String> = lines.iter().map(|v| v.to_string()).collect();
    std::fs::write(&plain, body.join("\n") + "\n").unwrap();
    let o = viewdex()
        .arg("eval")
        .arg("-i")
        .arg(&idx)
        .arg("--queries")
        .arg(&plain)
        .args([
            "--backend",
            "tract",
            "--setups",
            "off",
            "--json",
            "--pose-model",
        ])
        .arg(root().join(TINY_POSE))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let d: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let sym = &d["symmetry"];
    assert_eq!(sym["annotated"], 0, "{sym}");
    assert_eq!(sym["detected"], 11, "{sym}");
    assert_eq!(sym["unknown"], 1, "{sym}");
    assert_eq!(sym["unknown_models"], serde_json::json!(["not-in-index"]));
    assert_eq!(sym["orders"], want, "detected against annotated orders");
    check_test_set_fields(&d, &idx, &names);
    let o = eval(&["--json", "--setups", "off", "--viewpoints", "3"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(r["off_viewpoints"], 3);
    assert!(r["top1"]["Off"]["mean"].as_f64().is_some());
    // Markdown tables by default; --json-out writes the JSON of the same run beside them.
    let json_out = dir.path().join("report.json");
    let o = eval(&[
        "--setups",
        "gt,cano",
        "--json-out",
        json_out.to_str().unwrap(),
    ]);
    let text = String::from_utf8_lossy(&o.stdout);
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json_out).unwrap()).unwrap();
    assert_eq!(j["queries"], 12);
    assert!(j["top1"]["GT"]["mean"].as_f64().is_some() && j["top1"].get("Off").is_none());
    assert!(!json_out.with_extension("json.tmp").exists());
    assert!(
        text.contains("| category-specific |")
            && text.contains("| category-specific, symmetry-aware |")
            && text.contains("| test models | 6 | 6 | 6 |")
            && text.contains("| Top-1 by chance | 0.17 |")
            && text.contains("mean (crops): weighted by crops")
            && text.contains("| GT |")
            && text.contains("| Cano |"),
        "{text}"
    );
    assert!(!text.contains("| Off |"));
    // --per-query: one JSON line per query, in file order, with its errors
    // and each setup's top model.
    let rows_path = dir.path().join("rows.jsonl");
    let o = eval(&[
        "--setups",
        "gt,off",
        "--per-query",
        rows_path.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rows = crate::read_jsonl(&rows_path);
    assert_eq!(rows.len(), 12);
    for (i, r) in rows.iter().enumerate() {
        assert_eq!(r["line"], i + 1, "{r}");
        // The untrained network's PnP may fail: then no error and no top model.
        match (r["err_deg"].as_f64(), r["err_sym_deg"].as_f64()) {
            (Some(raw), Some(sym)) => {
                assert!((0.0..=180.0).contains(&raw) && sym <= raw + 1e-9, "{r}");
                assert!(
                    r["top1"]["GT"].is_string() && r["top1"]["Off"].is_string(),
                    "{r}"
                );
            }
            (None, None) => assert!(r["top1"].as_object().unwrap().is_empty(), "{r}"),
            _ => panic!("raw and symmetry-aware errors come together: {r}"),
        }
        assert!(r["refined"].is_null(), "no --refine: {r}");
        // Each query's own network time; no refinement, no refinement time.
        assert!(r["network_ms"].as_f64().is_some_and(|ms| ms >= 0.0), "{r}");
        assert!(r["refine_ms"].is_null(), "{r}");
    }
    // The per-query rows agree with the report: Off's hits counted from them.
    let hits = rows
        .iter()
        .filter(|r| r["top1"]["Off"] == r["model_id"])
        .count();
    let j: serde_json::Value =
        serde_json::from_slice(&eval(&["--json", "--setups", "gt,off"]).stdout).unwrap();
    let pooled = j["mean_crops"]["top1"]["Off"].as_f64().unwrap();
    assert!(
        (pooled - hits as f64 / 12.0).abs() < 1e-9,
        "{pooled} vs {hits}/12"
    );
    // Ref+Sil verifies around the refined pose: without --refine it is refused.
    let o = eval(&["--setups", "off,ref-sil"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("needs --refine"));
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
        .arg(root().join(TINY_POSE))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("bad-camera.jsonl") && e.contains("line 2") && e.contains("fx"),
        "{e}"
    );
}

/// The test-set fields of an eval report `r` of index `idx` on crops of
/// `cats`: counts, chance, symmetry-aware errors no worse than the raw ones,
/// crop-weighted means.
fn check_test_set_fields(r: &serde_json::Value, idx: &Path, cats: &[&str]) {
    let o = viewdex()
        .arg("info")
        .arg(idx)
        .arg("--json")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let info: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let mut crops = 0;
    for c in info["categories"].as_array().unwrap() {
        let name = c["name"].as_str().unwrap();
        let size = c["end"].as_u64().unwrap() - c["start"].as_u64().unwrap();
        assert!(cats.contains(&name), "{name}");
        assert_eq!(r["models_per_category"][name], size, "{name}");
        let chance = r["chance_top1"][name].as_f64().unwrap();
        assert!(
            (chance - 1.0 / size as f64).abs() < 1e-12,
            "{name}: {chance}"
        );
        let n = r["pose_specific"][name]["n"].as_u64().unwrap();
        let per_order: u64 = r["symmetry"]["orders"][name]
            .as_object()
            .unwrap()
            .values()
            .map(|v| v.as_u64().unwrap())
            .sum();
        assert_eq!(per_order, n, "{name}: crops per symmetry order");
        crops += n;
    }
    assert_eq!(r["queries"], crops);
    let m = &r["mean_crops"];
    for (raw, sym) in [
        ("pose_specific", "pose_specific_sym"),
        ("pose_agnostic", "pose_agnostic_sym"),
    ] {
        let f = |t: &str, c: &str, k: &str| r[t][c][k].as_f64().unwrap();
        for c in cats.iter().copied().chain(["mean"]) {
            assert!(
                f(sym, c, "med_err_deg") <= f(raw, c, "med_err_deg")
                    && f(sym, c, "acc_pi_6") >= f(raw, c, "acc_pi_6"),
                "{c}: {} against {}",
                r[sym][c],
                r[raw][c]
            );
        }
        // Crop-weighted: with equal crops per category, the plain mean.
        for k in ["med_err_deg", "acc_pi_6"] {
            for t in [raw, sym] {
                let w = m[t][k].as_f64().unwrap();
                assert!((w - f(t, "mean", k)).abs() < 1e-9, "{t} {k}: {w}");
            }
        }
        assert_eq!(m[raw]["n"], crops);
    }
    for (s, v) in r["top1"].as_object().unwrap() {
        let w = m["top1"][s].as_f64().unwrap();
        assert!((w - v["mean"].as_f64().unwrap()).abs() < 1e-9, "{s}: {w}");
    }
    let c = m["chance_top1"].as_f64().unwrap();
    assert!((c - r["chance_top1"]["mean"].as_f64().unwrap()).abs() < 1e-12);
}
