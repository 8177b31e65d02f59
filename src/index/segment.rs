//! One segment of an index: a manifest and the files it binds (model table,
//! one shard per viewpoint, optional silhouettes and source sums), rows
//! numbered locally from 0. An index of today's single-segment layout is one
//! segment; a segmented index (`index-format.md` §3a) is its base segment
//! plus sub-folders, each a complete one-segment index.

use super::error::{IndexError, Result};
use super::manifest::{FileRef, Manifest};
use super::models::ModelTable;
use super::shard::{Shard, ShardExpect};
use super::silhouettes::SilhouetteTable;
use super::sources::SourceTable;
use rayon::prelude::*;
use std::path::{Path, PathBuf};

/// An open segment.
pub struct Segment {
    /// The folder holding its files.
    pub dir: PathBuf,
    /// Its own manifest (for the base segment, the index's manifest).
    pub manifest: Manifest,
    pub models: ModelTable,
    pub shards: Vec<Shard>,
    pub silhouettes: Option<SilhouetteTable>,
    pub sources: Option<SourceTable>,
    /// Local rows no search returns (replaced models), ascending.
    pub deleted: Vec<u64>,
}

pub(crate) fn check_ref(path: &Path, r: &FileRef, len: u64, crc: u32) -> Result<()> {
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

/// Opens the model table and checks it against the manifest.
pub(crate) fn open_models(dir: &Path, m: &Manifest, mp: &Path) -> Result<ModelTable> {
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
pub(crate) fn open_shard(dir: &Path, m: &Manifest, mp: &Path, v: usize) -> Result<Shard> {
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
pub(crate) fn open_silhouettes(
    dir: &Path,
    m: &Manifest,
    mp: &Path,
) -> Result<Option<SilhouetteTable>> {
    let Some(r) = &m.silhouettes_file else {
        return Ok(None);
    };
    let sp = r.path_in(dir, mp)?;
    let t = SilhouetteTable::open(&sp, m.n_models, m.n_viewpoints)?;
    check_ref(&sp, r, t.file.header.file_len, t.file.header.header_crc)?;
    Ok(Some(t))
}

/// Opens the source table, if the manifest lists one.
pub(crate) fn open_sources(dir: &Path, m: &Manifest, mp: &Path) -> Result<Option<SourceTable>> {
    let Some(r) = &m.sources_file else {
        return Ok(None);
    };
    let sp = r.path_in(dir, mp)?;
    let t = SourceTable::open(&sp, m.n_models)?;
    check_ref(&sp, r, t.file.header.file_len, t.file.header.header_crc)?;
    Ok(Some(t))
}

impl Segment {
    /// Opens the files of `manifest` (read from `mp`) in `dir`: headers and
    /// block tables only (index-format.md §7).
    pub fn open(dir: &Path, manifest: Manifest, mp: &Path, deleted: Vec<u64>) -> Result<Self> {
        let models = open_models(dir, &manifest, mp)?;
        // Shards are independent: open them in parallel (one open + mmap +
        // header read each dominates for grids of hundreds of viewpoints).
        let shards = (0..manifest.shards.len())
            .into_par_iter()
            .map(|v| open_shard(dir, &manifest, mp, v))
            .collect::<Result<Vec<_>>>()?;
        let silhouettes = open_silhouettes(dir, &manifest, mp)?;
        let sources = open_sources(dir, &manifest, mp)?;
        Ok(Segment {
            dir: dir.into(),
            manifest,
            models,
            shards,
            silhouettes,
            sources,
            deleted,
        })
    }

    pub fn n_models(&self) -> u64 {
        self.manifest.n_models
    }

    /// Whether local row `row` is deleted.
    pub fn is_deleted(&self, row: u64) -> bool {
        self.deleted.binary_search(&row).is_ok()
    }

    /// Deleted rows within local rows `[a, b)`.
    pub fn deleted_in(&self, a: u64, b: u64) -> usize {
        self.deleted.partition_point(|&r| r < b) - self.deleted.partition_point(|&r| r < a)
    }

    /// Bytes of all its files.
    pub fn bytes_on_disk(&self) -> u64 {
        self.models.file.header.file_len
            + self
                .silhouettes
                .as_ref()
                .map_or(0, |s| s.file.header.file_len)
            + self.sources.as_ref().map_or(0, |s| s.file.header.file_len)
            + self
                .shards
                .iter()
                .map(|s| s.file.header.file_len)
                .sum::<u64>()
    }
}

/// Lists the complete one-segment index in sub-folder `name` of index `dir`
/// as a new segment of it, and deletes the rows `deleted` (segment, local
/// row) of its older segments: the root manifest is rewritten (temp file,
/// fsync, rename, as every index file), so a reader sees the index before
/// or after, never between. No file of an older segment is touched. The
/// caller holds the index's writer lock.
pub fn append_segment(dir: &Path, name: &str, deleted: &[(u32, u64)]) -> Result<Manifest> {
    use super::manifest::{DeletedRows, SegmentRef, MANIFEST_FILE, SEGMENTED_VERSION};
    let mp = dir.join(MANIFEST_FILE);
    let mut root = Manifest::read(&mp)?;
    let smp = dir.join(name).join(MANIFEST_FILE);
    let f = super::format::MappedFile::open(&smp, super::format::MAGIC_MANIFEST, "manifest")?;
    let seg = SegmentRef {
        dir: name.into(),
        n_models: 0,
        manifest: FileRef {
            name: MANIFEST_FILE.into(),
            file_len: f.header.file_len,
            header_crc: f.header.header_crc,
        },
    };
    drop(f);
    let m = Manifest::read(&smp)?;
    if root.segments.iter().any(|s| s.dir == name) {
        return Err(IndexError::Usage {
            path: dir.into(),
            what: format!("segment {name} is listed already"),
        });
    }
    root.segments.push(SegmentRef {
        n_models: m.n_models,
        ..seg
    });
    for &(s, r) in deleted {
        match root.deleted.iter_mut().find(|d| d.segment == s) {
            Some(d) => d.rows.push(r),
            None => root.deleted.push(DeletedRows {
                segment: s,
                rows: vec![r],
            }),
        }
    }
    for d in &mut root.deleted {
        d.rows.sort_unstable();
        d.rows.dedup();
    }
    root.deleted.sort_by_key(|d| d.segment);
    root.format_version = SEGMENTED_VERSION;
    // Checked as a reader will check it, before it replaces the old one.
    root.validate(&mp)?;
    super::reader::segment_manifest(dir, &root, &mp, root.segments.last().expect("pushed"))?;
    root.write(&mp)?;
    std::fs::File::open(dir)
        .and_then(|f| f.sync_all())
        .map_err(|e| IndexError::io(dir, e))?;
    Ok(root)
}
