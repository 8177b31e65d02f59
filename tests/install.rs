//! An installed viewdex (the binary copied anywhere, as `cargo install` or a
//! release download leaves it) run away from the repository, with no
//! `--model-dir`: it builds an index and answers `query` with the shipped
//! networks built into it, exactly as the repository's own files answer,
//! and says where it looked when a named folder lacks a network.

use std::path::PathBuf;
use std::process::{Command, Output};

use crate::support::{root, TINY_DEPTH};

/// The binary copied into `bin/` of a temporary folder, run from `work/`
/// of it, with its cache in `cache/` of it (`XDG_CACHE_HOME`).
struct Installed {
    tmp: tempfile::TempDir,
}

impl Installed {
    fn new() -> Self {
        let tmp = tempfile::tempdir().unwrap();
        assert!(
            !tmp.path().starts_with(root()),
            "the temporary folder must be outside the repository"
        );
        for d in ["bin", "work", "cache"] {
            std::fs::create_dir(tmp.path().join(d)).unwrap();
        }
        let bin = tmp.path().join("bin/viewdex");
        std::fs::copy(env!("CARGO_BIN_EXE_viewdex"), &bin).unwrap();
        Installed { tmp }
    }

    fn path(&self, p: &str) -> PathBuf {
        self.tmp.path().join(p)
    }

    fn viewdex(&self) -> Command {
        let mut c = Command::new(self.path("bin/viewdex"));
        c.current_dir(self.path("work"))
            .env_remove("VIEWDEX_MODEL_DIR")
            .env("XDG_CACHE_HOME", self.path("cache"));
        c
    }
}

fn ok(o: Output) -> Output {
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    o
}

