//! Streaming, crash-safe, resumable index writer (`index-format.md` §6).
//!
//! ```text
//! INDEX/.build/            while building (renamed from .build.tmp at create)
//!   build.vdx              params + model list (JSON container)
//!   raw-00000.f32 …        one per viewpoint, preallocated n_rows × dim × f32;
//!                          row r written in place with pwrite
//!   journal.log            append-only records "row r done(crc) | skipped(reason)"
//! INDEX/models.vdx, shard-*.vdx   written by finish (temp + fsync + rename)
//! INDEX/MANIFEST.vdx       written last: its presence = the index is complete
//! INDEX/.writer.lock       held (flock) by the one writer; names its holder
//! ```
//!
//! One writer at a time: `create` and `resume` take an exclusive lock on
//! `.writer.lock` before they look at anything, so a second builder fails
//! at once with the holder's pid, host and start time instead of racing the
//! first. The lock dies with its process, so a kill never leaves it stale.
//!
//! Every row journaled done carries the CRC-32 of its raw bytes (all
//! viewpoints, then its silhouettes): `resume` re-reads the rows and redoes
//! any whose bytes changed on disk, and `finish` refuses a raw row that
//! fails its sum, so a flipped bit in `raw-*.f32` never reaches the index.
//!
//! A row is journaled only after its data in every raw shard is fsynced
//! (batches of `sync_every` rows), so after a kill at any moment the journal
//! lists durable rows only; resume redoes exactly the others. Rows have
//! fixed slots, so nothing can be duplicated. Skipped rows are dropped at
//! finish (later rows move up; category ranges are recomputed).

use super::error::{IndexError, Result};
use super::manifest::{
    read_json_file, shard_file_name, write_json_file, CategoryRange, FileRef, IndexParams,
    Manifest, ModelEntry, SkippedModel, MANIFEST_FILE, MODELS_FILE, SILHOUETTES_FILE, SOURCES_FILE,
};
use super::models::write_models;
use super::shard::{write_shard, ShardSpec};
use super::silhouettes::write_silhouettes;
use super::sources::write_sources;
use crate::search::hnsw::HnswParams;
use memmap2::Mmap;
use rayon::prelude::*;
use std::collections::HashMap;
use std::fs::{File, OpenOptions};
use std::io::{Read, Write};
use std::os::unix::fs::FileExt;
use std::path::{Path, PathBuf};

pub const BUILD_DIR: &str = ".build";
/// A finished build's directory while it is deleted (stale if a kill
/// interrupted that; removed by the next writer).
const DONE_DIR: &str = ".build.done";
const BUILD_FILE: &str = "build.vdx";
const JOURNAL_FILE: &str = "journal.log";
const RAW_SIL_FILE: &str = "raw-sil.bin";
const MAGIC_BUILD: [u8; 8] = *b"VDXBUILD";
const JOURNAL_MAGIC: &[u8; 8] = b"VDXJRNL1";

/// The writer lock file, kept in the index folder (also after `finish`).
pub const LOCK_FILE: &str = ".writer.lock";

const ST_PENDING: u8 = 0;
const ST_INFLIGHT: u8 = 1;
/// Done, written by versions before row checksums (no sum to check).
const ST_DONE: u8 = 2;
const ST_SKIPPED: u8 = 3;
/// Done, with the CRC-32 of the row's raw bytes after the status byte.
const ST_DONE_SUM: u8 = 4;

/// Largest journal record payload; a skip reason is cut to fit, so a
/// longer length field can only be corruption.
const MAX_RECORD: usize = 4096;

/// Largest HNSW `m` the reader accepts (level 0 holds `2·m ≤ 4096` links).
pub const MAX_HNSW_M: u32 = 2048;

#[derive(serde::Serialize, serde::Deserialize)]
struct BuildSpec {
    params: IndexParams,
    models: Vec<ModelEntry>,
    /// The search structures `finish` will build, as planned at create;
    /// absent in builds started before they were recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    planned: Option<Planned>,
    /// Absolute working directory of the run that created the build:
    /// relative source paths are resolved against it, so a resume works
    /// from any directory.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    base_dir: Option<PathBuf>,
}

/// What a build was created to write, beyond its parameters.
#[derive(Clone, Copy, serde::Serialize, serde::Deserialize)]
struct Planned {
    /// HNSW graphs (`None`: exact search only).
    hnsw: Option<HnswParams>,
}

/// What `finish` produced.
#[derive(Clone, Debug, serde::Serialize)]
pub struct IndexSummary {
    pub dir: PathBuf,
    pub n_models: u64,
    pub n_skipped: u64,
    pub n_viewpoints: u32,
    pub bytes: u64,
}

