//! `viewdex render --annotations`: every crop of an annotations JSONL drawn
//! again by our renderer, as depth under the crop's own camera, optionally
//! with the object turned about its up axis.
//!
//! Why: a check that scores a pose hypothesis against a crop needs the depth
//! of the pose the crop is confused with (its front–back twin,
//! `--object-turn 180`) beside the true one, framed exactly as the crop is
//! (the learned check of README "A learned front–back check" was trained on
//! such pairs, and was not kept); and a crop folder written by another
//! renderer (Blender) can be compared with ours pixel for pixel. Records are grouped
//! by model so that each mesh loads once; a record whose model or fields are
//! broken is reported and skipped; existing outputs are kept, so a killed run
//! resumes.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use nalgebra::{Matrix3, Vector3};
use viewdex::camera::rotation::rot_z;
use viewdex::camera::Pose;
use viewdex::mesh::{self, LoadOptions};
use viewdex::render::{framing, image_io};
use viewdex::synth::Annotation;

use super::render::{make_renderer, Flags, Mode};

/// One record to draw: its line (0-based, the output's stem) and camera.
struct Job {
    line: usize,
    r: Matrix3<f64>,
    t: Vector3<f64>,
    k: [f64; 4],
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
    if args.mode != Mode::Depth || args.depth_vis {
        bail!("--annotations writes 16-bit depth only (no --mode rgb, no --depth-vis)");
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
        let finite = k
            .iter()
            .chain(r.iter())
            .chain(a.t.iter())
            .all(|v| v.is_finite());
        if !(finite && k[0] > 0.0 && k[1] > 0.0) {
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
                // The object turned about its own up axis (+Z) first.
                r: r * rot_z(args.object_turn.to_radians()),
                t: Vector3::from(a.t),
                k,
            });
    }
    let todo: usize = by_model.values().map(Vec::len).sum();
    let renderer = make_renderer(args.renderer.into(), !args.no_cull)?;
    let started = Instant::now();
    // Written, and handled (written or skipped here): progress counts the latter.
    let (mut done, mut handled) = (0usize, 0usize);
    let mut last_report = Instant::now();
    for (model, jobs) in &by_model {
        handled += jobs.len();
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
        let imgs = match renderer.depth(&loaded.mesh, &cams) {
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
            // A depth beyond the PNG's range is this record's problem (an
            // object far from the camera): reported and skipped. Any other
            // write error (a full disk) stops the run.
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
            let rate = handled as f64 / started.elapsed().as_secs_f64().max(1e-9);
            eprintln!(
                "render: {handled}/{todo} crops, {rate:.1} crops/s, ETA {:.0} s",
                (todo - handled) as f64 / rate.max(1e-9)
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
