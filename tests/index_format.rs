//! Format round trip, corruption and truncation detection, error kinds.

use std::path::{Path, PathBuf};
use viewdex::bench::{synthetic_descriptors, synthetic_index_of, synthetic_params, Mixture};
use viewdex::index::format::{FileHeader, HEADER_LEN};
use viewdex::index::shard::Shard;
use viewdex::index::{search_shard, verify, Dtype, Index, IndexError, IndexWriter, Method, Metric};
use viewdex::search::rows::RowSource;
use viewdex::search::{HnswParams, Searcher};

const NV: usize = 3;
const DIM: usize = 24;

/// Builds 40 models over 3 categories, 3 viewpoints; rows 5 and 17 skipped.
fn build(dir: &Path, dtype: Dtype, metric: Metric, hnsw: bool) -> Mixture {
    let mix = Mixture::new(DIM, 4, 0.3, 11);
    let models = viewdex::bench::synthetic_models(40, 3);
    let mut w = IndexWriter::create(dir, synthetic_params(DIM, NV, dtype, metric), models).unwrap();
    w.set_sync_every(7);
    let mut buf = vec![0.0; NV * DIM];
    for row in w.pending_rows() {
        if row == 5 || row == 17 {
            w.skip(row, "mesh has no faces").unwrap();
            continue;
        }
        let i = synthetic_index_of(&w.models()[row as usize].id);
        synthetic_descriptors(&mix, i, NV, &mut buf);
        w.put(row, &buf).unwrap();
    }
    let hp = hnsw.then_some(HnswParams {
        m: 4,
        ef_construction: 20,
        seed: 1,
    });
    let s = w.finish(hp).unwrap();
    assert_eq!(s.n_models, 38);
    assert_eq!(s.n_skipped, 2);
    assert!(!dir.join(".build").exists());
    mix
}

#[test]
fn round_trip_all_dtypes() {
    for (dtype, tol) in [
        (Dtype::F32, 0.0),
        (Dtype::F16, 1e-3),
        (Dtype::I8Row, 1e-2),
        (Dtype::I8Shard, 1e-2),
    ] {
        let t = tempfile::tempdir().unwrap();
        let mix = build(t.path(), dtype, Metric::L2, true);
        let idx = Index::open(t.path()).unwrap();
        let m = &idx.manifest;
        assert_eq!(m.n_models, 38);
        assert_eq!(m.n_viewpoints as usize, NV);
        assert_eq!(m.params.dtype, dtype);
        assert_eq!(m.skipped.len(), 2);
        assert_eq!(m.skipped[0].reason, "mesh has no faces");
        // Categories are contiguous, cover every row, and match each record.
        let names: Vec<_> = m.categories.iter().map(|c| c.name.as_str()).collect();
        assert_eq!(names, ["cat00", "cat01", "cat02"]);
        let mut seen = std::collections::HashSet::new();
        for (ci, c) in m.categories.iter().enumerate() {
            for row in c.start..c.end {
                let info = idx.model(row).unwrap();
                assert_eq!(info.category as usize, ci);
                assert!(info
                    .id
                    .ends_with(&format!("{}", synthetic_index_of(info.id))));
                assert_eq!(
                    info.source_path,
                    format!("synthetic/{}.obj", synthetic_index_of(info.id))
                );
                let i = synthetic_index_of(info.id);
                assert_eq!(format!("cat{:02}", i % 3), c.name);
                assert!(seen.insert(i));
            }
        }
        assert_eq!(seen.len(), 38);
        // The skipped models are the ones at rows 5 and 17 of the grouped order.
        let skipped: Vec<_> = m.skipped.iter().map(|s| s.id.clone()).collect();
        for s in &skipped {
            assert!(!seen.contains(&synthetic_index_of(s)));
        }
        let mut buf = vec![0.0; NV * DIM];
        let mut scratch = vec![0.0; DIM];
        for row in 0..m.n_models {
            let i = synthetic_index_of(idx.model(row).unwrap().id);
            synthetic_descriptors(&mix, i, NV, &mut buf);
            for v in 0..NV {
                let view = idx.segments[0].shards[v].rows().unwrap();
                viewdex::with_rows!(view, r => {
                    let got = r.row(row as usize, &mut scratch);
                    for j in 0..DIM {
                        let want = buf[v * DIM + j];
                        assert!((got[j] - want).abs() <= tol, "{dtype:?} row {row} v {v} j {j}: {} vs {want}", got[j]);
                    }
                });
            }
        }
        assert!(verify(t.path()).unwrap().is_clean());
    }
}