/// Builds one index directory; see the module doc for the protocol.
pub struct IndexWriter {
    dir: PathBuf,
    build: PathBuf,
    spec: BuildSpec,
    raw: Vec<File>,
    /// `raw-sil.bin` (n_rows × n_viewpoints × 128 B) when the index keeps silhouettes.
    raw_sil: Option<File>,
    journal: File,
    state: Vec<u8>,
    /// CRC-32 of each done row's raw bytes, when its record carries one.
    sums: Vec<Option<u32>>,
    /// The reason journaled with each skipped row (read at open, then kept
    /// as skips are journaled).
    skip_reasons: HashMap<u32, String>,
    /// Rows journaled done whose raw bytes failed their sum at resume:
    /// pending again.
    redone: Vec<u32>,
    /// (row, status, payload after the status byte) not yet journaled.
    batch: Vec<(u32, u8, Vec<u8>)>,
    sync_every: usize,
    /// Held for the writer's lifetime; dropping it releases the lock.
    lock: File,
    /// Models skipped by the builds of a merge's inputs, listed with this
    /// build's own skipped models in the manifest.
    carried_skipped: Vec<SkippedModel>,
}

fn io(p: &Path) -> impl FnOnce(std::io::Error) -> IndexError + '_ {
    move |e| IndexError::io(p, e)
}

fn fsync_dir(p: &Path) -> Result<()> {
    File::open(p).and_then(|f| f.sync_all()).map_err(io(p))
}

/// Fault injection for the kill sweep (`tools/kill-sweep.sh`, the crash
/// tests): with `VIEWDEX_CRASH_AT=<point>:<n>` in the environment, the n-th
/// time (from 1) this process reaches `point`, it SIGKILLs itself, exactly as
/// a kill at that moment would. Points sit on each side of every fsync and
/// rename of the build protocol. Without the variable this is one load of a
/// cached `None`.
pub fn crash_point(point: &str) {
    use std::sync::atomic::{AtomicU64, Ordering};
    static HITS: AtomicU64 = AtomicU64::new(0);
    if let Some((name, n)) = crash_spec() {
        if name == point && HITS.fetch_add(1, Ordering::SeqCst) + 1 == *n {
            // SAFETY: plain syscalls; the process ends here.
            unsafe {
                libc::kill(libc::getpid(), libc::SIGKILL);
            }
        }
    }
}

/// `VIEWDEX_CRASH_AT`, parsed once.
fn crash_spec() -> &'static Option<(String, u64)> {
    static SPEC: std::sync::OnceLock<Option<(String, u64)>> = std::sync::OnceLock::new();
    SPEC.get_or_init(|| {
        let v = std::env::var("VIEWDEX_CRASH_AT").ok()?;
        let (name, n) = v.rsplit_once(':')?;
        Some((name.to_string(), n.parse().ok()?))
    })
}

/// The crash points `crash_point` knows, in build order (for the sweep).
pub const CRASH_POINTS: &[&str] = &[
    "create-before-rename",
    "create-after-rename",
    "commit-after-raw-sync",
    "commit-torn-journal",
    "commit-after-journal",
    "finish-after-models",
    "finish-after-shard",
    "finish-before-manifest",
    "finish-after-manifest",
    "finish-after-retire",
];

/// The folder that holds `dir` (`.` for a bare relative name).
fn parent_of(dir: &Path) -> PathBuf {
    match dir.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

/// Takes the exclusive writer lock of index folder `dir` (created if
/// missing, its parent fsynced so the new folder survives a crash) and
/// records who holds it. Fails at once, naming the holder, when another
/// process holds it.
pub(crate) fn lock(dir: &Path) -> Result<File> {
    if !dir.is_dir() {
        std::fs::create_dir_all(dir).map_err(io(dir))?;
        fsync_dir(&parent_of(dir))?;
    }
    let p = dir.join(LOCK_FILE);
    let mut f = OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(&p)
        .map_err(io(&p))?;
    match f.try_lock() {
        Ok(()) => {}
        Err(std::fs::TryLockError::WouldBlock) => {
            let mut holder = String::new();
            let _ = (&f).take(512).read_to_string(&mut holder);
            let holder = holder.trim();
            return Err(IndexError::Usage {
                path: dir.into(),
                what: format!(
                    "another writer is building this index ({}); wait for it to finish or stop it",
                    if holder.is_empty() {
                        "holder unknown"
                    } else {
                        holder
                    }
                ),
            });
        }
        Err(std::fs::TryLockError::Error(e)) => return Err(IndexError::io(&p, e)),
    }
    let host = std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|h| h.trim().to_string())
        .unwrap_or_else(|_| "unknown host".into());
    let since = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let who = format!(
        "pid {} on {host}, since unix time {since}",
        std::process::id()
    );
    f.set_len(0)
        .and_then(|_| std::io::Seek::rewind(&mut f))
        .and_then(|_| f.write_all(who.as_bytes()))
        .map_err(io(&p))?;
    Ok(f)
}

