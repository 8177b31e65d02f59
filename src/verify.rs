//! Render and compare: the pose network's predicted silhouette against the
//! index's per-view silhouettes (`silhouettes.vdx`), to re-score retrieval
//! candidates (`query --verify N`, eval's *Off+Sil*) and to refine the pose
//! with the retrieved model (`query --refine`, eval's *refined* row).
//!
//! ```text
//!  crop ─► pose net ─► mask logits ─► tight-square bits ─┐
//!                 └─► R, t ─► apparent viewpoint ─► grid views around it
//!                                                        │ popcount IoU
//!  candidates (descriptor search, best N) ─► best IoU per model over those views
//!        score = IoU − weight · (distance / best distance − 1) ─► reordered
//!
//!  refine (RefineOptions): the top models' best grid view over every azimuth,
//!          ±10° elevation, scored by IoU less 0.0005 per degree from the
//!          network's pose, then online renders around it (coarse 3°, then
//!          fine 1.5° and ±3° in-plane); --reverify verifies again around it
//! ```
//!
//! The index renders every view with the object on the optical axis; a crop's
//! object is usually off it, which turns its silhouette by the angle between
//! the optical axis and the ray to the object. Both steps compare in the
//! *apparent* frame (that ray turned onto the axis) and turn the refined
//! rotation back.

use nalgebra::{Matrix3, Rotation3, Unit, Vector3};
use rayon::prelude::*;

use crate::camera::grid::GridSpec;
use crate::camera::{pascal, Pose, Viewpoint};
use crate::index::{Index, IndexError, ModelHit};
use crate::render::framing::frame_pose;
use crate::render::Renderer;
use crate::rerank::{RerankError, Reranker};
use crate::silhouette::{self, Bits};

/// How candidates are verified.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VerifyOptions {
    /// Re-score the best this many candidates of the descriptor search (0 = off).
    pub candidates: usize,
    /// Weight of the descriptor distance against the IoU (0 = IoU alone).
    pub weight: f32,
    /// Grid views within this azimuth of the predicted pose (180 = all).
    pub azimuth_span_deg: f64,
    /// … and within this elevation.
    pub elevation_span_deg: f64,
    /// IoU taken off a view per degree it lies from the predicted pose, so
    /// that of two equal silhouettes the view near the network's pose wins.
    pub prior_per_deg: f32,
    /// How the mask is made where verification or refinement uses it. The
    /// mirror image is off by default: the mask's IoU rises on every set, and
    /// verification and refinement gained on the real validation crops, but
    /// on the real test crops both lost (README, *Render and compare*).
    pub mask: crate::pose::mask::MaskOptions,
}

impl Default for VerifyOptions {
    /// Chosen on validation crops (README, *Render and compare*).
    fn default() -> Self {
        VerifyOptions {
            candidates: 0,
            weight: 0.05,
            azimuth_span_deg: 180.0,
            elevation_span_deg: 10.0,
            prior_per_deg: 0.0,
            mask: crate::pose::mask::MaskOptions {
                mirror: false,
                colour_weight: 1.0,
                cut_weight: 0.0,
                cut_iterations: 2,
            },
        }
    }
}

/// One candidate after verification.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Verified {
    pub row: u64,
    pub distance: f32,
    /// Best silhouette IoU over the views searched.
    pub iou: f32,
    /// The grid viewpoint of that IoU.
    pub viewpoint: u32,
    pub score: f32,
}

/// The rotation that turns the ray to `t` onto the optical axis (+z): a
/// centred render under `apparent(t) · R` looks like the object at `t` under `R`.
pub fn apparent(t: &Vector3<f64>) -> Matrix3<f64> {
    let z = Vector3::z();
    match Unit::try_new(*t, 1e-12) {
        Some(d) if d.z > 0.0 => Rotation3::rotation_between(&d, &z)
            .map(|r| *r.matrix())
            .unwrap_or_else(Matrix3::identity),
        _ => Matrix3::identity(),
    }
}

fn wrap_deg(a: f64) -> f64 {
    (a + 180.0).rem_euclid(360.0) - 180.0
}

