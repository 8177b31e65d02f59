//! Scanning: load every discovered model in parallel and report what each
//! holds and what is wrong with it. `build-index` reuses `load_entry`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use rayon::prelude::*;

use super::{discover, DatasetError, DiscoverOptions, Discovered, DiscoveredModel, Layout};
use crate::mesh::{self, Aabb, LoadOptions, LoadedModel, Problem, ProblemKind};

/// How to scan.
#[derive(Clone, Debug, Default)]
pub struct ScanOptions {
    pub load: LoadOptions,
    /// Worker threads; 0 = one per core.
    pub threads: usize,
}

/// Overall verdict on one model.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ModelStatus {
    Ok,
    /// Loaded, with warnings.
    Warning,
    Failed,
}

impl ModelStatus {
    pub fn as_str(self) -> &'static str {
        match self {
            ModelStatus::Ok => "ok",
            ModelStatus::Warning => "warning",
            ModelStatus::Failed => "failed",
        }
    }
}

/// What scanning found about one model.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ModelReport {
    pub id: String,
    pub category: String,
    pub synset: Option<String>,
    #[serde(serialize_with = "crate::mesh::problem::serialize_path_lossy")]
    pub path: PathBuf,
    pub status: ModelStatus,
    pub file_bytes: u64,
    pub vertices: usize,
    pub triangles: usize,
    /// Zero-area triangles dropped while loading (not in `triangles`).
    pub triangles_dropped: usize,
    /// Box of the raw source-frame vertices.
    pub raw_bounds: Option<Aabb>,
    /// Canonical-frame box dimensions after normalisation (longest = 1).
    pub dims: Option<[f32; 3]>,
    pub materials: Vec<String>,
    pub textures_found: usize,
    pub textures_missing: usize,
    pub problems: Vec<Problem>,
    pub load_ms: f64,
}

/// ok / with warnings / failed counts.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct CategoryCounts {
    pub ok: usize,
    pub warnings: usize,
    pub failed: usize,
}

impl CategoryCounts {
    fn add(&mut self, s: ModelStatus) {
        match s {
            ModelStatus::Ok => self.ok += 1,
            ModelStatus::Warning => self.warnings += 1,
            ModelStatus::Failed => self.failed += 1,
        }
    }
    pub fn total(&self) -> usize {
        self.ok + self.warnings + self.failed
    }
}

/// Totals over a scan.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ScanSummary {
    pub models: usize,
    pub totals: CategoryCounts,
    pub per_category: BTreeMap<String, CategoryCounts>,
    /// Problem counts by `ProblemKind::kind()` (a model may count in several).
    pub problems_by_kind: BTreeMap<String, usize>,
    pub total_bytes: u64,
    pub total_triangles: u64,
    pub seconds: f64,
    pub models_per_s: f64,
    pub mb_per_s: f64,
    pub threads: usize,
}

/// A whole scan: the models in discovery order and their summary.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ScanReport {
    #[serde(serialize_with = "crate::mesh::problem::serialize_path_lossy")]
    pub root: PathBuf,
    pub layout: Layout,
    pub models: Vec<ModelReport>,
    pub summary: ScanSummary,
}

/// Loads one discovered model; a discovery problem or a load error comes
/// back as a `Problem`.
pub fn load_entry(entry: &DiscoveredModel, opts: &LoadOptions) -> Result<LoadedModel, Problem> {
    if let Some(p) = &entry.problem {
        return Err(p.clone());
    }
    mesh::load(&entry.path, opts).map_err(|e| e.to_problem())
}