#[test]
fn cosine_rows_are_stored_normalised() {
    let t = tempfile::tempdir().unwrap();
    let mix = Mixture::new(DIM, 4, 0.3, 2);
    let mut w = IndexWriter::create(
        t.path(),
        synthetic_params(DIM, 1, Dtype::F32, Metric::Cosine),
        viewdex::bench::synthetic_models(5, 1),
    )
    .unwrap();
    let mut buf = vec![0.0; DIM];
    for row in 0..5 {
        mix.point(row as u64, &mut buf);
        buf.iter_mut().for_each(|x| *x *= 3.0 + row as f32);
        w.put(row, &buf).unwrap();
    }
    w.finish(None).unwrap();
    let idx = Index::open(t.path()).unwrap();
    let mut q = vec![0.0; DIM];
    mix.point(2, &mut q);
    q.iter_mut().for_each(|x| *x *= 10.0);
    let hits = search_shard(
        &idx.segments[0].shards[0],
        &q,
        1,
        Method::Exact,
        None,
        &mut Searcher::new(),
    )
    .unwrap();
    assert_eq!(hits[0].row, 2);
    assert!(hits[0].distance.abs() < 1e-5);
}

fn files(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    v.sort();
    v
}

fn flip(path: &Path, offset: u64) {
    let mut b = std::fs::read(path).unwrap();
    b[offset as usize] ^= 0x5a;
    std::fs::write(path, b).unwrap();
}

fn header(path: &Path) -> FileHeader {
    let b = std::fs::read(path).unwrap();
    bytemuck::pod_read_unaligned(&b[..HEADER_LEN])
}

/// Opens and searches everything; must not panic, whatever the damage.
fn try_use(dir: &Path) -> Result<(), String> {
    let idx = Index::open(dir).map_err(|e| e.to_string())?;
    let q = vec![0.1; DIM];
    let mut s = Searcher::new();
    for sh in &idx.segments[0].shards {
        search_shard(sh, &q, 5, Method::Exact, None, &mut s).map_err(|e| e.to_string())?;
        search_shard(sh, &q, 5, Method::Hnsw { ef: 16 }, None, &mut s)
            .map_err(|e| e.to_string())?;
    }
    for r in 0..idx.n_models() {
        idx.model(r).map_err(|e| e.to_string())?;
    }
    Ok(())
}