/// Removes what a killed writer can leave behind in the index folder:
/// `.build.tmp` (a create that never renamed), `.build.done` (a finished
/// build's directory whose deletion was cut short) and `*.vdx.tmp` (a
/// final file that never renamed). Only called under the writer lock.
fn clean_stale(dir: &Path) -> Result<()> {
    for stale in [".build.tmp", DONE_DIR] {
        let p = dir.join(stale);
        if p.exists() {
            std::fs::remove_dir_all(&p).map_err(io(&p))?;
        }
    }
    for e in std::fs::read_dir(dir).map_err(io(dir))? {
        let e = e.map_err(io(dir))?;
        let name = e.file_name();
        if name.to_string_lossy().ends_with(".vdx.tmp") {
            let p = e.path();
            std::fs::remove_file(&p).map_err(io(&p))?;
        }
    }
    Ok(())
}

/// CRC-32 of one row's raw bytes: its descriptors in viewpoint order, then
/// its silhouettes.
fn row_sum(descriptors: &[f32], silhouettes: Option<&[u8]>) -> u32 {
    let mut h = crc32fast::Hasher::new();
    h.update(bytemuck::cast_slice(descriptors));
    if let Some(s) = silhouettes {
        h.update(s);
    }
    h.finalize()
}

/// Checks HNSW build parameters against what the reader accepts, so a build
/// never writes an index that cannot open.
pub fn check_hnsw(p: &HnswParams) -> std::result::Result<(), String> {
    if !(2..=MAX_HNSW_M).contains(&p.m) {
        return Err(format!("HNSW m {} is outside 2..={MAX_HNSW_M}", p.m));
    }
    if p.ef_construction == 0 || p.ef_construction > 100_000 {
        return Err(format!(
            "HNSW ef_construction {} is outside 1..=100000",
            p.ef_construction
        ));
    }
    Ok(())
}

impl IndexWriter {
    /// Starts a build in `dir` (created if missing; must not hold an index or
    /// a build). Models are grouped by category (stable sort by name); row i
    /// is `models()[i]`.
    pub fn create(dir: &Path, params: IndexParams, models: Vec<ModelEntry>) -> Result<Self> {
        Self::create_planned(dir, params, models, None)
    }

    /// As [`IndexWriter::create`], recording the HNSW graphs `finish` will
    /// build (`Some(None)`: exact only), so a resume can refuse other ones.
    pub fn create_planned(
        dir: &Path,
        params: IndexParams,
        mut models: Vec<ModelEntry>,
        hnsw: Option<Option<HnswParams>>,
    ) -> Result<Self> {
        if let Some(Some(h)) = &hnsw {
            check_hnsw(h).map_err(|what| IndexError::Usage {
                path: dir.into(),
                what,
            })?;
        }
        if let Err(what) = params.validate() {
            return Err(IndexError::Usage {
                path: dir.into(),
                what,
            });
        }
        let lock = lock(dir)?;
        if dir.join(MANIFEST_FILE).exists() {
            return Err(IndexError::Usage {
                path: dir.into(),
                what: "already holds an index".into(),
            });
        }
        if dir.join(BUILD_DIR).exists() {
            return Err(IndexError::Usage {
                path: dir.into(),
                what: "a build is in progress here: resume it".into(),
            });
        }
        if models.len() >= u32::MAX as usize {
            return Err(IndexError::Usage {
                path: dir.into(),
                what: "too many models for one index".into(),
            });
        }
        models.sort_by(|a, b| a.category.cmp(&b.category));
        clean_stale(dir)?;
        let tmp = dir.join(".build.tmp");
        std::fs::create_dir(&tmp).map_err(io(&tmp))?;
        let base_dir = std::env::current_dir().and_then(std::fs::canonicalize).ok();
        let spec = BuildSpec {
            params,
            models,
            planned: hnsw.map(|hnsw| Planned { hnsw }),
            base_dir,
        };
        let json = serde_json::to_vec(&spec).map_err(|e| IndexError::Usage {
            path: tmp.join(BUILD_FILE),
            what: e.to_string(),
        })?;
        write_json_file(&tmp.join(BUILD_FILE), MAGIC_BUILD, &json)?;
        let row_bytes = spec.params.dim as u64 * 4;
        for v in 0..spec.params.grid.len() {
            let p = tmp.join(raw_name(v));
            let f = File::create(&p).map_err(io(&p))?;
            f.set_len(row_bytes * spec.models.len() as u64)
                .map_err(io(&p))?;
            f.sync_all().map_err(io(&p))?;
        }
        if spec.params.silhouette_side.is_some() {
            let p = tmp.join(RAW_SIL_FILE);
            let f = File::create(&p).map_err(io(&p))?;
            f.set_len(sil_row_bytes(&spec.params) * spec.models.len() as u64)
                .map_err(io(&p))?;
            f.sync_all().map_err(io(&p))?;
        }
        let jp = tmp.join(JOURNAL_FILE);
        let mut j = File::create(&jp).map_err(io(&jp))?;
        j.write_all(JOURNAL_MAGIC)
            .and_then(|_| j.sync_all())
            .map_err(io(&jp))?;
        fsync_dir(&tmp)?;
        crash_point("create-before-rename");
        let build = dir.join(BUILD_DIR);
        std::fs::rename(&tmp, &build).map_err(io(&build))?;
        fsync_dir(dir)?;
        crash_point("create-after-rename");
        Self::resume_locked(dir, lock)
    }

