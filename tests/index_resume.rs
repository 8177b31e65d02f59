//! Kill-and-resume: a writer in a child process (this test binary, started
//! again with VIEWDEX_RESUME_CHILD set) is SIGKILLed mid-build, twice; the
//! resumed build must equal one built in one go, byte for byte.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use viewdex::bench::{
    synthetic_descriptors, synthetic_index_of, synthetic_models, synthetic_params, Mixture,
};
use viewdex::index::{Dtype, Index, IndexWriter, Metric};
use viewdex::search::HnswParams;

const N: usize = 300;
const NV: usize = 4;
const DIM: usize = 16;
const ENV: &str = "VIEWDEX_RESUME_CHILD";

fn mix() -> Mixture {
    Mixture::new(DIM, 5, 0.3, 5)
}

fn hnsw() -> Option<HnswParams> {
    Some(HnswParams {
        m: 6,
        ef_construction: 30,
        seed: 3,
    })
}

/// Puts every pending row (row 7 is skipped), `delay` after each.
fn fill(w: &mut IndexWriter, delay: Duration) {
    let mix = mix();
    let mut buf = vec![0.0; NV * DIM];
    for row in w.pending_rows() {
        let i = synthetic_index_of(&w.models()[row as usize].id);
        if i == 7 {
            w.skip(row, "failed to render").unwrap();
        } else {
            synthetic_descriptors(&mix, i, NV, &mut buf);
            w.put(row, &buf).unwrap();
        }
        std::thread::sleep(delay);
    }
}

fn params() -> viewdex::index::IndexParams {
    synthetic_params(DIM, NV, Dtype::F16, Metric::L2)
}

/// The child: creates (or resumes) the build and fills it slowly.
#[test]
fn resume_child_writer() {
    let Ok(dir) = std::env::var(ENV) else { return };
    let dir = Path::new(&dir);
    let mut w = if dir.join(".build").exists() {
        IndexWriter::resume(dir).unwrap()
    } else {
        IndexWriter::create(dir, params(), synthetic_models(N, 3)).unwrap()
    };
    w.set_sync_every(5);
    fill(&mut w, Duration::from_millis(3));
    w.finish(hnsw()).unwrap();
}

fn journal_records(dir: &Path) -> usize {
    // Each record here is 8 + 9 bytes (puts) or longer (skips): a lower bound
    // on progress is enough.
    std::fs::metadata(dir.join(".build/journal.log"))
        .map(|m| (m.len() as usize).saturating_sub(8) / 17)
        .unwrap_or(0)
}

fn run_child_and_kill(dir: &Path, after_records: usize) {
    let exe = std::env::current_exe().unwrap();
    let mut child = Command::new(exe)
        .args([
            "--exact",
            "index_resume::resume_child_writer",
            "--nocapture",
            "--test-threads",
            "1",
        ])
        .env(ENV, dir)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    while journal_records(dir) < after_records {
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "child made no progress"
        );
        if let Some(st) = child.try_wait().unwrap() {
            panic!("child exited early: {st}");
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
}

fn read_dir_bytes(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| {
            let e = e.unwrap();
            (
                e.file_name().into_string().unwrap(),
                std::fs::read(e.path()).unwrap(),
            )
        })
        .collect();
    v.sort();
    v
}

#[test]
fn killed_build_resumes_to_the_same_index() {
    let killed = tempfile::tempdir().unwrap();
    run_child_and_kill(killed.path(), 60);
    assert!(!killed.path().join("MANIFEST.vdx").exists());
    assert!(
        Index::open(killed.path()).is_err(),
        "a killed build opened as an index"
    );
    let pending1 = IndexWriter::resume(killed.path())
        .unwrap()
        .pending_rows()
        .len();
    assert!(
        pending1 > 0 && pending1 < N - 50,
        "pending after first kill: {pending1}"
    );

    run_child_and_kill(killed.path(), 150);
    let mut w = IndexWriter::resume(killed.path()).unwrap();
    let pending2 = w.pending_rows();
    assert!(
        pending2.len() < pending1 && !pending2.is_empty(),
        "{} vs {pending1}",
        pending2.len()
    );
    fill(&mut w, Duration::ZERO);
    w.finish(hnsw()).unwrap();

    let whole = tempfile::tempdir().unwrap();
    let mut w = IndexWriter::create(whole.path(), params(), synthetic_models(N, 3)).unwrap();
    fill(&mut w, Duration::ZERO);
    w.finish(hnsw()).unwrap();

    let a = read_dir_bytes(killed.path());
    let b = read_dir_bytes(whole.path());
    assert_eq!(
        a.iter().map(|x| &x.0).collect::<Vec<_>>(),
        b.iter().map(|x| &x.0).collect::<Vec<_>>()
    );
    for ((name, x), (_, y)) in a.iter().zip(&b) {
        assert!(x == y, "{name} differs between resumed and one-go builds");
    }
    let idx = Index::open(killed.path()).unwrap();
    assert_eq!(idx.manifest.n_models as usize, N - 1);
    let mut ids: Vec<u64> = (0..idx.n_models())
        .map(|r| synthetic_index_of(idx.model(r).unwrap().id))
        .collect();
    ids.sort();
    let want: Vec<u64> = (0..N as u64).filter(|&i| i != 7).collect();
    assert_eq!(ids, want, "models lost or duplicated");
    assert!(viewdex::index::verify(killed.path()).unwrap().is_clean());
}

