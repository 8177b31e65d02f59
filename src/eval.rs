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
//! * Beside each raw pose error, the symmetry-aware one
//!   ([`symmetric_error`]): the error to the nearest of the poses that the
//!   model's symmetry about its up axis makes look the same, its order from
//!   the annotation's `symmetry` field or, absent, found by rendering the
//!   index's mesh of the model ([`crate::synth::symmetry::detect`]).
//! * The test set per category: crops, the models the index holds (the
//!   candidates: Top-1 by chance is one over them), crops per symmetry
//!   order; and crop-weighted means beside the per-category ones.
//! * Front–back flips ([`is_half_turn`]) of the network's and the refined
//!   pose, and the refined poses split by whether refinement was sure of
//!   their front–back choice ([`FrontBackReport`]), so a caller knows what
//!   the flag is worth.

use std::cell::RefCell;
use std::collections::{BTreeMap, HashMap, HashSet};
use std::path::{Path, PathBuf};
use std::time::Instant;

use nalgebra::Matrix3;
use serde::Serialize;

use crate::annotation::{AnnotationError, Annotations, QueryRecord};
use crate::camera::rotation::rot_z;
use crate::camera::{geodesic, pascal, GridLookup, Viewpoint};
use crate::index::{search_viewpoints, Index, Method, SearchError};
use crate::pose::estimate::{PoseError, PoseEstimate, PoseNet};
use crate::pose::pnp::Intrinsics;
use crate::query::verify_hits;
use crate::render::{image_io, RgbImage};
use crate::rerank::{RerankError, Reranker};
use crate::rng::Rng;
use crate::silhouette::Bits;
use crate::synth::symmetry::Order;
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
    /// The candidates verified again around the refined pose
    /// ([`crate::query::reverify`]; needs `--refine`, which refines against
    /// Off+Sil's top models when Off+Sil runs, else Off's).
    RefSil,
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
            Setup::RefSil => "Ref+Sil",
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
    #[error("{} has no mask output: Off+Sil, Ref+Sil, GT+Sil and refinement need a pose network with one", model.display())]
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

/// Crop-weighted means over every crop, beside the per-category maps'
/// "mean" (the unweighted mean over categories, the paper's): MedErr is the
/// mean of the per-category medians weighted by their crops, Acc_π/6, Top-1
/// and mask IoU the pooled value over all crops, chance the expected Top-1 of
/// a random pick among each crop's candidates.
#[derive(Clone, Debug, Default, Serialize)]
pub struct CropMeans {
    pub pose_specific: PoseScore,
    pub pose_specific_sym: PoseScore,
    pub pose_agnostic: PoseScore,
    pub pose_agnostic_sym: PoseScore,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pose_refined: Option<PoseScore>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pose_refined_sym: Option<PoseScore>,
    /// setup → Top-1 over all crops.
    pub top1: BTreeMap<String, f64>,
    pub chance_top1: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mask_iou: Option<f64>,
    /// Front–back flips over all crops: the network's pose, the refined one.
    pub half_turns: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub half_turns_refined: Option<f64>,
}

/// The refined poses split by [`verify::Refined::front_back_unsure`]: the
/// crops whose half turn fits the mask about as well as the pose, and the rest.
#[derive(Clone, Debug, Serialize)]
pub struct FrontBackReport {
    /// The IoU margin of the split ([`verify::FRONT_BACK_MARGIN`]).
    pub margin: f32,
    /// Refined crops on each side (crops without a refinement or stored
    /// views are on neither).
    pub sure_crops: usize,
    pub unsure_crops: usize,
    /// Symmetry-aware scores of the refined pose on each side, crop-weighted
    /// over categories ([`CropMeans`]).
    pub sure: PoseScore,
    pub unsure: PoseScore,
    /// Front–back flips of the refined pose on each side ([`is_half_turn`]).
    pub sure_half_turns: usize,
    pub unsure_half_turns: usize,
}

/// Where the crops' symmetry orders came from.
#[derive(Clone, Debug, Default, Serialize)]
pub struct SymmetryReport {
    /// category → order (0 continuous, 1 none, n an n-fold turn) → crops.
    pub orders: BTreeMap<String, BTreeMap<Order, usize>>,
    /// Crops whose annotation gave the order.
    pub annotated: usize,
    /// Crops whose order was found by rendering the index's mesh of the model.
    pub detected: usize,
    /// Crops of a model neither gave: not in the index, or its mesh would not
    /// load or render; scored as order 1 (symmetry-aware = raw).
    pub unknown: usize,
    /// Those crops' model ids.
    pub unknown_models: Vec<String>,
}

/// Everything `viewdex eval` reports.
#[derive(Clone, Debug, Serialize)]
pub struct EvalReport {
    pub queries: usize,
    pub categories: Vec<String>,
    /// category → score, plus "mean" (mean over categories).
    pub pose_specific: BTreeMap<String, PoseScore>,
    pub pose_agnostic: BTreeMap<String, PoseScore>,
    /// The same, symmetry-aware ([`symmetric_error`]).
    pub pose_specific_sym: BTreeMap<String, PoseScore>,
    pub pose_agnostic_sym: BTreeMap<String, PoseScore>,
    /// category → the distinct live models the index holds there: the
    /// candidates of its queries (the whole index for a category it lacks).
    pub models_per_category: BTreeMap<String, usize>,
    /// category → Top-1 by chance (one over its candidates), plus "mean".
    pub chance_top1: BTreeMap<String, f64>,
    /// Means weighted by crops (the maps' "mean" weights categories equally).
    pub mean_crops: CropMeans,
    /// The crops' symmetry orders per category, and their sources.
    pub symmetry: SymmetryReport,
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
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pose_refined_sym: Option<BTreeMap<String, PoseScore>>,
    /// Tight-box IoU of the predicted silhouette with the true one (the
    /// annotation's depth > 0), per category and "mean" (network with a mask only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mask_iou: Option<BTreeMap<String, f64>>,
    /// The share of crops whose category-specific pose is a front–back
    /// flip ([`is_half_turn`]), per category and "mean"; and of the refined pose.
    pub half_turns: BTreeMap<String, f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub half_turns_refined: Option<BTreeMap<String, f64>>,
    /// The refined poses split by how sure their front–back choice is
    /// (with `--refine` and stored silhouettes).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub front_back: Option<FrontBackReport>,
    /// Candidates verified per query (Off+Sil / GT+Sil).
    pub verify_candidates_mean: f64,
    /// Verification and refinement used the crops' true silhouettes
    /// (`--true-mask`, a diagnostic), not the network's mask.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub true_mask: bool,
    /// One row per query, in file order (`eval --per-query`; not in the JSON report).
    #[serde(skip)]
    pub per_query: Vec<QueryRow>,
}

