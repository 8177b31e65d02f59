//! `build-index --add`: indexes the models of a collection that a finished
//! index lacks (by id) into a new segment (`index-format.md` §3a), without
//! rewriting the old ones. Models whose source file changed (same id, other
//! length or CRC-32 than `sources.vdx` recorded) are reported, and replaced
//! (the new version in the new segment, the old row deleted) only when asked.
//!
//! Crash safety: the segment is an ordinary build in sub-folder
//! `seg-NNNNN` (resumable as any build), and the root manifest is rewritten
//! atomically only once it is complete; a killed add leaves the index as it
//! was plus an unlisted folder, which rerunning the same command resumes (or,
//! when it is complete, lists).

use super::{build_index, index_params, BuildError, BuildOptions, BuildReport, Progress};
use crate::dataset;
use crate::index::manifest::MANIFEST_FILE;
use crate::index::segment::append_segment;
use crate::index::sources::SourceSum;
use crate::index::writer::{lock, BUILD_DIR};
use crate::index::Index;
use crate::render::Renderer;
use serde::Serialize;
use std::collections::{HashMap, HashSet};
use std::path::Path;

/// A model whose source file differs from the one indexed under its id.
#[derive(Clone, Debug, Serialize)]
pub struct ChangedModel {
    pub id: String,
    pub path: String,
}

/// What an add did.
#[derive(Clone, Debug, Serialize)]
pub struct AddReport {
    /// The new segment's folder (none when there was nothing to add).
    pub segment: Option<String>,
    /// Models the index lacked, indexed into the segment (those that
    /// loaded; the build report lists skipped ones).
    pub added: usize,
    /// Models whose source changed since they were indexed.
    pub changed: Vec<ChangedModel>,
    /// Whether the changed models were replaced (`--replace-changed`).
    pub replaced: bool,
    /// Models already indexed with the same source.
    pub unchanged: usize,
    /// Models already indexed by an index that recorded no source sums
    /// (built before them): kept, not compared.
    pub unknown: usize,
    /// The segment's build.
    pub build: Option<BuildReport>,
}

/// Indexes into `opts.out` the models of `opts.dataset` (and partition) it
/// lacks, and with `replace_changed` the changed ones; builds the index from
/// nothing when there is none yet.
pub fn add_to_index(
    opts: &BuildOptions,
    replace_changed: bool,
    renderer: &dyn Renderer,
    progress: Progress<'_>,
) -> Result<AddReport, BuildError> {
    if !opts.out.join(MANIFEST_FILE).is_file() && !opts.out.join(BUILD_DIR).exists() {
        let build = build_index(opts, renderer, progress)?;
        return Ok(AddReport {
            segment: None,
            added: build.models_indexed as usize,
            changed: Vec::new(),
            replaced: false,
            unchanged: 0,
            unknown: 0,
            build: Some(build),
        });
    }
    let _held = Held(lock(&opts.out)?);
    let index = Index::open(&opts.out)?;
    check_settings(opts, &index)?;
    let have = indexed_models(&index)?;
    let plan = classify(opts, &have)?;
    let mut ids: HashSet<String> = plan.new.iter().cloned().collect();
    if replace_changed {
        ids.extend(plan.changed.iter().map(|c| c.id.clone()));
    }
    let mut report = AddReport {
        segment: None,
        added: 0,
        changed: plan.changed.clone(),
        replaced: replace_changed && !plan.changed.is_empty(),
        unchanged: plan.unchanged,
        unknown: plan.unknown,
        build: None,
    };
    if ids.is_empty() {
        return Ok(report);
    }
    let name = segment_name(&opts.out, &index)?;
    let seg_dir = opts.out.join(&name);
    let complete = seg_dir.join(MANIFEST_FILE).is_file() && !seg_dir.join(BUILD_DIR).exists();
    if !complete {
        let seg_opts = BuildOptions {
            out: seg_dir.clone(),
            resume: seg_dir.join(BUILD_DIR).exists(),
            only_ids: Some(ids.clone()),
            ..opts.clone()
        };
        let build = build_index(&seg_opts, renderer, progress)?;
        let done = build.complete;
        report.build = Some(build);
        if !done {
            report.segment = Some(name);
            return Ok(report);
        }
    }
    // The rows the new segment holds (models that failed to load are not in
    // it, so their old versions stay).
    let seg = Index::open(&seg_dir)?;
    let mut in_segment = HashSet::new();
    for r in 0..seg.n_models() {
        in_segment.insert(seg.model(r)?.id.to_string());
    }
    let unplanned: Vec<&String> = in_segment.iter().filter(|id| !ids.contains(*id)).collect();
    if let Some(id) = unplanned.first() {
        return Err(BuildError::Config {
            path: seg_dir,
            message: format!(
                "an unlisted segment from an earlier add holds model {id}, which this add would not index; remove the folder and add again"
            ),
        });
    }
    drop(seg);
    let deleted: Vec<(u32, u64)> = if replace_changed {
        plan.changed
            .iter()
            .filter(|c| in_segment.contains(&c.id))
            .filter_map(|c| index.rows().locate(have[&c.id].0))
            .collect()
    } else {
        Vec::new()
    };
    drop(index);
    append_segment(&opts.out, &name, &deleted)?;
    report.added = in_segment.len();
    report.segment = Some(name);
    Ok(report)
}

