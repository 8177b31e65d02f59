//! The README's quickstart, `viewdex demo`, with the shipped networks in
//! `fixtures/models`: it builds the fixture index, queries three bundled
//! crops (re-ranked, with overlays) and prints the evaluation tables. A
//! second run reuses the index.

use std::process::Command;

use crate::support::root;

#[test]
fn quickstart_demo_indexes_queries_and_evaluates_the_fixtures() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demo");
    let run = || {
        Command::new(env!("CARGO_BIN_EXE_viewdex"))
            .current_dir(root())
            .arg("demo")
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap()
    };
    let o = run();
    let err = String::from_utf8_lossy(&o.stderr);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{err}\n{text}");
    assert!(
        err.contains("$ viewdex build-index fixtures/shapenet"),
        "{err}"
    );
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("index/build-report.json")).unwrap())
            .unwrap();
    assert_eq!(report["models_indexed"], 72);
    assert_eq!(report["skipped"].as_array().unwrap().len(), 0);
    for i in 0..3 {
        let p = out.join(format!("overlay-{i}.png"));
        let img = viewdex::render::image_io::read_rgb_png(&p).unwrap();
        // 64 px crops are drawn 4× larger (overlays are at least 256 px).
        assert_eq!((img.width, img.height), (256, 256));
    }
    for row in [
        "| category-specific |",
        "| GT |",
        "| Pred |",
        "| Off |",
        "| Cano |",
        "| Rand |",
        "| Off+Sil |",
        "| mask IoU |",
    ] {
        assert!(text.contains(row), "{row} missing from\n{text}");
    }
    assert!(text.contains("online render"), "{text}");
    assert!(text.contains("silhouette IoU"), "{text}");
    // The shipped pose network on the 48 bundled crops (4 per category, so noisy):
    // 37° / 0.60 when it was shipped. Floors far above a broken pipeline's (a
    // random rotation is within 30° of the truth about 2 % of the time) catch a
    // bad export, preprocessing or PnP end to end.
    let row = text
        .lines()
        .find(|l| l.starts_with("| category-specific |"))
        .unwrap();
    let mean = row.trim_end_matches('|').rsplit('|').next().unwrap().trim();
    let (med, acc) = mean.split_once(" / ").unwrap();
    let (med, acc): (f64, f64) = (med.parse().unwrap(), acc.parse().unwrap());
    assert!(
        med < 60.0 && acc >= 0.4,
        "shipped pose net on fixtures/queries: {mean}"
    );
    let o = run();
    assert!(o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("reused"));
}