#[test]
fn every_flipped_region_is_reported() {
    let base = tempfile::tempdir().unwrap();
    build(base.path(), Dtype::F32, Metric::L2, true);
    let shard0 = base.path().join("shard-00000.vdx");
    let sh = Shard::open(&shard0, None).unwrap();
    let (m, h) = (sh.meta, sh.file.header);
    drop(sh);
    let models_h = header(&base.path().join("models.vdx"));
    let man_h = header(&base.path().join("MANIFEST.vdx"));
    // (file, offset, region verify must name, whether open must fail)
    let cases: Vec<(&str, u64, &str, bool)> = vec![
        ("shard-00000.vdx", 9, "file", true),  // header: version byte
        ("shard-00000.vdx", 70, "file", true), // header: meta
        ("shard-00000.vdx", m.matrix_offset + 13, "matrix", false), // matrix
        ("shard-00000.vdx", m.graph_offset + 200, "graph", false), // graph links
        ("shard-00000.vdx", h.table_offset + 1, "file", true), // block table
        ("models.vdx", 20, "file", true),      // header
        ("models.vdx", 128 + 33, "model table", false), // records
        (
            "models.vdx",
            models_h.table_offset - 70,
            "model table",
            false,
        ), // string heap
        ("MANIFEST.vdx", 30, "file", true),    // header
        ("MANIFEST.vdx", man_h.data_offset + 10, "file", true), // JSON
    ];
    for (file, off, region, open_fails) in cases {
        let t = tempfile::tempdir().unwrap();
        for f in files(base.path()) {
            std::fs::copy(&f, t.path().join(f.file_name().unwrap())).unwrap();
        }
        let p = t.path().join(file);
        flip(&p, off);
        let rep = verify(t.path()).unwrap();
        assert!(!rep.is_clean(), "{file}@{off}: verify found nothing");
        assert!(
            rep.problems
                .iter()
                .any(|pr| pr.file == p && pr.region.contains(region)),
            "{file}@{off}: {:?}",
            rep.problems
        );
        let used = std::panic::catch_unwind(|| try_use(t.path()));
        let used = used.unwrap_or_else(|_| panic!("{file}@{off}: panicked"));
        if open_fails {
            let e = Index::open(t.path())
                .err()
                .unwrap_or_else(|| panic!("{file}@{off}: opened"));
            assert!(e.to_string().contains(file), "{e}");
        } else {
            let _ = used; // may succeed (data is only checked by verify) or fail cleanly
        }
    }
}

#[test]
fn graph_links_out_of_range_give_an_error_not_a_panic() {
    let t = tempfile::tempdir().unwrap();
    build(t.path(), Dtype::F32, Metric::L2, true);
    let p = t.path().join("shard-00001.vdx");
    let sh = Shard::open(&p, None).unwrap();
    let g = sh.graph().unwrap().unwrap();
    let level0_off = g.level0.as_ptr() as u64 - sh.file.bytes().as_ptr() as u64;
    drop(sh);
    // Overwrite every level-0 link with a huge id (count fields kept).
    let mut b = std::fs::read(&p).unwrap();
    let stride = 1 + 2 * 4;
    for node in 0..38usize {
        for j in 1..stride {
            let o = level0_off as usize + 4 * (node * stride + j);
            b[o..o + 4].copy_from_slice(&u32::MAX.to_le_bytes());
        }
    }
    std::fs::write(&p, b).unwrap();
    let idx = Index::open(t.path()).unwrap();
    let e = search_shard(
        &idx.segments[0].shards[1],
        &[0.1; DIM],
        5,
        Method::Hnsw { ef: 16 },
        None,
        &mut Searcher::new(),
    )
    .unwrap_err();
    assert!(e.to_string().contains("shard-00001.vdx"), "{e}");
    assert!(!verify(t.path()).unwrap().is_clean());
}

