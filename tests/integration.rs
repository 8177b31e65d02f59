//! viewdex's integration tests, linked into one test binary.
//!
//! Each module was once a binary of its own. One binary links once instead of
//! 30 times (each link pulls in wgpu, tract and ort), which saves minutes and
//! gigabytes of disk in CI, and `cargo test` now reports every failing test
//! rather than stopping at the first failing binary. Run one file's tests with
//! a filter: `cargo test --test integration render_cpu::`.

mod render_cpu_common;
mod support;

/// Silences Mesa's device-select layer (a harmless warning on lavapipe) for
/// the GPU tests. Set once, and only when the caller has not set it: other
/// test threads may be reading the environment from C code meanwhile.
pub fn quiet_device_select() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        if std::env::var_os("NODEVICE_SELECT").is_none() {
            std::env::set_var("NODEVICE_SELECT", "1");
        }
    });
}

/// The JSON values of a JSON-lines file (`eval --per-query`), one a line.
pub fn read_jsonl(path: &std::path::Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

mod bench_cli;
mod blender_crops;
mod build_index;
mod camera_grid;
mod camera_pascal;
mod demo;
mod embed_golden;
mod eval_cli;
mod fuzz_regressions;
mod gen_queries;
mod index_cli;
mod index_format;
mod index_golden;
mod index_hostile;
mod index_resume;
mod install;
mod mesh_hostile;
mod mesh_load;
mod mesh_problems;
mod photo_input;
mod pnp_opencv;
mod pose_cli;
mod procgen;
mod query_cli;
mod ray_build;
mod render_agree;
mod render_annotations;
mod render_cpu;
mod render_cpu_cli;
mod render_cpu_framing;
mod render_cpu_rgb;
mod render_gpu;
mod rerank;
mod scan_dataset;
mod scan_real;
mod search_exact;
mod search_hnsw;
mod segments;
mod serve;
mod shipped_models;
mod tools_pytest;
mod verify;

/// With `autotests = false`, a new file in `tests/` runs only once it is
/// declared above: this fails until it is.
#[test]
fn every_test_file_is_a_module_of_this_binary() {
    let root = include_str!("integration.rs");
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests");
    let mut missing = Vec::new();
    for entry in std::fs::read_dir(&dir).unwrap() {
        let name = entry.unwrap().file_name().into_string().unwrap();
        let Some(stem) = name.strip_suffix(".rs") else {
            continue;
        };
        if stem != "integration" && !root.contains(&format!("\nmod {stem};\n")) {
            missing.push(name);
        }
    }
    assert!(
        missing.is_empty(),
        "files in tests/ not declared in tests/integration.rs: {missing:?}"
    );
}