    /// Reopens an interrupted build; rows not journaled are pending again,
    /// and so are journaled rows whose raw bytes no longer match their sum
    /// ([`IndexWriter::redone_rows`]).
    pub fn resume(dir: &Path) -> Result<Self> {
        let build = dir.join(BUILD_DIR);
        if !build.is_dir() {
            return Err(if dir.join(MANIFEST_FILE).exists() {
                IndexError::Usage {
                    path: dir.into(),
                    what: "index is already complete; nothing to resume".into(),
                }
            } else {
                IndexError::Missing { path: build }
            });
        }
        let lock = lock(dir)?;
        Self::resume_locked(dir, lock)
    }

    /// The resume proper, under the writer lock.
    fn resume_locked(dir: &Path, lock: File) -> Result<Self> {
        let build = dir.join(BUILD_DIR);
        if !build.is_dir() {
            // Another writer finished (or removed) the build while we waited.
            return Err(IndexError::Missing { path: build });
        }
        clean_stale(dir)?;
        let bp = build.join(BUILD_FILE);
        let json = read_json_file(&bp, MAGIC_BUILD, "build spec")?;
        let spec: BuildSpec = serde_json::from_slice(&json)
            .map_err(|e| IndexError::inconsistent(&bp, format!("build spec: {e}")))?;
        let n = spec.models.len();
        let row_bytes = spec.params.dim as u64 * 4;
        let mut raw = Vec::new();
        for v in 0..spec.params.grid.len() {
            let p = build.join(raw_name(v));
            let f = OpenOptions::new()
                .read(true)
                .write(true)
                .open(&p)
                .map_err(io(&p))?;
            let len = f.metadata().map_err(io(&p))?.len();
            if len != row_bytes * n as u64 {
                return Err(IndexError::Truncated {
                    path: p,
                    expected: row_bytes * n as u64,
                    actual: len,
                });
            }
            raw.push(f);
        }
        let raw_sil = if spec.params.silhouette_side.is_some() {
            let p = build.join(RAW_SIL_FILE);
            let f = OpenOptions::new()
                .read(true)
                .write(true)
                .open(&p)
                .map_err(io(&p))?;
            let want = sil_row_bytes(&spec.params) * n as u64;
            let len = f.metadata().map_err(io(&p))?.len();
            if len != want {
                return Err(IndexError::Truncated {
                    path: p,
                    expected: want,
                    actual: len,
                });
            }
            Some(f)
        } else {
            None
        };
        let jp = build.join(JOURNAL_FILE);
        let Journal {
            state,
            sums,
            skip_reasons,
            good_len,
        } = read_journal(&jp, n)?;
        let journal = OpenOptions::new()
            .read(true)
            .write(true)
            .open(&jp)
            .map_err(io(&jp))?;
        // Cut a torn tail so new records follow the last good one.
        journal
            .set_len(good_len)
            .and_then(|_| journal.sync_all())
            .map_err(io(&jp))?;
        let mut journal = journal;
        std::io::Seek::seek(&mut journal, std::io::SeekFrom::End(0)).map_err(io(&jp))?;
        let mut w = IndexWriter {
            dir: dir.into(),
            build,
            spec,
            raw,
            raw_sil,
            journal,
            state,
            sums,
            skip_reasons,
            redone: Vec::new(),
            batch: Vec::new(),
            sync_every: 256,
            lock,
            carried_skipped: Vec::new(),
        };
        w.redone = w.bad_rows()?;
        for &r in &w.redone {
            w.state[r as usize] = ST_PENDING;
            w.sums[r as usize] = None;
        }
        Ok(w)
    }

    /// Done rows whose raw bytes do not match their journaled sum.
    fn bad_rows(&self) -> Result<Vec<u32>> {
        let rows: Vec<u32> = (0..self.state.len() as u32)
            .filter(|&r| self.sums[r as usize].is_some())
            .collect();
        if rows.is_empty() {
            return Ok(Vec::new());
        }
        let maps = self.map_raw()?;
        let dim = self.spec.params.dim as usize * 4;
        let sil = sil_row_bytes(&self.spec.params) as usize;
        Ok(rows
            .into_par_iter()
            .filter(|&r| {
                let r = r as usize;
                let mut h = crc32fast::Hasher::new();
                for m in &maps.0 {
                    h.update(&m[r * dim..(r + 1) * dim]);
                }
                if let Some(m) = &maps.1 {
                    h.update(&m[r * sil..(r + 1) * sil]);
                }
                Some(h.finalize()) != self.sums[r]
            })
            .collect())
    }

