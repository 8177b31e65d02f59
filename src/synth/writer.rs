//! Writing a query set to a folder, resumably.
//!
//! Layout: `images/NNNNNN.png` (RGB), `depth/NNNNNN.png` (16-bit depth),
//! `depth/NNNNNN_neg.png` (with negatives), `annotations.jsonl`, `meta.json`.
//! Files are written to a temporary name and renamed; a JSONL line is
//! appended only after its files exist. On restart the JSONL is read back,
//! torn or invalid lines and lines whose files are gone are dropped, and only
//! the missing indices are made. A finished run rewrites the JSONL sorted by
//! index, so a resumed set is byte-identical to a clean one.

use std::collections::BTreeMap;
use std::fs::{self, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use rayon::prelude::*;

use super::{sample, Annotation, Collection, QueryConfig, Sample, SynthError};
use crate::render::image_io;

/// How to run a generation.
#[derive(Clone, Debug)]
pub struct GenOptions {
    pub out: PathBuf,
    pub count: usize,
    /// Worker threads (0 = rayon's default).
    pub threads: usize,
    /// Whether the caller shows progress (the CLI's bar on stderr); the
    /// library draws none: it reports to [`generate_with`]'s callback.
    pub progress: bool,
    /// Recorded in meta.json.
    pub command_line: Vec<String>,
}

/// What a run did.
#[derive(Clone, Debug, serde::Serialize)]
pub struct GenReport {
    pub count: usize,
    /// Samples found complete from an earlier run.
    pub resumed: usize,
    pub generated: usize,
    /// (index, reason) of samples that could not be made.
    pub failed: Vec<(usize, String)>,
    pub per_category: BTreeMap<String, usize>,
    pub seconds: f64,
    pub samples_per_s: f64,
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> SynthError + '_ {
    move |source| SynthError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Writes `bytes` via a temporary file and a rename.
fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), SynthError> {
    let tmp = tmp_path(path);
    fs::write(&tmp, bytes).map_err(io(&tmp))?;
    fs::rename(&tmp, path).map_err(io(path))
}

fn tmp_path(path: &Path) -> PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(".tmp");
    path.with_file_name(name)
}

/// The sample's files; each appears complete or not at all.
fn write_files(out: &Path, s: &Sample) -> Result<(), SynthError> {
    let a = &s.annotation;
    let img = out.join(&a.image);
    let tmp = tmp_path(&img);
    image_io::write_rgb_png(&tmp, &s.rgb)?;
    fs::rename(&tmp, &img).map_err(io(&img))?;
    let mut depths = vec![(out.join(&a.depth), &s.depth)];
    if let (Some(p), Some(d)) = (&a.negative_depth, &s.negative_depth) {
        depths.push((out.join(p), d));
    }
    for (p, d) in depths {
        let tmp = tmp_path(&p);
        image_io::write_depth_png(&tmp, d, a.depth_scale)?;
        fs::rename(&tmp, &p).map_err(io(&p))?;
    }
    Ok(())
}

/// Reads `annotations.jsonl`, keeping the lines that parse (a torn last
/// line does not); the second value counts the dropped lines.
pub fn read_annotations(path: &Path) -> Result<(Vec<Annotation>, usize), SynthError> {
    let (lines, dropped) = read_lines(path)?;
    Ok((lines.into_iter().map(|l| l.0).collect(), dropped))
}

/// Parsed lines with their original text (re-serialising parsed floats
/// need not give the same digits, so resumed lines are kept verbatim).
fn read_lines(path: &Path) -> Result<(Vec<(Annotation, String)>, usize), SynthError> {
    let text = match fs::read(path) {
        Ok(b) => String::from_utf8_lossy(&b).into_owned(),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok((Vec::new(), 0)),
        Err(e) => return Err(io(path)(e)),
    };
    let mut kept = Vec::new();
    let mut dropped = 0;
    for line in text.lines().filter(|l| !l.trim().is_empty()) {
        match serde_json::from_str::<Annotation>(line) {
            Ok(a) => kept.push((a, line.to_string())),
            Err(_) => dropped += 1,
        }
    }
    Ok((kept, dropped))
}