/// Grid viewpoints around the (apparent) rotation `r_cv`: the nearest
/// elevation ring of the grid and the rings within `el_span` of it, the
/// nearest azimuth and those within `az_span` of the pose's, at the grid's
/// in-plane angle nearest the pose's. A pose outside the grid's elevations
/// still gets the nearest ring; spans of 0 give the one nearest view.
pub fn neighbourhood(grid: &GridSpec, r_cv: &Matrix3<f64>, az_span: f64, el_span: f64) -> Vec<u32> {
    let v = pascal::viewpoint_from_opencv_rotation(r_cv, grid.distance);
    let (az, el, th) = (
        v.azimuth.to_degrees(),
        v.elevation.to_degrees(),
        v.theta.to_degrees(),
    );
    let nearest = |pick: &dyn Fn(&Viewpoint) -> f64, d: &dyn Fn(f64) -> f64| -> f64 {
        (0..grid.len())
            .map(|i| pick(&grid.viewpoint(i)))
            .min_by(|a, b| d(*a).total_cmp(&d(*b)))
            .unwrap_or(0.0)
    };
    let ring = nearest(&|g| g.elevation.to_degrees(), &|e| (e - el).abs());
    let theta = nearest(&|g| g.theta.to_degrees(), &|t| wrap_deg(t - th).abs());
    let col = nearest(&|g| g.azimuth.to_degrees(), &|a| wrap_deg(a - az).abs());
    let mut out = Vec::new();
    for i in 0..grid.len() {
        let g = grid.viewpoint(i);
        if (g.theta.to_degrees() - theta).abs() > 1e-6 {
            continue;
        }
        let (ga, ge) = (g.azimuth.to_degrees(), g.elevation.to_degrees());
        let az_ok = wrap_deg(ga - az).abs() <= az_span + 1e-6 || wrap_deg(ga - col).abs() < 1e-6;
        if az_ok && (ge - ring).abs() <= el_span + 1e-6 {
            out.push(i as u32);
        }
    }
    out
}

/// A grid view to compare with, and the IoU its distance from the pose costs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct View {
    pub id: u32,
    pub penalty: f32,
}

/// `views` with the penalty of `prior_per_deg` per degree between each
/// view's rotation and `r_cv` (an apparent rotation).
pub fn with_prior(
    grid: &GridSpec,
    r_cv: &Matrix3<f64>,
    views: &[u32],
    prior_per_deg: f32,
) -> Vec<View> {
    views
        .iter()
        .map(|&id| View {
            id,
            penalty: if prior_per_deg == 0.0 {
                0.0
            } else {
                let g = pascal::opencv_rotation(&grid.viewpoint(id as usize));
                prior_per_deg * crate::camera::geodesic(&g, r_cv).to_degrees() as f32
            },
        })
        .collect()
}

/// The IoU of `mask` with view `v` of a stored silhouette row (`bytes`:
/// every view's 128 bytes); `None` past its end.
#[inline]
fn view_iou(bytes: &[u8], mask: &Bits, v: u32) -> Option<f32> {
    let s = v as usize * silhouette::BYTES;
    let b = bytes.get(s..s + silhouette::BYTES)?;
    Some(silhouette::iou_bytes(mask, b))
}

/// The view of `row` whose IoU with `mask` less its penalty is best:
/// (IoU, view, IoU less penalty).
pub fn best_view(
    index: &Index,
    row: u64,
    mask: &Bits,
    views: &[View],
) -> Result<(f32, u32, f32), IndexError> {
    let bytes = index.silhouette_row(row)?;
    let mut best = (0.0f32, views.first().map_or(0, |v| v.id), f32::NEG_INFINITY);
    for v in views {
        let Some(iou) = view_iou(bytes, mask, v.id) else {
            continue;
        };
        if iou - v.penalty > best.2 {
            best = (iou, v.id, iou - v.penalty);
        }
    }
    // A row without a readable view ranks below every real fit, penalised or not.
    let fit = if best.2.is_finite() { best.2 } else { f32::MIN };
    Ok((best.0, best.1, fit))
}

/// IoUs per [`verify`] call from which the candidates are split over threads.
const PARALLEL_IOUS: usize = 16 * 1024;

