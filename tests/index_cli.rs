//! `viewdex info` and `viewdex verify` through the binary: output and exit codes.

use std::process::Command;
use viewdex::bench::{build_synthetic, synthetic_params, Mixture};
use viewdex::index::{Dtype, Metric};
use viewdex::search::HnswParams;

fn viewdex(args: &[&str]) -> (i32, String, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_viewdex"))
        .args(args)
        .output()
        .unwrap();
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stdout).into(),
        String::from_utf8_lossy(&o.stderr).into(),
    )
}

#[test]
fn info_and_verify_report_and_exit_codes() {
    let t = tempfile::tempdir().unwrap();
    let dir = t.path().join("idx");
    let mix = Mixture::new(16, 3, 0.3, 4);
    let hp = HnswParams {
        m: 4,
        ef_construction: 20,
        seed: 1,
    };
    build_synthetic(
        &dir,
        &mix,
        64,
        2,
        synthetic_params(16, 2, Dtype::F32, Metric::L2),
        Some(hp),
        32,
    )
    .unwrap();
    let d = dir.to_str().unwrap();

    let (code, out, _) = viewdex(&["info", d]);
    assert_eq!(code, 0);
    assert!(out.contains("models         64 (0 skipped)"), "{out}");
    assert!(out.contains("cat00") && out.contains("rows 0..32"), "{out}");
    let (code, out, _) = viewdex(&["info", d, "--json"]);
    assert_eq!(code, 0);
    let j: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(j["manifest"]["n_models"], 64);
    assert_eq!(j["n_shards"], 2);

    let (code, out, _) = viewdex(&["verify", d]);
    assert_eq!(code, 0, "{out}");
    assert!(out.contains("all checksums match"));

    // One flipped matrix byte: exit 1, the file and block are named.
    let s1 = dir.join("shard-00001.vdx");
    let mut b = std::fs::read(&s1).unwrap();
    b[128 + 100] ^= 1;
    std::fs::write(&s1, b).unwrap();
    let (code, out, _) = viewdex(&["verify", d]);
    assert_eq!(code, 1, "{out}");
    assert!(
        out.contains("shard-00001.vdx") && out.contains("block 0") && out.contains("matrix"),
        "{out}"
    );
    let (code, out, _) = viewdex(&["verify", d, "--json"]);
    assert_eq!(code, 1);
    let j: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(j["problems"].as_array().unwrap().len(), 1);

    // Not an index: exit 2 with a message naming the path.
    let (code, _, err) = viewdex(&["verify", t.path().to_str().unwrap()]);
    assert_eq!(code, 2);
    assert!(err.contains("MANIFEST.vdx"), "{err}");
    let (code, _, err) = viewdex(&["info", "/nonexistent/index"]);
    assert_eq!(code, 2);
    assert!(err.contains("/nonexistent/index"), "{err}");
}

#[test]
fn bench_runs_small_and_replots() {
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("b");
    let o = out.to_str().unwrap();
    let (code, stdout, err) = viewdex(&[
        "bench",
        "--sizes",
        "300,1000",
        "--dim",
        "16",
        "--queries",
        "20",
        "--ef",
        "16,64",
        "--m",
        "8",
        "--ef-construction",
        "40",
        "--dtype",
        "f32,f16,i8",
        "--out",
        o,
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(stdout.contains("read bandwidth"));
    let csv = std::fs::read_to_string(out.join("bench.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines[0], viewdex::bench::CSV_HEADER);
    // 2 sizes × (3 dtypes × 3 exact rows + 2 hnsw rows)
    assert_eq!(lines.len() - 1, 2 * (3 * 3 + 2), "{csv}");
    let rows = viewdex::bench::read_csvs(&[out.join("bench.csv")]).unwrap();
    let exact_f32 = rows
        .iter()
        .find(|r| r.method == "exact" && r.dtype == "f32")
        .unwrap();
    assert_eq!(exact_f32.recall10, 1.0);
    assert!(rows.iter().any(|r| r.method == "hnsw" && r.recall10 > 0.9));
    let svg = std::fs::read_to_string(out.join("latency.svg")).unwrap();
    assert!(
        svg.starts_with("<svg")
            && svg.contains("viewdex hnsw f32 (fastest ef with R@10 ≥ 0.95)")
            && svg.contains("bandwidth bound")
    );
    let ds: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("dataset.json")).unwrap()).unwrap();
    assert_eq!(ds["sizes"].as_array().unwrap().len(), 2);
    // --plot-only merges CSVs.
    let merged = t.path().join("m");
    let both = format!(
        "{},{}",
        out.join("bench.csv").display(),
        out.join("bench.csv").display()
    );
    let (code, _, err) = viewdex(&[
        "bench",
        "--plot-only",
        &both,
        "--out",
        merged.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(merged.join("latency.svg").exists());
    let (code, _, _) = viewdex(&["bench", "--dtype", "f64", "--out", o]);
    assert_eq!(code, 2);
}
