//! Opening an index (`index-format.md` §7): O(1) in its size. Reads and
//! validates the manifest, resolves the files it names inside the index
//! folder (plain names, regular files), maps the model table and every shard
//! and validates their headers against the manifest; no matrix or graph byte
//! is read until a search touches it, and then its blocks are checked against
//! their checksums first (once per open). `verify` runs the same checks and
//! every block's checksum.

use super::error::{IndexError, Result};
use super::format::{self, BadBlock};
use super::manifest::{CategoryRange, Manifest, SegmentRef, MANIFEST_FILE, SEGMENTED_VERSION};
use super::models::ModelInfo;
use super::rows::RowMap;
use super::segment::{check_ref, open_models, open_shard, open_silhouettes, open_sources, Segment};
use super::sources::SourceSum;
use super::writer::BUILD_DIR;
use crate::silhouette::Bits;
use std::path::{Path, PathBuf};

/// An open index: one or more segments (`index-format.md` §3a) searched as
/// one, rows numbered globally ([`RowMap`]: the identity for one segment).
pub struct Index {
    pub dir: PathBuf,
    /// The root manifest: the build parameters every segment shares; its
    /// counts and category ranges are the base segment's (see
    /// [`Index::n_models`] and [`Index::categories`] for the whole index).
    pub manifest: Manifest,
    pub segments: Vec<Segment>,
    rows: RowMap,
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

/// The folder and manifest of segment `r` of the index in `dir` (root
/// manifest `root_mp`), checked against the root: bound by length and
/// header checksum, one segment itself (no segments of its own), built with
/// the same parameters and search structures.
pub(crate) fn segment_manifest(
    dir: &Path,
    root: &Manifest,
    root_mp: &Path,
    r: &SegmentRef,
) -> Result<(PathBuf, PathBuf, Manifest)> {
    let sdir = format::index_file(dir, &r.dir, root_mp)?;
    let mp = manifest_path(&sdir)?;
    let f = format::MappedFile::open(&mp, format::MAGIC_MANIFEST, "manifest")?;
    check_ref(&mp, &r.manifest, f.header.file_len, f.header.header_crc)?;
    drop(f);
    let m = Manifest::read(&mp)?;
    let bad = |what: String| Err(IndexError::inconsistent(&mp, what));
    if m.format_version == SEGMENTED_VERSION {
        return bad("a segment may not hold segments of its own".into());
    }
    if !m.params.differing(&root.params).is_empty() || m.hnsw != root.hnsw {
        return bad(format!(
            "segment {} was built with other parameters than the index ({})",
            r.dir,
            root_mp.display()
        ));
    }
    if m.n_models != r.n_models {
        return bad(format!(
            "{} models, the root manifest says {}",
            m.n_models, r.n_models
        ));
    }
    Ok((sdir, mp, m))
}

/// The deleted local rows of segment `s` listed by the root manifest.
fn deleted_of(root: &Manifest, s: u32) -> Vec<u64> {
    root.deleted
        .iter()
        .find(|d| d.segment == s)
        .map(|d| d.rows.clone())
        .unwrap_or_default()
}

impl Index {
    /// Opens the index in `dir`: the manifest fully (every block, then
    /// [`Manifest::validate`]), every other file's header, block table and
    /// meta against the manifest (§7), and so for every segment it lists.
    /// Data blocks are checked lazily, on first use (`Shard::rows`/`graph`,
    /// `ModelTable::get`, `SilhouetteTable::row`), so open stays O(1) in the
    /// index's size.
    pub fn open(dir: &Path) -> Result<Self> {
        let mp = manifest_path(dir)?;
        let manifest = Manifest::read(&mp)?;
        let mut segments = vec![Segment::open(
            dir,
            manifest.clone(),
            &mp,
            deleted_of(&manifest, 0),
        )?];
        for (i, r) in manifest.segments.iter().enumerate() {
            let (sdir, smp, m) = segment_manifest(dir, &manifest, &mp, r)?;
            segments.push(Segment::open(
                &sdir,
                m,
                &smp,
                deleted_of(&manifest, i as u32 + 1),
            )?);
        }
        let cats: Vec<&[CategoryRange]> = segments
            .iter()
            .map(|s| &s.manifest.categories[..])
            .collect();
        let rows = RowMap::new(&cats);
        Ok(Index {
            dir: dir.into(),
            manifest,
            segments,
            rows,
        })
    }

    /// Checks every shard's data blocks now (in parallel) instead of on each
    /// shard's first search, for callers that want the cost up front (a
    /// service at startup, a benchmark before timing); the first corrupt
    /// block found is the error. The model table and silhouettes stay lazy.
    pub fn check_data(&self) -> Result<()> {
        use rayon::prelude::*;
        self.segments.iter().try_for_each(|seg| {
            seg.shards.par_iter().try_for_each(|s| {
                s.rows()?;
                s.graph().map(|_| ())
            })
        })
    }

    /// Rows of every segment (deleted ones included: they keep their numbers).
    pub fn n_models(&self) -> u64 {
        self.rows.n_rows()
    }

    /// Rows no search returns.
    pub fn n_deleted(&self) -> u64 {
        self.segments.iter().map(|s| s.deleted.len() as u64).sum()
    }

    pub fn n_viewpoints(&self) -> u32 {
        self.manifest.n_viewpoints
    }

