//! `eval`: the paper's metrics on an annotated query set.
//!
//! * Pose: MedErr (median geodesic error, degrees) and Acc_π/6 (share under
//!   30°), per category and their mean, for the category-specific heads and
//!   the agnostic head (the paper's Table 2).
//! * Retrieval: Top-1 (the query's own model ranked first) per category and
//!   mean for the setups of the paper's Table 3 that use the offline index:
//!   *GT* (shard of the ground-truth pose's nearest viewpoint), *Off*
//!   (predicted pose), *Cano* (the canonical frontal viewpoint, azimuth 0,
//!   elevation 0), *Rand* (a random viewpoint), and *Pred*: the candidates
//!   rendered online under the predicted pose and embedded with the depth
//!   network (`crate::rerank`), which needs no index vectors at all.
//! * Latency per stage (network, PnP, Off search, Pred re-rendering), p50/p99.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use nalgebra::Matrix3;
use serde::Serialize;

use crate::camera::{geodesic, pascal, GridLookup, Viewpoint};
use crate::index::{search_viewpoints, Index, Method, SearchError};
use crate::pose::estimate::{PoseError, PoseNet};
use crate::pose::pnp::Intrinsics;
use crate::render::image_io;
use crate::rerank::{RerankError, Reranker};
use crate::rng::Rng;

/// A retrieval setup of the paper's Table 3.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize)]
pub enum Setup {
    Gt,
    Pred,
    Off,
    Cano,
    Rand,
    /// Off, then the best candidates re-scored by silhouette around the
    /// predicted pose (`crate::verify`).
    OffSil,
    /// GT's candidates re-scored by silhouette around the true pose (the
    /// ceiling of verification with this mask).
    GtSil,
}

impl Setup {
    pub fn name(self) -> &'static str {
        match self {
            Setup::Gt => "GT",
            Setup::Pred => "Pred",
            Setup::Off => "Off",
            Setup::Cano => "Cano",
            Setup::Rand => "Rand",
            Setup::OffSil => "Off+Sil",
            Setup::GtSil => "GT+Sil",
        }
    }
}

