//! `build-index` end to end on the committed fixture models, with a real
//! (untrained, fixed-seed) ONNX depth network: stop-and-resume and
//! SIGKILL-and-resume give exactly the index a one-go build gives, and a
//! depth render of an indexed model, embedded and searched in its
//! viewpoint's shard, finds that model at rank 1.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use viewdex::camera::GridSpec;
use viewdex::embed::card::ModelCard;
use viewdex::embed::{BackendChoice, OnnxModel};
use viewdex::index::{search_shard, Index, Method};
use viewdex::mesh::{load, LoadOptions};
use viewdex::render::{framing, CpuRenderer, Renderer};
use viewdex::search::Searcher;

use crate::support::{root, TINY_DEPTH};

const GRID: &str = "az=30,el=0:30:30,theta=0,dist=3";

fn depth_model() -> PathBuf {
    root().join(TINY_DEPTH)
}

/// `viewdex build-index` over three fixture categories on a small grid.
fn build_cmd(out: &Path) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_viewdex"));
    c.arg("build-index")
        .arg(root().join("fixtures/shapenet"))
        .arg("-o")
        .arg(out)
        .args([
            "--grid",
            GRID,
            "--renderer",
            "cpu",
            "--backend",
            "tract",
            "--categories",
            "chair,car,aeroplane",
        ])
        .arg("--depth-model")
        .arg(depth_model());
    c
}

fn build(out: &Path, extra: &[&str]) -> std::process::Output {
    build_cmd(out).args(extra).output().unwrap()
}

fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().ends_with(".vdx"))
        .map(|e| {
            (
                e.file_name().to_string_lossy().into_owned(),
                std::fs::read(e.path()).unwrap(),
            )
        })
        .collect();
    v.sort();
    v
}