/// One query's outcome, for looking at errors one by one.
#[derive(Clone, Debug, Default, Serialize)]
pub struct QueryRow {
    /// 1-based line of the annotations file.
    pub line: usize,
    pub image: String,
    pub category: String,
    pub model_id: String,
    /// Symmetry order about the up axis (0: continuous).
    pub order: Order,
    /// Category-specific head: geodesic and symmetry-aware error (degrees;
    /// `None`: no pose).
    pub err_deg: Option<f64>,
    pub err_sym_deg: Option<f64>,
    /// The agnostic head's symmetry-aware error.
    pub agnostic_err_sym_deg: Option<f64>,
    /// Whether the category-specific pose is a front–back flip ([`is_half_turn`]).
    pub half_turn: Option<bool>,
    /// The Pascal3D+ viewpoint (azimuth, elevation, in-plane; degrees) of
    /// the network's rotation and of the true one, as rotations (the object
    /// turned onto the optical axis; not the off-axis `viewpoint_deg` of `pose`).
    pub viewpoint_deg: Option<[f64; 3]>,
    pub true_viewpoint_deg: [f64; 3],
    /// Tight-box IoU of the predicted silhouette with the true one.
    pub mask_iou: Option<f64>,
    /// setup → the model id it ranked first.
    pub top1: BTreeMap<String, String>,
    /// The refined pose's symmetry-aware error, and the refinement.
    pub refined_err_sym_deg: Option<f64>,
    pub refined_half_turn: Option<bool>,
    pub refined: Option<verify::Refined>,
    /// The model the refinement matched best (of `--refine-models` candidates).
    pub refined_model_id: Option<String>,
    /// This query's network and refinement times (ms): which crops make the
    /// tails of the report's percentiles.
    pub network_ms: Option<f64>,
    pub refine_ms: Option<f64>,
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

/// The crop-weighted mean of per-category scores (a "mean" entry ignored):
/// MedErr Σ n_c·med_c / Σ n_c, Acc_π/6 the pooled share Σ n_c·acc_c / Σ n_c.
fn crop_mean(per: &BTreeMap<String, PoseScore>) -> PoseScore {
    let cats = || {
        per.iter()
            .filter(|(c, s)| *c != "mean" && s.n > 0)
            .map(|x| x.1)
    };
    let n: usize = cats().map(|s| s.n).sum();
    let w = |f: fn(&PoseScore) -> f64| {
        if n == 0 {
            f64::NAN
        } else {
            cats().map(|s| s.n as f64 * f(s)).sum::<f64>() / n as f64
        }
    };
    PoseScore {
        n,
        med_err_deg: w(|s| s.med_err_deg),
        acc_pi_6: w(|s| s.acc_pi_6),
    }
}

/// The geodesic error (radians) of `r_pred` against `r_gt` (object →
/// camera) for a model of symmetry `order` about its up axis, object +Z: the
/// least over the poses that look the same, R_gt·Rz(2πk/n) for k < n (the
/// object turned about its own up axis, so the turn acts on the right, on
/// object coordinates). Order 1: the plain geodesic; 0 (continuous): the
/// least over every angle φ, in closed form.
pub fn symmetric_error(r_pred: &Matrix3<f64>, r_gt: &Matrix3<f64>, order: Order) -> f64 {
    let raw = geodesic(r_pred, r_gt);
    match order {
        0 => {
            // With M = R_predᵀ·R_gt, tr(M·Rz(φ)) = (m00 + m11)·cos φ +
            // (m01 − m10)·sin φ + m22 is largest (the angle least) at
            // φ = atan2(m01 − m10, m00 + m11).
            let m = r_pred.transpose() * r_gt;
            let phi = (m[(0, 1)] - m[(1, 0)]).atan2(m[(0, 0)] + m[(1, 1)]);
            geodesic(r_pred, &(r_gt * rot_z(phi))).min(raw)
        }
        1 => raw,
        n => (1..n)
            .map(|k| {
                let a = std::f64::consts::TAU * k as f64 / n as f64;
                geodesic(r_pred, &(r_gt * rot_z(a)))
            })
            .fold(raw, f64::min),
    }
}

/// A pose off by more than this (symmetry-aware, degrees) whose half turn
/// is within [`HALF_TURN_NEAR`] is a front–back flip.
pub const HALF_TURN_FAR: f64 = 150.0;
pub const HALF_TURN_NEAR: f64 = 30.0;

/// Whether `r` is a front–back flip of `r_gt`: more than [`HALF_TURN_FAR`]
/// off, while `r`·Rz(π), the object half turned about its up axis, is
/// within [`HALF_TURN_NEAR`] (both symmetry-aware). The silhouettes of a
/// pose and its half turn are alike for most objects, so refinement cannot
/// mend these; the report counts them apart.
pub fn is_half_turn(r: &Matrix3<f64>, r_gt: &Matrix3<f64>, o: Order) -> bool {
    half_turn_of(symmetric_error(r, r_gt, o).to_degrees(), r, r_gt, o)
}

/// [`is_half_turn`] for a pose whose symmetry-aware error `sym_deg` is
/// known: the half turn's error is needed only when the pose is far off.
fn half_turn_of(sym_deg: f64, r: &Matrix3<f64>, r_gt: &Matrix3<f64>, o: Order) -> bool {
    sym_deg > HALF_TURN_FAR
        && symmetric_error(&(r * rot_z(std::f64::consts::PI)), r_gt, o).to_degrees()
            < HALF_TURN_NEAR
}

/// Pose errors (degrees) per category, raw and symmetry-aware, and the
/// front–back flips among them.
#[derive(Default)]
struct Errors {
    raw: BTreeMap<String, Vec<f64>>,
    sym: BTreeMap<String, Vec<f64>>,
    half_turns: BTreeMap<String, usize>,
}

/// One pose's errors against the truth, computed once for the tallies and
/// the query's row.
#[derive(Clone, Copy, Debug)]
struct Scored {
    raw_deg: f64,
    sym_deg: f64,
    half_turn: bool,
}

impl Scored {
    fn of(r: &Matrix3<f64>, r_gt: &Matrix3<f64>, o: Order) -> Scored {
        let sym_deg = symmetric_error(r, r_gt, o).to_degrees();
        Scored {
            raw_deg: geodesic(r, r_gt).to_degrees(),
            sym_deg,
            half_turn: half_turn_of(sym_deg, r, r_gt, o),
        }
    }
}

impl Errors {
    /// Counts one crop's pose, `None` (no pose) as 180° off and no flip.
    fn push(&mut self, category: &str, s: Option<Scored>) {
        let (raw, sym) = s.map_or((180.0, 180.0), |s| (s.raw_deg, s.sym_deg));
        self.raw.entry(category.into()).or_default().push(raw);
        self.sym.entry(category.into()).or_default().push(sym);
        let half = s.is_some_and(|s| s.half_turn);
        *self.half_turns.entry(category.into()).or_default() += half as usize;
    }

