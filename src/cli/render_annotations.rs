//! `viewdex render --annotations`: every crop of an annotations JSONL drawn
//! again by our renderer, as depth under the crop's own camera, optionally
//! with the object turned about its up axis.
//!
//! Why: a learned check of a pose hypothesis needs the depth of the *wrong*
//! pose a crop is confused with (its front–back twin, `--object-turn 180`)
//! beside the true one, framed exactly as the crop is; and a crop folder
//! written by another renderer (Blender) can be compared with ours pixel for
//! pixel. Records are grouped by model so that each mesh loads once; a
//! record whose model or fields are broken is reported and skipped; existing
//! outputs are kept, so a killed run resumes.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use nalgebra::{Matrix3, Vector3};
use viewdex::camera::Pose;
use viewdex::embed::BackendChoice;
use viewdex::frontback::turned;
use viewdex::mesh::{self, LoadOptions};
use viewdex::pose::estimate::{framed_box, PoseNet};
use viewdex::pose::pnp::Intrinsics;
use viewdex::render::{framing, image_io};
use viewdex::synth::Annotation;

use super::render::{make_renderer, Flags};

/// One record to draw: its line (0-based, the output's stem), camera, and
/// the box the mesh is stretched to (with a pose network).
struct Job {
    line: usize,
    r: Matrix3<f64>,
    t: Vector3<f64>,
    k: [f64; 4],
    dims: Option<[f32; 3]>,
}

/// The model file a record names: as written when it exists (absolute, or
/// relative to the working directory as `gen-queries` writes it), else
/// relative to the annotations' folder.
fn model_file(dir: &Path, p: &str) -> PathBuf {
    let q = PathBuf::from(p);
    if q.is_absolute() || q.exists() {
        q
    } else {
        dir.join(q)
    }
}

pub fn run(path: &Path, args: &Flags) -> Result<i32> {
    if args.size == 0 || args.size > 4096 {
        bail!("--size {} must be in 1..=4096", args.size);
    }
    if !args.object_turn.is_finite() {
        bail!("--object-turn {} must be finite", args.object_turn);
    }
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let dir = path.parent().unwrap_or(Path::new("."));
    let out = &args.output;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    // Model file → the records that use it; broken records are reported.
    let mut by_model: BTreeMap<PathBuf, Vec<Job>> = BTreeMap::new();
    let (mut skipped, mut kept, mut total) = (0usize, 0usize, 0usize);
    for (line, l) in text.lines().enumerate() {
        if l.trim().is_empty() {
            continue;
        }
        total += 1;
        let a: Annotation = match serde_json::from_str(l) {
            Ok(a) => a,
            Err(e) => {
                eprintln!("{}:{}: skipped: {e}", path.display(), line + 1);
                skipped += 1;
                continue;
            }
        };
        if out.join(format!("{line:06}.png")).exists() {
            kept += 1;
            continue;
        }
        // The whole crop scaled to the output (as `eval` gives a crop to the
        // pose network: `framed_box`), so the depth lines up with its input.
        let side = a.image_size.max(1) as f64;
        let whole = framing::Box2 {
            x0: 0.0,
            y0: 0.0,
            x1: side,
            y1: side,
        };
        let frame = framing::fit_box(&whole, args.size, 0.0)?;
        let k = frame.crop_intrinsics([a.k[0][0], a.k[1][1], a.k[0][2], a.k[1][2]]);
        let r = Matrix3::from_fn(|i, j| a.r[i][j]);
        if !(k.iter().all(|v| v.is_finite()) && k[0] > 0.0 && k[1] > 0.0)
            || !r.iter().chain(a.t.iter()).all(|v| v.is_finite())
        {
            eprintln!(
                "{}:{}: skipped: K, R or t is not finite (or a focal length ≤ 0)",
                path.display(),
                line + 1
            );
            skipped += 1;
            continue;
        }
        by_model
            .entry(model_file(dir, &a.model_path))
            .or_default()
            .push(Job {
                line,
                r: turned(&r, args.object_turn),
                t: Vector3::from(a.t),
                k,
                dims: None,
            });
    }
    if let Some(p) = &args.pose_model {
        place_by_network(p, path, dir, &text, args.size, &mut by_model, &mut skipped)?;
    }
    let todo: usize = by_model.values().map(Vec::len).sum();
    let renderer = make_renderer(args.renderer.into(), !args.no_cull)?;
    let started = Instant::now();
    let mut done = 0usize;
    let mut last_report = Instant::now();
    for (model, jobs) in &by_model {
        let loaded = match mesh::load(model, &LoadOptions::default()) {
            Ok(m) => m,
            Err(e) => {
                eprintln!("{}: skipped {} record(s): {e}", model.display(), jobs.len());
                skipped += jobs.len();
                continue;
            }
        };
        let cams: Vec<_> = jobs
            .iter()
            .map(|j| {
                framing::full_pose_camera(
                    Pose::new(j.r, j.t),
                    j.k[0],
                    j.k[1],
                    j.k[2],
                    j.k[3],
                    args.size,
                    args.size,
                )
            })
            .collect();
        // Stretched meshes differ per record: one call each.
        let rendered = if jobs.iter().any(|j| j.dims.is_some()) {
            jobs.iter()
                .zip(&cams)
                .map(|(j, c)| {
                    let m = framing::mesh_with_dims(&loaded.mesh, j.dims.unwrap_or([0.0; 3]));
                    renderer
                        .depth(&m, std::slice::from_ref(c))
                        .map(|mut v| v.remove(0))
                })
                .collect()
        } else {
            renderer.depth(&loaded.mesh, &cams)
        };
        let imgs = match rendered {
            Ok(i) => i,
            Err(e) => {
                eprintln!(
                    "{}: skipped {} record(s): render: {e}",
                    model.display(),
                    jobs.len()
                );
                skipped += jobs.len();
                continue;
            }
        };
        for (j, img) in jobs.iter().zip(&imgs) {
            let file = out.join(format!("{:06}.png", j.line));
            // Written under a temporary name and renamed: a kill never leaves
            // a half-written file that a resumed run would keep.
            let tmp = out.join(format!(".{:06}.png.tmp", j.line));
            // A depth beyond the PNG's range is this record's problem (a far
            // PnP translation): reported and skipped. Any other write error
            // (a full disk) stops the run.
            if let Err(e) = image_io::depth_to_u16(img, args.depth_scale) {
                eprintln!("{}:{}: skipped: {e}", path.display(), j.line + 1);
                skipped += 1;
                continue;
            }
            image_io::write_depth_png(&tmp, img, args.depth_scale)
                .with_context(|| format!("writing {}", tmp.display()))?;
            std::fs::rename(&tmp, &file)
                .with_context(|| format!("renaming {} to {}", tmp.display(), file.display()))?;
            done += 1;
        }
        if last_report.elapsed().as_secs_f64() > 5.0 {
            let rate = done as f64 / started.elapsed().as_secs_f64().max(1e-9);
            eprintln!(
                "render: {done}/{todo} crops, {rate:.1} crops/s, ETA {:.0} s",
                (todo - done) as f64 / rate.max(1e-9)
            );
            last_report = Instant::now();
        }
    }
    println!(
        "wrote {done} depth images to {} ({} kept from an earlier run, {skipped} skipped, {total} records; object turned {}°; {}, {:.1} s)",
        out.display(),
        kept,
        args.object_turn,
        renderer.name(),
        started.elapsed().as_secs_f64()
    );
    Ok(if skipped > 0 && done + kept == 0 {
        1
    } else {
        0
    })
}