fn jsonl<'a>(lines: impl Iterator<Item = &'a String>) -> String {
    let mut s = String::new();
    for l in lines {
        s += l;
        s.push('\n');
    }
    s
}

fn config_json(cfg: &QueryConfig, count: usize) -> serde_json::Value {
    let mut v = serde_json::to_value(cfg).expect("config serialises");
    v["count"] = count.into();
    v["backgrounds_loaded"] = cfg.backgrounds.len().into();
    v
}

/// Progress callback: (samples made or failed so far in this run, samples
/// this run makes), called once before the first and after every batch.
pub type Progress<'a> = &'a (dyn Fn(usize, usize) + Sync);

/// Generates samples 0..count into `opts.out`, skipping those already there.
pub fn generate(
    cfg: &QueryConfig,
    coll: &Collection,
    opts: &GenOptions,
) -> Result<GenReport, SynthError> {
    generate_with(cfg, coll, opts, &|_, _| {})
}

/// As [`generate`], reporting progress to `progress`.
pub fn generate_with(
    cfg: &QueryConfig,
    coll: &Collection,
    opts: &GenOptions,
    progress: Progress<'_>,
) -> Result<GenReport, SynthError> {
    cfg.validate()?;
    let start = Instant::now();
    let out = &opts.out;
    prepare_folder(out)?;
    let meta = Meta {
        path: out.join("meta.json"),
        config: config_json(cfg, opts.count),
        cfg,
        coll,
        opts,
    };
    meta.check_settings()?;
    meta.write(false, None)?;

    let ann_path = out.join("annotations.jsonl");
    let mut done = finished_samples(out, &ann_path, opts.count)?;
    let resumed = done.len();
    let todo: Vec<usize> = (0..opts.count).filter(|i| !done.contains_key(i)).collect();
    let (generated, failed) = make_samples(cfg, coll, opts, &todo, &ann_path, &mut done, progress)?;
    // Sorted by index: a resumed set equals a clean one byte for byte.
    write_atomic(&ann_path, jsonl(done.values().map(|d| &d.1)).as_bytes())?;

    let mut per_category = BTreeMap::new();
    for (a, _) in done.values() {
        *per_category.entry(a.category.clone()).or_insert(0) += 1;
    }
    let seconds = start.elapsed().as_secs_f64();
    let report = GenReport {
        count: opts.count,
        resumed,
        generated,
        failed,
        per_category,
        seconds,
        samples_per_s: generated as f64 / seconds.max(1e-9),
    };
    meta.write(done.len() == opts.count, Some(&report))?;
    Ok(report)
}

/// Creates the output folders and removes the temporary files of a killed run.
fn prepare_folder(out: &Path) -> Result<(), SynthError> {
    for d in [out.to_path_buf(), out.join("images"), out.join("depth")] {
        fs::create_dir_all(&d).map_err(io(&d))?;
    }
    for d in [out.join("images"), out.join("depth")] {
        for e in fs::read_dir(&d).map_err(io(&d))?.flatten() {
            if e.file_name().to_string_lossy().ends_with(".png.tmp") {
                let _ = fs::remove_file(e.path());
            }
        }
    }
    Ok(())
}

/// A run's `meta.json`.
struct Meta<'a> {
    path: PathBuf,
    /// The settings, as [`config_json`] records them.
    config: serde_json::Value,
    cfg: &'a QueryConfig,
    coll: &'a Collection,
    opts: &'a GenOptions,
}