    /// The share of each category's crops that are front–back flips, with
    /// "mean" over categories, and the share over all crops.
    fn half_turn_shares(&self) -> (BTreeMap<String, f64>, f64) {
        let per: BTreeMap<String, Vec<f64>> = self
            .half_turns
            .iter()
            .map(|(c, &k)| {
                let n = self.sym.get(c).map_or(0, Vec::len);
                (c.clone(), vec![k as f64 / n.max(1) as f64])
            })
            .collect();
        let all = self.sym.values().map(Vec::len).sum::<usize>();
        let k = self.half_turns.values().sum::<usize>();
        (means(&per), k as f64 / all.max(1) as f64)
    }

    /// (raw, symmetry-aware) scores with "mean", and their crop-weighted means.
    #[allow(clippy::type_complexity)]
    fn scores(
        self,
    ) -> (
        BTreeMap<String, PoseScore>,
        BTreeMap<String, PoseScore>,
        PoseScore,
        PoseScore,
    ) {
        let (raw, sym) = (with_mean(self.raw), with_mean(self.sym));
        let (cr, cs) = (crop_mean(&raw), crop_mean(&sym));
        (raw, sym, cr, cs)
    }
}

/// The front–back split as text: how many refined crops are unsure, how many
/// of the refined flips they hold, and the refined pose on each side.
fn front_back_lines(f: &FrontBackReport) -> String {
    let n = f.sure_crops + f.unsure_crops;
    let flips = f.sure_half_turns + f.unsure_half_turns;
    let side = |name: &str, crops: usize, flips: usize, p: &PoseScore| {
        format!(
            "  {name:<7} {crops:>5} crops ({:>4.1} %), {flips:>4} flips, refined {:.1}° / {:.2}\n",
            100.0 * crops as f64 / n.max(1) as f64,
            p.med_err_deg,
            p.acc_pi_6
        )
    };
    format!(
        "\nFront–back choice of the refined pose: unsure where the stored views within \
         {:.0}° of its half turn fit the mask within {} IoU of its own; {} of {} flips are \
         unsure (MedErr / Acc_π/6 symmetry-aware, crop-weighted)\n{}{}",
        verify::HALF_TURN_WINDOW_DEG,
        f.margin,
        f.unsure_half_turns,
        flips,
        side("sure", f.sure_crops, f.sure_half_turns, &f.sure),
        side("unsure", f.unsure_crops, f.unsure_half_turns, &f.unsure),
    )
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
    /// How to refine (spans, prior, models; the minimum IoU gain).
    pub refine_with: verify::RefineOptions,
    /// A diagnostic: verify and refine with each crop's true silhouette (from
    /// its depth image) in place of the network's, for the headroom a perfect
    /// mask would give.
    pub true_mask: bool,
}

impl EvalOptions {
    fn wants(&self, s: Setup) -> bool {
        self.setups.contains(&s)
    }