    /// Read-only maps of the raw shards and the raw silhouettes.
    fn map_raw(&self) -> Result<(Vec<Mmap>, Option<Mmap>)> {
        let map = |f: &File, p: PathBuf| -> Result<Mmap> {
            // SAFETY: raw files are private to this build (the writer lock
            // keeps other writers out) and not written while mapped here.
            unsafe { Mmap::map(f) }.map_err(|e| IndexError::io(p, e))
        };
        let raw = self
            .raw
            .iter()
            .enumerate()
            .map(|(v, f)| map(f, self.build.join(raw_name(v))))
            .collect::<Result<Vec<_>>>()?;
        let sil = match &self.raw_sil {
            Some(f) => Some(map(f, self.build.join(RAW_SIL_FILE))?),
            None => None,
        };
        Ok((raw, sil))
    }

    /// Rows that were journaled done but whose raw bytes failed their sum
    /// when this writer resumed: pending again, to be redone.
    pub fn redone_rows(&self) -> &[u32] {
        &self.redone
    }

    /// The HNSW graphs planned at create (`None`: not recorded).
    pub fn planned_hnsw(&self) -> Option<Option<HnswParams>> {
        self.spec.planned.map(|p| p.hnsw)
    }

    /// Where model `row`'s source file is: its recorded path, resolved
    /// against the creating run's working directory when relative.
    pub fn source_path(&self, row: u32) -> PathBuf {
        let p = PathBuf::from(&self.spec.models[row as usize].source_path);
        match &self.spec.base_dir {
            Some(base) if p.is_relative() => base.join(p),
            _ => p,
        }
    }

    /// Rows per fsync batch (default 256): fewer = less redone after a kill.
    pub fn set_sync_every(&mut self, n: usize) {
        self.sync_every = n.max(1);
    }

    /// Models in row order.
    pub fn models(&self) -> &[ModelEntry] {
        &self.spec.models
    }

    pub fn params(&self) -> &IndexParams {
        &self.spec.params
    }

    /// Rows still to be put or skipped.
    pub fn pending_rows(&self) -> Vec<u32> {
        (0..self.state.len() as u32)
            .filter(|&r| self.state[r as usize] == ST_PENDING)
            .collect()
    }

    fn check_row(&self, row: u32) -> Result<()> {
        match self.state.get(row as usize) {
            None => Err(IndexError::Usage {
                path: self.build.clone(),
                what: format!("row {row} out of range ({} models)", self.state.len()),
            }),
            Some(&ST_PENDING) => Ok(()),
            Some(_) => Err(IndexError::Usage {
                path: self.build.clone(),
                what: format!(
                    "row {row} (model {}) was already written",
                    self.spec.models[row as usize].id
                ),
            }),
        }
    }

    /// Writes model `row`'s descriptors: `n_viewpoints × dim`, viewpoint-major.
    /// An index that keeps silhouettes needs [`IndexWriter::put_views`].
    pub fn put(&mut self, row: u32, descriptors: &[f32]) -> Result<()> {
        self.put_views(row, descriptors, None)
    }

    /// Writes model `row`'s descriptors and, when the index keeps them, its
    /// silhouettes: `n_viewpoints × silhouette::BYTES`, viewpoint order.
    pub fn put_views(
        &mut self,
        row: u32,
        descriptors: &[f32],
        silhouettes: Option<&[u8]>,
    ) -> Result<()> {
        self.check_row(row)?;
        let sil_bytes = sil_row_bytes(&self.spec.params) as usize;
        match (&self.raw_sil, silhouettes) {
            (Some(_), Some(s)) if s.len() == sil_bytes => {}
            (None, None) => {}
            (Some(_), got) => {
                return Err(IndexError::Usage {
                    path: self.build.clone(),
                    what: format!(
                        "model {}: {} silhouette bytes, expected {sil_bytes}",
                        self.spec.models[row as usize].id,
                        got.map_or(0, |s| s.len())
                    ),
                })
            }
            (None, Some(_)) => {
                return Err(IndexError::Usage {
                    path: self.build.clone(),
                    what: "silhouettes given to an index that keeps none".into(),
                })
            }
        }
        let dim = self.spec.params.dim as usize;
        let nv = self.raw.len();
        let id = &self.spec.models[row as usize].id;
        if descriptors.len() != nv * dim {
            return Err(IndexError::Usage {
                path: self.build.clone(),
                what: format!(
                    "model {id}: {} values, expected {nv} viewpoints × {dim}",
                    descriptors.len()
                ),
            });
        }
        if let Some(i) = descriptors.iter().position(|v| !v.is_finite()) {
            return Err(IndexError::Usage {
                path: self.build.clone(),
                what: format!("model {id}: descriptor value {i} is not finite"),
            });
        }
        let off = row as u64 * dim as u64 * 4;
        for (v, f) in self.raw.iter().enumerate() {
            let bytes: &[u8] = bytemuck::cast_slice(&descriptors[v * dim..(v + 1) * dim]);
            f.write_all_at(bytes, off)
                .map_err(|e| IndexError::io(self.build.join(raw_name(v)), e))?;
        }
        if let (Some(f), Some(s)) = (&self.raw_sil, silhouettes) {
            f.write_all_at(s, row as u64 * sil_bytes as u64)
                .map_err(|e| IndexError::io(self.build.join(RAW_SIL_FILE), e))?;
        }
        let sum = row_sum(descriptors, silhouettes);
        self.state[row as usize] = ST_INFLIGHT;
        self.sums[row as usize] = Some(sum);
        self.batch
            .push((row, ST_DONE_SUM, sum.to_le_bytes().to_vec()));
        self.maybe_commit()
    }