impl Meta<'_> {
    /// Refuses a folder whose `meta.json` was written with other settings
    /// (a larger count is allowed: it extends the set).
    fn check_settings(&self) -> Result<(), SynthError> {
        let Ok(text) = fs::read_to_string(&self.path) else {
            return Ok(());
        };
        let old: serde_json::Value = serde_json::from_str(&text).map_err(|e| SynthError::Meta {
            path: self.path.clone(),
            message: format!("unreadable ({e}); remove it or use a fresh folder"),
        })?;
        let mut a = old.get("config").cloned().unwrap_or_default();
        let mut b = self.config.clone();
        // Extending a set (a larger --count) is allowed.
        a["count"] = 0.into();
        b["count"] = 0.into();
        if a != b {
            return Err(SynthError::Meta {
                path: self.path.clone(),
                message:
                    "was written with different settings; use a fresh folder or the same flags"
                        .into(),
            });
        }
        Ok(())
    }

    /// Writes `meta.json`: whether the set is `complete`, and the run's report.
    fn write(&self, complete: bool, report: Option<&GenReport>) -> Result<(), SynthError> {
        let (cfg, coll) = (self.cfg, self.coll);
        let renderer_name = "cpu".to_string();
        let meta = serde_json::json!({
            "command_line": self.opts.command_line,
            "seed": cfg.seed,
            "config": self.config,
            "renderer": renderer_name,
            "collection": coll.root,
            "models": coll.models.len(),
            "categories": coll.categories.iter().map(|(c, m)| (c.clone(), m.len())).collect::<BTreeMap<_, _>>(),
            "skipped_models": coll.skipped,
            "complete": complete,
            "report": report,
            "written_unix_s": std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0),
        });
        write_atomic(
            &self.path,
            serde_json::to_string_pretty(&meta)
                .expect("meta serialises")
                .as_bytes(),
        )
    }
}

/// The samples below `count` an earlier run finished (their line in
/// `ann_path` parses and their files exist), by index with their line;
/// `ann_path` is rewritten to hold just those.
fn finished_samples(
    out: &Path,
    ann_path: &Path,
    count: usize,
) -> Result<BTreeMap<usize, (Annotation, String)>, SynthError> {
    let (old, _torn) = read_lines(ann_path)?;
    let mut done: BTreeMap<usize, (Annotation, String)> = BTreeMap::new();
    for (a, line) in old {
        let files_ok = out.join(&a.image).is_file()
            && out.join(&a.depth).is_file()
            && a.negative_depth
                .as_ref()
                .is_none_or(|p| out.join(p).is_file());
        if a.index < count && files_ok && a.image == format!("images/{}.png", super::stem(a.index))
        {
            done.entry(a.index).or_insert((a, line));
        }
    }
    write_atomic(ann_path, jsonl(done.values().map(|d| &d.1)).as_bytes())?;
    Ok(done)
}

/// Makes the samples `todo` in parallel batches, appending each batch's
/// lines to `ann_path` and adding them to `done`; how many were made, and
/// the (index, reason) of those that failed.
fn make_samples(
    cfg: &QueryConfig,
    coll: &Collection,
    opts: &GenOptions,
    todo: &[usize],
    ann_path: &Path,
    done: &mut BTreeMap<usize, (Annotation, String)>,
    progress: Progress<'_>,
) -> Result<(usize, Vec<(usize, String)>), SynthError> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(opts.threads)
        .build()
        .map_err(|e| SynthError::Config(format!("thread pool: {e}")))?;
    progress(0, todo.len());
    let mut file = OpenOptions::new()
        .append(true)
        .create(true)
        .open(ann_path)
        .map_err(io(ann_path))?;
    let mut failed = Vec::new();
    let chunk = (pool.current_num_threads() * 4).max(8);
    let mut generated = 0;
    let mut ticked = 0;
    for part in todo.chunks(chunk) {
        let results: Vec<(usize, Result<Annotation, SynthError>)> = pool.install(|| {
            part.par_iter()
                .map(|&i| {
                    let r = sample(cfg, coll, i).and_then(|s| {
                        write_files(&opts.out, &s)?;
                        Ok(s.annotation)
                    });
                    (i, r)
                })
                .collect()
        });
        let mut lines = String::new();
        for (i, r) in results {
            match r {
                Ok(a) => {
                    let line = serde_json::to_string(&a).expect("annotation serialises");
                    lines += &line;
                    lines.push('\n');
                    done.insert(i, (a, line));
                    generated += 1;
                }
                Err(e) => {
                    log::warn!("skipping sample {i}: {e}");
                    failed.push((i, e.to_string()));
                }
            }
        }
        file.write_all(lines.as_bytes()).map_err(io(ann_path))?;
        file.flush().map_err(io(ann_path))?;
        ticked += part.len();
        progress(ticked, todo.len());
    }
    Ok((generated, failed))
}
