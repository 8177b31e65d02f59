//! Index segments end to end (`index-format.md` §3a): `build-index --add`
//! indexes new models into a segment and leaves old files alone; search
//! covers every segment; changed models are reported and replaced on demand;
//! `--partition I/N` builds merged by `viewdex merge` give the bytes of a
//! one-machine build; mismatched and duplicate merges are refused.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use crate::support::{self, root};

fn viewdex(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_viewdex"))
        .args(args)
        .current_dir(root())
        .output()
        .unwrap()
}

fn ok(o: &Output) -> String {
    assert!(
        o.status.success(),
        "status {:?}\nstdout: {}\nstderr: {}",
        o.status,
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// The small, fast build every test here uses (tiny untrained 32-d depth
/// network, 6 viewpoints, CPU renderer, tract).
fn build(collection: &Path, out: &Path, extra: &[&str]) -> Output {
    let mut a = vec![
        "build-index",
        s(collection),
        "-o",
        s(out),
        "--grid",
        "az=60,el=0:30:30",
        "--renderer",
        "cpu",
        "--backend",
        "tract",
        "--depth-model",
        support::TINY_DEPTH,
    ];
    a.extend_from_slice(extra);
    viewdex(&a)
}

/// Copies the fixture categories `cats` (ShapeNet synset folders) into a
/// collection at `to`, with the taxonomy.
fn collection(to: &Path, synsets: &[&str]) {
    std::fs::create_dir_all(to).unwrap();
    let src = root().join("fixtures/shapenet");
    std::fs::copy(src.join("taxonomy.json"), to.join("taxonomy.json")).unwrap();
    for syn in synsets {
        copy_dir(&src.join(syn), &to.join(syn));
    }
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let p = e.path();
        if p.is_dir() {
            copy_dir(&p, &to.join(e.file_name()));
        } else {
            std::fs::copy(&p, to.join(e.file_name())).unwrap();
        }
    }
}

/// A rendered chair crop to query with.
fn crop(dir: &Path) -> PathBuf {
    let img = dir.join("chair.png");
    support::render_crop(support::CHAIR, 64, &img);
    img
}

/// (model id, distance bits) of a query's results.
fn answer(index: &Path, img: &Path, extra: &[&str]) -> Vec<(String, u32)> {
    let mut a = vec![
        "query",
        "-i",
        s(index),
        s(img),
        "--backend",
        "tract",
        "--json",
        "-k",
        "50",
        "--viewpoints",
        "3",
        "--pose-model",
        support::TINY_POSE,
    ];
    a.extend_from_slice(extra);
    let out = ok(&viewdex(&a));
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    v[0]["results"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| {
            (
                r["model_id"].as_str().unwrap().to_string(),
                (r["distance"].as_f64().unwrap() as f32).to_bits(),
            )
        })
        .collect()
}

fn info(index: &Path) -> serde_json::Value {
    serde_json::from_str(&ok(&viewdex(&["info", s(index), "--json"]))).unwrap()
}

fn bytes_of(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "vdx"))
        .map(|p| {
            (
                p.file_name().unwrap().to_string_lossy().into_owned(),
                std::fs::read(&p).unwrap(),
            )
        })
        .collect();
    v.sort();
    v
}

const CHAIR: &str = "03001627";
const SOFA: &str = "04256520";
const CAR: &str = "02958343";

#[test]
fn add_then_query_finds_old_and_new_models_and_leaves_old_files_alone() {
    let t = tempfile::tempdir().unwrap();
    let coll = t.path().join("coll");
    collection(&coll, &[CHAIR, CAR]);
    let idx = t.path().join("idx");
    ok(&build(&coll, &idx, &[]));
    let before = bytes_of(&idx);
    let n_before = info(&idx)["n_models"].as_u64().unwrap();

    // New models: a whole new category, and nothing else changed.
    copy_dir(
        &root().join("fixtures/shapenet").join(SOFA),
        &coll.join(SOFA),
    );
    let out = ok(&build(&coll, &idx, &["--add"]));
    assert!(out.contains("added segment"), "{out}");
    let i = info(&idx);
    assert_eq!(i["segments"].as_array().unwrap().len(), 2, "{i}");
    assert_eq!(i["manifest"]["format_version"], 2);
    let n_sofa = i["segments"][1]["n_models"].as_u64().unwrap();
    assert!(n_sofa > 0);
    assert_eq!(i["n_models"].as_u64().unwrap(), n_before + n_sofa);
    // The old segment's files are byte for byte what they were, bar the
    // root manifest, which now lists the segment.
    let after = bytes_of(&idx);
    for (name, b) in &before {
        if name != "MANIFEST.vdx" {
            let now = &after.iter().find(|(n, _)| n == name).unwrap().1;
            assert!(now == b, "{name} changed");
        }
    }
    ok(&viewdex(&["verify", s(&idx)]));

    // Search covers both segments, exactly as a one-shot build of the whole
    // collection answers (exact search: same models, same distances).
    let img = crop(t.path());
    let whole = t.path().join("whole");
    ok(&build(&coll, &whole, &[]));
    // (The untrained test pose network finds a pose for this crop under
    // the chair and sofa heads; the car head's PnP is degenerate.)
    for cat in ["chair", "sofa"] {
        let got = answer(&idx, &img, &["--category", cat]);
        assert!(!got.is_empty(), "{cat}");
        assert_eq!(got, answer(&whole, &img, &["--category", cat]), "{cat}");
    }
    let got = answer(&idx, &img, &[]);
    assert_eq!(got.len() as u64, n_before + n_sofa);
    assert_eq!(got, answer(&whole, &img, &[]));

    // Nothing new: nothing to add.
    let out = ok(&build(&coll, &idx, &["--add"]));
    assert!(out.contains("nothing to add"), "{out}");
    assert_eq!(info(&idx)["segments"].as_array().unwrap().len(), 2);

    // A changed model is reported, kept, and replaced only when asked.
    let obj = std::fs::read_dir(coll.join(CAR))
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.join("models/model_normalized.obj").is_file())
        .unwrap()
        .join("models/model_normalized.obj");
    let id = obj
        .parent()
        .and_then(Path::parent)
        .and_then(Path::file_name)
        .unwrap()
        .to_string_lossy()
        .into_owned();
    let mut text = std::fs::read_to_string(&obj).unwrap();
    text.push_str("\n# edited\n");
    std::fs::write(&obj, text).unwrap();
    let out = ok(&build(&coll, &idx, &["--add"]));
    assert!(out.contains(&format!("changed {id}")), "{out}");
    assert_eq!(info(&idx)["n_deleted"], 0);
    let out = ok(&build(&coll, &idx, &["--add", "--replace-changed"]));
    assert!(out.contains("1 changed models replaced"), "{out}");
    let i = info(&idx);
    assert_eq!(i["segments"].as_array().unwrap().len(), 3);
    assert_eq!(i["n_deleted"], 1);
    // The model is found once, from the new segment.
    let got = answer(&idx, &img, &[]);
    assert_eq!(got.iter().filter(|(m, _)| *m == id).count(), 1, "{got:?}");
    assert_eq!(got.len(), answer(&whole, &img, &[]).len());
    ok(&viewdex(&["verify", s(&idx)]));

    // The segmented index merges into one segment answering the same.
    let merged = t.path().join("merged");
    ok(&viewdex(&["merge", s(&idx), "-o", s(&merged)]));
    assert!(info(&merged)["segments"].as_array().unwrap().len() == 1);
    assert_eq!(answer(&merged, &img, &[]), answer(&idx, &img, &[]));
}

