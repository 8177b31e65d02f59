//! `tools/ray_build.py` on a local Ray cluster (this machine only): the
//! fixture collection built as N partitions by Ray tasks and merged answers a
//! query exactly as a one-machine build does; a partition whose first attempt
//! fails is retried with `--resume` (nothing redone) and, with `--copy-back`,
//! comes back to the driver as a tar.
//!
//! Needs a Python with `ray` (tools/requirements-ray.txt): `VIEWDEX_RAY_PYTHON`
//! names it. Without it the tests say SKIP, unless `VIEWDEX_REQUIRE_RAY=1`
//! (CI, `.ci/run`), where a missing Ray is a failure.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use crate::support::{self, root};

/// The build flags of `tests/query_cli.rs`: 18 models on a 2×12 grid with
/// the untrained 32-d test network, seconds on the CPU.
const BUILD_FLAGS: &[&str] = &[
    "--grid",
    "az=30,el=0:30:30",
    "--renderer",
    "cpu",
    "--backend",
    "tract",
    "--categories",
    "chair,car,sofa",
];

fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_viewdex")
}

/// `VIEWDEX_RAY_PYTHON`, or None (SKIP) when it is unset; with
/// `VIEWDEX_REQUIRE_RAY=1` its absence, or a Python without `ray`, fails.
fn ray_python(test: &str) -> Option<String> {
    let require = std::env::var("VIEWDEX_REQUIRE_RAY").is_ok_and(|v| v == "1");
    let Ok(py) = std::env::var("VIEWDEX_RAY_PYTHON") else {
        assert!(
            !require,
            "VIEWDEX_REQUIRE_RAY=1 but VIEWDEX_RAY_PYTHON is unset"
        );
        eprintln!("SKIP {test}: VIEWDEX_RAY_PYTHON is unset (a Python with ray, tools/requirements-ray.txt)");
        return None;
    };
    let ok = Command::new(&py)
        .args(["-c", "import ray"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !ok {
        assert!(!require, "VIEWDEX_REQUIRE_RAY=1 but {py} cannot import ray");
        eprintln!("SKIP {test}: {py} cannot import ray");
        return None;
    }
    Some(py)
}

fn depth_model() -> PathBuf {
    root().join(support::TINY_DEPTH)
}

fn check(o: &Output, what: &str) {
    assert!(
        o.status.success(),
        "{what}: {:?}\nstdout:\n{}\nstderr:\n{}",
        o.status,
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
}

/// `python tools/ray_build.py fixtures/shapenet -o OUT ARGS -- BUILD_FLAGS`.
fn ray_build(py: &str, viewdex: &Path, out: &Path, args: &[&str]) -> Output {
    Command::new(py)
        .current_dir(root())
        .arg("tools/ray_build.py")
        .arg("fixtures/shapenet")
        .arg("-o")
        .arg(out)
        .arg("--viewdex")
        .arg(viewdex)
        .args(["--num-cpus", "2"])
        .args(args)
        .arg("--")
        .args(BUILD_FLAGS)
        .arg("--depth-model")
        .arg(depth_model())
        .env_remove("RAY_ADDRESS")
        .output()
        .unwrap()
}

/// The same build on one machine, in one go.
fn one_machine_build(out: &Path) {
    let o = Command::new(bin())
        .current_dir(root())
        .arg("build-index")
        .arg("fixtures/shapenet")
        .arg("-o")
        .arg(out)
        .args(BUILD_FLAGS)
        .arg("--depth-model")
        .arg(depth_model())
        .output()
        .unwrap();
    check(&o, "one-machine build-index");
}

fn info(index: &Path) -> serde_json::Value {
    let o = Command::new(bin())
        .arg("info")
        .arg(index)
        .arg("--json")
        .output()
        .unwrap();
    check(&o, "viewdex info --json");
    serde_json::from_slice(&o.stdout).unwrap()
}

fn n_models(index: &Path) -> u64 {
    info(index)["n_models"].as_u64().unwrap()
}

/// A rendered chair crop, as the CLI tests query with.
fn chair_crop(dir: &Path) -> PathBuf {
    let img = dir.join("chair.png");
    support::render_crop(support::CHAIR, 64, &img);
    img
}

/// The top models (id, distance) that `viewdex query` answers on `index`.
fn top_models(index: &Path, img: &Path) -> Vec<(String, f64)> {
    let o = Command::new(bin())
        .arg("query")
        .arg("-i")
        .arg(index)
        .arg(img)
        .args([
            "--backend",
            "tract",
            "--json",
            "-k",
            "8",
            "--viewpoints",
            "2",
        ])
        .arg("--pose-model")
        .arg(root().join(support::TINY_POSE))
        .output()
        .unwrap();
    check(&o, "viewdex query");
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    v[0]["results"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| {
            (
                r["model_id"].as_str().unwrap().to_string(),
                r["distance"].as_f64().unwrap(),
            )
        })
        .collect()
}

fn assert_same_answers(merged: &[(String, f64)], one: &[(String, f64)]) {
    assert_eq!(merged.len(), one.len(), "{merged:?} vs {one:?}");
    for (m, o) in merged.iter().zip(one) {
        assert_eq!(m.0, o.0, "merged {merged:?}\none machine {one:?}");
        assert!(
            (m.1 - o.1).abs() <= 1e-6 * o.1.abs().max(1.0),
            "merged {merged:?}\none machine {one:?}"
        );
    }
}

#[test]
fn three_partitions_on_a_local_ray_cluster_answer_like_a_one_machine_build() {
    let Some(py) = ray_python("ray_build three partitions") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let merged = dir.path().join("merged");
    let o = ray_build(&py, Path::new(bin()), &merged, &["-n", "3"]);
    check(&o, "tools/ray_build.py -n 3");
    let stdout = String::from_utf8_lossy(&o.stdout);
    for i in 0..3 {
        assert!(
            stdout.contains(&format!("partition {i}/3 done")),
            "{stdout}"
        );
    }
    assert!(stdout.contains("3/3 done"), "{stdout}");

    // Every partition is a complete index of its own; together they hold
    // every model once.
    let parts: Vec<PathBuf> = (0..3)
        .map(|i| dir.path().join(format!("merged.parts/part-{i}-of-3")))
        .collect();
    let per_part: Vec<u64> = parts.iter().map(|p| n_models(p)).collect();
    let one = dir.path().join("one");
    one_machine_build(&one);
    assert_eq!(per_part.iter().sum::<u64>(), n_models(&one), "{per_part:?}");
    assert_eq!(n_models(&merged), n_models(&one));

    let o = Command::new(bin())
        .arg("verify")
        .arg(&merged)
        .output()
        .unwrap();
    check(&o, "viewdex verify of the merged index");

    let img = chair_crop(dir.path());
    let a = top_models(&merged, &img);
    let b = top_models(&one, &img);
    assert_eq!(b.len(), 8);
    assert_same_answers(&a, &b);
}

#[test]
fn a_failed_partition_is_retried_with_resume_and_copied_back() {
    let Some(py) = ray_python("ray_build retry and copy-back") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    // A viewdex whose first build of each partition stops after one model
    // (a resumable partial build) and exits 3; with --resume it builds.
    let wrapper = dir.path().join("flaky-viewdex");
    std::fs::write(
        &wrapper,
        format!(
            "#!/bin/sh\n\
             case \" $* \" in *\" --resume \"*) exec '{bin}' \"$@\";; esac\n\
             if [ \"$1\" = build-index ]; then\n\
             \x20 '{bin}' \"$@\" --stop-after 1 >/dev/null || exit\n\
             \x20 echo 'flaky-viewdex: first attempt stopped on purpose' >&2\n\
             \x20 exit 3\n\
             fi\n\
             exec '{bin}' \"$@\"\n",
            bin = bin()
        ),
    )
    .unwrap();
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&wrapper, std::fs::Permissions::from_mode(0o755)).unwrap();
    }
    let merged = dir.path().join("merged");
    let work = dir.path().join("work");
    let o = ray_build(
        &py,
        &wrapper,
        &merged,
        &[
            "-n",
            "2",
            "--copy-back",
            "--retries",
            "1",
            "--work",
            work.to_str().unwrap(),
        ],
    );
    check(&o, "tools/ray_build.py with a flaky viewdex");
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("2/2 done"), "{stdout}");
    let mut resumed = 0;
    let mut total = 0;
    for i in 0..2 {
        let part = work.join(format!("part-{i}-of-2"));
        let report: serde_json::Value =
            serde_json::from_slice(&std::fs::read(part.join("build-report.json")).unwrap())
                .unwrap();
        assert_eq!(report["complete"], true, "{report}");
        resumed += report["models_resumed"].as_u64().unwrap();
        total += n_models(&part);
    }
    assert!(resumed >= 1, "the retries resumed nothing");
    assert!(stdout.contains("2 attempts"), "{stdout}");
    assert_eq!(n_models(&merged), total);
    let o = Command::new(bin())
        .arg("verify")
        .arg(&merged)
        .output()
        .unwrap();
    check(&o, "viewdex verify of the merged index");
}

#[test]
fn a_partition_that_keeps_failing_fails_the_run_with_its_stderr() {
    let Some(py) = ray_python("ray_build failure") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let merged = dir.path().join("merged");
    let missing = dir.path().join("no-such-depth.onnx");
    let o = Command::new(&py)
        .current_dir(root())
        .arg("tools/ray_build.py")
        .arg("fixtures/shapenet")
        .arg("-o")
        .arg(&merged)
        .arg("--viewdex")
        .arg(bin())
        .args(["--num-cpus", "2", "-n", "2", "--retries", "0", "--"])
        .args(BUILD_FLAGS)
        .arg("--depth-model")
        .arg(&missing)
        .env_remove("RAY_ADDRESS")
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1), "{o:?}");
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(stdout.contains("FAILED after 1 attempt(s)"), "{stdout}");
    assert!(stdout.contains("no-such-depth.onnx"), "{stdout}");
    assert!(stderr.contains("2 of 2 partition(s) failed"), "{stderr}");
    assert!(!merged.exists());
}