    /// Marks model `row` as failed; it is left out of the index.
    pub fn skip(&mut self, row: u32, reason: &str) -> Result<()> {
        self.check_row(row)?;
        self.state[row as usize] = ST_INFLIGHT;
        let mut cut = reason.len().min(MAX_RECORD - 5);
        while !reason.is_char_boundary(cut) {
            cut -= 1;
        }
        self.batch
            .push((row, ST_SKIPPED, reason.as_bytes()[..cut].to_vec()));
        self.maybe_commit()
    }

    fn maybe_commit(&mut self) -> Result<()> {
        if self.batch.len() >= self.sync_every {
            self.commit()?;
        }
        Ok(())
    }

    /// Makes every row put so far durable and journals it.
    pub fn commit(&mut self) -> Result<()> {
        if self.batch.is_empty() {
            return Ok(());
        }
        for (v, f) in self.raw.iter().enumerate() {
            f.sync_data()
                .map_err(|e| IndexError::io(self.build.join(raw_name(v)), e))?;
        }
        if let Some(f) = &self.raw_sil {
            f.sync_data()
                .map_err(|e| IndexError::io(self.build.join(RAW_SIL_FILE), e))?;
        }
        let mut rec = Vec::new();
        for (row, st, extra) in &self.batch {
            let mut payload = row.to_le_bytes().to_vec();
            payload.push(*st);
            payload.extend_from_slice(extra);
            rec.extend_from_slice(&(payload.len() as u32).to_le_bytes());
            rec.extend_from_slice(&crc32fast::hash(&payload).to_le_bytes());
            rec.extend_from_slice(&payload);
        }
        crash_point("commit-after-raw-sync");
        let jp = self.build.join(JOURNAL_FILE);
        // Two writes with a crash point between: the kill sweep's torn
        // append (half the batch in the file, then the kill).
        let (head, tail) = rec.split_at(rec.len() / 2);
        self.journal.write_all(head).map_err(io(&jp))?;
        crash_point("commit-torn-journal");
        self.journal
            .write_all(tail)
            .and_then(|_| self.journal.sync_data())
            .map_err(io(&jp))?;
        crash_point("commit-after-journal");
        for (row, st, extra) in self.batch.drain(..) {
            self.state[row as usize] = st;
            if st == ST_SKIPPED {
                self.skip_reasons
                    .insert(row, String::from_utf8_lossy(&extra).into_owned());
            }
        }
        Ok(())
    }

    /// Writes the final files (quantised, with HNSW graphs if asked), the
    /// manifest last, and removes the build directory.
    pub fn finish(mut self, hnsw: Option<HnswParams>) -> Result<IndexSummary> {
        self.commit()?;
        self.refuse_unfinished()?;
        let live: Vec<u32> = (0..self.state.len() as u32)
            .filter(|&r| is_done(self.state[r as usize]))
            .collect();
        let (categories, cat_of) = self.category_ranges(&live);
        let entries: Vec<&ModelEntry> = live
            .iter()
            .map(|&r| &self.spec.models[r as usize])
            .collect();
        let mp = self.dir.join(MODELS_FILE);
        let mh = write_models(&mp, &entries, &cat_of, categories.len() as u32)?;
        crash_point("finish-after-models");
        let headers = self.write_shards(&live, hnsw)?;
        let silhouettes_file = self.write_silhouettes_file(&live)?;
        let sources_file = self.write_sources_file(&entries)?;
        let bytes = mh.file_len
            + headers.iter().map(|h| h.file_len).sum::<u64>()
            + silhouettes_file.as_ref().map_or(0, |f| f.file_len)
            + sources_file.as_ref().map_or(0, |f| f.file_len);
        let manifest = Manifest {
            format_version: super::format::FORMAT_VERSION,
            params: self.spec.params.clone(),
            n_models: live.len() as u64,
            n_viewpoints: self.raw.len() as u32,
            categories,
            skipped: {
                let mut s = self.skipped_models();
                s.extend(self.carried_skipped.iter().cloned());
                s
            },
            hnsw,
            models_file: FileRef {
                name: MODELS_FILE.into(),
                file_len: mh.file_len,
                header_crc: mh.header_crc,
            },
            shards: headers,
            silhouettes_file,
            sources_file,
            segments: Vec::new(),
            deleted: Vec::new(),
        };
        fsync_dir(&self.dir)?;
        crash_point("finish-before-manifest");
        manifest.write(&self.dir.join(MANIFEST_FILE))?;
        fsync_dir(&self.dir)?;
        crash_point("finish-after-manifest");
        let summary = IndexSummary {
            dir: self.dir.clone(),
            n_models: manifest.n_models,
            n_skipped: manifest.skipped.len() as u64,
            n_viewpoints: manifest.n_viewpoints,
            bytes,
        };
        self.retire()?;
        Ok(summary)
    }