    /// The categories as ranges of global rows.
    pub fn categories(&self) -> &[CategoryRange] {
        self.rows.categories()
    }

    /// Global row range of a category.
    pub fn category_range(&self, name: &str) -> Option<(u64, u64)> {
        self.categories()
            .iter()
            .find(|c| c.name == name)
            .map(|c| (c.start, c.end))
    }

    /// The global row numbering.
    pub fn rows(&self) -> &RowMap {
        &self.rows
    }

    /// (segment, local row) of global row `row`, or an error naming the index.
    pub fn locate(&self, row: u64) -> Result<(&Segment, u64)> {
        let (s, r) = self.segment_row(row)?;
        Ok((&self.segments[s as usize], r))
    }

    /// (segment number, local row) of global row `row`.
    fn segment_row(&self, row: u64) -> Result<(u32, u64)> {
        self.rows.locate(row).ok_or_else(|| {
            IndexError::inconsistent(
                &self.dir,
                format!("row {row} out of range ({} rows)", self.n_models()),
            )
        })
    }

    /// Global row `row`'s model; its `row` and `category` are global.
    pub fn model(&self, row: u64) -> Result<ModelInfo<'_>> {
        let (s, r) = self.segment_row(row)?;
        let seg = &self.segments[s as usize];
        let mut m = seg.models.get(r)?;
        m.row = row;
        m.category = self.rows.global_category(s, m.category).ok_or_else(|| {
            IndexError::inconsistent(&seg.models.file.path, format!("row {r}: bad category"))
        })?;
        Ok(m)
    }

    /// Whether a search may return global row `row` (not deleted).
    pub fn is_live(&self, row: u64) -> bool {
        self.rows
            .locate(row)
            .is_some_and(|(s, r)| !self.segments[s as usize].is_deleted(r))
    }

    /// The source sum global row `row` was indexed with, when recorded.
    pub fn source_sum(&self, row: u64) -> Result<Option<SourceSum>> {
        let (seg, r) = self.locate(row)?;
        match &seg.sources {
            Some(t) => t.get(r),
            None => Ok(None),
        }
    }

    /// Whether every segment keeps per-view silhouettes (they share the
    /// parameters, so all do or none).
    pub fn has_silhouettes(&self) -> bool {
        self.segments.iter().all(|s| s.silhouettes.is_some())
    }

    /// Every view's silhouette bytes of global row `row`, viewpoint order.
    pub fn silhouette_row(&self, row: u64) -> Result<&[u8]> {
        let (seg, r) = self.locate(row)?;
        match &seg.silhouettes {
            Some(t) => t.row(r),
            None => Err(IndexError::inconsistent(
                &seg.dir,
                "this index keeps no silhouettes",
            )),
        }
    }

    /// The silhouette of global row `row` at viewpoint `v`.
    pub fn silhouette(&self, row: u64, v: u32) -> Result<Bits> {
        let (seg, r) = self.locate(row)?;
        match &seg.silhouettes {
            Some(t) => t.get(r, v),
            None => Err(IndexError::inconsistent(
                &seg.dir,
                "this index keeps no silhouettes",
            )),
        }
    }

    /// Bytes of all files of all segments.
    pub fn bytes_on_disk(&self) -> u64 {
        self.segments.iter().map(Segment::bytes_on_disk).sum()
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
    verify_files(dir, &manifest, &mp, &mut rep);
    for r in &manifest.segments {
        rep.files_checked += 1;
        match segment_manifest(dir, &manifest, &mp, r) {
            Ok((sdir, smp, m)) => verify_files(&sdir, &m, &smp, &mut rep),
            Err(e) => rep.problems.push(problem_of(e)),
        }
    }
    Ok(rep)
}

/// Checks the files one segment's manifest `m` (at `mp`) binds in `dir`.
fn verify_files(dir: &Path, manifest: &Manifest, mp: &Path, rep: &mut VerifyReport) {
    let check = |rep: &mut VerifyReport,
                 file: &format::MappedFile,
                 region: &dyn Fn(&BadBlock) -> String| {
        rep.bytes_checked += file.header.file_len;
        for b in file.verify_blocks() {
            rep.problems
                .push(block_problem(&file.path, &region(&b), &b));
        }
    };
    rep.files_checked += 1;
    match open_models(dir, manifest, mp) {
        Ok(t) => check(rep, &t.file, &|_| "model table".into()),
        Err(e) => rep.problems.push(problem_of(e)),
    }
    for v in 0..manifest.shards.len() {
        rep.files_checked += 1;
        match open_shard(dir, manifest, mp, v) {
            Ok(s) => check(rep, &s.file, &|b| s.region_label(b)),
            Err(e) => rep.problems.push(problem_of(e)),
        }
    }
    rep.files_checked += manifest.silhouettes_file.is_some() as usize;
    match open_silhouettes(dir, manifest, mp) {
        Ok(Some(t)) => check(rep, &t.file, &|_| "silhouettes".into()),
        Ok(None) => {}
        Err(e) => rep.problems.push(problem_of(e)),
    }
    rep.files_checked += manifest.sources_file.is_some() as usize;
    match open_sources(dir, manifest, mp) {
        Ok(Some(t)) => check(rep, &t.file, &|_| "sources".into()),
        Ok(None) => {}
        Err(e) => rep.problems.push(problem_of(e)),
    }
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