#[test]
fn stop_resume_and_kill_resume_equal_a_one_go_build_and_gt_search_finds_the_model() {
    let tmp = tempfile::tempdir().unwrap();
    let one = tmp.path().join("one");
    let t0 = std::time::Instant::now();
    let o = build(&one, &[]);
    let one_go = t0.elapsed();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(one.join("build-report.json")).unwrap()).unwrap();
    assert_eq!(report["models_indexed"], 18);
    assert_eq!(report["complete"], true);

    // Stop after 5 models, then resume: nothing redone, nothing lost.
    let part = tmp.path().join("part");
    let o = build(&part, &["--stop-after", "5"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(
        !part.join("MANIFEST.vdx").exists(),
        "a partial build must not look complete"
    );
    assert!(Index::open(&part).is_err());
    let o = build(&part, &["--resume"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: serde_json::Value =
        serde_json::from_slice(&std::fs::read(part.join("build-report.json")).unwrap()).unwrap();
    assert_eq!(r["models_resumed"], 5);
    assert_eq!(r["models_this_run"], 13);
    assert_eq!(
        files(&one),
        files(&part),
        "resumed index differs from a one-go build"
    );
    // Resuming a finished build is a no-op that succeeds and touches nothing.
    let o = build(&part, &["--resume"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stdout).contains("nothing to resume"));
    assert_eq!(files(&one), files(&part));
    // …unless the settings differ from the finished build's: refused, index kept.
    let o = build(
        &part,
        &["--resume", "--margin", "0.1", "--up", "+z", "--front", "+y"],
    );
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("source axes") && err.contains("margin"),
        "{err}"
    );
    assert_eq!(files(&one), files(&part));

    // SIGKILL at some moment of the build, then resume.
    let killed = tmp.path().join("killed");
    let mut child = build_cmd(&killed)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Kill about half-way through (whatever moment it hits must be safe).
    std::thread::sleep(one_go / 2);
    let _ = child.kill();
    let _ = child.wait();
    let extra: &[&str] = if killed.join("MANIFEST.vdx").exists() {
        &[]
    } else {
        &["--resume"]
    };
    if extra.is_empty() {
        eprintln!("note: the build finished before the kill");
    } else {
        let o = build(&killed, extra);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    assert_eq!(
        files(&one),
        files(&killed),
        "kill + resume differs from a one-go build"
    );

    // GT setting on clean renders: an indexed model's own view is its nearest neighbour.
    let index = Index::open(&one).unwrap();
    let grid: GridSpec = GRID.parse().unwrap();
    let card = ModelCard::load(&depth_model().with_extension("json")).unwrap();
    let net = OnnxModel::load(&depth_model(), BackendChoice::Tract, 1).unwrap();
    let renderer = CpuRenderer::default();
    let mut searcher = Searcher::new();
    for row in [0u64, 7, 17] {
        let info = index.model(row).unwrap();
        let model = load(
            Path::new(&info.source_path.to_string()),
            &LoadOptions::default(),
        )
        .unwrap();
        for v in [0usize, 5] {
            let cam = framing::frame_viewpoint(&model.mesh, &grid.viewpoint(v), 64, 0.05).unwrap();
            let depth = renderer.depth(&model.mesh, &[cam]).unwrap();
            let mut input = Vec::new();
            card.encode_depth(&depth[0], &mut input);
            let d = net.run_named(&input, [1, 1, 64, 64], "descriptor").unwrap();
            let hits = search_shard(
                &index.segments[0].shards[v],
                &d.data,
                3,
                Method::Exact,
                None,
                &mut searcher,
            )
            .unwrap();
            assert_eq!(hits[0].row, row, "view {v} of row {row}: {hits:?}");
            assert!(hits[0].distance < 1e-3, "{hits:?}");
        }
    }
}

#[test]
fn missing_network_or_dataset_is_a_clear_error() {
    let tmp = tempfile::tempdir().unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_viewdex"))
        .args(["build-index", "fixtures/shapenet", "-o"])
        .arg(tmp.path().join("x"))
        .arg("--depth-model")
        .arg(tmp.path().join("nope.onnx"))
        .current_dir(root())
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("nope.onnx"));
    let o = Command::new(env!("CARGO_BIN_EXE_viewdex"))
        .arg("build-index")
        .arg(tmp.path().join("no-such-collection"))
        .arg("-o")
        .arg(tmp.path().join("y"))
        .arg("--depth-model")
        .arg(depth_model())
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("no-such-collection"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// `build-index` started in the repository with a relative collection path.
fn relative_build(out: &Path, cwd: &Path, extra: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_viewdex"))
        .args(["build-index", "fixtures/shapenet", "-o"])
        .arg(out)
        .args(["--grid", GRID, "--renderer", "cpu", "--backend", "tract"])
        .args(["--categories", "chair,car"])
        .arg("--depth-model")
        .arg(depth_model())
        .args(extra)
        .current_dir(cwd)
        .output()
        .unwrap()
}

#[test]
fn resume_works_from_another_directory_and_refuses_changed_settings() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("idx");
    let o = relative_build(&out, root(), &["--stop-after", "2"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));

    // Other storage, metric or graphs than the interrupted build: refused,
    // the build left as it was.
    for (flags, says) in [
        (&["--resume", "--dtype", "f16"][..], "--dtype"),
        (&["--resume", "--metric", "cosine"][..], "--metric"),
        (&["--resume", "--hnsw"][..], "HNSW"),
    ] {
        let o = relative_build(&out, root(), flags);
        assert_eq!(o.status.code(), Some(2), "{flags:?}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(says), "{flags:?}: {err}");
    }

    // Resumed from elsewhere (the collection path "fixtures/shapenet" means
    // nothing there): the sources are found where the first run saw them.
    let o = relative_build(&out, tmp.path(), &["--resume"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("build-report.json")).unwrap()).unwrap();
    assert_eq!(r["models_resumed"], 2);
    assert_eq!(r["skipped"].as_array().unwrap().len(), 0, "{r}");
    assert_eq!(r["models_indexed"], r["models_total"], "{r}");
}

/// An index built from a relative collection path records absolute source
/// paths, so `query --rerank`, which reloads the models, works from any
/// directory, not only the build's.
#[test]
fn a_relative_build_reloads_its_models_from_another_directory() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("idx");
    let o = relative_build(&out, root(), &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let index = Index::open(&out).unwrap();
    for row in 0..index.n_models() as u64 {
        let p = index.model(row).unwrap().source_path.to_string();
        assert!(
            Path::new(&p).is_absolute() && Path::new(&p).is_file(),
            "{p}"
        );
    }
    let img = tmp.path().join("chair.png");
    crate::support::render_crop(crate::support::CHAIR, 64, &img);
    let o = Command::new(env!("CARGO_BIN_EXE_viewdex"))
        .current_dir(tmp.path())
        .args(["query", "-i", "idx", "chair.png", "--category", "chair"])
        .args([
            "--rerank",
            "3",
            "--backend",
            "tract",
            "--json",
            "--pose-model",
        ])
        .arg(root().join(crate::support::TINY_POSE))
        .arg("--depth-model")
        .arg(depth_model())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v[0]["results"].as_array().unwrap().len(), 5, "{v}");
}

#[test]
fn out_of_range_counts_are_refused_before_any_work() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("idx");
    let o = relative_build(&out, root(), &["--hnsw", "--m", "5000"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("5000"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(!out.join(".build").exists());
}

/// A kill at chosen points of the build protocol (the writer's fault
/// injection, `VIEWDEX_CRASH_AT`), then `--resume`: byte for byte the index
/// of an uninterrupted build, `verify` clean. `tools/kill-sweep.sh` runs
/// every point several times and random-moment kills besides.
#[test]
fn kills_around_fsync_and_rename_resume_to_the_same_index() {
    use std::os::unix::process::ExitStatusExt;
    let tmp = tempfile::tempdir().unwrap();
    let one = tmp.path().join("one");
    let o = build(&one, &["--sync-every", "2"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for point in [
        "create-before-rename:1",
        "commit-torn-journal:2",
        "commit-after-raw-sync:3",
        "finish-after-shard:2",
        "finish-before-manifest:1",
        "finish-after-manifest:1",
        "finish-after-retire:1",
    ] {
        let dir = tmp.path().join(point.replace(':', "-"));
        let o = build_cmd(&dir)
            .args(["--sync-every", "2"])
            .env("VIEWDEX_CRASH_AT", point)
            .output()
            .unwrap();
        assert_eq!(o.status.signal(), Some(9), "{point}: not killed: {o:?}");
        let o = build(&dir, &["--resume"]);
        assert!(
            o.status.success(),
            "{point}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        assert!(files(&one) == files(&dir), "{point}: resumed index differs");
        assert!(!dir.join(".build").exists(), "{point}");
        let report = viewdex::index::verify(&dir).unwrap();
        assert!(report.is_clean(), "{point}: {report:?}");
    }
}

fn copy_tree(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap().flatten() {
        let p = e.path();
        if p.is_dir() {
            copy_tree(&p, &to.join(e.file_name()));
        } else {
            std::fs::copy(&p, to.join(e.file_name())).unwrap();
        }
    }
}

/// `demo` and `bench --e2e` reuse an index of their own only while its models
/// are the files it was built from: a model regenerated since (a new version
/// of the generator rewrote the fixtures) makes it stale, and it is removed.
#[test]
fn a_reused_index_is_stale_once_a_model_file_changed() {
    use viewdex::pipeline::reuse::{reusable_index, Reuse, OWN_INDEX_MARKER};
    let tmp = tempfile::tempdir().unwrap();
    let coll = tmp.path().join("coll");
    copy_tree(
        &root().join("fixtures/shapenet/03001627"),
        &coll.join("03001627"),
    );
    let out = tmp.path().join("idx");
    let o = Command::new(env!("CARGO_BIN_EXE_viewdex"))
        .arg("build-index")
        .arg(&coll)
        .arg("-o")
        .arg(&out)
        .args(["--grid", GRID, "--renderer", "cpu", "--backend", "tract"])
        .arg("--depth-model")
        .arg(depth_model())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    std::fs::write(out.join(OWN_INDEX_MARKER), b"").unwrap();
    assert_eq!(
        reusable_index(&out, &depth_model()).unwrap(),
        Reuse::Reusable
    );
    let model = std::fs::read_dir(coll.join("03001627"))
        .unwrap()
        .flatten()
        .next()
        .unwrap()
        .path()
        .join("models/model_normalized.obj");
    let mut text = std::fs::read_to_string(&model).unwrap();
    text.push_str("# regenerated\n");
    std::fs::write(&model, text).unwrap();
    match reusable_index(&out, &depth_model()).unwrap() {
        Reuse::Removed { why } => {
            assert!(why.contains("another version of"), "{why}");
            assert!(why.contains("model_normalized.obj"), "{why}");
        }
        other => panic!("{other:?}"),
    }
    assert!(!out.exists(), "the stale index is removed");
}