    /// Refuses to finish while a row is pending or a done row's raw bytes
    /// fail their sum.
    fn refuse_unfinished(&self) -> Result<()> {
        let pending = self.pending_rows();
        if let Some(&r) = pending.first() {
            return Err(IndexError::Usage {
                path: self.build.clone(),
                what: format!(
                    "{} rows not written yet (first: row {r}, model {})",
                    pending.len(),
                    self.spec.models[r as usize].id
                ),
            });
        }
        let bad = self.bad_rows()?;
        if let Some(&r) = bad.first() {
            return Err(IndexError::RawRowsChanged {
                path: self.build.join(raw_name(0)),
                rows: bad.len(),
                first_row: r,
                model: self.spec.models[r as usize].id.clone(),
            });
        }
        Ok(())
    }

    /// The category ranges of the `live` rows (which are grouped by
    /// category), and each live row's category number.
    fn category_ranges(&self, live: &[u32]) -> (Vec<CategoryRange>, Vec<u32>) {
        let mut categories: Vec<CategoryRange> = Vec::new();
        let mut cat_of = Vec::with_capacity(live.len());
        for (i, &r) in live.iter().enumerate() {
            let c = &self.spec.models[r as usize].category;
            if categories.last().is_none_or(|l| &l.name != c) {
                categories.push(CategoryRange {
                    name: c.clone(),
                    start: i as u64,
                    end: i as u64,
                });
            }
            let last = categories.last_mut().expect("pushed above");
            last.end = i as u64 + 1;
            cat_of.push(categories.len() as u32 - 1);
        }
        (categories, cat_of)
    }

    /// Writes one final shard per viewpoint from its raw file (the `live`
    /// rows, in parallel).
    fn write_shards(&self, live: &[u32], hnsw: Option<HnswParams>) -> Result<Vec<FileRef>> {
        let p = &self.spec.params;
        let dim = p.dim as usize;
        (0..self.raw.len())
            .into_par_iter()
            .map(|v| -> Result<_> {
                let rp = self.build.join(raw_name(v));
                // SAFETY: raw files are private to this build and no longer
                // written (all rows are committed).
                let map = unsafe { Mmap::map(&self.raw[v]) }.map_err(io(&rp))?;
                let raw: &[f32] = if map.is_empty() {
                    &[]
                } else {
                    bytemuck::try_cast_slice(&map[..])
                        .map_err(|_| IndexError::inconsistent(&rp, "raw shard misaligned"))?
                };
                let name = shard_file_name(v);
                let h = write_shard(
                    &self.dir.join(&name),
                    &ShardSpec {
                        viewpoint: v as u32,
                        dim,
                        dtype: p.dtype,
                        metric: p.metric,
                        raw,
                        live,
                        hnsw,
                    },
                )?;
                crash_point("finish-after-shard");
                Ok(FileRef {
                    name,
                    file_len: h.file_len,
                    header_crc: h.header_crc,
                })
            })
            .collect()
    }

    /// Writes the final silhouettes file of the `live` rows, when the index
    /// keeps silhouettes.
    fn write_silhouettes_file(&self, live: &[u32]) -> Result<Option<FileRef>> {
        let Some(f) = &self.raw_sil else {
            return Ok(None);
        };
        let rp = self.build.join(RAW_SIL_FILE);
        // SAFETY: as for the raw shards in `write_shards`.
        let map = unsafe { Mmap::map(f) }.map_err(io(&rp))?;
        let raw: &[u8] = if map.is_empty() { &[] } else { &map[..] };
        let h = write_silhouettes(
            &self.dir.join(SILHOUETTES_FILE),
            raw,
            live,
            self.raw.len() as u32,
        )?;
        Ok(Some(FileRef {
            name: SILHOUETTES_FILE.into(),
            file_len: h.file_len,
            header_crc: h.header_crc,
        }))
    }

    /// Writes the source table of the live rows when the build knows any
    /// row's source sum (indexes of callers that give none stay as before).
    fn write_sources_file(&self, entries: &[&ModelEntry]) -> Result<Option<FileRef>> {
        if entries.iter().all(|m| m.source_sum.is_none()) {
            return Ok(None);
        }
        let sums: Vec<_> = entries.iter().map(|m| m.source_sum).collect();
        let h = write_sources(&self.dir.join(SOURCES_FILE), &sums)?;
        Ok(Some(FileRef {
            name: SOURCES_FILE.into(),
            file_len: h.file_len,
            header_crc: h.header_crc,
        }))
    }

    /// Lists `skipped` (models the builds of a merge's inputs left out) in
    /// the manifest after this build's own.
    pub fn carry_skipped(&mut self, skipped: Vec<SkippedModel>) {
        self.carried_skipped = skipped;
    }

