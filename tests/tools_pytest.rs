//! The training and export tools' own tests (`tools/tests`, pytest), run by
//! `cargo test` so that CI checks the Python side that makes the shipped
//! networks as well as the Rust side that reads them.
//!
//! Needs a Python with tools/requirements-train.txt (PyTorch, ONNX, ONNX
//! Runtime, pytest): `VIEWDEX_TRAIN_PYTHON` names it. Without it the test
//! says SKIP, unless `VIEWDEX_REQUIRE_TRAIN=1` (CI, `.ci/run`), where a
//! missing or incomplete Python is a failure.

use std::process::Command;

#[test]
fn the_training_tools_pass_their_own_tests() {
    let require = std::env::var("VIEWDEX_REQUIRE_TRAIN").is_ok_and(|v| v == "1");
    let Ok(py) = std::env::var("VIEWDEX_TRAIN_PYTHON") else {
        assert!(
            !require,
            "VIEWDEX_REQUIRE_TRAIN=1 but VIEWDEX_TRAIN_PYTHON is unset"
        );
        eprintln!(
            "SKIP tools/tests: VIEWDEX_TRAIN_PYTHON is unset (a Python with tools/requirements-train.txt)"
        );
        return;
    };
    let has = Command::new(&py)
        .args(["-c", "import torch, onnx, onnxruntime, pytest"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !has {
        assert!(
            !require,
            "VIEWDEX_REQUIRE_TRAIN=1 but {py} cannot import torch, onnx, onnxruntime and pytest"
        );
        eprintln!("SKIP tools/tests: {py} lacks torch, onnx, onnxruntime or pytest");
        return;
    }
    let o = Command::new(&py)
        .args([
            "-m",
            "pytest",
            "-q",
            "-p",
            "no:cacheprovider",
            "tools/tests",
        ])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .env("PYTHONDONTWRITEBYTECODE", "1")
        .output()
        .expect("running pytest");
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "pytest tools/tests failed:\n{out}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    // A run that collected nothing exits 5, but say what ran all the same.
    let summary = out.lines().last().unwrap_or_default();
    assert!(summary.contains(" passed"), "{out}");
    eprintln!("tools/tests: {summary}");
}
