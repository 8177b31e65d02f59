//! The index reader on mutated copies of the golden index with silhouettes
//! (`tests/golden/v1-silhouettes`): one file of it is changed (bytes XORed,
//! or cut short, optionally with its checksums recomputed so the semantic
//! checks behind them are reached; or, for the manifest, its JSON replaced
//! and written back through `Manifest::write`), then the index is opened,
//! described, searched (exact and HNSW) and read row by row, and `verify`
//! runs. Any panic, abort or hang is a crash; errors are the point.
#![no_main]
use libfuzzer_sys::fuzz_target;
#[path = "support.rs"]
mod support;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use viewdex::index::format::{FileHeader, HEADER_LEN};
use viewdex::index::{Index, Manifest};
use viewdex::search::{search_shard, Method, Searcher};

const GOLDEN: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/golden/v1-silhouettes");

struct Fixture {
    dir: PathBuf,
    files: Vec<(String, Vec<u8>)>,
}

fn fixture() -> &'static Fixture {
    static F: OnceLock<Fixture> = OnceLock::new();
    F.get_or_init(|| {
        let dir = std::env::temp_dir().join(format!("viewdex-fuzz-index-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let mut files: Vec<(String, Vec<u8>)> = std::fs::read_dir(GOLDEN)
            .expect("golden index")
            .map(|e| {
                let e = e.unwrap();
                let name = e.file_name().into_string().unwrap();
                let bytes = std::fs::read(e.path()).unwrap();
                std::fs::write(dir.join(&name), &bytes).unwrap();
                (name, bytes)
            })
            .collect();
        files.sort();
        Fixture { dir, files }
    })
}

/// Recomputes a file's block checksums, table checksum and header checksum
/// from its (possibly mutated) header fields, where they are in range.
fn reseal(b: &mut [u8]) {
    if b.len() < HEADER_LEN {
        return;
    }
    let mut h: FileHeader = bytemuck::pod_read_unaligned(&b[..HEADER_LEN]);
    let (d0, dl, t0) = (h.data_offset as usize, h.data_len as usize, h.table_offset as usize);
    let bs = h.block_size as usize;
    let n = h.n_blocks as usize;
    if bs > 0
        && d0.checked_add(dl).is_some_and(|e| e <= b.len())
        && t0.checked_add(4 * n).is_some_and(|e| e <= b.len())
        && n == dl.div_ceil(bs)
    {
        for i in 0..n {
            let s = d0 + i * bs;
            let e = (s + bs).min(d0 + dl);
            let c = crc32fast::hash(&b[s..e]);
            b[t0 + 4 * i..t0 + 4 * i + 4].copy_from_slice(&c.to_le_bytes());
        }
        h.table_crc = crc32fast::hash(&b[t0..t0 + 4 * n]);
    }
    h.header_crc = h.compute_crc();
    b[..HEADER_LEN].copy_from_slice(bytemuck::bytes_of(&h));
}

fn exercise(dir: &Path) {
    if let Ok(index) = Index::open(dir) {
        let _ = serde_json::to_string(&index.info());
        let dim = index.manifest.params.dim as usize;
        let q = vec![0.25f32; dim];
        let mut searcher = Searcher::new();
        for shard in &index.shards {
            let _ = search_shard(shard, &q, 3, Method::Exact, None, &mut searcher);
            let _ = search_shard(shard, &q, 3, Method::Hnsw { ef: 8 }, None, &mut searcher);
            let _ = search_shard(shard, &q, 2, Method::Exact, Some((0, 1)), &mut searcher);
        }
        for r in 0..index.models.len().min(64) {
            let _ = index.models.get(r).map(|m| m.id.len());
        }
        if let Some(s) = &index.silhouettes {
            for r in 0..index.manifest.n_models.min(8) {
                let _ = s.row(r);
                let _ = s.get(r, 0);
            }
        }
    }
    let _ = viewdex::index::verify(dir);
}

fuzz_target!(|data: &[u8]| {
    support::quiet_caught_panics();
    let f = fixture();
    let [pick, mode, rest @ ..] = data else {
        return;
    };
    let (name, orig) = &f.files[*pick as usize % f.files.len()];
    let path = f.dir.join(name);
    if mode & 4 != 0 && name == "MANIFEST.vdx" {
        // The JSON itself, written back in a valid container.
        match serde_json::from_slice::<Manifest>(rest) {
            Ok(m) => {
                if m.write(&path).is_err() {
                    return;
                }
            }
            Err(_) => return,
        }
    } else {
        let mut b = orig.clone();
        let mut ops = rest.chunks_exact(3);
        if mode & 2 != 0 {
            if let Some(op) = ops.next() {
                let at = u16::from_le_bytes([op[0], op[1]]) as usize;
                b.truncate(at.min(b.len()));
            }
        }
        for op in ops {
            if b.is_empty() {
                break;
            }
            let at = u16::from_le_bytes([op[0], op[1]]) as usize % b.len();
            b[at] ^= op[2];
        }
        if mode & 1 != 0 {
            reseal(&mut b);
        }
        std::fs::write(&path, &b).unwrap();
    }
    exercise(&f.dir);
    std::fs::write(&path, orig).unwrap();
});