/// Why an evaluation could not run.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error("{path}: {message}")]
    Annotations { path: PathBuf, message: String },
    #[error(transparent)]
    Pose(#[from] PoseError),
    #[error(transparent)]
    Search(#[from] SearchError),
    #[error(transparent)]
    Rerank(#[from] RerankError),
    #[error(transparent)]
    NotPaired(#[from] Box<crate::query::NotPaired>),
    #[error(
        "the Pred setup and refinement need the depth network (online renders); pass it or drop them"
    )]
    NoReranker,
    /// A silhouette setup or refinement asked of a pose network without a mask output.
    #[error("{} has no mask output: Off+Sil, GT+Sil and refinement need a pose network with one", model.display())]
    NoMask { model: PathBuf },
    /// A silhouette setup asked of an index without silhouettes.
    #[error("{} has no silhouettes (built before them or without them): rebuild it for Off+Sil / GT+Sil", index.display())]
    NoSilhouettes { index: PathBuf },
    #[error("{0}")]
    Verify(String),
}

/// MedErr and Acc_π/6 of one group.
#[derive(Clone, Debug, Default, Serialize)]
pub struct PoseScore {
    pub n: usize,
    pub med_err_deg: f64,
    pub acc_pi_6: f64,
}

/// Everything `viewdex eval` reports.
#[derive(Clone, Debug, Serialize)]
pub struct EvalReport {
    pub queries: usize,
    pub categories: Vec<String>,
    /// category → score, plus "mean" (mean over categories).
    pub pose_specific: BTreeMap<String, PoseScore>,
    pub pose_agnostic: BTreeMap<String, PoseScore>,
    /// setup → category → Top-1, plus "mean".
    pub top1: BTreeMap<String, BTreeMap<String, f64>>,
    /// Pose network + PnP per query.
    pub latency_ms_p50: f64,
    pub latency_ms_p99: f64,
    /// stage → [p50, p99] ms: network, pnp, search (Off), pred (re-render + embed).
    pub stage_latency_ms: BTreeMap<String, [f64; 2]>,
    /// Candidates per Pred query (0 when Pred was not run).
    pub pred_candidates_mean: f64,
    /// Grid viewpoints the Off setup searched per query.
    pub off_viewpoints: usize,
    /// The network's pose refined against the top model of Off+Sil (Off
    /// without it) by its silhouettes (`--refine`), category-specific head.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pose_refined: Option<BTreeMap<String, PoseScore>>,
    /// Tight-box IoU of the predicted silhouette with the true one (the
    /// annotation's depth > 0), per category and "mean" (network with a mask only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mask_iou: Option<BTreeMap<String, f64>>,
    /// Candidates verified per query (Off+Sil / GT+Sil).
    pub verify_candidates_mean: f64,
}

/// How the Pred setup picks its candidates.
#[derive(Clone, Copy, Debug)]
pub struct PredOptions {
    /// Re-render every model of the searched range when it holds at most
    /// this many, else the best this many of the Off search (0 = always all).
    pub max_candidates: usize,
}

/// [p50, p99] of `v` (sorted in place), NaN when empty.
fn percentiles(v: &mut [f64]) -> [f64; 2] {
    v.sort_by(f64::total_cmp);
    [0.5, 0.99].map(|p| crate::stats::percentile(v, p).unwrap_or(f64::NAN))
}

fn score(errs: &[f64]) -> PoseScore {
    let mut e = errs.to_vec();
    e.sort_by(f64::total_cmp);
    let n = e.len();
    let med = if n == 0 {
        f64::NAN
    } else if n % 2 == 1 {
        e[n / 2]
    } else {
        0.5 * (e[n / 2 - 1] + e[n / 2])
    };
    PoseScore {
        n,
        med_err_deg: med,
        acc_pi_6: e.iter().filter(|&&x| x < 30.0).count() as f64 / n.max(1) as f64,
    }
}

fn with_mean(per: BTreeMap<String, Vec<f64>>) -> BTreeMap<String, PoseScore> {
    let mut out: BTreeMap<String, PoseScore> =
        per.iter().map(|(c, e)| (c.clone(), score(e))).collect();
    let k = out.len().max(1) as f64;
    let mean = PoseScore {
        n: out.values().map(|s| s.n).sum(),
        med_err_deg: out.values().map(|s| s.med_err_deg).sum::<f64>() / k,
        acc_pi_6: out.values().map(|s| s.acc_pi_6).sum::<f64>() / k,
    };
    out.insert("mean".into(), mean);
    out
}

fn mat(v: &serde_json::Value) -> Option<Matrix3<f64>> {
    let r = v.as_array()?;
    let mut m = Matrix3::zeros();
    for i in 0..3 {
        for j in 0..3 {
            m[(i, j)] = r.get(i)?.get(j)?.as_f64()?;
        }
    }
    Some(m)
}

/// What to evaluate and how.
#[derive(Clone, Debug)]
pub struct EvalOptions {
    pub setups: Vec<Setup>,
    pub method: Method,
    /// Evaluate at most this many queries.
    pub limit: Option<usize>,
    /// Seed of the Rand setup's viewpoints.
    pub seed: u64,
    pub pred: PredOptions,
    /// Off (and Pred's candidate search): search the K grid viewpoints nearest
    /// the predicted pose, a model scoring its best (the paper: 1).
    pub off_viewpoints: usize,
    /// Off+Sil / GT+Sil: candidates (0 = every model of the category), weight, spans.
    pub verify: crate::verify::VerifyOptions,
    /// Refine the pose by silhouettes (needs the reranker's renderer).
    pub refine: bool,
    /// IoU gain below which refinement keeps the network's pose.
    pub refine_min_gain: f32,
}

/// Evaluates `net` and `index` on the queries of `annotations` (a
/// `gen-queries` JSONL); `reranker` serves the Pred setup.
pub fn evaluate(
    index: &Index,
    net: &PoseNet,
    annotations: &Path,
    opts: &EvalOptions,
    reranker: Option<&Reranker>,
) -> Result<EvalReport, EvalError> {
    let (setups, method, limit, seed, pred) = (
        &opts.setups[..],
        opts.method,
        opts.limit,
        opts.seed,
        opts.pred,
    );
    if (setups.contains(&Setup::Pred) || opts.refine) && reranker.is_none() {
        return Err(EvalError::NoReranker);
    }
    let wants_sil =
        setups.contains(&Setup::OffSil) || setups.contains(&Setup::GtSil) || opts.refine;
    if wants_sil && net.card.mask.is_none() {
        return Err(EvalError::NoMask {
            model: net.model.path().to_path_buf(),
        });
    }
    if (setups.contains(&Setup::OffSil) || setups.contains(&Setup::GtSil))
        && index.silhouettes.is_none()
    {
        return Err(EvalError::NoSilhouettes {
            index: index.dir.clone(),
        });
    }
    crate::query::check_pairing(net, index)?;
    let bad = |message: String| EvalError::Annotations {
        path: annotations.to_path_buf(),
        message,
    };
    let text =
        std::fs::read_to_string(annotations).map_err(|e| bad(format!("cannot read: {e}")))?;
    let dir = annotations.parent().unwrap_or(Path::new("."));
    let grid = index.manifest.params.grid;
    let k_off = opts.off_viewpoints.max(1);
    let lookup = GridLookup::new(&grid, k_off).map_err(|e| bad(format!("index grid: {e}")))?;
    let cano = lookup.nearest(
        &pascal::opencv_rotation(&Viewpoint {
            azimuth: 0.0,
            elevation: 0.0,
            theta: 0.0,
            distance: grid.distance,
        }),
        1,
    )[0]
    .0 as u32;
    let mut rng = Rng::new(seed);
    let (mut spec, mut agn): (BTreeMap<String, Vec<f64>>, BTreeMap<String, Vec<f64>>) =
        Default::default();
    let mut hits: BTreeMap<Setup, BTreeMap<String, (usize, usize)>> = BTreeMap::new();
    let mut latency = Vec::new();
    let (mut t_net, mut t_pnp, mut t_search, mut t_pred) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut pred_cands = 0usize;
    let (mut ver_cands, mut ver_runs) = (0usize, 0usize);
    let mut refined: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    let mut mask_ious: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    let mut t_verify = Vec::new();
    let mut t_refine = Vec::new();
    let mut n = 0;
    for (lineno, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        if limit.is_some_and(|l| n >= l) {
            break;
        }
        let a: serde_json::Value =
            serde_json::from_str(line).map_err(|e| bad(format!("line {}: {e}", lineno + 1)))?;
        let field = |k: &str| {
            a.get(k)
                .ok_or_else(|| bad(format!("line {}: no field {k:?}", lineno + 1)))
        };
        let category = field("category")?.as_str().unwrap_or("").to_string();
        let model_id = field("model_id")?.as_str().unwrap_or("").to_string();
        let r_gt =
            mat(field("R")?).ok_or_else(|| bad(format!("line {}: R is not 3×3", lineno + 1)))?;
        let k =
            mat(field("K")?).ok_or_else(|| bad(format!("line {}: K is not 3×3", lineno + 1)))?;
        let img_path = dir.join(field("image")?.as_str().unwrap_or(""));
        let img = image_io::read_rgb_png(&img_path)
            .map_err(|e| bad(format!("line {}: {e}", lineno + 1)))?;
        let kk = Intrinsics {
            fx: k[(0, 0)],
            fy: k[(1, 1)],
            cx: k[(0, 2)],
            cy: k[(1, 2)],
        };
        // gen-queries crops are framed like the network's input already.
        let whole = crate::pose::estimate::framed_box(img.width, img.height);
        let t = Instant::now();
        let known = net.card.categories.iter().any(|c| c == &category);
        // One network run serves both heads. A PnP failure (wild corners)
        // is a wrong answer, not a reason to stop.
        let inf = net.infer(&img, whole)?;
        let t_inf = t.elapsed().as_secs_f64() * 1e3;
        let solve =
            |cat: Option<&str>| -> Result<Option<crate::pose::estimate::PoseEstimate>, EvalError> {
                match inf.solve(net.head_of(cat)?, cat, &kk) {
                    Ok(e) => Ok(Some(e)),
                    Err(PoseError::Pnp(_)) => Ok(None),
                    Err(e) => Err(e.into()),
                }
            };
        let e = solve(known.then_some(category.as_str()))?;
        let total = t.elapsed().as_secs_f64() * 1e3;
        latency.push(total);
        t_net.push(t_inf);
        t_pnp.push(total - t_inf);
        let ea = if known { solve(None)? } else { e.clone() };
        let err = |e: &Option<crate::pose::estimate::PoseEstimate>| {
            e.as_ref()
                .map_or(180.0, |e| geodesic(&e.pose.rotation, &r_gt).to_degrees())
        };
        spec.entry(category.clone()).or_default().push(err(&e));
        agn.entry(category.clone()).or_default().push(err(&ea));
        let range = index.category_range(&category);
        let mask = e.as_ref().and_then(|e| e.silhouette());
        if net.card.mask.is_some() {
            let truth = match a.get("depth").and_then(|d| d.as_str()) {
                Some(d) => {
                    image_io::read_depth_png(&dir.join(d))
                        .map_err(|e| bad(format!("line {}: {e}", lineno + 1)))?
                        .0
                }
                None => return Err(bad(format!("line {}: no depth image", lineno + 1))),
            };
            let iou = match (crate::silhouette::from_depth(&truth), &mask) {
                (Some(t), Some(m)) => crate::silhouette::iou(&t, m) as f64,
                _ => 0.0,
            };
            mask_ious.entry(category.clone()).or_default().push(iou);
        }
        let mut off_top: Option<u64> = None;
        let mut sil_top: Option<u64> = None;
        let off: Option<Vec<u32>> = e.as_ref().map(|e| {
            lookup
                .nearest(&e.pose.rotation, k_off)
                .iter()
                .map(|v| v.0 as u32)
                .collect()
        });
        for &s in setups {
            let c = hits
                .entry(s)
                .or_default()
                .entry(category.clone())
                .or_default();
            c.1 += 1;
            let (Some(e), Some(off)) = (&e, &off) else {
                continue;
            };
            let best = if s == Setup::OffSil || s == Setup::GtSil {
                let (Some(m), Some(table)) = (&mask, &index.silhouettes) else {
                    continue;
                };
                let (a0, b0) = range.unwrap_or((0, index.manifest.n_models));
                let n_c = if opts.verify.candidates == 0 {
                    (b0 - a0) as usize
                } else {
                    opts.verify.candidates
                };
                let tv = Instant::now();
                let (vs, r_around): (Vec<u32>, Matrix3<f64>) = if s == Setup::OffSil {
                    (
                        off.clone(),
                        crate::verify::apparent(&e.pose.translation) * e.pose.rotation,
                    )
                } else {
                    let t_gt = a
                        .get("t")
                        .and_then(|t| t.as_array())
                        .and_then(|t| {
                            Some(nalgebra::Vector3::new(
                                t.first()?.as_f64()?,
                                t.get(1)?.as_f64()?,
                                t.get(2)?.as_f64()?,
                            ))
                        })
                        .ok_or_else(|| bad(format!("line {}: t is not a 3-vector", lineno + 1)))?;
                    (
                        vec![lookup.nearest(&r_gt, 1)[0].0 as u32],
                        crate::verify::apparent(&t_gt) * r_gt,
                    )
                };
                let cands = search_viewpoints(index, &e.descriptor, &vs, n_c, method, range)?;
                let views = crate::verify::neighbourhood(
                    &grid,
                    &r_around,
                    opts.verify.azimuth_span_deg,
                    opts.verify.elevation_span_deg,
                );
                let ranked = crate::verify::verify(table, &cands, m, &views, opts.verify.weight)
                    .map_err(SearchError::from)?;
                if s == Setup::OffSil {
                    t_verify.push(tv.elapsed().as_secs_f64() * 1e3);
                    ver_cands += cands.len();
                    ver_runs += 1;
                    sil_top = ranked.first().map(|x| x.row);
                }
                ranked.first().map(|x| x.row)
            } else if s == Setup::Pred {
                let r = reranker.ok_or(EvalError::NoReranker)?;
                let tp = Instant::now();
                let (a, b) = range.unwrap_or((0, index.manifest.n_models));
                let rows: Vec<u64> =
                    if pred.max_candidates == 0 || (b - a) as usize <= pred.max_candidates {
                        (a..b).collect()
                    } else {
                        search_viewpoints(
                            index,
                            &e.descriptor,
                            off,
                            pred.max_candidates,
                            method,
                            range,
                        )?
                        .iter()
                        .map(|h| h.row)
                        .collect()
                    };
                pred_cands += rows.len();
                let ranked = r.rank(index, &rows, e)?;
                t_pred.push(tp.elapsed().as_secs_f64() * 1e3);
                ranked.first().map(|x| x.row)
            } else {
                let one: [u32; 1];
                let v: &[u32] = match s {
                    Setup::Gt => {
                        one = [lookup.nearest(&r_gt, 1)[0].0 as u32];
                        &one
                    }
                    Setup::Off => off,
                    Setup::Cano => std::slice::from_ref(&cano),
                    Setup::Rand => {
                        one = [rng.below(grid.len() as u64) as u32];
                        &one
                    }
                    Setup::Pred | Setup::OffSil | Setup::GtSil => unreachable!("handled above"),
                };
                let ts = Instant::now();
                let top = search_viewpoints(index, &e.descriptor, v, 1, method, range)?;
                if s == Setup::Off {
                    t_search.push(ts.elapsed().as_secs_f64() * 1e3);
                    off_top = top.first().map(|h| h.row);
                }
                top.first().map(|h| h.row)
            };
            let ok = match best {
                Some(row) => index.models.get(row).map_err(SearchError::from)?.id == model_id,
                None => false,
            };
            if let Some(c) = hits.get_mut(&s).and_then(|m| m.get_mut(&category)) {
                c.0 += ok as usize;
            }
        }
        if opts.refine {
            let r = reranker.ok_or(EvalError::NoReranker)?;
            let top = match (sil_top.or(off_top), &e, &off) {
                (Some(t), _, _) => Some(t),
                (None, Some(e), Some(off)) => {
                    search_viewpoints(index, &e.descriptor, off, 1, method, range)?
                        .first()
                        .map(|h| h.row)
                }
                _ => None,
            };
            let err = match (&e, &mask, top) {
                (Some(e), Some(m), Some(row)) => {
                    let tr = Instant::now();
                    let f = crate::verify::refine(index, r, row, m, &e.pose, opts.refine_min_gain)?;
                    t_refine.push(tr.elapsed().as_secs_f64() * 1e3);
                    geodesic(&f.rotation, &r_gt).to_degrees()
                }
                (Some(e), _, _) => geodesic(&e.pose.rotation, &r_gt).to_degrees(),
                _ => 180.0,
            };
            refined.entry(category.clone()).or_default().push(err);
        }
        n += 1;
    }
    if n == 0 {
        return Err(bad("no queries".into()));
    }
    let mut top1 = BTreeMap::new();
    for (s, per) in hits {
        let mut m: BTreeMap<String, f64> = per
            .iter()
            .map(|(c, (h, t))| (c.clone(), *h as f64 / *t as f64))
            .collect();
        let mean = m.values().sum::<f64>() / m.len().max(1) as f64;
        m.insert("mean".into(), mean);
        top1.insert(s.name().to_string(), m);
    }
    let [p50, p99] = percentiles(&mut latency);
    let mut stage_latency_ms = BTreeMap::new();
    for (name, v) in [
        ("network", &mut t_net),
        ("pnp", &mut t_pnp),
        ("search", &mut t_search),
        ("pred", &mut t_pred),
        ("verify", &mut t_verify),
        ("refine", &mut t_refine),
    ] {
        if !v.is_empty() {
            stage_latency_ms.insert(name.to_string(), percentiles(v));
        }
    }
    Ok(EvalReport {
        queries: n,
        categories: spec.keys().cloned().collect(),
        pose_specific: with_mean(spec),
        pose_agnostic: with_mean(agn),
        top1,
        latency_ms_p50: p50,
        latency_ms_p99: p99,
        stage_latency_ms,
        pred_candidates_mean: if t_pred.is_empty() {
            0.0
        } else {
            pred_cands as f64 / t_pred.len() as f64
        },
        off_viewpoints: k_off,
        pose_refined: opts.refine.then(|| with_mean(refined)),
        mask_iou: (!mask_ious.is_empty()).then(|| {
            let mut m: BTreeMap<String, f64> = mask_ious
                .iter()
                .map(|(c, v)| (c.clone(), v.iter().sum::<f64>() / v.len().max(1) as f64))
                .collect();
            let mean = m.values().sum::<f64>() / m.len().max(1) as f64;
            m.insert("mean".into(), mean);
            m
        }),
        verify_candidates_mean: if ver_runs == 0 {
            0.0
        } else {
            ver_cands as f64 / ver_runs as f64
        },
    })
}

/// The report as Markdown tables laid out like the paper's Tables 2 and 3.
pub fn markdown(r: &EvalReport) -> String {
    let mut cols = r.categories.clone();
    cols.push("mean".into());
    let head = format!(
        "| | {} |\n|---|{}\n",
        cols.join(" | "),
        "---|".repeat(cols.len())
    );
    let mut s = format!(
        "Pose ({} queries): MedErr (°) / Acc_π/6\n\n{head}",
        r.queries
    );
    let mut rows = vec![
        ("category-specific", &r.pose_specific),
        ("category-agnostic", &r.pose_agnostic),
    ];
    if let Some(t) = &r.pose_refined {
        rows.push(("refined by silhouette", t));
    }
    for (name, t) in rows {
        let cells: Vec<String> = cols
            .iter()
            .map(|c| {
                t.get(c).map_or("-".into(), |p| {
                    format!("{:.1} / {:.2}", p.med_err_deg, p.acc_pi_6)
                })
            })
            .collect();
        s += &format!("| {name} | {} |\n", cells.join(" | "));
    }
    s += &format!("\nTop-1 retrieval accuracy\n\n{head}");
    for setup in ["GT", "Pred", "Off", "Cano", "Rand", "Off+Sil", "GT+Sil"] {
        let Some(t) = r.top1.get(setup) else { continue };
        let cells: Vec<String> = cols
            .iter()
            .map(|c| t.get(c).map_or("-".into(), |v| format!("{v:.2}")))
            .collect();
        s += &format!("| {setup} | {} |\n", cells.join(" | "));
    }
    s += &format!(
        "\nPose network + PnP latency per query: p50 {:.1} ms, p99 {:.1} ms\n",
        r.latency_ms_p50, r.latency_ms_p99
    );
    let stages: Vec<String> = r
        .stage_latency_ms
        .iter()
        .map(|(k, [a, b])| format!("{k} {a:.2} / {b:.2}"))
        .collect();
    if !stages.is_empty() {
        s += &format!("Per stage, p50 / p99 ms: {}\n", stages.join(", "));
    }
    if let Some(m) = &r.mask_iou {
        let cells: Vec<String> = cols
            .iter()
            .map(|c| m.get(c).map_or("-".into(), |v| format!("{v:.2}")))
            .collect();
        s += &format!(
            "\nSilhouette IoU (predicted vs true, tight boxes, 32×32)\n\n{head}| mask IoU | {} |\n",
            cells.join(" | ")
        );
    }
    if r.verify_candidates_mean > 0.0 {
        s += &format!(
            "Off+Sil verified {:.1} candidates per query\n",
            r.verify_candidates_mean
        );
    }
    if r.pred_candidates_mean > 0.0 {
        s += &format!(
            "Pred re-rendered {:.1} candidates per query\n",
            r.pred_candidates_mean
        );
    }
    if r.off_viewpoints > 1 {
        s += &format!(
            "Off searched the {} grid viewpoints nearest the predicted pose\n",
            r.off_viewpoints
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_and_accuracy_by_hand() {
        let s = score(&[5.0, 40.0, 10.0, 29.9]);
        assert_eq!(s.n, 4);
        assert!((s.med_err_deg - 19.95).abs() < 1e-12);
        assert!((s.acc_pi_6 - 0.75).abs() < 1e-12);
        let s = score(&[3.0, 1.0, 2.0]);
        assert_eq!(s.med_err_deg, 2.0);
        let mut per = BTreeMap::new();
        per.insert("a".to_string(), vec![10.0]);
        per.insert("b".to_string(), vec![50.0]);
        let m = with_mean(per);
        assert_eq!(m["mean"].med_err_deg, 30.0);
        assert_eq!(m["mean"].acc_pi_6, 0.5);
    }
}
