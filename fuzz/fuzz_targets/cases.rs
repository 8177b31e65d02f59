//! The fuzz cases, shared by the libFuzzer targets (`fuzz/`, nightly) and
//! by `tests/fuzz_regressions.rs`, which replays every committed corpus
//! input and every crash ever found through the same code on stable.
//! Each case takes arbitrary bytes; returning is success, whatever error
//! viewdex reports. A panic that escapes, an abort or a hang is a bug.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use viewdex::index::format::{FileHeader, HEADER_LEN};
use viewdex::index::{search_shard, Index, Manifest, Method};
use viewdex::search::Searcher;

/// Load limits scaled to libFuzzer's memory limit (the defaults allow
/// models of gigabytes): far above any input the fuzzer makes, so every
/// check still runs, low enough that a pass never nears `-rss_limit_mb`.
pub fn limits() -> viewdex::mesh::Limits {
    viewdex::mesh::Limits {
        max_vertices: 2_000_000,
        max_triangles: 4_000_000,
        max_buffer_bytes: 64 << 20,
        max_texture_pixels: 16 << 20,
        ..Default::default()
    }
}

/// OBJ from bytes (there is no folder, so `mtllib` finds nothing).
pub fn mesh_obj(data: &[u8]) {
    let opts = viewdex::mesh::LoadOptions {
        load_textures: true,
        limits: limits(),
        ..Default::default()
    };
    let _ = viewdex::mesh::load_bytes(Path::new("/nonexistent-fuzz/model.obj"), data, &opts);
}

/// glTF (JSON) or GLB from bytes: bit 0 of the first byte picks which,
/// bit 1 whether textures are decoded. Buffers and images can only be
/// data: URIs or the GLB chunk, so every accessor, sparse, node-tree and
/// image path is reached from the bytes alone.
pub fn mesh_gltf(data: &[u8]) {
    let Some((&pick, rest)) = data.split_first() else {
        return;
    };
    let name = if pick & 1 == 0 {
        "/nonexistent-fuzz/model.gltf"
    } else {
        "/nonexistent-fuzz/model.glb"
    };
    let opts = viewdex::mesh::LoadOptions {
        load_textures: pick & 2 != 0,
        limits: limits(),
        ..Default::default()
    };
    let _ = viewdex::mesh::load_bytes(Path::new(name), rest, &opts);
}

/// A query photo (PNG or JPEG, EXIF orientation, alpha) from bytes.
pub fn photo(data: &[u8]) {
    if let Ok(img) = viewdex::render::image_io::decode_photo(Path::new("photo"), data) {
        assert_eq!(
            img.data.len(),
            img.width as usize * img.height as usize * 3,
            "decoded size does not match its dimensions"
        );
    }
}

/// The index reader on a mutated copy of the golden index with
/// silhouettes (`tests/golden/v1-silhouettes`). Byte 0 picks the file
/// (sorted names), byte 1 the mode: bit 0 recompute its checksums (so the
/// semantic checks behind them are reached), bit 1 cut it short at the
/// first op's offset, bit 2 (manifest only) take the rest as the manifest's
/// JSON, written back through `Manifest::write`. Otherwise the rest is ops
/// of 3 bytes: offset u16 LE, XOR mask. The index is then opened,
/// described, searched (exact, HNSW, a row range) and read row by row, and
/// `verify` runs; the file is restored after.
pub fn index_reader(data: &[u8]) {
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
}

/// Removes the scratch copy of the golden index `index_reader` works in.
pub fn remove_index_scratch() {
    if let Some(f) = FIXTURE.get() {
        let _ = std::fs::remove_dir_all(&f.dir);
    }
}

/// The golden index: the fuzz crate (in `fuzz/`) and the main package's
/// tests both compile this file, with different manifest dirs.
fn golden() -> PathBuf {
    let here = Path::new(env!("CARGO_MANIFEST_DIR"));
    let main = here.join("tests/golden/v1-silhouettes");
    if main.is_dir() {
        main
    } else {
        here.join("../tests/golden/v1-silhouettes")
    }
}

struct Fixture {
    dir: PathBuf,
    files: Vec<(String, Vec<u8>)>,
}

static FIXTURE: OnceLock<Fixture> = OnceLock::new();

fn fixture() -> &'static Fixture {
    FIXTURE.get_or_init(|| {
        let dir = std::env::temp_dir().join(format!("viewdex-fuzz-index-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let mut files: Vec<(String, Vec<u8>)> = std::fs::read_dir(golden())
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
    let (d0, dl, t0) = (
        h.data_offset as usize,
        h.data_len as usize,
        h.table_offset as usize,
    );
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
        for shard in index.segments.iter().flat_map(|s| s.shards.iter()) {
            let _ = search_shard(shard, &q, 3, Method::Exact, None, &mut searcher);
            let _ = search_shard(shard, &q, 3, Method::Hnsw { ef: 8 }, None, &mut searcher);
            let _ = search_shard(shard, &q, 2, Method::Exact, Some((0, 1)), &mut searcher);
        }
        for r in 0..index.n_models().min(64) {
            let _ = index.model(r).map(|m| m.id.len());
        }
        if let Some(s) = &index.segments[0].silhouettes {
            for r in 0..index.manifest.n_models.min(8) {
                let _ = s.row(r);
                let _ = s.get(r, 0);
            }
        }
    }
    let _ = viewdex::index::verify(dir);
}
