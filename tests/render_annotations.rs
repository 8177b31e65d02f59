//! `viewdex render --annotations`: every crop of a crop folder drawn again by
//! our renderer under the crop's own camera, checked against the depth images
//! `gen-queries` wrote for the bundled crops.

use std::path::{Path, PathBuf};

use viewdex::render::image_io;

use crate::support::run as viewdex;

fn text(o: &std::process::Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// The bundled crops' annotations with absolute image and depth paths, in `dir`.
fn annotations(dir: &Path, take: usize) -> PathBuf {
    let root = Path::new("fixtures/queries").canonicalize().unwrap();
    let lines: Vec<String> = std::fs::read_to_string(root.join("annotations.jsonl"))
        .unwrap()
        .lines()
        .take(take)
        .map(|l| {
            let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
            for k in ["image", "depth"] {
                let p = root.join(v[k].as_str().unwrap());
                v[k] = serde_json::Value::String(p.to_string_lossy().into_owned());
            }
            v.to_string()
        })
        .collect();
    let path = dir.join("annotations.jsonl");
    std::fs::write(&path, lines.join("\n") + "\n").unwrap();
    path
}

fn depth(path: &Path) -> Vec<f32> {
    image_io::read_depth_png(path).unwrap().0.data
}

/// (silhouette IoU, largest depth difference where both have the object).
fn agreement(a: &[f32], b: &[f32]) -> (f64, f32) {
    let (mut i, mut u, mut dz) = (0usize, 0usize, 0.0f32);
    for (&x, &y) in a.iter().zip(b) {
        if x > 0.0 || y > 0.0 {
            u += 1;
        }
        if x > 0.0 && y > 0.0 {
            i += 1;
            dz = dz.max((x - y).abs());
        }
    }
    (i as f64 / u.max(1) as f64, dz)
}

#[test]
fn turn_zero_redraws_each_crops_depth_and_a_full_turn_is_the_same() {
    let dir = tempfile::tempdir().unwrap();
    let ann = annotations(dir.path(), 12);
    let a = ann.to_str().unwrap();
    for (turn, out) in [("0", "t0"), ("360", "t360"), ("180", "t180")] {
        let o = dir.path().join(out);
        let r = viewdex(&[
            "render",
            "--annotations",
            a,
            "--object-turn",
            turn,
            "--size",
            "64",
            "--renderer",
            "cpu",
            "-o",
            o.to_str().unwrap(),
        ]);
        assert!(r.status.success(), "{}", text(&r));
        assert!(text(&r).contains("wrote 12 depth images"), "{}", text(&r));
    }
    let records: Vec<serde_json::Value> = std::fs::read_to_string(&ann)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let mut twins_differ = 0;
    for (i, rec) in records.iter().enumerate() {
        let name = format!("{i:06}.png");
        let truth = depth(Path::new(rec["depth"].as_str().unwrap()));
        let zero = depth(&dir.path().join("t0").join(&name));
        let (iou, dz) = agreement(&truth, &zero);
        assert!(iou > 0.995 && dz < 2e-3, "crop {i}: IoU {iou}, Δz {dz}");
        let full = depth(&dir.path().join("t360").join(&name));
        let (iou, dz) = agreement(&zero, &full);
        assert!(
            iou > 0.995 && dz < 2e-3,
            "crop {i}, 360°: IoU {iou}, Δz {dz}"
        );
        let twin = depth(&dir.path().join("t180").join(&name));
        let (iou, dz) = agreement(&zero, &twin);
        if iou < 0.99 || dz > 0.01 {
            twins_differ += 1;
        }
    }
    // Most bundled models are not symmetric under a half turn.
    assert!(twins_differ >= 8, "only {twins_differ} of 12 twins differ");
}

#[test]
fn broken_records_are_skipped_finished_ones_kept_and_bad_flags_refused() {
    let dir = tempfile::tempdir().unwrap();
    let ann = annotations(dir.path(), 4);
    let mut lines: Vec<String> = std::fs::read_to_string(&ann)
        .unwrap()
        .lines()
        .map(String::from)
        .collect();
    let mut missing: serde_json::Value = serde_json::from_str(&lines[1]).unwrap();
    missing["model_path"] = "no/such/model.obj".into();
    lines[1] = missing.to_string();
    lines[2] = "{not json".into();
    std::fs::write(&ann, lines.join("\n") + "\n").unwrap();
    let out = dir.path().join("out");
    let args = |extra: &[&str]| {
        let mut v = vec![
            "render",
            "--annotations",
            ann.to_str().unwrap(),
            "--renderer",
            "cpu",
            "--size",
            "64",
            "-o",
            out.to_str().unwrap(),
        ];
        v.extend_from_slice(extra);
        v.into_iter().map(String::from).collect::<Vec<_>>()
    };
    let run = |extra: &[&str]| {
        let a = args(extra);
        viewdex(&a.iter().map(String::as_str).collect::<Vec<_>>())
    };
    let r = run(&[]);
    let t = text(&r);
    assert!(r.status.success(), "{t}");
    assert!(t.contains("wrote 2 depth images"), "{t}");
    assert!(t.contains("2 skipped"), "{t}");
    assert!(t.contains("no/such/model.obj"), "{t}");
    assert!(t.contains(":3: skipped"), "{t}");
    assert!(out.join("000000.png").is_file() && out.join("000003.png").is_file());
    assert!(!out.join("000001.png").exists() && !out.join("000002.png").exists());
    // A second run keeps what the first finished.
    let r = run(&[]);
    let t = text(&r);
    assert!(
        t.contains("wrote 0 depth images") && t.contains("2 kept"),
        "{t}"
    );
    // Refused flags exit 2 with the reason.
    for (extra, want) in [
        (&["--object-turn", "nan"][..], "--object-turn"),
        (&["--size", "0"][..], "--size"),
        (&["--mode", "rgb"][..], "depth only"),
    ] {
        let r = run(extra);
        assert_eq!(r.status.code(), Some(2), "{}", text(&r));
        assert!(text(&r).contains(want), "{}", text(&r));
    }
    // --object-turn needs --annotations.
    let r = viewdex(&[
        "render",
        "x.obj",
        "--azimuth",
        "0",
        "--elevation",
        "0",
        "--object-turn",
        "1",
        "-o",
        "x.png",
    ]);
    assert_eq!(r.status.code(), Some(2), "{}", text(&r));
}