#[test]
fn truncation_wrong_magic_version_missing_incomplete() {
    let t = tempfile::tempdir().unwrap();
    build(t.path(), Dtype::F16, Metric::L2, false);
    let dir = t.path();
    let s2 = dir.join("shard-00002.vdx");
    let orig = std::fs::read(&s2).unwrap();

    // Truncated by one byte, and to half a header.
    for len in [orig.len() - 1, 60] {
        std::fs::write(&s2, &orig[..len]).unwrap();
        match Index::open(dir) {
            Err(IndexError::Truncated { path, .. }) => assert_eq!(path, s2),
            Err(e) => panic!("len {len}: {e}"),
            Ok(_) => panic!("len {len}: opened"),
        }
        let rep = verify(dir).unwrap();
        assert!(rep
            .problems
            .iter()
            .any(|p| p.file == s2 && p.message.contains("truncated")));
    }
    // A foreign file.
    std::fs::write(&s2, vec![7u8; 4096]).unwrap();
    assert!(matches!(
        Index::open(dir),
        Err(IndexError::WrongMagic { .. })
    ));
    // Another kind of index file under a shard's name.
    std::fs::copy(dir.join("models.vdx"), &s2).unwrap();
    assert!(matches!(
        Index::open(dir),
        Err(IndexError::WrongMagic { .. })
    ));
    // A newer version with a valid header checksum.
    let mut b = orig.clone();
    let mut h: FileHeader = bytemuck::pod_read_unaligned(&b[..HEADER_LEN]);
    h.version = 99;
    h.header_crc = h.compute_crc();
    b[..HEADER_LEN].copy_from_slice(bytemuck::bytes_of(&h));
    std::fs::write(&s2, &b).unwrap();
    match Index::open(dir) {
        Err(IndexError::UnsupportedVersion {
            found: 99, path, ..
        }) => assert_eq!(path, s2),
        other => panic!("{:?}", other.err()),
    }
    std::fs::write(&s2, &orig).unwrap();
    assert!(Index::open(dir).is_ok());
    // Missing file.
    std::fs::remove_file(&s2).unwrap();
    match Index::open(dir) {
        Err(IndexError::Missing { path }) => assert_eq!(path, s2),
        other => panic!("{:?}", other.err()),
    }
    std::fs::write(&s2, &orig).unwrap();
    // An unfinished build is never taken for an index.
    let u = tempfile::tempdir().unwrap();
    let mut w = IndexWriter::create(
        u.path(),
        synthetic_params(DIM, NV, Dtype::F32, Metric::L2),
        viewdex::bench::synthetic_models(3, 1),
    )
    .unwrap();
    w.put(0, &vec![0.5; NV * DIM]).unwrap();
    w.commit().unwrap();
    assert!(matches!(
        Index::open(u.path()),
        Err(IndexError::Incomplete { .. })
    ));
    assert!(
        w.put(0, &vec![0.5; NV * DIM]).is_err(),
        "a row is written once"
    );
    assert!(w.put(1, &[0.5; 3]).is_err(), "wrong length");
    assert!(w.put(9, &vec![0.5; NV * DIM]).is_err(), "row out of range");
    let mut nan = vec![0.5; NV * DIM];
    nan[4] = f32::NAN;
    assert!(w.put(1, &nan).is_err(), "NaN rejected");
    assert!(w.finish(None).is_err(), "rows pending");
}

#[test]
fn swapped_in_shard_of_another_index_is_rejected() {
    let a = tempfile::tempdir().unwrap();
    let b = tempfile::tempdir().unwrap();
    build(a.path(), Dtype::F32, Metric::L2, false);
    let mix = Mixture::new(DIM, 4, 0.3, 99);
    viewdex::bench::build_synthetic(
        b.path(),
        &mix,
        38,
        3,
        synthetic_params(DIM, NV, Dtype::F32, Metric::L2),
        None,
        64,
    )
    .unwrap();
    std::fs::copy(
        b.path().join("shard-00001.vdx"),
        a.path().join("shard-00001.vdx"),
    )
    .unwrap();
    let e = Index::open(a.path()).err().expect("opened a mixed index");
    assert!(matches!(e, IndexError::Inconsistent { .. }), "{e}");
    assert!(e.to_string().contains("shard-00001.vdx"));
}

#[test]
fn empty_and_all_skipped_indexes_open_and_search() {
    for n in [0usize, 4] {
        let t = tempfile::tempdir().unwrap();
        let mut w = IndexWriter::create(
            t.path(),
            synthetic_params(DIM, NV, Dtype::I8Row, Metric::L2),
            viewdex::bench::synthetic_models(n, 2),
        )
        .unwrap();
        for row in w.pending_rows() {
            w.skip(row, "no mesh").unwrap();
        }
        let s = w
            .finish(Some(HnswParams {
                m: 4,
                ef_construction: 8,
                seed: 1,
            }))
            .unwrap();
        assert_eq!((s.n_models, s.n_skipped), (0, n as u64));
        let idx = Index::open(t.path()).unwrap();
        assert!(idx.manifest.categories.is_empty());
        let mut se = Searcher::new();
        for m in [Method::Exact, Method::Hnsw { ef: 8 }] {
            assert!(
                search_shard(&idx.segments[0].shards[0], &[0.0; DIM], 3, m, None, &mut se)
                    .unwrap()
                    .is_empty()
            );
        }
        assert!(verify(t.path()).unwrap().is_clean());
    }
}