    /// The skipped rows' models and journaled reasons, in row order.
    fn skipped_models(&self) -> Vec<SkippedModel> {
        self.state
            .iter()
            .enumerate()
            .filter(|(_, &s)| s == ST_SKIPPED)
            .map(|(r, _)| SkippedModel {
                id: self.spec.models[r].id.clone(),
                reason: self
                    .skip_reasons
                    .get(&(r as u32))
                    .cloned()
                    .unwrap_or_default(),
            })
            .collect()
    }

    /// Removes the build directory once the manifest is written. It is
    /// retired in one step before being deleted: a kill part-way through a
    /// recursive delete must not leave a `.build` without its spec, which
    /// would look like a build to resume. (The lock is held until the end,
    /// so no other writer sees it.)
    fn retire(self) -> Result<()> {
        let done = self.dir.join(DONE_DIR);
        if done.exists() {
            std::fs::remove_dir_all(&done).map_err(io(&done))?;
        }
        std::fs::rename(&self.build, &done).map_err(io(&self.build))?;
        fsync_dir(&self.dir)?;
        crash_point("finish-after-retire");
        std::fs::remove_dir_all(&done).map_err(io(&done))?;
        // A finished index names no holder, so two builds of the same
        // collection leave the same bytes (the holder note is for live and
        // killed writers).
        self.lock
            .set_len(0)
            .map_err(io(&self.dir.join(LOCK_FILE)))?;
        Ok(())
    }
}

fn is_done(st: u8) -> bool {
    st == ST_DONE || st == ST_DONE_SUM
}

/// Bytes of one row's silhouettes (0 when the index keeps none).
fn sil_row_bytes(p: &IndexParams) -> u64 {
    if p.silhouette_side.is_some() {
        p.grid.len() as u64 * crate::silhouette::BYTES as u64
    } else {
        0
    }
}

fn raw_name(v: usize) -> String {
    format!("raw-{v:05}.f32")
}

/// What one walk of a journal finds for an index of `n` rows.
struct Journal {
    /// Each row's last journaled status (`ST_PENDING` when none).
    state: Vec<u8>,
    /// Each done row's sum, when its record carries one.
    sums: Vec<Option<u32>>,
    /// The last reason journaled for each skipped row.
    skip_reasons: HashMap<u32, String>,
    /// Length of the good prefix.
    good_len: u64,
}

/// Parses journal records into each row's status, sum and skip reason, and
/// the length of the good prefix. A torn tail (the last batch cut short by a
/// crash: a record running past the end, a bad sum on the last record, or
/// zeros to the end) is ignored; anything else wrong before the end is
/// corruption, never silently dropped.
fn read_journal(p: &Path, n: usize) -> Result<Journal> {
    let mut state = vec![ST_PENDING; n];
    let mut sums = vec![None; n];
    let mut skip_reasons = HashMap::new();
    let mut buf = Vec::new();
    File::open(p)
        .and_then(|mut f| f.read_to_end(&mut buf))
        .map_err(io(p))?;
    if buf.len() < 8 || &buf[..8] != JOURNAL_MAGIC {
        return Err(IndexError::inconsistent(
            p,
            "not a viewdex build journal (bad magic)",
        ));
    }
    let corrupt = |pos: usize, what: &str| {
        IndexError::inconsistent(p, format!("journal record at byte {pos}: {what}"))
    };
    let mut pos = 8usize;
    while pos < buf.len() {
        if buf[pos..].iter().all(|&b| b == 0) {
            break;
        }
        if pos + 8 > buf.len() {
            break;
        }
        let len = u32::from_le_bytes(buf[pos..pos + 4].try_into().unwrap()) as usize;
        let crc = u32::from_le_bytes(buf[pos + 4..pos + 8].try_into().unwrap());
        if !(5..=MAX_RECORD).contains(&len) {
            return Err(corrupt(pos, &format!("length {len}")));
        }
        let end = pos + 8 + len;
        if end > buf.len() {
            break;
        }
        let payload = &buf[pos + 8..end];
        if crc32fast::hash(payload) != crc {
            if end == buf.len() {
                break;
            }
            return Err(IndexError::Checksum {
                path: p.into(),
                region: format!("journal record at byte {pos}"),
            });
        }
        let row = u32::from_le_bytes(payload[..4].try_into().unwrap()) as usize;
        let st = payload[4];
        if row >= state.len() {
            return Err(corrupt(pos, &format!("row {row}")));
        }
        match (st, payload.len()) {
            (ST_DONE, _) => sums[row] = None,
            (ST_SKIPPED, _) => {
                sums[row] = None;
                skip_reasons.insert(
                    row as u32,
                    String::from_utf8_lossy(&payload[5..]).into_owned(),
                );
            }
            (ST_DONE_SUM, 9) => {
                sums[row] = Some(u32::from_le_bytes(payload[5..9].try_into().unwrap()))
            }
            _ => return Err(corrupt(pos, &format!("status {st}"))),
        }
        state[row] = st;
        pos = end;
    }
    Ok(Journal {
        state,
        sums,
        skip_reasons,
        good_len: pos as u64,
    })
}
