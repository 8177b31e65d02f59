//! `viewdex query` end to end: build an index of fixture models with the
//! untrained test depth network, query it with a rendered crop through the
//! untrained test pose network (both 32-d), check the answer's shape, the
//! category filter and the errors. Retrieval *accuracy* needs trained networks.

use std::path::Path;

use crate::support::{
    fixture_index, fixture_index_with, render_crop, root, viewdex, CHAIR, TINY_DEPTH, TINY_POSE,
};

#[test]
fn query_returns_k_models_of_the_asked_category_with_timings() {
    let dir = tempfile::tempdir().unwrap();
    let idx = dir.path().join("idx");
    fixture_index(&idx, "az=30,el=0:30:30", "chair,car,sofa");
    let img = dir.path().join("chair.png");
    render_crop(CHAIR, 64, &img);
    let q = |extra: &[&str]| {
        viewdex()
            .arg("query")
            .arg("-i")
            .arg(&idx)
            .arg(&img)
            .args(["--backend", "tract", "--json", "--pose-model"])
            .arg(root().join(TINY_POSE))
            .args(extra)
            .output()
            .unwrap()
    };
    let o = q(&["-k", "4", "--viewpoints", "2", "--category", "chair"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let res = v[0]["results"].as_array().unwrap();
    assert_eq!(res.len(), 4);
    assert!(res.iter().all(|r| r["category"] == "chair"));
    let d: Vec<f64> = res
        .iter()
        .map(|r| r["distance"].as_f64().unwrap())
        .collect();
    assert!(
        d.windows(2).all(|w| w[0] <= w[1]),
        "sorted by distance: {d:?}"
    );
    assert_eq!(v[0]["grid_viewpoints"].as_array().unwrap().len(), 2);
    assert!(v[0]["timings_ms"]["total_ms"].as_f64().unwrap() > 0.0);
    // Without a category: all 18 models are candidates.
    let o = q(&["-k", "18"]);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v[0]["results"].as_array().unwrap().len(), 18);
    // A category the index lacks, HNSW on an index without graphs, and
    // counts no machine could allocate for: clear errors, never an abort.
    for (extra, want) in [
        (&["--category", "bus"][..], "bus"),
        (&["--search", "hnsw"][..], "HNSW"),
        (&["-k", "1000000000000"][..], "1000000000000"),
        (&["--rerank", "1000000000000"][..], "1000000000000"),
        (&["--verify", "1000000000000"][..], "1000000000000"),
        (&["--mask-colour", "11"][..], "--mask-colour in [0, 10]"),
        (&["--mask-cut", "101"][..], "--mask-cut in [0, 100]"),
        (
            &["--mask-cut-iterations", "0"][..],
            "--mask-cut-iterations in [1, 10]",
        ),
    ] {
        let o = q(extra);
        assert_eq!(o.status.code(), Some(2));
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(want), "{err}");
    }
    // The shipped pose network's partner is not the depth network that embedded
    // this index: refused, naming both, instead of answering with noise.
    let o = viewdex()
        .current_dir(root())
        .arg("query")
        .arg("-i")
        .arg(&idx)
        .arg(&img)
        .args(["--backend", "tract", "--model-dir", "fixtures/models"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("another depth network"), "{err}");
    assert!(err.contains("fixtures/models/depth.onnx"), "{err}");
    // Naming the index's own network as the partner passes the check.
    let tiny = root().join(TINY_DEPTH);
    let o = q(&["--depth-model", tiny.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));

    // An index of the shipped depth network: the shipped pose network queries it,
    // re-ranking with its paired depth network, but not with another one.
    let shipped = dir.path().join("shipped");
    fixture_index_with(
        &shipped,
        "az=90,el=0:30:30",
        "chair",
        &["--model-dir", "fixtures/models"],
    );
    // The shipped networks on their chair index, the crop asked as a chair.
    let shipped_query = |extra: &[&str]| {
        viewdex()
            .current_dir(root())
            .arg("query")
            .arg("-i")
            .arg(&shipped)
            .arg(&img)
            .args(["--backend", "tract", "--category", "chair"])
            .args(extra)
            .output()
            .unwrap()
    };
    let rerank = |extra: &[&str]| shipped_query(&[&["--rerank", "2"], extra].concat());
    let o = rerank(&[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // --rerank-framing reaches the re-ranker: the crop's camera and the model's
    // own box frame the online renders differently, so their distances differ.
    let online = |framing: &str| -> Vec<f64> {
        let o = rerank(&["--json", "--rerank-framing", framing]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        v[0]["results"]
            .as_array()
            .unwrap()
            .iter()
            .filter_map(|h| h["rerank_distance"].as_f64())
            .collect()
    };
    let (fit, crop) = (online("fit"), online("crop"));
    assert_eq!((fit.len(), crop.len()), (2, 2)); // --rerank 2
    assert_ne!(fit, crop);
    // Render and compare: the shipped pose network's mask against the index's
    // silhouettes re-scores the candidates and refines the pose.
    let o = shipped_query(&["--json", "--verify", "3", "--refine", "-k", "3"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let res = v[0]["results"].as_array().unwrap();
    assert_eq!(res.len(), 3);
    let ious: Vec<f64> = res.iter().map(|r| r["iou"].as_f64().unwrap()).collect();
    assert!(ious.iter().all(|i| (0.0..=1.0).contains(i)), "{ious:?}");
    let scores: Vec<f64> = res
        .iter()
        .map(|r| r["verify_score"].as_f64().unwrap())
        .collect();
    assert!(
        scores.windows(2).all(|w| w[0] >= w[1]),
        "best score first: {scores:?}"
    );
    let refined = &v[0]["refined"];
    assert!(refined["renders"].as_u64().unwrap() > 0, "{refined}");
    assert!(refined["iou"].as_f64().unwrap() >= refined["predicted_iou"].as_f64().unwrap());
    assert!(v[0]["mask_area"].as_u64().unwrap() > 0);
    // --mirror-mask: the same candidates and pose, another mask (the mean with
    // the mirrored crop's), so other IoUs.
    let o = shipped_query(&["--json", "--verify", "3", "-k", "3", "--mirror-mask"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let m: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(m[0]["estimate"], v[0]["estimate"]);
    let ious_of = |r: &serde_json::Value| -> Vec<(String, f64)> {
        let mut v: Vec<(String, f64)> = r[0]["results"]
            .as_array()
            .unwrap()
            .iter()
            .map(|h| {
                (
                    h["model_id"].as_str().unwrap().to_string(),
                    h["iou"].as_f64().unwrap(),
                )
            })
            .collect();
        v.sort_by(|a, b| a.0.cmp(&b.0));
        v
    };
    assert_ne!(ious_of(&m), ious_of(&v), "another mask, other IoUs");
    // --mask-colour 0: the network's mask without the crop's colours (the
    // default weighs them 1), again the same pose and another mask.
    let o = shipped_query(&["--json", "--verify", "3", "-k", "3", "--mask-colour", "0"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let c: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(c[0]["estimate"], v[0]["estimate"]);
    assert_ne!(ious_of(&c), ious_of(&v), "another mask, other IoUs");
    // --reverify: the candidates verified again around the refined pose,
    // still best score first, the refined pose unchanged.
    let o = shipped_query(&[
        "--json",
        "--verify",
        "3",
        "--refine",
        "--reverify",
        "-k",
        "3",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let w: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let again: Vec<f64> = w[0]["results"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["verify_score"].as_f64().unwrap())
        .collect();
    assert_eq!(again.len(), 3);
    assert!(again.windows(2).all(|p| p[0] >= p[1]), "{again:?}");
    assert_eq!(w[0]["refined"]["rotation"], v[0]["refined"]["rotation"]);
    // eval with --refine on the same index: the refined row, the refinement
    // per query and the Ref+Sil setup, counted like the others.
    let crops = dir.path().join("crops");
    let o = viewdex()
        .arg("gen-queries")
        .arg(root().join("fixtures/shapenet"))
        .arg(&crops)
        .args([
            "--count",
            "4",
            "--seed",
            "3",
            "--categories",
            "chair",
            "--split",
            "test",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // eval with tract on the shipped index and these crops, one JSON line per query to `rows`.
    let eval_crops = |args: &[&str], rows: &Path| {
        viewdex()
            .current_dir(root())
            .arg("eval")
            .arg("-i")
            .arg(&shipped)
            .arg("--queries")
            .arg(crops.join("annotations.jsonl"))
            .args(["--backend", "tract"])
            .args(args)
            .arg("--per-query")
            .arg(rows)
            .output()
            .unwrap()
    };
    let rows_path = dir.path().join("rows.jsonl");
    let o = eval_crops(
        &["--json", "--refine", "--setups", "off,off-sil,ref-sil"],
        &rows_path,
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(
        j["pose_refined_sym"]["mean"]["med_err_deg"]
            .as_f64()
            .is_some(),
        "{j}"
    );
    let ref_sil = j["mean_crops"]["top1"]["Ref+Sil"].as_f64().unwrap();
    let rows = crate::read_jsonl(&rows_path);
    assert_eq!(rows.len(), 4);
    let hits = rows
        .iter()
        .filter(|r| r["top1"]["Ref+Sil"] == r["model_id"])
        .count();
    assert!(
        (ref_sil - hits as f64 / 4.0).abs() < 1e-9,
        "{ref_sil} vs {hits}/4"
    );
    for r in &rows {
        assert!(r["refined"]["renders"].as_u64().unwrap() > 0, "{r}");
        assert!(r["refined_model_id"].is_string(), "{r}");
        assert!(r["refine_ms"].as_f64().is_some_and(|ms| ms >= 0.0), "{r}");
        let (net, refined) = (r["err_sym_deg"].as_f64(), r["refined_err_sym_deg"].as_f64());
        assert!(net.is_some() && refined.is_some(), "{r}");
        if r["refined"]["moved"] == false {
            assert_eq!(
                net, refined,
                "an unmoved refinement keeps the network's pose: {r}"
            );
        }
        // A front–back flip is more than 150° off.
        for (flag, err) in [("half_turn", net), ("refined_half_turn", refined)] {
            let flip = r[flag].as_bool().unwrap_or_else(|| panic!("{flag}: {r}"));
            assert!(!flip || err.unwrap() > 150.0, "{r}");
        }
    }
    // The report's share of flips is the rows' own.
    let flips = |flag: &str| rows.iter().filter(|r| r[flag] == true).count() as f64 / 4.0;
    assert_eq!(
        j["mean_crops"]["half_turns"].as_f64(),
        Some(flips("half_turn"))
    );
    assert_eq!(
        j["mean_crops"]["half_turns_refined"].as_f64(),
        Some(flips("refined_half_turn"))
    );
    // The front–back split counts each refined row on the side its own flag
    // says, with that row's flip; the flag is the two IoUs' margin.
    let fb = &j["front_back"];
    let margin = fb["margin"].as_f64().unwrap();
    let (mut crops, mut half) = ([0u64; 2], [0u64; 2]);
    for r in &rows {
        let f = &r["refined"];
        let (p, h) = (
            f["pose_grid_iou"].as_f64(),
            f["half_turn_grid_iou"].as_f64(),
        );
        let (p, h) = (p.unwrap(), h.unwrap());
        assert!((0.0..=1.0).contains(&p) && (0.0..=1.0).contains(&h), "{r}");
        let unsure = f["front_back_unsure"].as_bool().unwrap();
        assert_eq!(unsure, ((p as f32) - (h as f32)) < margin as f32, "{r}");
        crops[unsure as usize] += 1;
        half[unsure as usize] += (r["refined_half_turn"] == true) as u64;
    }
    assert_eq!(fb["sure_crops"].as_u64(), Some(crops[0]), "{fb}");
    assert_eq!(fb["unsure_crops"].as_u64(), Some(crops[1]), "{fb}");
    assert_eq!(fb["sure_half_turns"].as_u64(), Some(half[0]), "{fb}");
    assert_eq!(fb["unsure_half_turns"].as_u64(), Some(half[1]), "{fb}");
    // --true-mask (a diagnostic): the crops' true silhouettes serve
    // verification and refinement, so the refined views fit the mask they
    // were chosen by better than the network's masks are fitted; the mask IoU
    // reported stays the network's.
    let true_rows = dir.path().join("rows-true.jsonl");
    let o = eval_crops(
        &["--refine", "--true-mask", "--setups", "off,off-sil"],
        &true_rows,
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // The tables say so; the JSON report of an ordinary run has no such key.
    assert!(String::from_utf8_lossy(&o.stdout).contains("true silhouette (--true-mask"));
    assert!(j.get("true_mask").is_none(), "{j}");
    let truth = crate::read_jsonl(&true_rows);
    assert_eq!(truth.len(), rows.len());
    let mean_iou = |rs: &[serde_json::Value]| {
        rs.iter()
            .map(|r| r["refined"]["iou"].as_f64().unwrap())
            .sum::<f64>()
            / rs.len() as f64
    };
    for (a, b) in rows.iter().zip(&truth) {
        assert_eq!(a["mask_iou"], b["mask_iou"], "{a} / {b}");
    }
    assert!(
        mean_iou(&truth) > mean_iou(&rows),
        "{} vs {}",
        mean_iou(&truth),
        mean_iou(&rows)
    );
    // The tiny test network has no mask output: --verify says so.
    let o = q(&["--verify", "3", "--depth-model", tiny.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("no mask output"), "{err}");
    // The library refuses the same pairing, not only the CLI: the shipped pose
    // network against the tiny network's index, then against its own.
    let pose = viewdex::pose::estimate::PoseNet::load(
        &root().join("fixtures/models/pose.onnx"),
        viewdex::embed::BackendChoice::Tract,
        1,
    )
    .unwrap();
    let open = |p: &Path| viewdex::index::Index::open(p).unwrap();
    let err = viewdex::query::check_pairing(&pose, &open(&idx)).unwrap_err();
    assert_eq!(err.index, idx);
    assert!(err.partner.ends_with("fixtures/models/depth.onnx"), "{err}");
    assert!(err.to_string().contains("another depth network"), "{err}");
    viewdex::query::check_pairing(&pose, &open(&shipped)).unwrap();
    let o = rerank(&["--depth-model", tiny.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("is not the depth network paired with"),
        "{err}"
    );
}
