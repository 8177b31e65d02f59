//! Opening an index (`index-format.md` §7): O(1) in its size. Reads and
//! validates the manifest, resolves the files it names inside the index
//! folder (plain names, regular files), maps the model table and every shard
//! and validates their headers against the manifest; no matrix or graph byte
//! is read until a search touches it, and then its blocks are checked against
//! their checksums first (once per open). `verify` runs the same checks and
//! every block's checksum.

use super::error::{IndexError, Result};
use super::format::{self, BadBlock};
use super::manifest::{FileRef, Manifest, MANIFEST_FILE};
use super::models::ModelTable;
use super::shard::{Shard, ShardExpect};
use super::silhouettes::SilhouetteTable;
use super::writer::BUILD_DIR;
use rayon::prelude::*;
use std::path::{Path, PathBuf};

/// An open index.
pub struct Index {
    pub dir: PathBuf,
    pub manifest: Manifest,
    pub models: ModelTable,
    pub shards: Vec<Shard>,
    /// Per-view silhouettes (`silhouettes.vdx`), when the index keeps them.
    pub silhouettes: Option<SilhouetteTable>,
}

fn check_ref(path: &Path, r: &FileRef, len: u64, crc: u32) -> Result<()> {
    if r.file_len != len || r.header_crc != crc {
        return Err(IndexError::inconsistent(
            path,
            format!(
                "file does not belong to this manifest (len {len}, header crc {crc:08x}; manifest: {}, {:08x})",
                r.file_len, r.header_crc
            ),
        ));
    }
    Ok(())
}

/// Where the manifest of index folder `dir` is, checked to be a file in it
/// (a FIFO named `MANIFEST.vdx` must not block the reader); a folder with a
/// build but no manifest is *incomplete*.
fn manifest_path(dir: &Path) -> Result<PathBuf> {
    let mp = dir.join(MANIFEST_FILE);
    match std::fs::symlink_metadata(&mp) {
        Ok(_) => {}
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            if dir.join(BUILD_DIR).exists() {
                return Err(IndexError::Incomplete { path: dir.into() });
            }
            if !dir.exists() {
                return Err(IndexError::Missing { path: dir.into() });
            }
            return Err(IndexError::Missing { path: mp });
        }
        Err(e) => return Err(IndexError::io(&mp, e)),
    }
    let mp = format::index_file(dir, MANIFEST_FILE, &mp)?;
    format::check_regular(&mp)?;
    Ok(mp)
}

/// Opens the model table and checks it against the manifest.
fn open_models(dir: &Path, m: &Manifest, mp: &Path) -> Result<ModelTable> {
    let tp = m.models_file.path_in(dir, mp)?;
    let models = ModelTable::open(&tp)?;
    check_ref(
        &tp,
        &m.models_file,
        models.file.header.file_len,
        models.file.header.header_crc,
    )?;
    if models.len() != m.n_models || models.meta.n_categories as usize != m.categories.len() {
        return Err(IndexError::inconsistent(
            &tp,
            format!(
                "{} rows and {} categories, manifest says {} and {}",
                models.len(),
                models.meta.n_categories,
                m.n_models,
                m.categories.len()
            ),
        ));
    }
    Ok(models)
}

/// Opens viewpoint `v`'s shard and checks it against the manifest.
fn open_shard(dir: &Path, m: &Manifest, mp: &Path, v: usize) -> Result<Shard> {
    let r = &m.shards[v];
    let sp = r.path_in(dir, mp)?;
    let want = ShardExpect {
        viewpoint: v as u32,
        dim: m.params.dim,
        dtype: m.params.dtype,
        metric: m.params.metric,
        n_rows: m.n_models,
        has_graph: m.hnsw.is_some(),
    };
    let s = Shard::open(&sp, Some(&want))?;
    check_ref(&sp, r, s.file.header.file_len, s.file.header.header_crc)?;
    Ok(s)
}

/// Opens the silhouette table, if the manifest lists one.
fn open_silhouettes(dir: &Path, m: &Manifest, mp: &Path) -> Result<Option<SilhouetteTable>> {
    let Some(r) = &m.silhouettes_file else {
        return Ok(None);
    };
    let sp = r.path_in(dir, mp)?;
    let t = SilhouetteTable::open(&sp, m.n_models, m.n_viewpoints)?;
    check_ref(&sp, r, t.file.header.file_len, t.file.header.header_crc)?;
    Ok(Some(t))
}

impl Index {
    /// Opens the index in `dir`: the manifest fully (every block, then
    /// [`Manifest::validate`]), every other file's header, block table and
    /// meta against the manifest (§7). Data blocks are checked lazily, on
    /// first use (`Shard::rows`/`graph`, `ModelTable::get`,
    /// `SilhouetteTable::row`), so open stays O(1) in the index's size.
    pub fn open(dir: &Path) -> Result<Self> {
        let mp = manifest_path(dir)?;
        let manifest = Manifest::read(&mp)?;
        let models = open_models(dir, &manifest, &mp)?;
        // Shards are independent: open them in parallel (one open + mmap +
        // header read each dominates for grids of hundreds of viewpoints).
        let shards = (0..manifest.shards.len())
            .into_par_iter()
            .map(|v| open_shard(dir, &manifest, &mp, v))
            .collect::<Result<Vec<_>>>()?;
        let silhouettes = open_silhouettes(dir, &manifest, &mp)?;
        Ok(Index {
            dir: dir.into(),
            manifest,
            models,
            shards,
            silhouettes,
        })
    }