/// The root's writer lock, held for the add; emptied when released, so
/// that, as after a build, a finished index names no holder.
struct Held(std::fs::File);

impl Drop for Held {
    fn drop(&mut self) {
        let _ = self.0.set_len(0);
    }
}

/// Refuses an add whose settings (or HNSW graphs) differ from the index's.
fn check_settings(opts: &BuildOptions, index: &Index) -> Result<(), BuildError> {
    let (_, want) = index_params(opts)?;
    let differs = index.manifest.params.differing(&want);
    if !differs.is_empty() {
        return Err(BuildError::AddDiffers {
            path: opts.out.clone(),
            differs,
        });
    }
    if index.manifest.hnsw != opts.hnsw {
        return Err(BuildError::AddHnsw {
            path: opts.out.clone(),
            index: index.manifest.hnsw,
            asked: opts.hnsw,
        });
    }
    Ok(())
}

/// Every live model of the index: id → (global row, source sum).
fn indexed_models(index: &Index) -> Result<HashMap<String, (u64, Option<SourceSum>)>, BuildError> {
    let mut have = HashMap::new();
    for row in 0..index.n_models() {
        if index.is_live(row) {
            let id = index.model(row)?.id.to_string();
            have.insert(id, (row, index.source_sum(row)?));
        }
    }
    Ok(have)
}

/// The collection's models sorted by what an add does with them.
struct AddPlan {
    new: Vec<String>,
    changed: Vec<ChangedModel>,
    unchanged: usize,
    unknown: usize,
}

fn classify(
    opts: &BuildOptions,
    have: &HashMap<String, (u64, Option<SourceSum>)>,
) -> Result<AddPlan, BuildError> {
    let mut found = dataset::discover(&opts.dataset, &opts.discover)?;
    found
        .models
        .retain(|m| opts.partition.is_none_or(|p| p.holds(&m.id)));
    let mut plan = AddPlan {
        new: Vec::new(),
        changed: Vec::new(),
        unchanged: 0,
        unknown: 0,
    };
    for m in &found.models {
        match have.get(&m.id) {
            None => plan.new.push(m.id.clone()),
            Some((_, None)) => plan.unknown += 1,
            Some((_, Some(old))) if old.changed_at(&m.path) => plan.changed.push(ChangedModel {
                id: m.id.clone(),
                path: m.path.to_string_lossy().into_owned(),
            }),
            Some(_) => plan.unchanged += 1,
        }
    }
    Ok(plan)
}

/// The folder of the next segment: `seg-NNNNN`, one past the highest
/// listed. A folder of that name that is not listed is a killed add's: its
/// build is resumed (or, complete, listed) by the caller.
fn segment_name(dir: &Path, index: &Index) -> Result<String, BuildError> {
    let n = index
        .manifest
        .segments
        .iter()
        .filter_map(|s| s.dir.strip_prefix("seg-")?.parse::<u32>().ok())
        .max()
        .unwrap_or(0)
        + 1;
    let name = format!("seg-{n:05}");
    let p = dir.join(&name);
    if p.exists() && !p.is_dir() {
        return Err(BuildError::Config {
            path: p,
            message: "is in the way of the new segment's folder".into(),
        });
    }
    Ok(name)
}
