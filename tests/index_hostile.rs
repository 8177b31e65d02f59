//! An index handed over by someone else: the reader must neither follow its
//! manifest out of the index folder, nor block on a FIFO, nor echo a foreign
//! file's bytes, nor answer from corrupt data, nor panic on manifest values
//! (issue 17). Most cases start from a copy of the golden index
//! (`tests/golden/v1`: 21 models, 20 kept, 4 viewpoints, dim 8, HNSW).
//!
//! The assertions go through messages and exit codes only, so this file
//! also builds against a reader without the checks (and fails there).

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};
use viewdex::index::manifest::Manifest;
use viewdex::index::{search_shard, search_viewpoints, verify, Index, Method};
use viewdex::search::Searcher;

use crate::support;

/// How long any open, verify or CLI call may take before it counts as hung.
const WATCHDOG: Duration = Duration::from_secs(20);
const DIM: usize = 8;

fn golden(name: &str) -> PathBuf {
    support::root().join("tests/golden").join(name)
}

/// A fresh copy of a golden index in `t/idx`.
fn copy_golden(t: &Path, name: &str) -> PathBuf {
    let dir = t.join("idx");
    std::fs::create_dir_all(&dir).unwrap();
    for e in std::fs::read_dir(golden(name)).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), dir.join(e.file_name())).unwrap();
    }
    dir
}

/// Rewrites the manifest (a valid container: every checksum matches, so
/// only what it says can be wrong).
fn edit_manifest(dir: &Path, f: impl FnOnce(&mut Manifest)) {
    let p = dir.join("MANIFEST.vdx");
    let mut m = Manifest::read(&p).unwrap();
    f(&mut m);
    m.write(&p).unwrap();
}

fn flip(path: &Path, offset: usize, mask: u8) {
    let mut b = std::fs::read(path).unwrap();
    b[offset] ^= mask;
    std::fs::write(path, b).unwrap();
}

fn mkfifo(p: &Path) {
    use std::os::unix::ffi::OsStrExt;
    let c = std::ffi::CString::new(p.as_os_str().as_bytes()).unwrap();
    // SAFETY: a valid NUL-terminated path.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o644) }, 0, "mkfifo");
}

/// Runs `f` on a thread and fails the test if it does not return within
/// [`WATCHDOG`] (a reader blocked on a FIFO stays blocked; the test process
/// ends anyway) or panics.
fn within<T: Send + 'static>(what: &str, f: impl FnOnce() -> T + Send + 'static) -> T {
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(f());
    });
    match rx.recv_timeout(WATCHDOG) {
        Ok(v) => v,
        Err(mpsc::RecvTimeoutError::Timeout) => panic!("{what}: still blocked after {WATCHDOG:?}"),
        Err(mpsc::RecvTimeoutError::Disconnected) => panic!("{what}: panicked"),
    }
}

/// `viewdex ARGS`, killed (and the test failed) after [`WATCHDOG`].
fn viewdex(args: &[&str]) -> (i32, String, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_viewdex"))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let t = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if t.elapsed() > WATCHDOG {
            let _ = child.kill();
            let _ = child.wait();
            panic!("viewdex {args:?}: still running after {WATCHDOG:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let o = child.wait_with_output().unwrap();
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stdout).into(),
        String::from_utf8_lossy(&o.stderr).into(),
    )
}

fn open_err(dir: &Path) -> String {
    let d = dir.to_path_buf();
    match within("Index::open", move || Index::open(&d).map(|_| ())) {
        Ok(()) => panic!("{}: opened", dir.display()),
        Err(e) => e.to_string(),
    }
}

/// verify's problems, one per line (fails if verify finds none).
fn verify_problems(dir: &Path) -> String {
    let d = dir.to_path_buf();
    let rep = within("verify", move || verify(&d))
        .unwrap_or_else(|e| panic!("verify erred instead of reporting: {e}"));
    assert!(!rep.is_clean(), "verify called {} clean", dir.display());
    rep.problems
        .iter()
        .map(|p| format!("{}: {}", p.file.display(), p.message))
        .collect::<Vec<_>>()
        .join("\n")
}

/// open and `viewdex info` (exit 2) refuse `dir`, and `verify` (library and
/// CLI, exit 1) reports it; each message contains every string of `want`.
fn refused_everywhere(dir: &Path, want: &[&str]) {
    let has = |s: &str| want.iter().all(|w| s.contains(w));
    let e = open_err(dir);
    assert!(has(&e), "open: {e}");
    let probs = verify_problems(dir);
    assert!(has(&probs), "verify: {probs}");
    let d = dir.to_str().unwrap();
    let (code, _, err) = viewdex(&["info", d]);
    assert_eq!(code, 2, "info: {err}");
    assert!(has(&err), "info: {err}");
    let (code, out, _) = viewdex(&["verify", d]);
    assert_eq!(code, 1, "verify: {out}");
    assert!(has(&out), "verify: {out}");
}