/// Re-scores `hits` (nearest first) by silhouette; best score first.
pub fn verify(
    index: &Index,
    hits: &[ModelHit],
    mask: &Bits,
    views: &[View],
    weight: f32,
) -> Result<Vec<Verified>, IndexError> {
    let d0 = hits
        .iter()
        .map(|h| h.distance)
        .fold(f32::INFINITY, f32::min)
        .max(1e-6);
    let one = |h: &ModelHit| -> Result<Verified, IndexError> {
        let (iou, viewpoint, fit) = best_view(index, h.row, mask, views)?;
        Ok(Verified {
            row: h.row,
            distance: h.distance,
            iou,
            viewpoint,
            score: fit - weight * (h.distance / d0 - 1.0),
        })
    };
    // Each candidate costs views × 15 ns; from 16k IoUs (about 150 candidates
    // of 108 views) the work outweighs handing it to the pool (2 ms → 1.1 ms
    // at 1,000 candidates).
    let mut out = if hits.len() * views.len() >= PARALLEL_IOUS {
        hits.par_iter()
            .with_min_len(64)
            .map(one)
            .collect::<Result<Vec<_>, _>>()?
    } else {
        hits.iter().map(one).collect::<Result<Vec<_>, _>>()?
    };
    out.sort_by(|a, b| {
        b.score
            .total_cmp(&a.score)
            .then(a.distance.total_cmp(&b.distance))
            .then(a.row.cmp(&b.row))
    });
    Ok(out)
}

/// How a pose is refined against a model's silhouettes.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct RefineOptions {
    /// IoU gain over the network's own pose that refinement needs to move it
    /// (a noisy mask should not move a good pose).
    pub min_gain: f32,
    /// Stored grid views within this azimuth of the network's pose …
    pub azimuth_span_deg: f64,
    /// … and within this elevation of its nearest ring.
    pub elevation_span_deg: f64,
    /// IoU taken off a view per degree it lies from the network's pose (0: the
    /// silhouettes alone decide within the spans).
    pub prior_per_deg: f32,
    /// Refine against the best this many verified candidates and keep the
    /// best-scoring result (similar models give similar silhouettes, so a
    /// wrong top-1 can still give the right pose).
    pub models: usize,
    /// With verification: verify the candidates again around the refined
    /// pose (eval's *Ref+Sil*). Off by default: its validation gain (+0.02)
    /// was within the noise and the test sets did not confirm it (README).
    pub reverify: bool,
    /// … over the views within this azimuth of the refined pose.
    pub reverify_azimuth_deg: f64,
    /// Weight of the crop's descriptor distance to the model's stored view
    /// against the IoU when picking the grid view (0 = silhouettes alone).
    /// A silhouette cannot tell a front from a back view of a left-right
    /// symmetric object; the depth descriptor sees relief, but it is not
    /// trained to tell one model's views apart, and on the validation crops
    /// it did not gain beyond noise (README), so it is off by default.
    pub descriptor_weight: f32,
}

/// What refinement compares a model with: the crop's silhouette, and
/// optionally its descriptor (`RefineOptions::descriptor_weight`).
#[derive(Clone, Copy, Debug)]
pub struct Evidence<'a> {
    pub mask: &'a Bits,
    pub descriptor: Option<&'a [f32]>,
}

impl<'a> Evidence<'a> {
    /// The silhouette alone.
    pub fn mask(mask: &'a Bits) -> Self {
        Evidence {
            mask,
            descriptor: None,
        }
    }
}

impl Default for RefineOptions {
    /// Chosen on validation crops (README, *Render and compare*).
    fn default() -> Self {
        RefineOptions {
            min_gain: 0.05,
            azimuth_span_deg: 180.0,
            elevation_span_deg: 10.0,
            prior_per_deg: 0.0005,
            models: 1,
            reverify: false,
            reverify_azimuth_deg: 40.0,
            descriptor_weight: 0.0,
        }
    }
}

impl RefineOptions {
    /// Checks the ranges; the message names the flags.
    pub fn check(&self) -> Result<(), String> {
        let ok = (0.0..=1.0).contains(&self.min_gain)
            && (0.0..=180.0).contains(&self.azimuth_span_deg)
            && (0.0..=180.0).contains(&self.elevation_span_deg)
            && (0.0..=1.0).contains(&self.prior_per_deg)
            && (1..=64).contains(&self.models)
            && (0.0..=180.0).contains(&self.reverify_azimuth_deg)
            && (0.0..=10.0).contains(&self.descriptor_weight);
        if ok {
            Ok(())
        } else {
            Err("--refine-min-gain must be in [0, 1], --refine-azimuth and --refine-elevation in [0, 180], --refine-prior in [0, 1], --refine-models in [1, 64], --reverify-azimuth in [0, 180], --refine-descriptor in [0, 10]".into())
        }
    }
}

