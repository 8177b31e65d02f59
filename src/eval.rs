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

use crate::annotation::{AnnotationError, Annotations, QueryRecord};
use crate::camera::{geodesic, pascal, GridLookup, Viewpoint};
use crate::index::{search_viewpoints, Index, Method, SearchError};
use crate::pose::estimate::{PoseError, PoseEstimate, PoseNet};
use crate::pose::pnp::Intrinsics;
use crate::query::verify_hits;
use crate::render::{image_io, RgbImage};
use crate::rerank::{RerankError, Reranker};
use crate::rng::Rng;
use crate::silhouette::Bits;
use crate::verify::{self, VerifyOptions};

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
    #[error(transparent)]
    Annotation(#[from] AnnotationError),
    #[error("{}: no queries", path.display())]
    NoQueries { path: PathBuf },
    #[error("{}: grid: {message}", index.display())]
    Grid { index: PathBuf, message: String },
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
    let n_cat = out.len().max(1) as f64;
    let mean = PoseScore {
        n: out.values().map(|s| s.n).sum(),
        med_err_deg: out.values().map(|s| s.med_err_deg).sum::<f64>() / n_cat,
        acc_pi_6: out.values().map(|s| s.acc_pi_6).sum::<f64>() / n_cat,
    };
    out.insert("mean".into(), mean);
    out
}

/// Per category means of `per`, plus "mean" over categories.
fn means(per: &BTreeMap<String, Vec<f64>>) -> BTreeMap<String, f64> {
    let mut m: BTreeMap<String, f64> = per
        .iter()
        .map(|(c, v)| (c.clone(), v.iter().sum::<f64>() / v.len().max(1) as f64))
        .collect();
    let mean = m.values().sum::<f64>() / m.len().max(1) as f64;
    m.insert("mean".into(), mean);
    m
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
    pub verify: VerifyOptions,
    /// Refine the pose by silhouettes (needs the reranker's renderer).
    pub refine: bool,
    /// IoU gain below which refinement keeps the network's pose.
    pub refine_min_gain: f32,
}

impl EvalOptions {
    fn wants(&self, s: Setup) -> bool {
        self.setups.contains(&s)
    }

    fn wants_silhouette_setup(&self) -> bool {
        self.wants(Setup::OffSil) || self.wants(Setup::GtSil)
    }
}

/// Refuses setups that the networks or the index cannot serve, before any
/// query runs.
fn check_setups(
    index: &Index,
    net: &PoseNet,
    opts: &EvalOptions,
    reranker: Option<&Reranker>,
) -> Result<(), EvalError> {
    if (opts.wants(Setup::Pred) || opts.refine) && reranker.is_none() {
        return Err(EvalError::NoReranker);
    }
    if (opts.wants_silhouette_setup() || opts.refine) && net.card.mask.is_none() {
        return Err(EvalError::NoMask {
            model: net.model.path().to_path_buf(),
        });
    }
    if opts.wants_silhouette_setup() && !index.has_silhouettes() {
        return Err(EvalError::NoSilhouettes {
            index: index.dir.clone(),
        });
    }
    crate::query::check_pairing(net, index)?;
    Ok(())
}

/// Everything counted and timed over the queries.
#[derive(Default)]
struct Tally {
    queries: usize,
    /// category → pose errors (degrees), specific and agnostic heads, refined.
    specific: BTreeMap<String, Vec<f64>>,
    agnostic: BTreeMap<String, Vec<f64>>,
    refined: BTreeMap<String, Vec<f64>>,
    mask_ious: BTreeMap<String, Vec<f64>>,
    /// setup → category → (hits, queries).
    hits: BTreeMap<Setup, BTreeMap<String, (usize, usize)>>,
    /// ms: network + PnP, and per stage.
    latency: Vec<f64>,
    network: Vec<f64>,
    pnp: Vec<f64>,
    search: Vec<f64>,
    pred: Vec<f64>,
    verify: Vec<f64>,
    refine: Vec<f64>,
    pred_candidates: usize,
    verify_candidates: usize,
}

