//! Opening an index (`index-format.md` §7): O(1) in its size. Reads the
//! manifest, maps the model table and every shard and validates their
//! headers against the manifest; no matrix or graph byte is read until a
//! search touches it. `verify` checks every block.

use super::error::{IndexError, Result};
use super::format::BadBlock;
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

impl Index {
    pub fn open(dir: &Path) -> Result<Self> {
        let mp = dir.join(MANIFEST_FILE);
        if !mp.exists() {
            if dir.join(BUILD_DIR).exists() {
                return Err(IndexError::Incomplete { path: dir.into() });
            }
            if !dir.exists() {
                return Err(IndexError::Missing { path: dir.into() });
            }
            return Err(IndexError::Missing { path: mp });
        }
        let manifest = Manifest::read(&mp)?;
        let p = &manifest.params;
        if manifest.shards.len() != manifest.n_viewpoints as usize
            || p.grid.len() != manifest.n_viewpoints as usize
        {
            return Err(IndexError::inconsistent(
                &mp,
                format!(
                    "{} shards listed, {} viewpoints, grid has {}",
                    manifest.shards.len(),
                    manifest.n_viewpoints,
                    p.grid.len()
                ),
            ));
        }
        let mut prev = 0;
        for c in &manifest.categories {
            if c.start != prev || c.end < c.start || c.end > manifest.n_models {
                return Err(IndexError::inconsistent(
                    &mp,
                    format!("category {} range", c.name),
                ));
            }
            prev = c.end;
        }
        if prev != manifest.n_models {
            return Err(IndexError::inconsistent(
                &mp,
                "category ranges do not cover all rows",
            ));
        }
        let tp = dir.join(&manifest.models_file.name);
        let models = ModelTable::open(&tp)?;
        check_ref(
            &tp,
            &manifest.models_file,
            models.file.header.file_len,
            models.file.header.header_crc,
        )?;
        if models.len() != manifest.n_models
            || models.meta.n_categories as usize != manifest.categories.len()
        {
            return Err(IndexError::inconsistent(
                &tp,
                format!("{} rows, manifest says {}", models.len(), manifest.n_models),
            ));
        }
        // Shards are independent: open them in parallel (one open + mmap +
        // header read each dominates for grids of hundreds of viewpoints).
        let shards = manifest
            .shards
            .par_iter()
            .enumerate()
            .map(|(v, r)| {
                let sp = dir.join(&r.name);
                let want = ShardExpect {
                    viewpoint: v as u32,
                    dim: p.dim,
                    dtype: p.dtype,
                    metric: p.metric,
                    n_rows: manifest.n_models,
                    has_graph: manifest.hnsw.is_some(),
                };
                let s = Shard::open(&sp, Some(&want))?;
                check_ref(&sp, r, s.file.header.file_len, s.file.header.header_crc)?;
                Ok(s)
            })
            .collect::<Result<Vec<_>>>()?;
        let silhouettes = match &manifest.silhouettes_file {
            None => None,
            Some(r) => {
                if p.silhouette_side != Some(crate::silhouette::SIDE as u32) {
                    return Err(IndexError::inconsistent(
                        &mp,
                        format!(
                            "silhouette side {:?}; this reader knows {}",
                            p.silhouette_side,
                            crate::silhouette::SIDE
                        ),
                    ));
                }
                let sp = dir.join(&r.name);
                let t = SilhouetteTable::open(&sp, manifest.n_models, manifest.n_viewpoints)?;
                check_ref(&sp, r, t.file.header.file_len, t.file.header.header_crc)?;
                Some(t)
            }
        };
        Ok(Index {
            dir: dir.into(),
            manifest,
            models,
            shards,
            silhouettes,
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

fn problem_of(e: IndexError, fallback: &Path) -> Problem {
    let file = match &e {
        IndexError::Io { path, .. }
        | IndexError::Missing { path }
        | IndexError::WrongMagic { path, .. }
        | IndexError::UnsupportedVersion { path, .. }
        | IndexError::Truncated { path, .. }
        | IndexError::Checksum { path, .. }
        | IndexError::Inconsistent { path, .. }
        | IndexError::Incomplete { path }
        | IndexError::Usage { path, .. } => path.clone(),
    };
    let _ = fallback;
    Problem {
        file,
        region: "file".into(),
        block: None,
        message: e.to_string(),
    }
}

/// Checks every checksum of every file, carrying on past bad files so all
/// problems are reported. Errs only when the directory is unusable (no
/// manifest, I/O error on it).
pub fn verify(dir: &Path) -> Result<VerifyReport> {
    let mp = dir.join(MANIFEST_FILE);
    if !mp.exists() {
        if dir.join(BUILD_DIR).exists() {
            return Err(IndexError::Incomplete { path: dir.into() });
        }
        return Err(IndexError::Missing { path: mp });
    }
    let mut rep = VerifyReport::default();
    rep.files_checked += 1;
    let manifest = match Manifest::read(&mp) {
        Ok(m) => m,
        Err(e) => {
            rep.problems.push(problem_of(e, &mp));
            return Ok(rep);
        }
    };
    let tp = dir.join(&manifest.models_file.name);
    rep.files_checked += 1;
    match ModelTable::open(&tp) {
        Ok(t) => {
            rep.bytes_checked += t.file.header.file_len;
            if let Err(e) = check_ref(
                &tp,
                &manifest.models_file,
                t.file.header.file_len,
                t.file.header.header_crc,
            ) {
                rep.problems.push(problem_of(e, &tp));
            }
            for b in t.file.verify_blocks() {
                rep.problems.push(block_problem(&tp, "model table", &b));
            }
        }
        Err(e) => rep.problems.push(problem_of(e, &tp)),
    }
    for (v, r) in manifest.shards.iter().enumerate() {
        let sp = dir.join(&r.name);
        rep.files_checked += 1;
        let want = ShardExpect {
            viewpoint: v as u32,
            dim: manifest.params.dim,
            dtype: manifest.params.dtype,
            metric: manifest.params.metric,
            n_rows: manifest.n_models,
            has_graph: manifest.hnsw.is_some(),
        };
        match Shard::open(&sp, Some(&want)) {
            Ok(s) => {
                rep.bytes_checked += s.file.header.file_len;
                if let Err(e) = check_ref(&sp, r, s.file.header.file_len, s.file.header.header_crc)
                {
                    rep.problems.push(problem_of(e, &sp));
                }
                for b in s.file.verify_blocks() {
                    let region = s.region_of(b.start);
                    let end_region = s.region_of(b.end.saturating_sub(1));
                    let region = if region == end_region {
                        region.to_string()
                    } else {
                        format!("{region}..{end_region}")
                    };
                    rep.problems.push(block_problem(&sp, &region, &b));
                }
            }
            Err(e) => rep.problems.push(problem_of(e, &sp)),
        }
    }
    if let Some(r) = &manifest.silhouettes_file {
        let sp = dir.join(&r.name);
        rep.files_checked += 1;
        match SilhouetteTable::open(&sp, manifest.n_models, manifest.n_viewpoints) {
            Ok(t) => {
                rep.bytes_checked += t.file.header.file_len;
                if let Err(e) = check_ref(&sp, r, t.file.header.file_len, t.file.header.header_crc)
                {
                    rep.problems.push(problem_of(e, &sp));
                }
                for b in t.file.verify_blocks() {
                    rep.problems.push(block_problem(&sp, "silhouettes", &b));
                }
            }
            Err(e) => rep.problems.push(problem_of(e, &sp)),
        }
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