/// Replaces each job's translation, camera and box by what `pose_model`
/// makes of its crop (category head, the crop as `eval` gives it); a record
/// whose crop cannot be read or whose PnP fails is reported and dropped.
fn place_by_network(
    pose_model: &Path,
    path: &Path,
    dir: &Path,
    text: &str,
    size: u32,
    by_model: &mut BTreeMap<PathBuf, Vec<Job>>,
    skipped: &mut usize,
) -> Result<()> {
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let net = PoseNet::load(pose_model, BackendChoice::Auto, threads)
        .with_context(|| format!("loading {}", pose_model.display()))?;
    if net.card.input_size != size {
        bail!(
            "--size {size} must be the pose network's input size ({}) with --pose-model",
            net.card.input_size
        );
    }
    let lines: Vec<&str> = text.lines().collect();
    for jobs in by_model.values_mut() {
        let mut kept = Vec::with_capacity(jobs.len());
        for mut j in jobs.drain(..) {
            let a: Annotation = serde_json::from_str(lines[j.line])?;
            let placed = (|| -> Result<_, String> {
                let img = image_io::read_rgb_png(&dir.join(&a.image)).map_err(|e| e.to_string())?;
                let inf = net
                    .infer(&img, framed_box(img.width, img.height))
                    .map_err(|e| e.to_string())?;
                let head = net
                    .head_of(Some(a.category.as_str()))
                    .or_else(|_| net.head_of(None))
                    .map_err(|e| e.to_string())?;
                let k = Intrinsics {
                    fx: a.k[0][0],
                    fy: a.k[1][1],
                    cx: a.k[0][2],
                    cy: a.k[1][2],
                };
                inf.solve(head, Some(a.category.as_str()), &k)
                    .map_err(|e| e.to_string())
            })();
            match placed {
                Ok(e) => {
                    j.t = e.pose.translation;
                    j.k = [e.crop_k.fx, e.crop_k.fy, e.crop_k.cx, e.crop_k.cy];
                    j.dims = Some(e.dims.map(|d| d as f32));
                    kept.push(j);
                }
                Err(e) => {
                    eprintln!("{}:{}: skipped: {e}", path.display(), j.line + 1);
                    *skipped += 1;
                }
            }
        }
        *jobs = kept;
    }
    Ok(())
}
