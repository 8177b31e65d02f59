//! `viewdex merge`: joins indexes (and the segments of each) built with the
//! same parameters and networks into one one-segment index.
//!
//! Rows are ordered by (category, model id), the order `build-index` gives
//! one collection's rows (discovery sorts by category, then id), so merging
//! the `--partition I/N` builds of a collection gives the rows, shards and
//! graphs of a one-machine build of it. Descriptors are read back as f32
//! and written through [`IndexWriter`], so the merge is crash-safe and
//! resumable like a build: f32 and f16 rows are copied exactly, i8 rows are
//! quantised again from their decoded values (i8-shard over the merged
//! shard). HNSW graphs are built anew over the merged rows; deleted rows are
//! left out.

use super::error::{IndexError, Result};
use super::manifest::{IndexParams, ModelEntry, SkippedModel};
use super::reader::Index;
use super::writer::{IndexSummary, IndexWriter, BUILD_DIR};
use crate::search::hnsw::HnswParams;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// A model of one input, by where it is found.
struct Source {
    input: usize,
    row: u64,
    entry: ModelEntry,
}

/// Progress callback: (rows done, rows).
pub type MergeProgress<'a> = &'a (dyn Fn(usize, usize) + Sync);

/// Merges `inputs` into a new index at `out` (or resumes a killed merge
/// there); refuses inputs whose parameters or HNSW settings differ (naming
/// the first that does and the settings) and a model id found twice.
pub fn merge(inputs: &[PathBuf], out: &Path, progress: MergeProgress<'_>) -> Result<IndexSummary> {
    let usage = |what: String| IndexError::Usage {
        path: out.into(),
        what,
    };
    if inputs.is_empty() {
        return Err(usage("nothing to merge".into()));
    }
    let indexes = inputs
        .iter()
        .map(|p| Index::open(p))
        .collect::<Result<Vec<_>>>()?;
    let (params, hnsw) = common_settings(inputs, &indexes)?;
    let sources = collect_rows(inputs, &indexes)?;
    let entries: Vec<ModelEntry> = sources.iter().map(|s| s.entry.clone()).collect();
    let mut w = if out.join(BUILD_DIR).exists() {
        let w = IndexWriter::resume(out)?;
        if w.models() != entries.as_slice() || *w.params() != params {
            return Err(usage(
                "holds an interrupted merge (or build) of other inputs; remove it".into(),
            ));
        }
        w
    } else {
        IndexWriter::create_planned(out, params.clone(), entries, Some(hnsw))?
    };
    w.carry_skipped(skipped_of(&indexes, &sources));
    let n_views = params.grid.len();
    let dim = params.dim as usize;
    let pending = w.pending_rows();
    let total = pending.len();
    let mut desc = vec![0f32; n_views * dim];
    let mut scratch = vec![0f32; dim];
    for (done, row) in pending.into_iter().enumerate() {
        let s = &sources[row as usize];
        let idx = &indexes[s.input];
        let (seg, local) = idx.locate(s.row)?;
        for (v, shard) in seg.shards.iter().enumerate() {
            let rows = shard.rows()?;
            let out = &mut desc[v * dim..(v + 1) * dim];
            crate::with_rows!(&rows, r => {
                use crate::search::rows::RowSource;
                out.copy_from_slice(r.row(local as usize, &mut scratch))
            });
        }
        let sil = if params.silhouette_side.is_some() {
            Some(idx.silhouette_row(s.row)?)
        } else {
            None
        };
        w.put_views(row, &desc, sil)?;
        progress(done + 1, total);
    }
    w.finish(hnsw)
}

/// The parameters and HNSW settings every input shares, or an error naming
/// the first input that differs from the first and how.
fn common_settings(
    inputs: &[PathBuf],
    indexes: &[Index],
) -> Result<(IndexParams, Option<HnswParams>)> {
    let p0 = &indexes[0].manifest.params;
    let h0 = indexes[0].manifest.hnsw;
    for (path, idx) in inputs.iter().zip(indexes).skip(1) {
        let d = p0.differing(&idx.manifest.params);
        if !d.is_empty() {
            return Err(IndexError::Usage {
                path: path.clone(),
                what: format!(
                    "built with another {} than {}: indexes merge only when built with the same settings and networks",
                    d.iter().map(|s| s.name()).collect::<Vec<_>>().join(", "),
                    inputs[0].display()
                ),
            });
        }
        if idx.manifest.hnsw != h0 {
            return Err(IndexError::Usage {
                path: path.clone(),
                what: format!(
                    "built with other HNSW settings than {} ({} against {})",
                    inputs[0].display(),
                    describe(idx.manifest.hnsw),
                    describe(h0)
                ),
            });
        }
    }
    Ok((p0.clone(), h0))
}

fn describe(h: Option<HnswParams>) -> String {
    match h {
        None => "no graphs".into(),
        Some(h) => format!(
            "m {}, ef_construction {}, seed {}",
            h.m, h.ef_construction, h.seed
        ),
    }
}

/// Every live row of every input, ordered by (category, id); a model id in
/// two places is an error naming both.
fn collect_rows(inputs: &[PathBuf], indexes: &[Index]) -> Result<Vec<Source>> {
    let mut out = Vec::new();
    let mut seen: HashMap<String, usize> = HashMap::new();
    for (i, idx) in indexes.iter().enumerate() {
        for row in 0..idx.n_models() {
            if !idx.is_live(row) {
                continue;
            }
            let m = idx.model(row)?;
            if let Some(&j) = seen.get(m.id) {
                return Err(IndexError::Usage {
                    path: inputs[i].clone(),
                    what: format!(
                        "model {} is also in {}: an id may be indexed once (merge partitions of one collection, or indexes of disjoint ones)",
                        m.id,
                        inputs[j].display()
                    ),
                });
            }
            seen.insert(m.id.to_string(), i);
            let category = idx
                .categories()
                .get(m.category as usize)
                .map(|c| c.name.clone())
                .unwrap_or_default();
            out.push(Source {
                input: i,
                row,
                entry: ModelEntry {
                    id: m.id.to_string(),
                    category,
                    source_path: m.source_path.to_string(),
                    box_dims: m.box_dims,
                    source_sum: idx.source_sum(row)?,
                },
            });
        }
    }
    out.sort_by(|a, b| (&a.entry.category, &a.entry.id).cmp(&(&b.entry.category, &b.entry.id)));
    Ok(out)
}

/// The models the inputs' builds skipped, by id (a skipped model indexed
/// elsewhere among the inputs is not skipped).
fn skipped_of(indexes: &[Index], sources: &[Source]) -> Vec<SkippedModel> {
    let indexed: std::collections::HashSet<&str> =
        sources.iter().map(|s| s.entry.id.as_str()).collect();
    let mut out: Vec<SkippedModel> = indexes
        .iter()
        .flat_map(|i| i.segments.iter())
        .flat_map(|s| s.manifest.skipped.iter().cloned())
        .filter(|s| !indexed.contains(s.id.as_str()))
        .collect();
    out.sort_by(|a, b| a.id.cmp(&b.id));
    out.dedup_by(|a, b| a.id == b.id);
    out
}
