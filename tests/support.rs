//! What the integration tests share: the repository root, the binary, and the
//! small fixture index and crop most CLI tests start from, so that a change
//! to a flag or a fixture is made once.

use std::path::Path;
use std::process::{Command, Output};

/// A fixture chair and car (ShapeNet layout) the CLI tests render crops of.
pub const CHAIR: &str = "fixtures/shapenet/03001627/2b9546f4582b6eab/models/model_normalized.obj";
pub const CAR: &str = "fixtures/shapenet/02958343/038d2cfa3249aab3/models/model_normalized.obj";
/// The untrained, fixed-seed test networks (32-d descriptors).
pub const TINY_DEPTH: &str = "tests/data/tiny_depth.onnx";
pub const TINY_POSE: &str = "tests/data/tiny_pose.onnx";

pub fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// The `viewdex` binary, run from the caller's directory.
pub fn viewdex() -> Command {
    Command::new(env!("CARGO_BIN_EXE_viewdex"))
}

/// `viewdex ARGS…` from the caller's directory, its output collected.
pub fn run(args: &[&str]) -> Output {
    viewdex().args(args).output().unwrap()
}

/// Fails the test with the command's stderr unless it succeeded.
pub fn assert_ok(o: &Output) {
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

/// Builds `out` from the fixture collection on `grid` for `categories` (the
/// CPU renderer and tract, so it runs anywhere), embedded by the test depth
/// network; `fixture_index_with` takes other flags in its place.
pub fn fixture_index(out: &Path, grid: &str, categories: &str) {
    let depth = root().join(TINY_DEPTH);
    fixture_index_with(
        out,
        grid,
        categories,
        &["--depth-model", depth.to_str().unwrap()],
    );
}

/// [`fixture_index`] with `extra` instead of the test depth network (e.g.
/// `--model-dir fixtures/models` for the shipped networks); run from the
/// repository root, so `extra` may hold paths relative to it.
pub fn fixture_index_with(out: &Path, grid: &str, categories: &str, extra: &[&str]) {
    let o = viewdex()
        .current_dir(root())
        .args(["build-index", "fixtures/shapenet", "-o"])
        .arg(out)
        .args(["--grid", grid, "--renderer", "cpu", "--backend", "tract"])
        .args(["--categories", categories])
        .args(extra)
        .output()
        .unwrap();
    assert_ok(&o);
}

/// An RGB crop of `model` (a path relative to the repository root) at
/// azimuth 30° and elevation 10°, `size` px, by the CPU renderer.
pub fn render_crop(model: &str, size: u32, out: &Path) {
    let o = viewdex()
        .arg("render")
        .arg(root().join(model))
        .args(["--azimuth", "30", "--elevation", "10", "--mode", "rgb"])
        .args(["--size", &size.to_string(), "--renderer", "cpu", "-o"])
        .arg(out)
        .output()
        .unwrap();
    assert_ok(&o);
}