    fn wants_silhouette_setup(&self) -> bool {
        self.wants(Setup::OffSil) || self.wants(Setup::GtSil) || self.wants(Setup::RefSil)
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
    if opts.wants(Setup::RefSil) && !opts.refine {
        return Err(EvalError::Verify(
            "the Ref+Sil setup verifies around the refined pose: it needs --refine".into(),
        ));
    }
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
    specific: Errors,
    agnostic: Errors,
    refined: Errors,
    /// The refined poses whose front–back choice is sure (0) and unsure (1).
    front_back: [Errors; 2],
    symmetry: SymmetryReport,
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
    rows: Vec<QueryRow>,
}

fn ms_since(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

impl Tally {
    /// The report; `models`: category → candidates (see
    /// [`EvalReport::models_per_category`]).
    fn report(
        mut self,
        off_viewpoints: usize,
        refine: bool,
        true_mask: bool,
        models: BTreeMap<String, usize>,
    ) -> EvalReport {
        let mut top1 = BTreeMap::new();
        let mut top1_crops = BTreeMap::new();
        for (s, per) in &self.hits {
            let mut m: BTreeMap<String, f64> = per
                .iter()
                .map(|(c, (h, t))| (c.clone(), *h as f64 / *t as f64))
                .collect();
            let mean = m.values().sum::<f64>() / m.len().max(1) as f64;
            m.insert("mean".into(), mean);
            top1.insert(s.name().to_string(), m);
            let (h, t) = per.values().fold((0, 0), |a, b| (a.0 + b.0, a.1 + b.1));
            top1_crops.insert(s.name().to_string(), h as f64 / t.max(1) as f64);
        }
        let categories: Vec<String> = self.specific.raw.keys().cloned().collect();
        let crops: BTreeMap<&str, usize> = self
            .specific
            .raw
            .iter()
            .map(|(c, e)| (c.as_str(), e.len()))
            .collect();
        // A category without a live model has no chance figure (its crops
        // cannot be retrieved at all): left out of the map and the means.
        let chance = |c: &str| models.get(c).filter(|&&m| m > 0).map(|&m| 1.0 / m as f64);
        let mut chance_top1: BTreeMap<String, f64> = categories
            .iter()
            .filter_map(|c| chance(c).map(|p| (c.clone(), p)))
            .collect();
        let (weighted, n_crops) = crops
            .iter()
            .filter_map(|(c, &n)| chance(c).map(|p| (n as f64 * p, n)))
            .fold((0.0, 0usize), |a, b| (a.0 + b.0, a.1 + b.1));
        let chance_crops = weighted / n_crops.max(1) as f64;
        let chance_mean = chance_top1.values().sum::<f64>() / chance_top1.len().max(1) as f64;
        chance_top1.insert("mean".into(), chance_mean);
        let (half_specific, half_specific_crops) = self.specific.half_turn_shares();
        let (half_refined, half_refined_crops) = self.refined.half_turn_shares();
        let (pose_specific, pose_specific_sym, cs, css) = self.specific.scores();
        let (pose_agnostic, pose_agnostic_sym, ca, cas) = self.agnostic.scores();
        let (refined, refined_sym, cr, crs) = self.refined.scores();
        let [sure, unsure] = std::mem::take(&mut self.front_back);
        let n_of = |e: &Errors| e.sym.values().map(Vec::len).sum::<usize>();
        let flips_of = |e: &Errors| e.half_turns.values().sum::<usize>();
        let front_back = (refine && n_of(&sure) + n_of(&unsure) > 0).then(|| FrontBackReport {
            margin: verify::FRONT_BACK_MARGIN,
            sure_crops: n_of(&sure),
            unsure_crops: n_of(&unsure),
            sure_half_turns: flips_of(&sure),
            unsure_half_turns: flips_of(&unsure),
            sure: sure.scores().3,
            unsure: unsure.scores().3,
        });
        let mask_crops = (!self.mask_ious.is_empty()).then(|| {
            let all: Vec<f64> = self.mask_ious.values().flatten().copied().collect();
            all.iter().sum::<f64>() / all.len().max(1) as f64
        });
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
            categories,
            pose_specific,
            pose_agnostic,
            pose_specific_sym,
            pose_agnostic_sym,
            models_per_category: models,
            chance_top1,
            mean_crops: CropMeans {
                pose_specific: cs,
                pose_specific_sym: css,
                pose_agnostic: ca,
                pose_agnostic_sym: cas,
                pose_refined: refine.then_some(cr),
                pose_refined_sym: refine.then_some(crs),
                top1: top1_crops,
                chance_top1: chance_crops,
                mask_iou: mask_crops,
                half_turns: half_specific_crops,
                half_turns_refined: refine.then_some(half_refined_crops),
            },
            symmetry: self.symmetry,
            top1,
            latency_ms_p50: p50,
            latency_ms_p99: p99,
            stage_latency_ms,
            pred_candidates_mean: per_run(self.pred_candidates, self.pred.len()),
            off_viewpoints,
            pose_refined: refine.then_some(refined),
            pose_refined_sym: refine.then_some(refined_sym),
            mask_iou: (!self.mask_ious.is_empty()).then(|| means(&self.mask_ious)),
            half_turns: half_specific,
            half_turns_refined: refine.then_some(half_refined),
            front_back,
            verify_candidates_mean: per_run(self.verify_candidates, self.verify.len()),
            true_mask,
            per_query: std::mem::take(&mut self.rows),
        }
    }
}

/// One query's pose: the category-specific head's estimate (the agnostic
/// head's for a category the network lacks) and the agnostic one; `None`
/// where PnP failed, a wrong answer rather than a reason to stop.
struct Posed {
    specific: Option<PoseEstimate>,
    agnostic: Option<PoseEstimate>,
    /// This query's network time (ms), mask included.
    network_ms: f64,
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
    /// model id → symmetry order found by rendering (`None`: none found).
    orders: RefCell<HashMap<String, Option<Order>>>,
}

/// The top rows one query's setups found (refinement starts from them).
#[derive(Default)]
struct Tops {
    off: Option<u64>,
    /// Off+Sil's ranking, best first.
    sil: Vec<u64>,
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
            orders: RefCell::new(HashMap::new()),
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
        let inf = self.net.infer_with(img, whole, self.opts.verify.mask)?;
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
        Ok(Posed {
            specific,
            agnostic,
            network_ms: t_inf,
        })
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
        let order = self.order(rec, t)?;
        let rot = |e: &Option<PoseEstimate>| e.as_ref().map(|e| e.pose.rotation);
        let e = &posed.specific;
        let vp_deg = |r: &Matrix3<f64>| {
            let v = pascal::viewpoint_from_opencv_rotation(r, 1.0);
            [v.azimuth, v.elevation, v.theta].map(f64::to_degrees)
        };
        let score = |r: Option<Matrix3<f64>>| r.map(|r| Scored::of(&r, &r_gt, order));
        let (specific, agnostic) = (score(rot(e)), score(rot(&posed.agnostic)));
        let mut row = QueryRow {
            line,
            image: rec.image.clone(),
            category: category.into(),
            model_id: rec.model_id.clone(),
            order,
            err_deg: specific.map(|s| s.raw_deg),
            err_sym_deg: specific.map(|s| s.sym_deg),
            agnostic_err_sym_deg: agnostic.map(|s| s.sym_deg),
            half_turn: specific.map(|s| s.half_turn),
            viewpoint_deg: rot(e).as_ref().map(vp_deg),
            true_viewpoint_deg: vp_deg(&r_gt),
            network_ms: Some(posed.network_ms),
            ..Default::default()
        };
        t.specific.push(category, specific);
        t.agnostic.push(category, agnostic);
        let mut mask = e.as_ref().and_then(|e| e.silhouette());
        if self.net.card.mask.is_some() || self.opts.true_mask {
            let truth = self.true_silhouette(ann, line, rec)?;
            if self.net.card.mask.is_some() {
                let iou = match (&truth, &mask) {
                    (Some(t), Some(m)) => crate::silhouette::iou(t, m) as f64,
                    _ => 0.0,
                };
                t.mask_ious.entry(category.into()).or_default().push(iou);
                row.mask_iou = Some(iou);
            }
            if self.opts.true_mask && e.is_some() {
                mask = truth;
            }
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
            let id = self.index.model(best).map_err(SearchError::from)?.id;
            row.top1.insert(s.name().into(), id.to_string());
            let ok = id == rec.model_id;
            if let Some(c) = t.hits.get_mut(&s).and_then(|m| m.get_mut(category)) {
                c.0 += ok as usize;
            }
        }
        if self.opts.refine {
            let evidence = mask.as_ref().map(|m| verify::Evidence {
                mask: m,
                descriptor: e.as_ref().map(|e| e.descriptor.as_slice()),
            });
            let timed = t.refine.len();
            let (r, refined) =
                self.refined_rotation(e, off.as_deref(), evidence, &tops, category, t)?;
            row.refine_ms = t.refine.get(timed).copied();
            let s = score(r);
            t.refined.push(category, s);
            if let Some(unsure) = refined.as_ref().and_then(|f| f.front_back_unsure) {
                t.front_back[unsure as usize].push(category, s);
            }
            row.refined_half_turn = s.map(|s| s.half_turn);
            row.refined_err_sym_deg = s.map(|s| s.sym_deg);
            if let Some(f) = &refined {
                row.refined_model_id = Some(
                    self.index
                        .model(f.row)
                        .map_err(SearchError::from)?
                        .id
                        .to_string(),
                );
            }
            if let (true, Some(f), Some(m)) = (self.opts.wants(Setup::RefSil), &refined, &mask) {
                self.refined_silhouette_top(e, f, m, category, &mut row, t, rec)?;
            }
            row.refined = refined;
        }
        t.queries += 1;
        t.rows.push(row);
        Ok(())
    }