fn failed(o: Output) -> String {
    assert_eq!(
        o.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&o.stdout)
    );
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// The models `query --json` returned, with their distances.
fn results(o: &Output) -> Vec<(String, f64)> {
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

/// A car crop of the bundled queries, with its camera.
fn car_query() -> Vec<String> {
    let ann = std::fs::read_to_string(root().join("fixtures/queries/annotations.jsonl")).unwrap();
    let r: serde_json::Value = ann
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .find(|r| r["category"] == "car")
        .unwrap();
    let k = |i: usize, j: usize| r["K"][i][j].as_f64().unwrap();
    let image = root()
        .join("fixtures/queries")
        .join(r["image"].as_str().unwrap());
    vec![
        image.to_string_lossy().into_owned(),
        "--framed".into(),
        "--focal".into(),
        format!("{:.3}", k(0, 0)),
        "--principal".into(),
        format!("{:.3},{:.3}", k(0, 2), k(1, 2)),
        "--category".into(),
        "car".into(),
        "-k".into(),
        "4".into(),
        "--rerank".into(),
        "4".into(),
        "--backend".into(),
        "tract".into(),
        "--json".into(),
    ]
}

#[test]
fn an_installed_binary_indexes_and_answers_with_the_built_in_networks() {
    let inst = Installed::new();
    let idx = inst.path("work/index");
    let o = ok(inst
        .viewdex()
        .arg("build-index")
        .arg(root().join("fixtures/shapenet"))
        .args([
            "-o",
            "index",
            "--grid",
            "az=30,el=0:30:30",
            "--renderer",
            "cpu",
        ])
        .args(["--backend", "tract", "--categories", "car,chair"])
        .output()
        .unwrap());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("networks: the copies built into viewdex"),
        "{err}"
    );
    // Unpacked into the cache, byte for byte the shipped files.
    let unpacked: Vec<PathBuf> = std::fs::read_dir(inst.path("cache/viewdex"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(unpacked.len(), 1, "{unpacked:?}");
    for f in ["pose.onnx", "pose.json", "depth.onnx", "depth.json"] {
        assert!(
            std::fs::read(unpacked[0].join(f)).unwrap()
                == std::fs::read(root().join("fixtures/models").join(f)).unwrap(),
            "{f}"
        );
    }

    let q = car_query();
    let installed = ok(inst
        .viewdex()
        .arg("query")
        .args(["-i", "index"])
        .args(&q)
        .output()
        .unwrap());
    let err = String::from_utf8_lossy(&installed.stderr);
    assert!(
        err.contains("networks: the copies built into viewdex"),
        "{err}"
    );
    // The repository's binary, in the repository, with its files: the index
    // built with the built-in copies pairs with them, and the answer is the same.
    let repo = ok(Command::new(env!("CARGO_BIN_EXE_viewdex"))
        .current_dir(root())
        .env_remove("VIEWDEX_MODEL_DIR")
        .arg("query")
        .arg("-i")
        .arg(&idx)
        .args(&q)
        .args(["--model-dir", "fixtures/models"])
        .output()
        .unwrap());
    let (a, b) = (results(&installed), results(&repo));
    assert_eq!(a.len(), 4, "{a:?}");
    let ids = |r: &[(String, f64)]| r.iter().map(|x| x.0.clone()).collect::<Vec<_>>();
    assert_eq!(ids(&a), ids(&b));
    for ((_, x), (_, y)) in a.iter().zip(&b) {
        assert!((x - y).abs() <= 1e-5 * y.abs().max(1.0), "{a:?} vs {b:?}");
    }
    // A second run finds the unpacked copies and answers the same.
    let again = ok(inst
        .viewdex()
        .arg("query")
        .args(["-i", "index"])
        .args(&q)
        .output()
        .unwrap());
    assert_eq!(ids(&results(&again)), ids(&a));
}

#[test]
fn a_named_folder_without_the_network_is_an_error_naming_it() {
    let inst = Installed::new();
    let img = root().join("fixtures/queries/images/000005.png");
    let pose = |mut c: Command, extra: &[&std::ffi::OsStr]| {
        c.arg("pose")
            .arg(&img)
            .args(["--framed", "--backend", "tract"])
            .args(extra)
            .output()
            .unwrap()
    };
    let nowhere = inst.path("nowhere");
    let err = failed(pose(
        inst.viewdex(),
        &["--model-dir".as_ref(), nowhere.as_ref()],
    ));
    assert!(
        err.contains(&format!(
            "no pose network at {}",
            nowhere.join("pose.onnx").display()
        )),
        "{err}"
    );
    assert!(err.contains("--model-dir"), "{err}");
    // The variable comes before the folders found by looking.
    std::fs::create_dir_all(inst.path("bin/models")).unwrap();
    std::fs::copy(root().join(TINY_DEPTH), inst.path("bin/models/depth.onnx")).unwrap();
    let mut c = inst.viewdex();
    c.env("VIEWDEX_MODEL_DIR", &nowhere);
    let err = failed(pose(c, &[]));
    assert!(
        err.contains(&format!(
            "taken from VIEWDEX_MODEL_DIR={}",
            nowhere.display()
        )),
        "{err}"
    );
    // A models/ folder beside the executable with a network in it is used
    // (and so is one without the pose network: an error, not the built-in copy).
    let err = failed(pose(inst.viewdex(), &[]));
    let beside = inst.path("bin/models");
    assert!(
        err.contains(&format!(
            "no pose network at {}",
            beside.join("pose.onnx").display()
        )),
        "{err}"
    );
    assert!(err.contains("beside the executable"), "{err}");
    // …after ./fixtures/models, as in a checkout of the repository.
    std::fs::create_dir_all(inst.path("work/fixtures/models")).unwrap();
    std::fs::copy(
        root().join(TINY_DEPTH),
        inst.path("work/fixtures/models/depth.onnx"),
    )
    .unwrap();
    let err = failed(pose(inst.viewdex(), &[]));
    assert!(
        err.contains("no pose network at fixtures/models/pose.onnx"),
        "{err}"
    );
    // An explicit file that is missing is named as such.
    let p = nowhere.join("p.onnx");
    let err = failed(pose(inst.viewdex(), &["--pose-model".as_ref(), p.as_ref()]));
    assert!(
        err.contains(&format!(
            "no pose network at {} (--pose-model)",
            p.display()
        )),
        "{err}"
    );
    // Nothing was unpacked: every run above had a folder to take.
    assert!(!inst.path("cache/viewdex").exists());
}