/// A pose refined against one model's silhouettes.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Refined {
    /// Object → camera rotation of the source image (OpenCV convention).
    pub rotation: Matrix3<f64>,
    /// Pascal3D+ azimuth, elevation, in-plane angle of that rotation (degrees).
    pub viewpoint_deg: [f64; 3],
    /// IoU of the refined view with the predicted silhouette.
    pub iou: f32,
    /// IoU of the best grid view, and of the network's own pose.
    pub grid_iou: f32,
    pub predicted_iou: f32,
    /// The refined view's IoU less the prior's penalty (what picks among models).
    pub score: f32,
    /// The model (index row) refined against.
    pub row: u64,
    /// Online renders made.
    pub renders: usize,
    /// Whether the silhouettes moved the pose: the best view beat the
    /// network's own by at least the minimum gain (else `rotation` is the
    /// network's).
    pub moved: bool,
    /// The best stored view's IoU within [`HALF_TURN_WINDOW_DEG`] of azimuth
    /// of the answered pose, and of its half turn about the up axis (the
    /// front–back twin a silhouette can hardly tell from it), among the
    /// views refinement searched; `None` without stored silhouettes or
    /// searched views there (an azimuth span under 150°). Both at the grid's resolution, so
    /// the two compare fairly: where they are close, the front–back choice
    /// rests on little.
    pub pose_grid_iou: Option<f32>,
    pub half_turn_grid_iou: Option<f32>,
    /// Whether the half turn's views fit the mask within
    /// [`FRONT_BACK_MARGIN`] of the pose's own, or better: the pose may be
    /// its front–back twin, R·Rz(π). `None` where either IoU is.
    pub front_back_unsure: Option<bool>,
}

/// IoU margin under which [`Refined::front_back_unsure`] holds. Chosen on
/// real val v2 (README, "How sure the front–back choice is"): it marks 38 %
/// of the crops, and they hold 71 % of the front–back flips.
pub const FRONT_BACK_MARGIN: f32 = 0.02;

/// How far in azimuth (degrees) from the answered pose, and from its half
/// turn, the stored views count for [`Refined::pose_grid_iou`] and
/// [`Refined::half_turn_grid_iou`].
pub const HALF_TURN_WINDOW_DEG: f64 = 30.0;

/// Refines against each of `rows` (best candidate first, at most
/// `opts.models` of them) and keeps the best-scoring result; `None` without rows.
pub fn refine_any(
    index: &Index,
    reranker: &Reranker,
    rows: &[u64],
    evidence: &Evidence,
    pose: &Pose,
    opts: &RefineOptions,
) -> Result<Option<Refined>, RerankError> {
    let mut best: Option<Refined> = None;
    let mut renders = 0;
    for &row in rows.iter().take(opts.models.max(1)) {
        let r = refine(index, reranker, row, evidence, pose, opts)?;
        renders += r.renders;
        if best.as_ref().is_none_or(|b| r.score > b.score) {
            best = Some(r);
        }
    }
    Ok(best.map(|b| Refined { renders, ..b }))
}