/// The report for one model from its load result.
pub fn report(
    entry: &DiscoveredModel,
    result: &Result<LoadedModel, Problem>,
    load_ms: f64,
) -> ModelReport {
    let file_bytes = |p: &Path| {
        std::fs::metadata(p)
            .map(|m| if m.is_file() { m.len() } else { 0 })
            .unwrap_or(0)
    };
    let mut r = ModelReport {
        id: entry.id.clone(),
        category: entry.category.clone(),
        synset: entry.synset.clone(),
        path: entry.path.clone(),
        status: ModelStatus::Failed,
        file_bytes: 0,
        vertices: 0,
        triangles: 0,
        triangles_dropped: 0,
        raw_bounds: None,
        dims: None,
        materials: Vec::new(),
        textures_found: 0,
        textures_missing: 0,
        problems: Vec::new(),
        load_ms,
    };
    match result {
        Ok(m) => {
            r.status = if m.warnings.is_empty() {
                ModelStatus::Ok
            } else {
                ModelStatus::Warning
            };
            r.file_bytes = m.file_bytes;
            r.vertices = m.mesh.positions.len();
            r.triangles = m.mesh.triangles.len();
            r.triangles_dropped = m.triangles_dropped;
            r.raw_bounds = Some(m.raw_bounds);
            r.dims = Some(m.dims);
            r.materials = m.mesh.materials.iter().map(|x| x.name.clone()).collect();
            r.textures_found = m.textures_found.len();
            r.textures_missing = m.textures_missing.len();
            r.problems = m.warnings.clone();
        }
        Err(p) => {
            r.file_bytes = file_bytes(&entry.path);
            r.problems = vec![p.clone()];
        }
    }
    r
}

fn scan_one(entry: &DiscoveredModel, opts: &LoadOptions) -> ModelReport {
    let t = Instant::now();
    let result = load_entry(entry, opts);
    let ms = t.elapsed().as_secs_f64() * 1e3;
    report(entry, &result, ms)
}

/// Discovers and scans the collection under `root`.
pub fn scan(
    root: &Path,
    discover_opts: &DiscoverOptions,
    opts: &ScanOptions,
) -> Result<ScanReport, DatasetError> {
    let d = discover(root, discover_opts)?;
    Ok(scan_discovered(&d, opts, &|_| {}))
}

/// Scans discovered models in parallel, calling `on_done` as each finishes
/// (for progress bars); the reports keep discovery order.
pub fn scan_discovered(
    d: &Discovered,
    opts: &ScanOptions,
    on_done: &(dyn Fn(&ModelReport) + Sync),
) -> ScanReport {
    let start = Instant::now();
    // Side files (MTL, textures, buffers) may lie anywhere under the
    // collection, not only in each model's own folder.
    let load = LoadOptions {
        root: opts.load.root.clone().or_else(|| Some(d.root.clone())),
        ..opts.load.clone()
    };
    let run = || -> Vec<ModelReport> {
        d.models
            .par_iter()
            .map(|e| {
                let r = scan_one(e, &load);
                on_done(&r);
                r
            })
            .collect()
    };
    let (models, threads) = if opts.threads > 0 {
        match rayon::ThreadPoolBuilder::new()
            .num_threads(opts.threads)
            .build()
        {
            Ok(pool) => (pool.install(run), opts.threads),
            Err(e) => {
                log::warn!(
                    "cannot start {} threads ({e}); using the default pool",
                    opts.threads
                );
                (run(), rayon::current_num_threads())
            }
        }
    } else {
        (run(), rayon::current_num_threads())
    };
    let seconds = start.elapsed().as_secs_f64();
    let summary = summarise(&models, seconds, threads);
    ScanReport {
        root: d.root.clone(),
        layout: d.layout,
        models,
        summary,
    }
}

/// Totals over model reports.
pub fn summarise(models: &[ModelReport], seconds: f64, threads: usize) -> ScanSummary {
    let mut per_category: BTreeMap<String, CategoryCounts> = BTreeMap::new();
    let mut totals = CategoryCounts::default();
    let mut problems_by_kind: BTreeMap<String, usize> = BTreeMap::new();
    let mut total_bytes = 0;
    let mut total_triangles = 0;
    for m in models {
        per_category
            .entry(m.category.clone())
            .or_default()
            .add(m.status);
        totals.add(m.status);
        let mut kinds: Vec<ProblemKind> = m.problems.iter().map(|p| p.kind).collect();
        kinds.sort();
        kinds.dedup();
        for k in kinds {
            *problems_by_kind.entry(k.kind().to_string()).or_default() += 1;
        }
        total_bytes += m.file_bytes;
        total_triangles += m.triangles as u64;
    }
    let per_s = |x: f64| if seconds > 0.0 { x / seconds } else { 0.0 };
    ScanSummary {
        models: models.len(),
        totals,
        per_category,
        problems_by_kind,
        total_bytes,
        total_triangles,
        seconds,
        models_per_s: per_s(models.len() as f64),
        mb_per_s: per_s(total_bytes as f64 / 1e6),
        threads,
    }
}
