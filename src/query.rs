//! `query`: a crop in; its pose, the grid viewpoints nearest that pose, and
//! the top-k models of the index searched in those viewpoints' shards
//! (the paper's *Off* setting: offline renders, predicted pose). With a
//! [`Reranker`] the best `rerank` of those are rendered again under the exact
//! predicted pose and reordered (the *Pred* setting, `crate::rerank`).

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use nalgebra::Matrix3;

use crate::camera::GridLookup;
use crate::index::{search_viewpoints, Index, Method, ModelHit, SearchError};
use crate::pose::estimate::{PoseError, PoseEstimate, PoseNet};
use crate::pose::pnp::Intrinsics;
use crate::render::RgbImage;
use crate::rerank::{RerankError, Reranked, Reranker};
use crate::silhouette::Bits;
use crate::verify::{self, Refined, Verified, VerifyOptions};

/// Why a query failed.
#[derive(Debug, thiserror::Error)]
pub enum QueryError {
    #[error(transparent)]
    Pose(#[from] PoseError),
    #[error(transparent)]
    Search(#[from] SearchError),
    #[error(transparent)]
    Rerank(#[from] RerankError),
    #[error(transparent)]
    NotPaired(#[from] Box<NotPaired>),
    #[error("{0}")]
    Mismatch(String),
    /// Verification asked of an index without silhouettes.
    #[error("{} has no silhouettes (built before them or without them): rebuild it to verify", index.display())]
    NoSilhouettes { index: PathBuf },
    /// Verification (or with `refine`, refinement) asked of a pose network
    /// without a mask output, or a crop where it saw no object.
    #[error("{} has no mask output (or saw no object): {} needs a pose network with one", model.display(), if *refine { "refinement" } else { "verification" })]
    NoMask { model: PathBuf, refine: bool },
    /// Refinement asked without a re-ranker.
    #[error("refinement renders online: it needs the depth network's re-ranker")]
    NoReranker,
}

/// An index embedded by another depth network than the pose network's
/// partner: the crop's descriptors and the index's live in different spaces,
/// and every retrieval would be noise.
#[derive(Debug)]
pub struct NotPaired {
    pub index: PathBuf,
    pub name: String,
    pub found: String,
    pub partner: PathBuf,
    /// The pose card that pairs them; `None` for an older card without
    /// `paired_depth`, whose partner [`pair_old_card`] took.
    pub card: Option<PathBuf>,
    pub want: String,
}

impl NotPaired {
    /// The message up to "not comparable." (what to do follows it).
    pub fn what(&self) -> String {
        let paired = match &self.card {
            Some(card) => format!("paired in {}, {}", card.display(), self.want),
            None => self.want.clone(),
        };
        format!(
            "{} was embedded by another depth network ({}, {}) than the pose network's partner {} ({paired}): their descriptors are not comparable.",
            self.index.display(),
            self.name,
            self.found,
            self.partner.display()
        )
    }
}

impl std::fmt::Display for NotPaired {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} Rebuild the index with the partner, or query it with the networks it was built with",
            self.what()
        )
    }
}

impl std::error::Error for NotPaired {}

/// Refuses `index` unless the depth network that embedded it is the pose
/// network's partner: the one the pose card pairs with `net`
/// (`paired_depth`, the checksum `build-index` records), or for a card
/// without it (older exports) the one [`pair_old_card`] took. An older card
/// not paired that way passes.
pub fn check_pairing(net: &PoseNet, index: &Index) -> Result<(), Box<NotPaired>> {
    let e = &index.manifest.params.embedding;
    let (partner, card, want) = match (&net.card.paired_depth, &net.old_card_partner) {
        (Some(p), _) => (
            net.model.path().with_file_name(&p.file),
            Some(crate::embed::card::ModelCard::path_for(net.model.path())),
            &p.checksum,
        ),
        (None, Some((path, checksum))) => (path.clone(), None, checksum),
        (None, None) => return Ok(()),
    };
    if *want == e.checksum {
        return Ok(());
    }
    Err(Box::new(NotPaired {
        index: index.dir.clone(),
        name: e.name.clone(),
        found: e.checksum.clone(),
        partner,
        card,
        want: want.clone(),
    }))
}

/// Why a pose network could not be paired with an index.
#[derive(Debug, thiserror::Error)]
pub enum PairingError {
    #[error(transparent)]
    NotPaired(#[from] Box<NotPaired>),
    #[error(transparent)]
    Embed(#[from] crate::embed::EmbedError),
}

/// Pairs an older pose card (without `paired_depth`) with `depth`, the depth
/// network its caller names, and checks `index` against the pair
/// ([`check_pairing`]; later queries with `net` refuse the same). Where
/// `depth` is missing only a warning is logged and nothing is checked. A
/// card with `paired_depth` is checked against its own partner alone.
pub fn pair_old_card(net: &mut PoseNet, index: &Index, depth: &Path) -> Result<(), PairingError> {
    if net.card.paired_depth.is_none() {
        if !depth.is_file() {
            log::warn!(
                "no depth network at {} and no paired_depth in the pose card: cannot check that {} was embedded by the pose network's partner",
                depth.display(),
                index.dir.display()
            );
        } else {
            let checksum = crate::embed::file_checksum(depth)?;
            net.old_card_partner = Some((depth.to_path_buf(), checksum));
        }
    }
    Ok(check_pairing(net, index)?)
}

/// How to search.
#[derive(Clone, Debug)]
pub struct QueryOptions {
    pub k: usize,
    /// How many nearest grid viewpoints to search (merged per model).
    pub viewpoints: usize,
    pub method: Method,
    /// Restrict retrieval (and the pose head) to this category.
    pub category: Option<String>,
    /// The source image's camera (focal length and principal point, pixels).
    pub intrinsics: Intrinsics,
    /// Re-render and reorder this many of the best offline candidates
    /// (needs a [`Reranker`]; 0 = off).
    pub rerank: usize,
    /// Re-score candidates by silhouette (`verify.candidates` = 0: off; needs a
    /// pose network with a mask output and an index with silhouettes).
    pub verify: VerifyOptions,
    /// Refine the pose with the top model's silhouettes (needs a [`Reranker`]
    /// for the online renders, and the mask).
    pub refine: bool,
    /// How to refine (spans, prior, models; the minimum IoU gain).
    pub refine_with: verify::RefineOptions,
}

/// One retrieved model.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Retrieved {
    pub rank: usize,
    pub model_id: String,
    pub category: String,
    pub source_path: String,
    pub distance: f32,
    /// Grid viewpoint where the model matched best offline.
    pub viewpoint: u32,
    /// Distance of the online render under the predicted pose (with `rerank`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rerank_distance: Option<f32>,
    /// Best silhouette IoU with the predicted mask and its score (with `verify`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub iou: Option<f32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub verify_score: Option<f32>,
}

/// Milliseconds per stage.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct Timings {
    /// Crop, pose network and PnP.
    pub pose_ms: f64,
    /// Of which crop + network, and PnP.
    pub network_ms: f64,
    pub pnp_ms: f64,
    pub lookup_ms: f64,
    pub search_ms: f64,
    /// Online renders + depth network of the re-ranked candidates.
    pub rerank_ms: f64,
    /// Silhouette verification of the candidates.
    pub verify_ms: f64,
    /// Pose refinement (grid silhouettes + online renders).
    pub refine_ms: f64,
    pub total_ms: f64,
}

/// The answer to one query.
#[derive(Clone, Debug, serde::Serialize)]
pub struct QueryResult {
    pub estimate: PoseEstimate,
    /// (viewpoint, geodesic distance in degrees) searched, nearest first.
    pub viewpoints: Vec<(u32, f64)>,
    pub results: Vec<Retrieved>,
    /// The pose refined against the top model (with `refine`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub refined: Option<Refined>,
    /// Set pixels of the predicted silhouette (of 32×32 after framing), when
    /// the network has a mask output.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mask_area: Option<u32>,
    pub timings: Timings,
}

/// The rows of `category` in `index` (`None`: every row), refusing a
/// category the index lacks.
pub fn category_range(
    index: &Index,
    category: Option<&str>,
) -> Result<Option<(u64, u64)>, QueryError> {
    let Some(c) = category else { return Ok(None) };
    index.category_range(c).map(Some).ok_or_else(|| {
        QueryError::Mismatch(format!(
            "{}: no category {c:?} in this index (it has: {})",
            index.dir.display(),
            index
                .categories()
                .iter()
                .map(|c| c.name.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        ))
    })
}

/// Refuses a descriptor of another length than the index's vectors.
fn check_descriptor(index: &Index, estimate: &PoseEstimate) -> Result<(), QueryError> {
    let dim = index.manifest.params.dim as usize;
    if estimate.descriptor.len() != dim {
        return Err(QueryError::Mismatch(format!(
            "the pose network's descriptor has {} values, the index {} holds {dim}: build the index with the matching depth network",
            estimate.descriptor.len(),
            index.dir.display()
        )));
    }
    Ok(())
}

/// How many candidates to verify: `opts.verify.candidates`, refused when the
/// index has no silhouettes or the network gave no mask.
fn verify_count(
    index: &Index,
    net: &PoseNet,
    mask: Option<&Bits>,
    opts: &QueryOptions,
) -> Result<usize, QueryError> {
    if opts.verify.candidates == 0 {
        return Ok(0);
    }
    if !index.has_silhouettes() {
        return Err(QueryError::NoSilhouettes {
            index: index.dir.clone(),
        });
    }
    if mask.is_none() {
        return Err(QueryError::NoMask {
            model: net.model.path().to_path_buf(),
            refine: false,
        });
    }
    Ok(opts.verify.candidates)
}

/// Re-scores the best `n` of `hits` by the IoU of `mask` with their
/// silhouettes in the grid views around `r_around` (an apparent rotation,
/// [`verify::apparent`]), moving them in their new order to the front.
/// Returns the scores, best first; none when the index has no silhouettes.
pub fn verify_hits(
    index: &Index,
    hits: &mut Vec<ModelHit>,
    n: usize,
    mask: &Bits,
    r_around: &Matrix3<f64>,
    opts: &VerifyOptions,
) -> Result<Vec<Verified>, SearchError> {
    if !index.has_silhouettes() {
        return Ok(Vec::new());
    }
    let n = n.min(hits.len());
    let grid = &index.manifest.params.grid;
    let near = verify::neighbourhood(
        grid,
        r_around,
        opts.azimuth_span_deg,
        opts.elevation_span_deg,
    );
    let views = verify::with_prior(grid, r_around, &near, opts.prior_per_deg);
    let verified = verify::verify(index, &hits[..n], mask, &views, opts.weight)?;
    // Row → hit once: looking each verified row up in the list would be
    // quadratic in N (a million comparisons at N = 1,000).
    let by_row: HashMap<u64, ModelHit> = hits[..n].iter().map(|h| (h.row, *h)).collect();
    let head: Vec<ModelHit> = verified
        .iter()
        .filter_map(|x| by_row.get(&x.row).copied())
        .collect();
    hits.splice(..n, head);
    Ok(verified)
}

/// Verification again, around the refined rotation `r_refined` of
/// `estimate`: the descriptor searched at the grid viewpoints nearest it
/// (`viewpoints` of them, best `n_search` candidates, within `range`), then
/// the best `n_verify` of them re-scored by silhouette over the views within
/// `refine.reverify_azimuth_deg` of it. A pose the silhouettes have corrected
/// picks better views and better descriptor distances than the network's.
/// It runs whether or not refinement moved the pose (as measured: then it is
/// the first verification with the narrower span).
#[allow(clippy::too_many_arguments)]
pub fn reverify(
    index: &Index,
    lookup: &GridLookup,
    estimate: &PoseEstimate,
    r_refined: &Matrix3<f64>,
    mask: &Bits,
    n_search: usize,
    n_verify: usize,
    viewpoints: usize,
    method: Method,
    range: Option<(u64, u64)>,
    opts: &VerifyOptions,
    refine: &verify::RefineOptions,
) -> Result<(Vec<ModelHit>, Vec<Verified>), SearchError> {
    let vps: Vec<u32> = lookup
        .nearest(r_refined, viewpoints.max(1))
        .iter()
        .map(|&(v, _)| v as u32)
        .collect();
    let mut hits = search_viewpoints(index, &estimate.descriptor, &vps, n_search, method, range)?;
    let r_app = verify::apparent(&estimate.pose.translation) * r_refined;
    let around = VerifyOptions {
        azimuth_span_deg: refine.reverify_azimuth_deg,
        ..*opts
    };
    let verified = verify_hits(index, &mut hits, n_verify, mask, &r_app, &around)?;
    Ok((hits, verified))
}

/// Renders the best `n` of `hits` again under the predicted pose and moves
/// them, reordered by the online distance, to the front.
pub fn rerank_hits(
    reranker: &Reranker,
    index: &Index,
    hits: &mut Vec<ModelHit>,
    n: usize,
    estimate: &PoseEstimate,
) -> Result<Vec<Reranked>, RerankError> {
    let n = n.min(hits.len());
    let rows: Vec<u64> = hits[..n].iter().map(|h| h.row).collect();
    let ranked = reranker.rank(index, &rows, estimate)?;
    let by_row: HashMap<u64, ModelHit> = hits[..n].iter().map(|h| (h.row, *h)).collect();
    let head: Vec<ModelHit> = ranked
        .iter()
        .filter_map(|x| by_row.get(&x.row).copied())
        .collect();
    hits.splice(..n, head);
    Ok(ranked)
}

/// The pose refined against the top models' silhouettes, when asked.
fn refine_top(
    index: &Index,
    net: &PoseNet,
    opts: &QueryOptions,
    reranker: Option<&Reranker>,
    evidence: Option<verify::Evidence>,
    estimate: &PoseEstimate,
    top: &[ModelHit],
) -> Result<Option<Refined>, QueryError> {
    if !opts.refine {
        return Ok(None);
    }
    let Some(r) = reranker else {
        return Err(QueryError::NoReranker);
    };
    let Some(ev) = evidence else {
        return Err(QueryError::NoMask {
            model: net.model.path().to_path_buf(),
            refine: true,
        });
    };
    let rows: Vec<u64> = top.iter().map(|h| h.row).collect();
    // No candidates: `refine_any` refines none and answers None.
    Ok(verify::refine_any(
        index,
        r,
        &rows,
        &ev,
        &estimate.pose,
        &opts.refine_with,
    )?)
}

/// The hits as answers, with their models' records and the scores of the
/// later stages.
fn retrieved(
    index: &Index,
    hits: &[ModelHit],
    online: &[Reranked],
    verified: &[Verified],
) -> Result<Vec<Retrieved>, SearchError> {
    let mut results = Vec::with_capacity(hits.len());
    for (rank, h) in hits.iter().enumerate() {
        let m = index.model(h.row)?;
        let category = index
            .categories()
            .get(m.category as usize)
            .map(|c| c.name.clone())
            .unwrap_or_default();
        let v = verified.iter().find(|x| x.row == h.row);
        results.push(Retrieved {
            rank: rank + 1,
            model_id: m.id.to_string(),
            category,
            source_path: m.source_path.to_string(),
            distance: h.distance,
            viewpoint: h.viewpoint,
            rerank_distance: online.iter().find(|x| x.row == h.row).map(|x| x.distance),
            iou: v.map(|x| x.iou),
            verify_score: v.map(|x| x.score),
        });
    }
    Ok(results)
}

/// Runs one query against an open index: pose (crop, network, PnP), the grid
/// viewpoints nearest it, their shards searched, then the optional stages
/// (silhouette verification, online re-ranking, refinement) in that order.
/// `eval` runs the same stages ([`category_range`] aside: it scores every
/// category it meets), so its figures are this function's.
pub fn query(
    index: &Index,
    lookup: &GridLookup,
    net: &PoseNet,
    image: &RgbImage,
    box_px: [f64; 4],
    opts: &QueryOptions,
    reranker: Option<&Reranker>,
) -> Result<QueryResult, QueryError> {
    let t0 = Instant::now();
    check_pairing(net, index)?;
    let range = category_range(index, opts.category.as_deref())?;
    let head = net.head_of(opts.category.as_deref())?;
    let mask_used = opts.verify.candidates > 0 || opts.refine;
    let mask_opts = if mask_used {
        opts.verify.mask
    } else {
        Default::default()
    };
    let inference = net.infer_with(image, box_px, mask_opts)?;
    let t_net = Instant::now();
    let estimate = inference.solve(head, opts.category.as_deref(), &opts.intrinsics)?;
    let t1 = Instant::now();
    check_descriptor(index, &estimate)?;
    let near = lookup.nearest(&estimate.pose.rotation, opts.viewpoints.max(1));
    let vps: Vec<u32> = near.iter().map(|&(v, _)| v as u32).collect();
    let t2 = Instant::now();
    let n_rerank = if reranker.is_some() { opts.rerank } else { 0 };
    let mask = estimate.silhouette();
    let n_verify = verify_count(index, net, mask.as_ref(), opts)?;
    let n_refine = if opts.refine {
        opts.refine_with.models
    } else {
        0
    };
    let wanted = opts.k.max(n_rerank).max(n_verify).max(n_refine);
    let mut hits = search_viewpoints(
        index,
        &estimate.descriptor,
        &vps,
        wanted,
        opts.method,
        range,
    )?;
    let t3 = Instant::now();
    let verified = match (&mask, n_verify) {
        (Some(m), 1..) => {
            let r_app = verify::apparent(&estimate.pose.translation) * estimate.pose.rotation;
            verify_hits(index, &mut hits, n_verify, m, &r_app, &opts.verify)?
        }
        _ => Vec::new(),
    };
    let t_verify = Instant::now();
    let rerank = |hits: &mut Vec<ModelHit>| match (reranker, n_rerank) {
        (Some(r), 1..) => rerank_hits(r, index, hits, n_rerank, &estimate),
        _ => Ok(Vec::new()),
    };
    // Re-verification replaces the hits with a new search: re-ranking then
    // runs once, after it (and refinement starts from the verified order).
    let reverifies = opts.refine && opts.refine_with.reverify && n_verify > 0;
    let online = if reverifies {
        Vec::new()
    } else {
        rerank(&mut hits)?
    };
    let t4 = Instant::now();
    let evidence = mask.as_ref().map(|m| verify::Evidence {
        mask: m,
        descriptor: Some(&estimate.descriptor),
    });
    let refined = refine_top(index, net, opts, reranker, evidence, &estimate, &hits)?;
    // With verification, the candidates are verified again around the refined
    // pose (a new search there), then re-ranked when asked.
    let (verified, online) = match (&mask, &refined) {
        (Some(m), Some(f)) if reverifies => {
            let (h, v) = reverify(
                index,
                lookup,
                &estimate,
                &f.rotation,
                m,
                wanted,
                n_verify,
                opts.viewpoints,
                opts.method,
                range,
                &opts.verify,
                &opts.refine_with,
            )?;
            hits = h;
            (v, rerank(&mut hits)?)
        }
        _ => (verified, online),
    };
    hits.truncate(opts.k);
    let t5 = Instant::now();
    let results = retrieved(index, &hits, &online, &verified)?;
    let ms = |a: Instant, b: Instant| (b - a).as_secs_f64() * 1e3;
    Ok(QueryResult {
        estimate,
        viewpoints: near
            .iter()
            .map(|&(v, d)| (v as u32, d.to_degrees()))
            .collect(),
        results,
        refined,
        mask_area: mask.as_ref().map(crate::silhouette::area),
        timings: Timings {
            pose_ms: ms(t0, t1),
            network_ms: ms(t0, t_net),
            pnp_ms: ms(t_net, t1),
            lookup_ms: ms(t1, t2),
            search_ms: ms(t2, t3),
            verify_ms: ms(t3, t_verify),
            rerank_ms: ms(t_verify, t4),
            refine_ms: ms(t4, t5),
            total_ms: ms(t0, t5),
        },
    })
}