    /// Checks every shard's data blocks now (in parallel) instead of on each
    /// shard's first search, for callers that want the cost up front (a
    /// service at startup, a benchmark before timing); the first corrupt
    /// block found is the error. The model table and silhouettes stay lazy.
    pub fn check_data(&self) -> Result<()> {
        self.shards.par_iter().try_for_each(|s| {
            s.rows()?;
            s.graph().map(|_| ())
        })
    }

    /// Row range of a category.
    pub fn category_range(&self, name: &str) -> Option<(u64, u64)> {
        self.manifest
            .categories
            .iter()
            .find(|c| c.name == name)
            .map(|c| (c.start, c.end))
    }

    /// Bytes of all files.
    pub fn bytes_on_disk(&self) -> u64 {
        self.models.file.header.file_len
            + self
                .silhouettes
                .as_ref()
                .map_or(0, |s| s.file.header.file_len)
            + self
                .shards
                .iter()
                .map(|s| s.file.header.file_len)
                .sum::<u64>()
    }
}

/// One problem found by [`verify`].
#[derive(Clone, Debug, serde::Serialize)]
pub struct Problem {
    pub file: PathBuf,
    /// "header", "matrix", "graph", "model table", … or "file".
    pub region: String,
    pub block: Option<u32>,
    pub message: String,
}

/// Result of checking an index.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct VerifyReport {
    pub files_checked: usize,
    pub bytes_checked: u64,
    pub problems: Vec<Problem>,
}

impl VerifyReport {
    pub fn is_clean(&self) -> bool {
        self.problems.is_empty()
    }
}

fn problem_of(e: IndexError) -> Problem {
    Problem {
        file: e.path().to_path_buf(),
        region: "file".into(),
        block: None,
        message: e.to_string(),
    }
}

/// Checks everything [`Index::open`] checks (the same functions: manifest
/// validation, each file against the manifest) and every block checksum of
/// every file, carrying on past bad files so all problems are reported.
/// Errs only when the directory is unusable (no manifest, an I/O error
/// reaching it); a manifest that is not a regular file is a problem.
pub fn verify(dir: &Path) -> Result<VerifyReport> {
    let mut rep = VerifyReport::default();
    let mp = match manifest_path(dir) {
        Ok(mp) => mp,
        Err(
            e
            @ (IndexError::Missing { .. } | IndexError::Incomplete { .. } | IndexError::Io { .. }),
        ) => return Err(e),
        Err(e) => {
            rep.files_checked += 1;
            rep.problems.push(problem_of(e));
            return Ok(rep);
        }
    };
    rep.files_checked += 1;
    let manifest = match Manifest::parse(&mp) {
        Ok(m) => m,
        Err(e) => {
            rep.problems.push(problem_of(e));
            return Ok(rep);
        }
    };
    // A manifest that open refuses is a problem; the files it lists are
    // still checked, each against what the manifest says of it.
    if let Err(e) = manifest.validate(&mp) {
        rep.problems.push(problem_of(e));
    }
    rep.files_checked += 1;
    match open_models(dir, &manifest, &mp) {
        Ok(t) => {
            rep.bytes_checked += t.file.header.file_len;
            for b in t.file.verify_blocks() {
                rep.problems
                    .push(block_problem(&t.file.path, "model table", &b));
            }
        }
        Err(e) => rep.problems.push(problem_of(e)),
    }
    for v in 0..manifest.shards.len() {
        rep.files_checked += 1;
        match open_shard(dir, &manifest, &mp, v) {
            Ok(s) => {
                rep.bytes_checked += s.file.header.file_len;
                for b in s.file.verify_blocks() {
                    rep.problems
                        .push(block_problem(&s.file.path, &s.region_label(&b), &b));
                }
            }
            Err(e) => rep.problems.push(problem_of(e)),
        }
    }
    if manifest.silhouettes_file.is_some() {
        rep.files_checked += 1;
    }
    match open_silhouettes(dir, &manifest, &mp) {
        Ok(Some(t)) => {
            rep.bytes_checked += t.file.header.file_len;
            for b in t.file.verify_blocks() {
                rep.problems
                    .push(block_problem(&t.file.path, "silhouettes", &b));
            }
        }
        Ok(None) => {}
        Err(e) => rep.problems.push(problem_of(e)),
    }
    Ok(rep)
}

fn block_problem(p: &Path, region: &str, b: &BadBlock) -> Problem {
    Problem {
        file: p.into(),
        region: region.into(),
        block: Some(b.block),
        message: format!(
            "checksum mismatch in block {} (bytes {}..{}, {region})",
            b.block, b.start, b.end
        ),
    }
}