fn ms_since(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

impl Tally {
    fn report(mut self, off_viewpoints: usize, refine: bool) -> EvalReport {
        let mut top1 = BTreeMap::new();
        for (s, per) in &self.hits {
            let mut m: BTreeMap<String, f64> = per
                .iter()
                .map(|(c, (h, t))| (c.clone(), *h as f64 / *t as f64))
                .collect();
            let mean = m.values().sum::<f64>() / m.len().max(1) as f64;
            m.insert("mean".into(), mean);
            top1.insert(s.name().to_string(), m);
        }
        let [p50, p99] = percentiles(&mut self.latency);
        let mut stage_latency_ms = BTreeMap::new();
        for (name, v) in [
            ("network", &mut self.network),
            ("pnp", &mut self.pnp),
            ("search", &mut self.search),
            ("pred", &mut self.pred),
            ("verify", &mut self.verify),
            ("refine", &mut self.refine),
        ] {
            if !v.is_empty() {
                stage_latency_ms.insert(name.to_string(), percentiles(v));
            }
        }
        let per_run = |n: usize, runs: usize| {
            if runs == 0 {
                0.0
            } else {
                n as f64 / runs as f64
            }
        };
        EvalReport {
            queries: self.queries,
            categories: self.specific.keys().cloned().collect(),
            pose_specific: with_mean(self.specific),
            pose_agnostic: with_mean(self.agnostic),
            top1,
            latency_ms_p50: p50,
            latency_ms_p99: p99,
            stage_latency_ms,
            pred_candidates_mean: per_run(self.pred_candidates, self.pred.len()),
            off_viewpoints,
            pose_refined: refine.then(|| with_mean(self.refined)),
            mask_iou: (!self.mask_ious.is_empty()).then(|| means(&self.mask_ious)),
            verify_candidates_mean: per_run(self.verify_candidates, self.verify.len()),
        }
    }
}

/// One query's pose: the category-specific head's estimate (the agnostic
/// head's for a category the network lacks) and the agnostic one; `None`
/// where PnP failed, a wrong answer rather than a reason to stop.
struct Posed {
    specific: Option<PoseEstimate>,
    agnostic: Option<PoseEstimate>,
}

/// The evaluation of one index and network, shared by every query.
struct Evaluator<'a> {
    index: &'a Index,
    net: &'a PoseNet,
    opts: &'a EvalOptions,
    reranker: Option<&'a Reranker>,
    lookup: GridLookup,
    /// The grid viewpoint of the canonical frontal view (Cano).
    cano: u32,
}

/// The top rows one query's setups found (refinement starts from them).
#[derive(Default)]
struct Tops {
    off: Option<u64>,
    sil: Option<u64>,
}

impl<'a> Evaluator<'a> {
    fn new(
        index: &'a Index,
        net: &'a PoseNet,
        opts: &'a EvalOptions,
        reranker: Option<&'a Reranker>,
    ) -> Result<Self, EvalError> {
        let grid = index.manifest.params.grid;
        let lookup =
            GridLookup::new(&grid, opts.off_viewpoints.max(1)).map_err(|e| EvalError::Grid {
                index: index.dir.clone(),
                message: e.to_string(),
            })?;
        let frontal = pascal::opencv_rotation(&Viewpoint {
            azimuth: 0.0,
            elevation: 0.0,
            theta: 0.0,
            distance: grid.distance,
        });
        let cano = lookup.nearest(&frontal, 1)[0].0 as u32;
        Ok(Evaluator {
            index,
            net,
            opts,
            reranker,
            lookup,
            cano,
        })
    }

    fn k_off(&self) -> usize {
        self.opts.off_viewpoints.max(1)
    }

    /// One network run serves both heads.
    fn pose(
        &self,
        img: &RgbImage,
        category: &str,
        cam: &Intrinsics,
        t: &mut Tally,
    ) -> Result<Posed, EvalError> {
        // gen-queries crops are framed like the network's input already.
        let whole = crate::pose::estimate::framed_box(img.width, img.height);
        let start = Instant::now();
        let known = self.net.card.categories.iter().any(|c| c == category);
        let inf = self.net.infer(img, whole)?;
        let t_inf = ms_since(start);
        let solve = |cat: Option<&str>| -> Result<Option<PoseEstimate>, EvalError> {
            match inf.solve(self.net.head_of(cat)?, cat, cam) {
                Ok(e) => Ok(Some(e)),
                Err(PoseError::Pnp(_)) => Ok(None),
                Err(e) => Err(e.into()),
            }
        };
        let specific = solve(known.then_some(category))?;
        let total = ms_since(start);
        t.latency.push(total);
        t.network.push(t_inf);
        t.pnp.push(total - t_inf);
        let agnostic = if known {
            solve(None)?
        } else {
            specific.clone()
        };
        Ok(Posed { specific, agnostic })
    }