/// Refines the rotation of `pose` so that `row`'s silhouette matches `mask`:
/// the best stored grid view within the spans of `opts`, then online renders
/// around it with `reranker`'s renderer and mesh cache. Each view's IoU is
/// lowered by `opts.prior_per_deg` per degree from the network's rotation.
/// The network's rotation stays unless the best view's score beats its own
/// IoU by `opts.min_gain`. With a descriptor and `opts.descriptor_weight`,
/// each grid view's score also loses `weight · (d / d_min − 1)`, `d` the
/// descriptor's distance to the model's stored view and `d_min` the least
/// over the views searched; the network's pose pays its nearest view's.
pub fn refine(
    index: &Index,
    reranker: &Reranker,
    row: u64,
    evidence: &Evidence,
    pose: &Pose,
    opts: &RefineOptions,
) -> Result<Refined, RerankError> {
    let (mask, descriptor) = (evidence.mask, evidence.descriptor);
    let p = &index.manifest.params;
    let grid = p.grid;
    let to_app = apparent(&pose.translation);
    let r_app = to_app * pose.rotation;
    let mesh = reranker.mesh(index, row)?;
    let path = || {
        std::path::PathBuf::from(
            index
                .model(row)
                .map(|m| m.source_path.to_string())
                .unwrap_or_default(),
        )
    };
    let rot = |v: &Viewpoint| pascal::opencv_rotation(v);
    let penalty = |r: &Matrix3<f64>| {
        opts.prior_per_deg * crate::camera::rotation::geodesic(r, &r_app).to_degrees() as f32
    };
    let mut renders = 0usize;
    // One render call per batch of views: the renderer's per-call work (an
    // open-mesh check over every edge) then runs once, not once a view.
    let mut render_ious = |rs: &[Matrix3<f64>]| -> Result<Vec<f32>, RerankError> {
        let cams = rs
            .iter()
            .map(|r| {
                let centred = Pose::new(*r, Vector3::new(0.0, 0.0, grid.distance));
                frame_pose(&mesh, &centred, p.render_size, p.framing_margin as f64).map_err(|e| {
                    RerankError::Model {
                        path: path(),
                        message: format!("framing: {e}"),
                    }
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        let ds = reranker
            .renderer()
            .depth(&mesh, &cams)
            .map_err(|e| RerankError::Model {
                path: path(),
                message: format!("render: {e}"),
            })?;
        renders += ds.len();
        Ok(ds
            .iter()
            .map(|d| silhouette::from_depth(d).map_or(0.0, |s| silhouette::iou(mask, &s)))
            .collect())
    };
    let pred = pascal::viewpoint_from_opencv_rotation(&r_app, grid.distance);
    let predicted_iou = render_ious(&[r_app])?[0];
    let views = neighbourhood(
        &grid,
        &r_app,
        opts.azimuth_span_deg,
        opts.elevation_span_deg,
    );
    // The descriptor's cost of each view, and of the network's nearest one
    // (none without the descriptor term: every view then costs 0).
    let (cost, predicted_cost) = match descriptor {
        Some(q) if opts.descriptor_weight > 0.0 && index.has_silhouettes() && !views.is_empty() => {
            let d = crate::index::view_distances(index, q, row, &views)?;
            let d_min = d.iter().copied().fold(f32::INFINITY, f32::min).max(1e-6);
            let c: Vec<f32> = d
                .iter()
                .map(|x| opts.descriptor_weight * (x / d_min - 1.0))
                .collect();
            // The neighbourhood always holds the pose's nearest view.
            let own = neighbourhood(&grid, &r_app, 0.0, 0.0);
            let own_cost = own
                .first()
                .and_then(|o| views.iter().position(|v| v == o))
                .map_or(0.0, |i| c[i]);
            (Some(c), own_cost)
        }
        _ => (None, 0.0),
    };
    let predicted_score = predicted_iou - predicted_cost;
    // (score, IoU, view); the online renders around a view keep its cost.
    let mut best = (predicted_score, predicted_iou, pred);
    let mut centre_cost = predicted_cost;
    let mut grid_iou = 0.0;
    // Every stored view's IoU, for the half-turn report: (azimuth, IoU).
    let mut stored: Vec<(f64, f32)> = Vec::new();
    if index.has_silhouettes() {
        let bytes = index.silhouette_row(row).map_err(|e| RerankError::Model {
            path: index.dir.clone(),
            message: e.to_string(),
        })?;
        for (i, &v) in views.iter().enumerate() {
            let c = cost.as_ref().map_or(0.0, |c| c[i]);
            let Some(iou) = view_iou(bytes, mask, v) else {
                continue;
            };
            grid_iou = f32::max(grid_iou, iou);
            // Keep the network's in-plane angle: the grid has (usually) one.
            let g = Viewpoint {
                theta: pred.theta,
                ..grid.viewpoint(v as usize)
            };
            stored.push((g.azimuth, iou));
            let score = iou - penalty(&rot(&g)) - c;
            if score > best.0 {
                best = (score, iou, g);
                centre_cost = c;
            }
        }
    }
    let centre = best.2;
    // Coarse: ±6° in azimuth and elevation, 3° apart; fine: ±1.5° and ±3° in-plane
    // around the coarse best. Each stage's views are rendered in one batch and
    // scored in the order they were listed.
    for (steps, da, dt) in [(2i32, 3.0f64, 0.0f64), (1, 1.5, 3.0)] {
        let c = if steps == 2 { centre } else { best.2 };
        let mut stage = Vec::new();
        for i in -steps..=steps {
            for j in -steps..=steps {
                for k in [-1i32, 0, 1] {
                    if (k != 0 && dt == 0.0) || (i == 0 && j == 0 && k == 0) {
                        continue;
                    }
                    stage.push(Viewpoint {
                        azimuth: c.azimuth + (i as f64 * da).to_radians(),
                        elevation: c.elevation + (j as f64 * da).to_radians(),
                        theta: c.theta + (k as f64 * dt).to_radians(),
                        distance: c.distance,
                    });
                }
            }
        }
        let rs: Vec<Matrix3<f64>> = stage.iter().map(rot).collect();
        let ious = render_ious(&rs)?;
        for ((v, r), iou) in stage.into_iter().zip(&rs).zip(ious) {
            let score = iou - penalty(r) - centre_cost;
            if score > best.0 {
                best = (score, iou, v);
            }
        }
    }
    let moved = best.0 - predicted_score >= opts.min_gain && best.0 > predicted_score;
    let answered = if moved { best.2 } else { pred };
    let near = |turn: f64| -> Option<f32> {
        stored
            .iter()
            .filter(|(a, _)| {
                wrap_deg((a - answered.azimuth - turn).to_degrees()).abs()
                    <= HALF_TURN_WINDOW_DEG + 1e-6
            })
            .map(|&(_, iou)| iou)
            .reduce(f32::max)
    };
    let (pose_grid_iou, half_turn_grid_iou) = (near(0.0), near(std::f64::consts::PI));
    let front_back_unsure = pose_grid_iou
        .zip(half_turn_grid_iou)
        .map(|(p, h)| p - h < FRONT_BACK_MARGIN);
    let rotation = if moved {
        to_app.transpose() * rot(&best.2)
    } else {
        pose.rotation
    };
    let vp = pascal::viewpoint_from_opencv_rotation(&rotation, pose.translation.norm());
    Ok(Refined {
        rotation,
        viewpoint_deg: [
            vp.azimuth.to_degrees(),
            vp.elevation.to_degrees(),
            vp.theta.to_degrees(),
        ],
        iou: if moved { best.1 } else { predicted_iou },
        grid_iou,
        predicted_iou,
        score: if moved { best.0 } else { predicted_score },
        row,
        renders,
        moved,
        pose_grid_iou,
        half_turn_grid_iou,
        front_back_unsure,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn apparent_turns_the_ray_onto_the_axis() {
        let t = Vector3::new(0.4, -0.3, 2.0);
        let r = apparent(&t);
        let d = r * t.normalize();
        assert!((d - Vector3::z()).norm() < 1e-12);
        assert!((r.determinant() - 1.0).abs() < 1e-12);
        assert_eq!(apparent(&Vector3::new(0.0, 0.0, 3.0)), Matrix3::identity());
    }

    #[test]
    fn neighbourhood_spans_azimuth_and_clamped_elevation() {
        let grid = GridSpec::default();
        let v = Viewpoint {
            azimuth: 95f64.to_radians(),
            elevation: 31f64.to_radians(),
            theta: 0.0,
            distance: 3.0,
        };
        let r = pascal::opencv_rotation(&v);
        let all = neighbourhood(&grid, &r, 180.0, 10.0);
        // Every azimuth (36) on the nearest ring (30) and the rings 10° from it.
        assert_eq!(all.len(), 3 * grid.n_azimuth());
        let near = neighbourhood(&grid, &r, 30.0, 10.0);
        // Azimuths 70..120 (6) × 3 elevations.
        assert_eq!(near.len(), 18);
        // Spans of 0: the one nearest view (azimuth 90 or 100, elevation 30).
        let one = neighbourhood(&grid, &r, 0.0, 0.0);
        assert_eq!(one.len(), 1);
        let g = grid.viewpoint(one[0] as usize);
        assert!((g.elevation.to_degrees() - 30.0).abs() < 1e-9);
        for &i in &near {
            let g = grid.viewpoint(i as usize);
            assert!(wrap_deg(g.azimuth.to_degrees() - 95.0).abs() <= 30.0 + 1e-6);
        }
        // Far below the grid: the lowest ring.
        let low = pascal::opencv_rotation(&Viewpoint {
            elevation: (-70f64).to_radians(),
            ..v
        });
        let ring = neighbourhood(&grid, &low, 180.0, 0.0);
        assert_eq!(ring.len(), grid.n_azimuth());
    }
}