#[test]
fn add_with_other_settings_is_refused() {
    let t = tempfile::tempdir().unwrap();
    let coll = t.path().join("coll");
    collection(&coll, &[CHAIR]);
    let idx = t.path().join("idx");
    ok(&build(&coll, &idx, &[]));
    copy_dir(
        &root().join("fixtures/shapenet").join(SOFA),
        &coll.join(SOFA),
    );
    let o = build(&coll, &idx, &["--add", "--dtype", "f16"]);
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("--dtype"), "{e}");
    let o = build(&coll, &idx, &["--add", "--hnsw"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("HNSW"));
    assert_eq!(info(&idx)["segments"].as_array().unwrap().len(), 1);
}

#[test]
fn merged_partitions_are_byte_identical_to_one_build() {
    let t = tempfile::tempdir().unwrap();
    let coll = root().join("fixtures/shapenet");
    let one = t.path().join("one");
    let flags = ["--categories", "chair,sofa,car,table", "--hnsw", "--m", "4"];
    ok(&build(&coll, &one, &flags));
    let mut parts = Vec::new();
    let mut sizes = Vec::new();
    for i in 0..3 {
        let p = t.path().join(format!("part-{i}"));
        let part = format!("{i}/3");
        let mut f = flags.to_vec();
        f.extend_from_slice(&["--partition", &part]);
        ok(&build(&coll, &p, &f));
        sizes.push(info(&p)["n_models"].as_u64().unwrap());
        parts.push(p);
    }
    assert!(
        sizes.iter().all(|&n| n > 0),
        "every partition holds models: {sizes:?}"
    );
    assert_eq!(
        sizes.iter().sum::<u64>(),
        info(&one)["n_models"].as_u64().unwrap()
    );
    let merged = t.path().join("merged");
    let mut a = vec!["merge"];
    a.extend(parts.iter().map(|p| s(p)));
    a.extend_from_slice(&["-o", s(&merged)]);
    ok(&viewdex(&a));
    let (m, o) = (bytes_of(&merged), bytes_of(&one));
    assert_eq!(
        m.iter().map(|x| &x.0).collect::<Vec<_>>(),
        o.iter().map(|x| &x.0).collect::<Vec<_>>()
    );
    for ((name, a), (_, b)) in m.iter().zip(&o) {
        assert!(a == b, "{name} differs from the one-machine build");
    }
    let img = crop(t.path());
    assert_eq!(answer(&merged, &img, &[]), answer(&one, &img, &[]));
}

#[test]
fn mismatched_and_duplicate_merges_are_refused() {
    let t = tempfile::tempdir().unwrap();
    let coll = t.path().join("coll");
    collection(&coll, &[CHAIR]);
    let a = t.path().join("a");
    ok(&build(&coll, &a, &[]));
    let b = t.path().join("b");
    let o = viewdex(&[
        "build-index",
        s(&coll),
        "-o",
        s(&b),
        "--grid",
        "az=90,el=0:30:30",
        "--renderer",
        "cpu",
        "--backend",
        "tract",
        "--depth-model",
        support::TINY_DEPTH,
    ]);
    ok(&o);
    let out = t.path().join("out");
    let o = viewdex(&["merge", s(&a), s(&b), "-o", s(&out)]);
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("grid") && e.contains(s(&b)), "{e}");
    assert!(!out.join("MANIFEST.vdx").exists());
    // The same models twice.
    let o = viewdex(&["merge", s(&a), s(&a), "-o", s(&out)]);
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("is also in"), "{e}");
}