#[test]
fn resume_after_a_kill_during_finish() {
    // Simulate a finish killed after some final files were renamed into
    // place but before the manifest: resume must complete it.
    let d = tempfile::tempdir().unwrap();
    let mut w = IndexWriter::create(d.path(), params(), synthetic_models(40, 2)).unwrap();
    fill(&mut w, Duration::ZERO);
    w.commit().unwrap();
    drop(w);
    std::fs::write(d.path().join("shard-00000.vdx"), b"half-written garbage").unwrap();
    std::fs::write(d.path().join("shard-00001.vdx.tmp"), b"temp").unwrap();
    assert!(Index::open(d.path()).is_err());
    let w = IndexWriter::resume(d.path()).unwrap();
    assert!(w.pending_rows().is_empty());
    w.finish(None).unwrap();
    let idx = Index::open(d.path()).unwrap();
    assert_eq!(idx.manifest.n_models, 39);
    assert!(viewdex::index::verify(d.path()).unwrap().is_clean());
    assert!(
        IndexWriter::resume(d.path()).is_err(),
        "resume of a complete index"
    );
    assert!(IndexWriter::create(d.path(), params(), synthetic_models(3, 1)).is_err());
}

#[test]
fn torn_journal_tail_is_cut_and_a_corrupt_record_is_reported() {
    let d = tempfile::tempdir().unwrap();
    let mut w = IndexWriter::create(d.path(), params(), synthetic_models(20, 2)).unwrap();
    w.set_sync_every(1);
    let mix = mix();
    let mut buf = vec![0.0; NV * DIM];
    for row in 0..6u32 {
        let i = synthetic_index_of(&w.models()[row as usize].id);
        synthetic_descriptors(&mix, i, NV, &mut buf);
        w.put(row, &buf).unwrap();
    }
    drop(w);
    let j = d.path().join(".build/journal.log");
    let good = std::fs::read(&j).unwrap();
    // A torn last record (as a crash mid-append leaves) is ignored.
    let mut torn = good.clone();
    torn.extend_from_slice(&[9, 0, 0, 0, 1, 2]);
    std::fs::write(&j, &torn).unwrap();
    let mut w = IndexWriter::resume(d.path()).unwrap();
    assert_eq!(w.pending_rows().len(), 14);
    assert_eq!(std::fs::read(&j).unwrap(), good, "torn tail not cut");
    fill(&mut w, Duration::ZERO);
    drop(w);
    // A damaged record before the end is corruption, reported with the file.
    let mut bad = std::fs::read(&j).unwrap();
    bad[8 + 8] ^= 0xff; // payload byte of the first record
    std::fs::write(&j, &bad).unwrap();
    let e = IndexWriter::resume(d.path())
        .err()
        .expect("resumed over a corrupt journal");
    assert!(e.to_string().contains("journal.log"), "{e}");
}

/// Puts rows `0..n` of a fresh build (sync every row) and drops the writer,
/// as a kill would leave it.
fn partial_build(dir: &Path, n: u32) {
    let mut w = IndexWriter::create(dir, params(), synthetic_models(20, 2)).unwrap();
    w.set_sync_every(1);
    let mix = mix();
    let mut buf = vec![0.0; NV * DIM];
    for row in 0..n {
        let i = synthetic_index_of(&w.models()[row as usize].id);
        synthetic_descriptors(&mix, i, NV, &mut buf);
        w.put(row, &buf).unwrap();
    }
}

#[test]
fn a_second_writer_fails_at_once_naming_the_holder() {
    let d = tempfile::tempdir().unwrap();
    let w = IndexWriter::create(d.path(), params(), synthetic_models(20, 2)).unwrap();
    let pid = std::process::id().to_string();
    for e in [
        IndexWriter::resume(d.path()).err(),
        IndexWriter::create(d.path(), params(), synthetic_models(20, 2)).err(),
    ] {
        let e = e.expect("a second writer got in").to_string();
        assert!(e.contains("another writer") && e.contains(&pid), "{e}");
    }
    // The second writer destroyed nothing: the first goes on to the end.
    assert!(d.path().join(".build/journal.log").is_file());
    let mut w = w;
    fill(&mut w, Duration::ZERO);
    w.finish(None).unwrap();
    assert!(viewdex::index::verify(d.path()).unwrap().is_clean());
    // Released with the writer: the finished index can be built on again.
    assert!(IndexWriter::resume(d.path())
        .err()
        .unwrap()
        .to_string()
        .contains("already complete"));
}