#[test]
fn shard_name_with_dotdot_is_refused() {
    let t = tempfile::tempdir().unwrap();
    let dir = copy_golden(t.path(), "v1");
    // The real shard, moved next door: the old reader used it and called
    // the index clean.
    let other = t.path().join("other");
    std::fs::create_dir(&other).unwrap();
    std::fs::rename(dir.join("shard-00002.vdx"), other.join("shard-00002.vdx")).unwrap();
    edit_manifest(&dir, |m| {
        m.shards[2].name = "../other/shard-00002.vdx".into()
    });
    refused_everywhere(&dir, &["../other/shard-00002.vdx", "refused"]);
}

#[test]
fn absolute_shard_name_is_refused() {
    let t = tempfile::tempdir().unwrap();
    let dir = copy_golden(t.path(), "v1");
    let elsewhere = t.path().join("shard-00001.vdx");
    std::fs::rename(dir.join("shard-00001.vdx"), &elsewhere).unwrap();
    let abs = elsewhere.to_str().unwrap().to_string();
    edit_manifest(&dir, |m| m.shards[1].name = abs.clone());
    refused_everywhere(&dir, &["absolute", "refused"]);
}

#[test]
fn other_bad_names_are_refused() {
    for (name, why) in [
        ("", "empty"),
        (".", "folder"),
        ("..", "folder"),
        ("sub/shard-00000.vdx", "separator"),
        ("shard\0.vdx", "NUL"),
    ] {
        let t = tempfile::tempdir().unwrap();
        let dir = copy_golden(t.path(), "v1");
        edit_manifest(&dir, |m| m.models_file.name = name.into());
        let e = open_err(&dir);
        assert!(e.contains(why) && e.contains("refused"), "{name:?}: {e}");
        let probs = verify_problems(&dir);
        assert!(probs.contains(why), "{name:?}: {probs}");
    }
}

#[test]
fn symlink_out_of_the_folder_is_refused_one_inside_is_not() {
    let t = tempfile::tempdir().unwrap();
    let dir = copy_golden(t.path(), "v1");
    let outside = t.path().join("elsewhere.vdx");
    std::fs::rename(dir.join("shard-00000.vdx"), &outside).unwrap();
    std::os::unix::fs::symlink(&outside, dir.join("shard-00000.vdx")).unwrap();
    refused_everywhere(&dir, &["shard-00000.vdx", "out of the index folder"]);
    // A symlink to a file in the folder itself is an ordinary entry.
    std::fs::remove_file(dir.join("shard-00000.vdx")).unwrap();
    std::fs::rename(&outside, dir.join("real-shard-0.vdx")).unwrap();
    std::os::unix::fs::symlink("real-shard-0.vdx", dir.join("shard-00000.vdx")).unwrap();
    Index::open(&dir).unwrap();
    assert!(verify(&dir).unwrap().is_clean());
}

#[test]
fn fifo_in_place_of_a_shard_does_not_block() {
    let t = tempfile::tempdir().unwrap();
    let dir = copy_golden(t.path(), "v1");
    let s = dir.join("shard-00001.vdx");
    std::fs::remove_file(&s).unwrap();
    mkfifo(&s);
    refused_everywhere(&dir, &["shard-00001.vdx", "FIFO"]);
}

#[test]
fn fifo_in_place_of_the_manifest_does_not_block() {
    let t = tempfile::tempdir().unwrap();
    let dir = copy_golden(t.path(), "v1");
    let mp = dir.join("MANIFEST.vdx");
    std::fs::remove_file(&mp).unwrap();
    mkfifo(&mp);
    refused_everywhere(&dir, &["MANIFEST.vdx", "FIFO"]);
}

#[test]
fn wrong_magic_does_not_echo_the_file() {
    let secret = b"SECRETPW";
    // A long foreign file and one shorter than a header.
    for len in [4096usize, 20] {
        let t = tempfile::tempdir().unwrap();
        let dir = copy_golden(t.path(), "v1");
        let mut bytes = secret.to_vec();
        bytes.resize(len, b'k');
        std::fs::write(dir.join("shard-00003.vdx"), &bytes).unwrap();
        let hex: String = secret.iter().map(|b| format!("{b:02x}")).collect();
        let leaks = |s: &str| s.contains("SECRET") || s.to_lowercase().contains(&hex[..8]);
        let e = open_err(&dir);
        assert!(
            e.contains("shard-00003.vdx") && e.contains("bad magic"),
            "{e}"
        );
        assert!(!leaks(&e), "{len}: {e}");
        let probs = verify_problems(&dir);
        assert!(!leaks(&probs), "{len}: {probs}");
        let (code, _, err) = viewdex(&["info", dir.to_str().unwrap()]);
        assert_eq!(code, 2);
        assert!(!leaks(&err), "{len}: {err}");
    }
    // Another kind of index file under a shard's name says which kind it is.
    let t = tempfile::tempdir().unwrap();
    let dir = copy_golden(t.path(), "v1");
    std::fs::copy(dir.join("models.vdx"), dir.join("shard-00003.vdx")).unwrap();
    let e = open_err(&dir);
    assert!(e.contains("model table"), "{e}");
}