    /// The symmetry order of `rec`'s model: the annotation's, else found by
    /// rendering (once per model), else 1; counted in `t`.
    fn order(&self, rec: &QueryRecord, t: &mut Tally) -> Result<Order, EvalError> {
        let s = &mut t.symmetry;
        let order = match rec.symmetry {
            Some(o) => {
                s.annotated += 1;
                o
            }
            None => match self.detected_order(rec)? {
                Some(o) => {
                    s.detected += 1;
                    o
                }
                None => {
                    s.unknown += 1;
                    if !s.unknown_models.contains(&rec.model_id) {
                        s.unknown_models.push(rec.model_id.clone());
                    }
                    1
                }
            },
        };
        *s.orders
            .entry(rec.category.clone())
            .or_default()
            .entry(order)
            .or_default() += 1;
        Ok(order)
    }

    /// The order of `rec`'s model found by rendering the index's mesh of it
    /// ([`crate::synth::symmetry::detect`]), cached; `None` when the index
    /// lacks the model or its mesh does not load or render.
    fn detected_order(&self, rec: &QueryRecord) -> Result<Option<Order>, EvalError> {
        if let Some(&o) = self.orders.borrow().get(&rec.model_id) {
            return Ok(o);
        }
        let index = self.index;
        let (a, b) = index
            .category_range(&rec.category)
            .unwrap_or((0, index.n_models()));
        let mut path = None;
        for row in a..b {
            let m = index.model(row).map_err(SearchError::from)?;
            if m.id == rec.model_id {
                path = Some(PathBuf::from(m.source_path));
                break;
            }
        }
        let load = crate::mesh::LoadOptions {
            axes: index.manifest.params.axes(),
            ..Default::default()
        };
        let order = path
            .and_then(|p| crate::mesh::load(&p, &load).ok())
            .filter(|m| !m.mesh.triangles.is_empty())
            .and_then(|m| crate::synth::symmetry::detect(&m.mesh).ok());
        self.orders.borrow_mut().insert(rec.model_id.clone(), order);
        Ok(order)
    }

    /// The annotation's true silhouette (tight box, as the predicted one is
    /// framed), from its depth image; `None` for an empty one.
    fn true_silhouette(
        &self,
        ann: &Annotations,
        line: usize,
        rec: &QueryRecord,
    ) -> Result<Option<Bits>, EvalError> {
        let Some(d) = &rec.depth else {
            return Err(ann.error(line, "no depth image").into());
        };
        let truth = image_io::read_depth_png(&ann.resolve(d))
            .map_err(|e| ann.error(line, e.to_string()))?
            .0;
        Ok(crate::silhouette::from_depth(&truth))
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
                let ranked = self.silhouette_top(s, ann, line, rec, e, off, m, t)?;
                let top = ranked.first().copied();
                if s == Setup::OffSil {
                    tops.sil = ranked;
                }
                return Ok(top);
            }
            Setup::Pred => return self.pred_top(e, off, range, t),
            // Scored after refinement (`refined_silhouette_top`).
            Setup::RefSil => return Ok(None),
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

    /// Candidates the silhouette setups verify within `range` (the whole
    /// index without one): `--verify-candidates`, or every row for 0.
    fn verify_count(&self, range: Option<(u64, u64)>) -> usize {
        let (a, b) = range.unwrap_or((0, self.index.n_models()));
        match self.opts.verify.candidates {
            0 => (b - a) as usize,
            n => n,
        }
    }