#[test]
fn a_raw_row_changed_on_disk_is_redone_not_indexed() {
    let d = tempfile::tempdir().unwrap();
    partial_build(d.path(), 6);
    // One flipped bit in row 3 of viewpoint 1's raw shard.
    let raw = d.path().join(".build/raw-00001.f32");
    let mut b = std::fs::read(&raw).unwrap();
    b[3 * DIM * 4 + 5] ^= 0x10;
    std::fs::write(&raw, &b).unwrap();
    let mut w = IndexWriter::resume(d.path()).unwrap();
    assert_eq!(w.redone_rows(), &[3]);
    assert_eq!(w.pending_rows().len(), 15);
    assert!(w.pending_rows().contains(&3));
    fill(&mut w, Duration::ZERO);
    w.finish(None).unwrap();

    let whole = tempfile::tempdir().unwrap();
    let mut w = IndexWriter::create(whole.path(), params(), synthetic_models(20, 2)).unwrap();
    fill(&mut w, Duration::ZERO);
    w.finish(None).unwrap();
    let strip = |v: Vec<(String, Vec<u8>)>| -> Vec<(String, Vec<u8>)> {
        v.into_iter().filter(|(n, _)| !n.starts_with('.')).collect()
    };
    assert!(
        strip(read_dir_bytes(d.path())) == strip(read_dir_bytes(whole.path())),
        "redone build differs from a one-go build"
    );
}

#[test]
fn finish_refuses_a_raw_row_that_changed_under_it() {
    let d = tempfile::tempdir().unwrap();
    let mut w = IndexWriter::create(d.path(), params(), synthetic_models(20, 2)).unwrap();
    fill(&mut w, Duration::ZERO);
    w.commit().unwrap();
    let raw = d.path().join(".build/raw-00000.f32");
    let mut b = std::fs::read(&raw).unwrap();
    b[10 * DIM * 4] ^= 1;
    std::fs::write(&raw, &b).unwrap();
    let e = w.finish(None).expect_err("finished over a corrupt row");
    assert!(e.to_string().contains("resume the build"), "{e}");
    assert!(!d.path().join("MANIFEST.vdx").exists());
}

#[test]
fn a_zero_length_journal_record_mid_file_is_corruption_not_the_end() {
    let d = tempfile::tempdir().unwrap();
    partial_build(d.path(), 6);
    let j = d.path().join(".build/journal.log");
    let mut b = std::fs::read(&j).unwrap();
    b[8..12].copy_from_slice(&0u32.to_le_bytes());
    std::fs::write(&j, &b).unwrap();
    let e = IndexWriter::resume(d.path())
        .err()
        .expect("a zero-length record silently dropped the rest");
    assert!(e.to_string().contains("journal.log"), "{e}");
    // …while zeros to the end (a crash after the file grew) are a torn tail.
    partial_build(&d.path().join("b"), 6);
    let j = d.path().join("b/.build/journal.log");
    let mut b = std::fs::read(&j).unwrap();
    b.extend_from_slice(&[0u8; 4096]);
    std::fs::write(&j, &b).unwrap();
    assert_eq!(
        IndexWriter::resume(&d.path().join("b"))
            .unwrap()
            .pending_rows()
            .len(),
        14
    );
}

#[test]
fn stale_temp_files_are_cleaned_and_bad_hnsw_settings_refused() {
    let d = tempfile::tempdir().unwrap();
    partial_build(d.path(), 2);
    std::fs::write(d.path().join("shard-00002.vdx.tmp"), b"left by a kill").unwrap();
    std::fs::create_dir(d.path().join(".build.tmp")).unwrap();
    let w = IndexWriter::resume(d.path()).unwrap();
    assert!(!d.path().join("shard-00002.vdx.tmp").exists());
    assert!(!d.path().join(".build.tmp").exists());
    drop(w);
    let e = IndexWriter::create_planned(
        &d.path().join("m"),
        params(),
        synthetic_models(3, 1),
        Some(Some(HnswParams {
            m: 5000,
            ef_construction: 200,
            seed: 1,
        })),
    )
    .err()
    .expect("m 5000 accepted");
    assert!(e.to_string().contains("5000"), "{e}");
}