#[test]
fn manifest_json_errors_do_not_echo_values() {
    use viewdex::index::format::{meta_bytes, FileWriter, ManifestMeta, MAGIC_MANIFEST};
    let t = tempfile::tempdir().unwrap();
    let dir = copy_golden(t.path(), "v1");
    let mp = dir.join("MANIFEST.vdx");
    let m = Manifest::read(&mp).unwrap();
    let mut j = serde_json::to_value(&m).unwrap();
    j["params"]["dtype"] = "SECRETVALUE".into();
    let json = serde_json::to_vec(&j).unwrap();
    let mut w = FileWriter::create(&mp).unwrap();
    let off = w.pos();
    w.write(&json).unwrap();
    let meta = ManifestMeta {
        json_offset: off,
        json_len: json.len() as u64,
        _reserved: [0; 6],
    };
    w.finish(MAGIC_MANIFEST, meta_bytes(&meta)).unwrap();
    let e = open_err(&dir);
    assert!(e.contains("manifest JSON"), "{e}");
    assert!(!e.contains("SECRET"), "{e}");
}

/// The golden index with one bit of shard 1's matrix flipped.
fn flipped_matrix(t: &Path) -> PathBuf {
    let dir = copy_golden(t, "v1");
    // Row 3, element 2 of the f32 matrix (at 128): a bit of its exponent.
    flip(
        &dir.join("shard-00001.vdx"),
        128 + (3 * DIM + 2) * 4 + 3,
        0x10,
    );
    dir
}

#[test]
fn flipped_matrix_bit_fails_search_with_a_named_error() {
    let t = tempfile::tempdir().unwrap();
    let dir = flipped_matrix(t.path());
    // Open checks headers only: it still opens...
    let idx = Index::open(&dir).unwrap();
    let q = [0.1f32; DIM];
    let mut s = Searcher::new();
    // ...but no search answers from the bad block, by any method, and the
    // verdict sticks.
    for m in [Method::Exact, Method::Hnsw { ef: 16 }, Method::Exact] {
        let e = search_shard(&idx.segments[0].shards[1], &q, 5, m, None, &mut s)
            .expect_err("searched a corrupt shard")
            .to_string();
        assert!(
            e.contains("shard-00001.vdx") && e.contains("block 0") && e.contains("checksum"),
            "{e}"
        );
    }
    let e = search_viewpoints(&idx, &q, &[0, 1], 5, Method::Exact, None)
        .expect_err("searched a corrupt shard")
        .to_string();
    assert!(e.contains("shard-00001.vdx"), "{e}");
    // The clean shards still answer.
    search_shard(
        &idx.segments[0].shards[0],
        &q,
        5,
        Method::Exact,
        None,
        &mut s,
    )
    .unwrap();
    search_viewpoints(&idx, &q, &[0, 2, 3], 5, Method::Exact, None).unwrap();
    assert!(idx.segments[0].shards[1].rows().is_err() && idx.segments[0].shards[0].rows().is_ok());
    assert!(verify_problems(&dir).contains("shard-00001.vdx"));
}

#[test]
fn flipped_model_table_bytes_fail_the_lookup() {
    let t = tempfile::tempdir().unwrap();
    let base = copy_golden(t.path(), "v1");
    let m = Index::open(&base).unwrap();
    let strings_offset = m.segments[0].models.meta.strings_offset as usize;
    let want = m.model(0).unwrap().id.to_string();
    drop(m);
    // (what, offset): row 0's category field, then the first id byte.
    for (what, off) in [("category", 128 + 16), ("id", strings_offset)] {
        let t = tempfile::tempdir().unwrap();
        let dir = copy_golden(t.path(), "v1");
        flip(&dir.join("models.vdx"), off, 0x01);
        let idx = Index::open(&dir).unwrap();
        match idx.model(0) {
            Ok(info) => panic!("{what}: read row 0 as {info:?} (was {want})"),
            Err(e) => {
                let e = e.to_string();
                assert!(
                    e.contains("models.vdx") && e.contains("checksum"),
                    "{what}: {e}"
                );
            }
        }
        assert!(verify_problems(&dir).contains("models.vdx"));
    }
}