    /// Evaluates the query of annotation line `line`.
    fn one(
        &self,
        ann: &Annotations,
        line: usize,
        rec: &QueryRecord,
        rng: &mut Rng,
        t: &mut Tally,
    ) -> Result<(), EvalError> {
        let img = image_io::read_rgb_png(&ann.resolve(&rec.image))
            .map_err(|e| ann.error(line, e.to_string()))?;
        let r_gt = rec.rotation();
        let category = rec.category.as_str();
        // A box or camera the pose path refuses is the annotation's fault:
        // named with its file and line, like any other bad field.
        let posed = self
            .pose(&img, category, &rec.intrinsics(), t)
            .map_err(|e| match e {
                EvalError::Pose(PoseError::Refused(r)) => ann.error(line, r.to_string()).into(),
                e => e,
            })?;
        let err = |e: &Option<PoseEstimate>| {
            e.as_ref()
                .map_or(180.0, |e| geodesic(&e.pose.rotation, &r_gt).to_degrees())
        };
        let e = &posed.specific;
        t.specific.entry(category.into()).or_default().push(err(e));
        t.agnostic
            .entry(category.into())
            .or_default()
            .push(err(&posed.agnostic));
        let mask = e.as_ref().and_then(|e| e.silhouette());
        if self.net.card.mask.is_some() {
            let iou = self.mask_iou(ann, line, rec, mask.as_ref())?;
            t.mask_ious.entry(category.into()).or_default().push(iou);
        }
        let off: Option<Vec<u32>> = e.as_ref().map(|e| {
            self.lookup
                .nearest(&e.pose.rotation, self.k_off())
                .iter()
                .map(|v| v.0 as u32)
                .collect()
        });
        let mut tops = Tops::default();
        for &s in &self.opts.setups {
            let c = t
                .hits
                .entry(s)
                .or_default()
                .entry(category.into())
                .or_default();
            c.1 += 1;
            let (Some(e), Some(off)) = (e, &off) else {
                continue;
            };
            let Some(best) =
                self.setup_top(s, ann, line, rec, e, off, mask.as_ref(), rng, &mut tops, t)?
            else {
                continue;
            };
            let ok = self.index.model(best).map_err(SearchError::from)?.id == rec.model_id;
            if let Some(c) = t.hits.get_mut(&s).and_then(|m| m.get_mut(category)) {
                c.0 += ok as usize;
            }
        }
        if self.opts.refine {
            let err =
                self.refined_error(e, off.as_deref(), mask.as_ref(), &tops, &r_gt, category, t)?;
            t.refined.entry(category.into()).or_default().push(err);
        }
        t.queries += 1;
        Ok(())
    }

    /// Tight-box IoU of the predicted silhouette with the annotation's true one.
    fn mask_iou(
        &self,
        ann: &Annotations,
        line: usize,
        rec: &QueryRecord,
        mask: Option<&Bits>,
    ) -> Result<f64, EvalError> {
        let Some(d) = &rec.depth else {
            return Err(ann.error(line, "no depth image").into());
        };
        let truth = image_io::read_depth_png(&ann.resolve(d))
            .map_err(|e| ann.error(line, e.to_string()))?
            .0;
        Ok(match (crate::silhouette::from_depth(&truth), mask) {
            (Some(t), Some(m)) => crate::silhouette::iou(&t, m) as f64,
            _ => 0.0,
        })
    }

    /// The top row of setup `s` for one query (`None`: nothing found).
    #[allow(clippy::too_many_arguments)]
    fn setup_top(
        &self,
        s: Setup,
        ann: &Annotations,
        line: usize,
        rec: &QueryRecord,
        e: &PoseEstimate,
        off: &[u32],
        mask: Option<&Bits>,
        rng: &mut Rng,
        tops: &mut Tops,
        t: &mut Tally,
    ) -> Result<Option<u64>, EvalError> {
        let index = self.index;
        let range = index.category_range(&rec.category);
        let method = self.opts.method;
        let r_gt = rec.rotation();
        let one: [u32; 1];
        let views: &[u32] = match s {
            Setup::OffSil | Setup::GtSil => {
                let Some(m) = mask else { return Ok(None) };
                let top = self.silhouette_top(s, ann, line, rec, e, off, m, t)?;
                if s == Setup::OffSil {
                    tops.sil = top;
                }
                return Ok(top);
            }
            Setup::Pred => return self.pred_top(e, off, range, t),
            Setup::Gt => {
                one = [self.lookup.nearest(&r_gt, 1)[0].0 as u32];
                &one
            }
            Setup::Off => off,
            Setup::Cano => std::slice::from_ref(&self.cano),
            Setup::Rand => {
                one = [rng.below(index.manifest.params.grid.len() as u64) as u32];
                &one
            }
        };
        let start = Instant::now();
        let top = search_viewpoints(index, &e.descriptor, views, 1, method, range)?
            .first()
            .map(|h| h.row);
        if s == Setup::Off {
            t.search.push(ms_since(start));
            tops.off = top;
        }
        Ok(top)
    }