    /// Off+Sil (around the predicted pose) or GT+Sil (around the true one):
    /// the descriptor's candidates re-scored by silhouette, query's
    /// [`verify_hits`] stage; the rows best first.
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
    ) -> Result<Vec<u64>, EvalError> {
        let index = self.index;
        let range = index.category_range(&rec.category);
        let n = self.verify_count(range);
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
        Ok(ranked.iter().map(|x| x.row).collect())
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

    /// Ref+Sil: the candidates verified again around the refined rotation,
    /// counted like the other setups.
    #[allow(clippy::too_many_arguments)]
    fn refined_silhouette_top(
        &self,
        e: &Option<PoseEstimate>,
        f: &verify::Refined,
        mask: &Bits,
        category: &str,
        row: &mut QueryRow,
        t: &mut Tally,
        rec: &QueryRecord,
    ) -> Result<(), EvalError> {
        let Some(e) = e else { return Ok(()) };
        let range = self.index.category_range(category);
        let n = self.verify_count(range);
        let (_, ranked) = crate::query::reverify(
            self.index,
            &self.lookup,
            e,
            &f.rotation,
            mask,
            n,
            n,
            self.k_off(),
            self.opts.method,
            range,
            &self.opts.verify,
            &self.opts.refine_with,
        )?;
        if let Some(top) = ranked.first() {
            let id = self.index.model(top.row).map_err(SearchError::from)?.id;
            row.top1.insert(Setup::RefSil.name().into(), id.to_string());
            if let Some(c) = t
                .hits
                .get_mut(&Setup::RefSil)
                .and_then(|m| m.get_mut(category))
            {
                c.0 += (id == rec.model_id) as usize;
            }
        }
        Ok(())
    }

    /// The rotation refined against the top models of Off+Sil (of Off
    /// without it, searched here), and the refinement; the network's rotation
    /// without a mask or a model, `None` without a pose.
    fn refined_rotation(
        &self,
        e: &Option<PoseEstimate>,
        off: Option<&[u32]>,
        evidence: Option<verify::Evidence>,
        tops: &Tops,
        category: &str,
        t: &mut Tally,
    ) -> Result<(Option<Matrix3<f64>>, Option<verify::Refined>), EvalError> {
        let r = self.reranker.ok_or(EvalError::NoReranker)?;
        let range = self.index.category_range(category);
        let n = self.opts.refine_with.models.max(1);
        let rows: Vec<u64> = match (e, off) {
            _ if !tops.sil.is_empty() => tops.sil.iter().copied().take(n).collect(),
            _ if n == 1 && tops.off.is_some() => tops.off.into_iter().collect(),
            (Some(e), Some(off)) => {
                search_viewpoints(self.index, &e.descriptor, off, n, self.opts.method, range)?
                    .iter()
                    .map(|h| h.row)
                    .collect()
            }
            _ => Vec::new(),
        };
        Ok(match (e, evidence) {
            (Some(e), Some(ev)) if !rows.is_empty() => {
                let start = Instant::now();
                let f =
                    verify::refine_any(self.index, r, &rows, &ev, &e.pose, &self.opts.refine_with)?;
                t.refine.push(ms_since(start));
                (Some(f.as_ref().map_or(e.pose.rotation, |f| f.rotation)), f)
            }
            (Some(e), _) => (Some(e.pose.rotation), None),
            _ => (None, None),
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
    let mut models = BTreeMap::new();
    for c in tally.specific.raw.keys() {
        models.insert(c.clone(), candidates(index, c)?);
    }
    Ok(tally.report(ev.k_off(), opts.refine, opts.true_mask, models))
}

/// The distinct live models a query of `category` is matched against: those
/// of the category, or of the whole index when it lacks the category.
fn candidates(index: &Index, category: &str) -> Result<usize, EvalError> {
    let (a, b) = index
        .category_range(category)
        .unwrap_or((0, index.n_models()));
    let mut ids = HashSet::new();
    for row in (a..b).filter(|&r| index.is_live(r)) {
        ids.insert(index.model(row).map_err(SearchError::from)?.id.to_string());
    }
    Ok(ids.len())
}

/// "2: 1, 4: 3": crops per symmetry order (∞ continuous).
fn orders_cell(o: &BTreeMap<Order, usize>) -> String {
    let name = |k: Order| match k {
        0 => "∞".to_string(),
        k => k.to_string(),
    };
    let v: Vec<String> = o
        .iter()
        .map(|(&k, n)| format!("{}: {n}", name(k)))
        .collect();
    v.join(", ")
}

/// Top-1 means over the categories with at least two test models, when some have one: a
/// one-model category scores 1 whatever the descriptor does, and lifts the plain mean.
fn multi_model_line(r: &EvalReport) -> String {
    let multi: Vec<&String> = r
        .categories
        .iter()
        .filter(|c| r.models_per_category.get(*c).is_some_and(|&n| n >= 2))
        .collect();
    if multi.is_empty() || multi.len() == r.categories.len() {
        return String::new();
    }
    let mean = |t: &BTreeMap<String, f64>| {
        let v: Vec<f64> = multi.iter().filter_map(|c| t.get(*c).copied()).collect();
        (v.len() == multi.len()).then(|| v.iter().sum::<f64>() / v.len() as f64)
    };
    let mut cells = Vec::new();
    if let Some(m) = mean(&r.chance_top1) {
        cells.push(format!("chance {m:.2}"));
    }
    for setup in [
        "GT", "Pred", "Off", "Cano", "Rand", "Off+Sil", "Ref+Sil", "GT+Sil",
    ] {
        if let Some(m) = r.top1.get(setup).and_then(mean) {
            cells.push(format!("{setup} {m:.2}"));
        }
    }
    let names: Vec<&str> = multi.iter().map(|c| c.as_str()).collect();
    format!(
        "\nTop-1 mean over the {} categories with at least 2 test models ({}): {}.\n",
        multi.len(),
        names.join(", "),
        cells.join(", ")
    )
}

/// The report as Markdown tables laid out like the paper's Tables 2 and 3.
pub fn markdown(r: &EvalReport) -> String {
    let cats = &r.categories;
    // "mean" stays the last column, as before the crop-weighted one came.
    let head = format!(
        "| | {} | mean (crops) | mean |\n|---|{}\n",
        cats.join(" | "),
        "---|".repeat(cats.len() + 2)
    );
    // One row: a cell per category, then the crop-weighted and plain means.
    let row = |name: &str, per: &dyn Fn(&str) -> String, crops: String, mean: String| {
        let mut cells: Vec<String> = cats.iter().map(|c| per(c)).collect();
        cells.extend([crops, mean]);
        format!("| {name} | {} |\n", cells.join(" | "))
    };
    let f2 = |v: Option<&f64>| v.map_or("-".into(), |v| format!("{v:.2}"));
    let m = &r.mean_crops;
    let mut s = format!(
        "Test set ({} crops): crops and test models (the index's models of the category, \
         the candidates: Top-1 by chance is one over them) per category, crops per symmetry \
         order about the up axis (1 none, ∞ continuous)\n\n{head}",
        r.queries
    );
    let crops = |c: &str| r.pose_specific.get(c).map_or(0, |p| p.n).to_string();
    s += &row("crops", &crops, r.queries.to_string(), String::new());
    let models = |c: &str| {
        r.models_per_category
            .get(c)
            .map_or("-".into(), |n| n.to_string())
    };
    s += &row("test models", &models, String::new(), String::new());
    let chance = |c: &str| f2(r.chance_top1.get(c));
    s += &row(
        "Top-1 by chance",
        &chance,
        f2(Some(&m.chance_top1)),
        chance("mean"),
    );
    let orders = |c: &str| r.symmetry.orders.get(c).map_or("-".into(), orders_cell);
    s += &row("symmetry", &orders, String::new(), String::new());
    let sy = &r.symmetry;
    s += &format!(
        "\nSymmetry orders: {} crops from the annotation, {} found by rendering the index's mesh",
        sy.annotated, sy.detected
    );
    if sy.unknown > 0 {
        s += &format!(
            ", {} unknown and scored as none (models {})",
            sy.unknown,
            sy.unknown_models.join(", ")
        );
    }
    s += ".\nmean: the unweighted mean over the categories (the paper's); mean (crops): \
          weighted by crops, MedErr the crop-weighted mean of the per-category medians, \
          Acc_π/6, Top-1 and IoU the pooled value over all crops.\n";
    s += &format!(
        "\nPose ({} queries): MedErr (°) / Acc_π/6, raw and symmetry-aware (the error to \
         the nearest pose the model's symmetry makes look the same)\n\n{head}",
        r.queries
    );
    let pose = |p: Option<&PoseScore>| {
        p.map_or("-".into(), |p| {
            format!("{:.1} / {:.2}", p.med_err_deg, p.acc_pi_6)
        })
    };
    let mut rows = vec![
        (
            "category-specific",
            &r.pose_specific,
            &m.pose_specific,
            &r.pose_specific_sym,
            &m.pose_specific_sym,
        ),
        (
            "category-agnostic",
            &r.pose_agnostic,
            &m.pose_agnostic,
            &r.pose_agnostic_sym,
            &m.pose_agnostic_sym,
        ),
    ];
    if let (Some(t), Some(ts), Some(c), Some(cs)) = (
        &r.pose_refined,
        &r.pose_refined_sym,
        &m.pose_refined,
        &m.pose_refined_sym,
    ) {
        rows.push(("refined by silhouette", t, c, ts, cs));
    }
    for (name, t, c, ts, cs) in rows {
        for (label, t, c) in [
            (name.to_string(), t, c),
            (format!("{name}, symmetry-aware"), ts, cs),
        ] {
            let per = |k: &str| pose(t.get(k));
            s += &row(&label, &per, pose(Some(c)), per("mean"));
        }
    }
    s += &format!(
        "\nFront–back flips: the share of crops more than {HALF_TURN_FAR:.0}° off (symmetry-aware) \
         whose half turn about the up axis is within {HALF_TURN_NEAR:.0}°\n\n{head}"
    );
    let shares = |name: &str, per: &BTreeMap<String, f64>, crops: f64| {
        row(
            name,
            &|c| f2(per.get(c)),
            f2(Some(&crops)),
            f2(per.get("mean")),
        )
    };
    s += &shares("category-specific", &r.half_turns, m.half_turns);
    if let (Some(per), Some(crops)) = (&r.half_turns_refined, m.half_turns_refined) {
        s += &shares("refined by silhouette", per, crops);
    }
    if let Some(f) = &r.front_back {
        s += &front_back_lines(f);
    }
    s += &format!("\nTop-1 retrieval accuracy\n\n{head}");
    for setup in [
        "GT", "Pred", "Off", "Cano", "Rand", "Off+Sil", "Ref+Sil", "GT+Sil",
    ] {
        let Some(t) = r.top1.get(setup) else { continue };
        let per = |c: &str| f2(t.get(c));
        s += &row(setup, &per, f2(m.top1.get(setup)), per("mean"));
    }
    s += &multi_model_line(r);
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
    if let Some(t) = &r.mask_iou {
        let per = |c: &str| f2(t.get(c));
        s += &format!(
            "\nSilhouette IoU (predicted vs true, tight boxes, 32×32)\n\n{head}{}",
            row("mask IoU", &per, f2(m.mask_iou.as_ref()), per("mean"))
        );
    }
    if r.verify_candidates_mean > 0.0 {
        s += &format!(
            "Off+Sil verified {:.1} candidates per query\n",
            r.verify_candidates_mean
        );
    }
    if r.true_mask {
        s += "Verification and refinement used each crop's true silhouette (--true-mask, a diagnostic), not the network's mask\n";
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

    fn deg(x: f64) -> f64 {
        x.to_radians()
    }

    fn close(a: f64, b_deg: f64) -> bool {
        (a.to_degrees() - b_deg).abs() < 1e-9
    }

    /// The true pose of a crop: azimuth 30°, elevation 20°, θ 5°.
    fn r_gt() -> Matrix3<f64> {
        pascal::opencv_rotation(&Viewpoint {
            azimuth: deg(30.0),
            elevation: deg(20.0),
            theta: deg(5.0),
            distance: 3.0,
        })
    }

    #[test]
    fn a_rectangular_table_turned_half_way_scores_zero() {
        // The same crop's pose from azimuth 210°: the table turned 180°
        // about its own up axis, which an order-2 model cannot show.
        let flipped = pascal::opencv_rotation(&Viewpoint {
            azimuth: deg(210.0),
            elevation: deg(20.0),
            theta: deg(5.0),
            distance: 3.0,
        });
        let g = r_gt();
        assert!(close(geodesic(&flipped, &g), 180.0));
        assert!(close(symmetric_error(&flipped, &g, 1), 180.0));
        assert!(symmetric_error(&flipped, &g, 2).to_degrees() < 1e-6);
        assert!(symmetric_error(&flipped, &g, 4).to_degrees() < 1e-6);
        assert!(symmetric_error(&flipped, &g, 0).to_degrees() < 1e-6);
        // A half turn about the camera's optical axis instead (the turn on
        // the wrong side, an in-plane flip) is a half turn about an axis u
        // with u_z = ±sin 20° in the object frame: the best turn about the
        // up axis (α = 180°) leaves cos Δ = 2·u_z² − 1, Δ = 180° − 2·20°.
        let wrong_side = rot_z(std::f64::consts::PI) * g;
        assert!(close(symmetric_error(&wrong_side, &g, 1), 180.0));
        for o in [2, 4, 0] {
            assert!(close(symmetric_error(&wrong_side, &g, o), 140.0), "{o}");
        }
    }

    #[test]
    fn symmetric_errors_by_hand() {
        let g = r_gt();
        let rx = crate::camera::rotation::rot_x;
        let turned = |a: f64| g * rot_z(deg(a));
        // 100° about the up axis: raw 100, order 2 min(100, 80), order 4
        // min(100, 10, 80, 170) = 10, continuous 0.
        let p = turned(100.0);
        assert!(close(symmetric_error(&p, &g, 1), 100.0));
        assert!(close(symmetric_error(&p, &g, 2), 80.0));
        assert!(close(symmetric_error(&p, &g, 4), 10.0));
        assert!(symmetric_error(&p, &g, 0).to_degrees() < 1e-6);
        // 90°: order 2 cannot help, order 4 can.
        assert!(close(symmetric_error(&turned(90.0), &g, 2), 90.0));
        assert!(symmetric_error(&turned(90.0), &g, 4).to_degrees() < 1e-6);
        // A tilt of 20° about the object's x axis after a half turn: raw
        // 180 (tr = −1), order 2 and continuous leave the tilt, 20.
        let p = g * rot_z(std::f64::consts::PI) * rx(deg(20.0));
        assert!(close(symmetric_error(&p, &g, 1), 180.0));
        assert!(close(symmetric_error(&p, &g, 2), 20.0));
        assert!(close(symmetric_error(&p, &g, 0), 20.0));
    }

    #[test]
    fn half_turns_by_hand() {
        let g = r_gt();
        let rx = crate::camera::rotation::rot_x;
        let turned = |a: f64| g * rot_z(deg(a));
        // 160° about the up axis: 160 off, its half turn 20 off.
        assert!(is_half_turn(&turned(160.0), &g, 1));
        assert!(is_half_turn(&turned(180.0), &g, 1));
        // 140° off is no flip, nor is a pose whose half turn is also far:
        // a half turn then 40° about x is 180° off, and so is its half turn
        // (Rz(π)·Rx(40°)·Rz(π) = Rx(−40°), 40° off).
        assert!(!is_half_turn(&turned(140.0), &g, 1));
        let h = std::f64::consts::PI;
        assert!(!is_half_turn(&(g * rot_z(h) * rx(deg(40.0))), &g, 1));
        assert!(is_half_turn(&(g * rot_z(h) * rx(deg(20.0))), &g, 1));
        // A model of order 2 looks the same half turned: never a flip.
        assert!(!is_half_turn(&turned(180.0), &g, 2));
        assert!(!is_half_turn(&turned(180.0), &g, 0));
        // The tally counts them per category and over all crops.
        let mut e = Errors::default();
        let s = |a: f64| Some(Scored::of(&turned(a), &g, 1));
        e.push("car", s(175.0));
        e.push("car", s(5.0));
        e.push("car", None);
        e.push("sofa", s(180.0));
        let (per, crops) = e.half_turn_shares();
        assert!((per["car"] - 1.0 / 3.0).abs() < 1e-12);
        assert_eq!(per["sofa"], 1.0);
        assert!((per["mean"] - (1.0 / 3.0 + 1.0) / 2.0).abs() < 1e-12);
        assert_eq!(crops, 0.5);
    }

    #[test]
    fn continuous_closed_form_matches_a_sweep() {
        let mut rng = Rng::new(7);
        for _ in 0..50 {
            let a = crate::camera::rotation::random_rotation(&mut rng);
            let b = crate::camera::rotation::random_rotation(&mut rng);
            let closed = symmetric_error(&a, &b, 0);
            let sweep = (0..36_000)
                .map(|k| geodesic(&a, &(b * rot_z(deg(k as f64 / 100.0)))))
                .fold(f64::INFINITY, f64::min);
            // A 0.01° step lands within 0.005° of the optimum; the angle
            // moves at most as fast as φ.
            assert!(closed <= sweep + 1e-12, "{closed} {sweep}");
            assert!(sweep - closed < deg(0.005), "{closed} {sweep}");
            assert!(closed <= symmetric_error(&a, &b, 4) + 1e-12);
            assert!(symmetric_error(&a, &b, 4) <= symmetric_error(&a, &b, 2));
            assert!(symmetric_error(&a, &b, 2) <= geodesic(&a, &b));
        }
    }

    #[test]
    fn crop_weighted_means_by_hand() {
        // a: 3 crops (errors 10, 20, 50: median 20, 2/3 under 30°),
        // b: 1 crop (40: median 40, none under 30°).
        let mut per = BTreeMap::new();
        per.insert("a".to_string(), vec![10.0, 20.0, 50.0]);
        per.insert("b".to_string(), vec![40.0]);
        let m = with_mean(per);
        assert_eq!(m["mean"].med_err_deg, 30.0);
        assert!((m["mean"].acc_pi_6 - 1.0 / 3.0).abs() < 1e-12);
        let c = crop_mean(&m);
        assert_eq!(c.n, 4);
        assert!((c.med_err_deg - (3.0 * 20.0 + 40.0) / 4.0).abs() < 1e-12);
        assert!((c.acc_pi_6 - 0.5).abs() < 1e-12, "pooled: 2 of 4");

        // The report: Top-1 pooled over crops, chance weighted by crops.
        let tally = || {
            let mut t = Tally::default();
            let g = Matrix3::identity();
            for (cat, n) in [("a", 3), ("b", 1)] {
                for _ in 0..n {
                    t.specific.push(cat, Some(Scored::of(&g, &g, 1)));
                    t.agnostic.push(cat, None);
                }
            }
            let hits = t.hits.entry(Setup::Off).or_default();
            hits.insert("a".into(), (3, 3));
            hits.insert("b".into(), (0, 1));
            t.queries = 4;
            t
        };
        let models = BTreeMap::from([("a".to_string(), 2), ("b".to_string(), 4)]);
        let r = tally().report(1, false, false, models);
        assert_eq!(r.top1["Off"]["mean"], 0.5);
        assert_eq!(r.mean_crops.top1["Off"], 0.75);
        assert_eq!(r.chance_top1["a"], 0.5);
        assert_eq!(r.chance_top1["mean"], 0.375);
        assert!((r.mean_crops.chance_top1 - (3.0 * 0.5 + 0.25) / 4.0).abs() < 1e-12);
        assert_eq!(r.mean_crops.pose_specific.med_err_deg, 0.0);
        assert_eq!(r.mean_crops.pose_agnostic_sym.med_err_deg, 180.0);
        assert_eq!(r.models_per_category["b"], 4);
        let text = markdown(&r);
        assert!(text.contains("| test models | 2 | 4 |"), "{text}");
        assert!(
            text.contains("| Off | 1.00 | 0.00 | 0.75 | 0.50 |"),
            "{text}"
        );
        // Every category has 2+ models: no separate multi-model mean.
        assert!(!text.contains("at least 2 test models"), "{text}");
        // One model in "b": the multi-model mean is "a"'s alone.
        let models = BTreeMap::from([("a".to_string(), 2), ("b".to_string(), 1)]);
        let r1 = tally().report(1, false, false, models);
        assert!(
            markdown(&r1).contains(
                "Top-1 mean over the 1 categories with at least 2 test models (a): \
                 chance 0.50, Off 1.00."
            ),
            "{}",
            markdown(&r1)
        );
        // A category whose models are all gone from the index has no chance
        // figure (not 1.0), and the means leave it out.
        let models = BTreeMap::from([("a".to_string(), 2), ("b".to_string(), 0)]);
        let r0 = tally().report(1, false, false, models);
        assert!(!r0.chance_top1.contains_key("b"), "{:?}", r0.chance_top1);
        assert_eq!(r0.chance_top1["mean"], 0.5);
        assert!((r0.mean_crops.chance_top1 - 0.5).abs() < 1e-12);
        assert!(
            markdown(&r0).contains("| Top-1 by chance | 0.50 | - |"),
            "{}",
            markdown(&r0)
        );
        assert!(
            text.contains("| category-specific, symmetry-aware |")
                && text.contains("mean (crops): weighted by crops"),
            "{text}"
        );
    }
}