#[test]
fn flipped_silhouette_bit_fails_the_lookup() {
    let t = tempfile::tempdir().unwrap();
    let dir = copy_golden(t.path(), "v1-silhouettes");
    flip(&dir.join("silhouettes.vdx"), 128 + 200, 0x04);
    let idx = Index::open(&dir).unwrap();
    let table = idx.segments[0].silhouettes.as_ref().unwrap();
    let e = table.get(1, 2).expect_err("read a corrupt silhouette");
    let e = e.to_string();
    assert!(
        e.contains("silhouettes.vdx") && e.contains("block 0"),
        "{e}"
    );
    assert!(table.row(0).is_err());
}

/// The shape of the report: a grid step so small that counting the
/// viewpoints overflowed, and no shards to contradict it.
#[test]
fn tiny_azimuth_step_is_refused_by_open_and_verify_without_panic() {
    let t = tempfile::tempdir().unwrap();
    let dir = copy_golden(t.path(), "v1");
    edit_manifest(&dir, |m| {
        m.params.grid.azimuth_step = 1e-300;
        m.n_viewpoints = 0;
        m.shards.clear();
    });
    refused_everywhere(&dir, &["MANIFEST.vdx", "grid"]);
    let mut g = viewdex::camera::grid::GridSpec::default();
    for step in [1e-300, 5e-324, 1e-6] {
        g.azimuth_step = step;
        assert!(g.validate().is_err(), "{step}");
        assert!(viewdex::camera::GridLookup::new(&g, 3).is_err(), "{step}");
    }
    g = viewdex::camera::grid::GridSpec {
        elevation_step: 1e-300,
        ..Default::default()
    };
    assert!(g.validate().is_err());
}

#[test]
fn other_manifest_values_are_refused() {
    type Edit = fn(&mut Manifest);
    let cases: [(&str, Edit); 6] = [
        ("elevation", |m| m.params.grid.elevation_max = 120.0),
        ("distance", |m| m.params.grid.distance = -3.0),
        ("render_size", |m| m.params.render_size = u32::MAX),
        ("framing_margin", |m| m.params.framing_margin = -1.0),
        ("format_version", |m| m.format_version = 7),
        ("viewpoints", |m| m.n_viewpoints = 3),
    ];
    for (what, f) in cases {
        let t = tempfile::tempdir().unwrap();
        let dir = copy_golden(t.path(), "v1");
        edit_manifest(&dir, f);
        let e = open_err(&dir);
        assert!(
            e.contains("MANIFEST.vdx") && e.contains(what),
            "{what}: {e}"
        );
        let probs = verify_problems(&dir);
        assert!(probs.contains(what), "{what}: {probs}");
    }
}

#[test]
fn categories_that_do_not_tile_the_rows_fail_verify() {
    type Edit = fn(&mut Manifest);
    let cases: [Edit; 3] = [
        |m| m.categories[1].start += 1,                // a gap
        |m| m.categories[1].start -= 1,                // an overlap
        |m| m.categories.last_mut().unwrap().end -= 1, // a short cover
    ];
    for f in cases {
        let t = tempfile::tempdir().unwrap();
        let dir = copy_golden(t.path(), "v1");
        edit_manifest(&dir, f);
        refused_everywhere(&dir, &["MANIFEST.vdx", "categor"]);
    }
}

/// `viewdex query` on an index whose every shard has one flipped bit: exit
/// 2 and the shard and block named, not a confident wrong answer.
#[test]
fn query_cli_fails_on_a_flipped_matrix_bit() {
    let t = tempfile::tempdir().unwrap();
    let idx = t.path().join("idx");
    support::fixture_index(&idx, "az=90,el=0", "chair");
    let img = t.path().join("chair.png");
    support::render_crop(support::CHAIR, 64, &img);
    let pose = support::root().join(support::TINY_POSE);
    let query = || {
        viewdex(&[
            "query",
            "-i",
            idx.to_str().unwrap(),
            img.to_str().unwrap(),
            "--backend",
            "tract",
            "--pose-model",
            pose.to_str().unwrap(),
        ])
    };
    let (code, _, err) = query();
    assert_eq!(code, 0, "{err}");
    for v in 0..4 {
        flip(&idx.join(format!("shard-{v:05}.vdx")), 128 + 41, 0x08);
    }
    let (code, out, err) = query();
    assert_eq!(code, 2, "answered from a corrupt shard: {out}");
    assert!(
        err.contains("shard-0000") && err.contains("block 0") && err.contains("checksum"),
        "{err}"
    );
}

#[test]
fn check_data_finds_a_corrupt_shard_up_front() {
    let t = tempfile::tempdir().unwrap();
    let clean = copy_golden(t.path(), "v1");
    Index::open(&clean).unwrap().check_data().unwrap();
    let t = tempfile::tempdir().unwrap();
    let dir = flipped_matrix(t.path());
    let e = Index::open(&dir).unwrap().check_data().unwrap_err();
    assert!(e.to_string().contains("shard-00001.vdx"), "{e}");
}