    /// Off+Sil (around the predicted pose) or GT+Sil (around the true one):
    /// the descriptor's candidates re-scored by silhouette, query's
    /// [`verify_hits`] stage.
    #[allow(clippy::too_many_arguments)]
    fn silhouette_top(
        &self,
        s: Setup,
        ann: &Annotations,
        line: usize,
        rec: &QueryRecord,
        e: &PoseEstimate,
        off: &[u32],
        mask: &Bits,
        t: &mut Tally,
    ) -> Result<Option<u64>, EvalError> {
        let index = self.index;
        let range = index.category_range(&rec.category);
        let (a, b) = range.unwrap_or((0, index.n_models()));
        let n = match self.opts.verify.candidates {
            0 => (b - a) as usize,
            n => n,
        };
        let start = Instant::now();
        let (views, r_around): (Vec<u32>, Matrix3<f64>) = if s == Setup::OffSil {
            let r_app = verify::apparent(&e.pose.translation) * e.pose.rotation;
            (off.to_vec(), r_app)
        } else {
            let t_gt = rec
                .translation()
                .ok_or_else(|| ann.error(line, "t is not a 3-vector"))?;
            let r_gt = rec.rotation();
            (
                vec![self.lookup.nearest(&r_gt, 1)[0].0 as u32],
                verify::apparent(&t_gt) * r_gt,
            )
        };
        let mut cands =
            search_viewpoints(index, &e.descriptor, &views, n, self.opts.method, range)?;
        let found = cands.len();
        let ranked = verify_hits(index, &mut cands, found, mask, &r_around, &self.opts.verify)?;
        if s == Setup::OffSil {
            t.verify.push(ms_since(start));
            t.verify_candidates += found;
        }
        Ok(ranked.first().map(|x| x.row))
    }

    /// Pred: every model of the range rendered online under the predicted
    /// pose, or the best `max_candidates` of the Off search.
    fn pred_top(
        &self,
        e: &PoseEstimate,
        off: &[u32],
        range: Option<(u64, u64)>,
        t: &mut Tally,
    ) -> Result<Option<u64>, EvalError> {
        let r = self.reranker.ok_or(EvalError::NoReranker)?;
        let start = Instant::now();
        let (a, b) = range.unwrap_or((0, self.index.n_models()));
        let max = self.opts.pred.max_candidates;
        let rows: Vec<u64> = if max == 0 || (b - a) as usize <= max {
            (a..b).filter(|&r| self.index.is_live(r)).collect()
        } else {
            search_viewpoints(self.index, &e.descriptor, off, max, self.opts.method, range)?
                .iter()
                .map(|h| h.row)
                .collect()
        };
        t.pred_candidates += rows.len();
        let ranked = r.rank(self.index, &rows, e)?;
        t.pred.push(ms_since(start));
        Ok(ranked.first().map(|x| x.row))
    }

    /// The error of the pose refined against the top model of Off+Sil (Off
    /// without it; searched here when Off did not run).
    #[allow(clippy::too_many_arguments)]
    fn refined_error(
        &self,
        e: &Option<PoseEstimate>,
        off: Option<&[u32]>,
        mask: Option<&Bits>,
        tops: &Tops,
        r_gt: &Matrix3<f64>,
        category: &str,
        t: &mut Tally,
    ) -> Result<f64, EvalError> {
        let r = self.reranker.ok_or(EvalError::NoReranker)?;
        let range = self.index.category_range(category);
        let top = match (tops.sil.or(tops.off), e, off) {
            (Some(top), _, _) => Some(top),
            (None, Some(e), Some(off)) => {
                search_viewpoints(self.index, &e.descriptor, off, 1, self.opts.method, range)?
                    .first()
                    .map(|h| h.row)
            }
            _ => None,
        };
        Ok(match (e, mask, top) {
            (Some(e), Some(m), Some(row)) => {
                let start = Instant::now();
                let f = verify::refine(self.index, r, row, m, &e.pose, self.opts.refine_min_gain)?;
                t.refine.push(ms_since(start));
                geodesic(&f.rotation, r_gt).to_degrees()
            }
            (Some(e), _, _) => geodesic(&e.pose.rotation, r_gt).to_degrees(),
            _ => 180.0,
        })
    }
}

/// Evaluates `net` and `index` on the queries of `annotations` (an
/// annotations JSONL, [`Annotations::read`]); `reranker` serves the Pred
/// setup and refinement.
pub fn evaluate(
    index: &Index,
    net: &PoseNet,
    annotations: &Path,
    opts: &EvalOptions,
    reranker: Option<&Reranker>,
) -> Result<EvalReport, EvalError> {
    check_setups(index, net, opts, reranker)?;
    let ann = Annotations::read(annotations, opts.limit)?;
    let ev = Evaluator::new(index, net, opts, reranker)?;
    let mut rng = Rng::new(opts.seed);
    let mut tally = Tally::default();
    for (line, rec) in &ann.records {
        ev.one(&ann, *line, rec, &mut rng, &mut tally)?;
    }
    if tally.queries == 0 {
        return Err(EvalError::NoQueries {
            path: ann.path.clone(),
        });
    }
    Ok(tally.report(ev.k_off(), opts.refine))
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
