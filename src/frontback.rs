//! The front–back check: a learned score of how well a pose hypothesis
//! explains a crop, used to choose between a pose and its twin turned 180°
//! about the object's up axis.
//!
//! Why: most large refined errors on real crops are such twins (README,
//! "Where the rest is"). A left–right symmetric object's front and back
//! views have nearly the same silhouette, so the silhouettes cannot choose;
//! the crop's appearance can. The network (`tools/train/flip.py`) reads the
//! crop through the pose network's frozen features and the hypothesis as our
//! renderer's depth of the model under the crop's camera:
//!
//! ```text
//!   crop ─ pose network's input (3 × S²) ─┐
//!                                          ├─ [N, 4, S, S] ─ flip.onnx ─ score [N]
//!   model, stretched to the predicted box,  │
//!   under (R, t) and (R·Rz(π), t) ─ depth ─┘
//! ```
//!
//! The twin wins when its score beats the pose's by a margin
//! ([`FrontBackOptions::margin`]). The network is tied to the pose network
//! whose features it reads: its card names that file's checksum, and
//! loading it beside another pose network is refused.

use std::path::{Path, PathBuf};

use nalgebra::Matrix3;

use crate::camera::pascal;
use crate::camera::rotation::rot_z;
use crate::camera::Pose;
use crate::embed::{file_checksum, BackendChoice, EmbedError, OnnxModel};
use crate::index::Index;
use crate::mesh::Mesh;
use crate::pose::estimate::PoseEstimate;
use crate::render::{framing, Renderer};
use crate::rerank::{RerankError, Reranker};
use crate::verify::{self, Evidence, RefineOptions, Refined};

/// Why the check could not load or run.
#[derive(Debug, thiserror::Error)]
pub enum FrontBackError {
    #[error("{path}: {message}")]
    Card { path: PathBuf, message: String },
    #[error(
        "{path} was trained on the features of the pose network with checksum {want}, but the pose network given ({pose}) has {got}"
    )]
    Mismatch {
        path: PathBuf,
        pose: PathBuf,
        want: String,
        got: String,
    },
    #[error(transparent)]
    Embed(#[from] EmbedError),
    #[error(transparent)]
    Rerank(#[from] RerankError),
    #[error("front–back check: {0}")]
    Run(String),
}

/// The fields of `flip.json` the check relies on.
#[derive(Clone, Debug, serde::Deserialize, serde::Serialize)]
pub struct FrontBackCard {
    pub kind: String,
    pub input_size: u32,
    /// `embed::file_checksum` of the pose network whose features it reads.
    pub pose_checksum: String,
}

/// How the check decides.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct FrontBackOptions {
    /// Score the twin must beat the pose by to replace it.
    pub margin: f32,
}

impl Default for FrontBackOptions {
    fn default() -> Self {
        FrontBackOptions { margin: 0.0 }
    }
}

/// What the check found for one pose.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct FrontBack {
    /// The pose's score and its twin's.
    pub score: f32,
    pub twin_score: f32,
    /// Each one's silhouette IoU with the crop's mask (framed to their boxes).
    pub iou: Option<f32>,
    pub twin_iou: Option<f32>,
    /// Whether the twin replaced the pose.
    pub flipped: bool,
}

/// The front–back network and its card.
pub struct FrontBackNet {
    pub model: OnnxModel,
    pub card: FrontBackCard,
}

/// `r` with the object first turned by `deg` about its own +Z (up) axis.
pub fn turned(r: &Matrix3<f64>, deg: f64) -> Matrix3<f64> {
    r * rot_z(deg.to_radians())
}

impl FrontBackNet {
    /// Loads `path` and its card (`.json` beside it), and checks that it was
    /// trained on the pose network at `pose_path`.
    pub fn load(
        path: &Path,
        pose_path: &Path,
        backend: BackendChoice,
        threads: usize,
    ) -> Result<Self, FrontBackError> {
        let card_path = path.with_extension("json");
        let card_err = |message: String| FrontBackError::Card {
            path: card_path.clone(),
            message,
        };
        let text = std::fs::read_to_string(&card_path)
            .map_err(|e| card_err(format!("cannot read the model card: {e}")))?;
        let card: FrontBackCard =
            serde_json::from_str(&text).map_err(|e| card_err(format!("bad model card: {e}")))?;
        if card.kind != "flip" {
            return Err(card_err(format!(
                "model card says kind {:?}, a front–back check has \"flip\"",
                card.kind
            )));
        }
        if !(8..=1024).contains(&card.input_size) {
            return Err(card_err(format!(
                "input_size {} is outside 8..=1024",
                card.input_size
            )));
        }
        let got = file_checksum(pose_path)?;
        if got != card.pose_checksum {
            return Err(FrontBackError::Mismatch {
                path: path.to_path_buf(),
                pose: pose_path.to_path_buf(),
                want: card.pose_checksum,
                got,
            });
        }
        Ok(FrontBackNet {
            model: OnnxModel::load(path, backend, threads)?,
            card,
        })
    }

    /// Scores each hypothesis' depth (`side`² each, linear camera z, 0 =
    /// background) against the crop's network input `rgb` (3 × side²).
    pub fn scores(&self, rgb: &[f32], depths: &[Vec<f32>]) -> Result<Vec<f32>, FrontBackError> {
        let side = self.card.input_size as usize;
        let plane = side * side;
        if rgb.len() != 3 * plane {
            return Err(FrontBackError::Run(format!(
                "the crop's input has {} values, the network takes 3 × {side}²",
                rgb.len()
            )));
        }
        let mut input = Vec::with_capacity(depths.len() * 4 * plane);
        for d in depths {
            if d.len() != plane {
                return Err(FrontBackError::Run(format!(
                    "a depth image has {} values, the network takes {side}²",
                    d.len()
                )));
            }
            input.extend_from_slice(rgb);
            input.extend_from_slice(d);
        }
        let out = self
            .model
            .run_named(&input, [depths.len(), 4, side, side], "score")?;
        if out.data.len() != depths.len() {
            return Err(FrontBackError::Run(format!(
                "{} scores for {} hypotheses",
                out.data.len(),
                depths.len()
            )));
        }
        Ok(out.data)
    }

    /// Chooses between `rotation` (object → camera of the source image) and
    /// its twin for the crop of `est`: `mesh` (normalised, as the index loads
    /// it) stretched to the predicted box and rendered under each rotation
    /// with the estimate's translation and the crop's camera.
    pub fn check(
        &self,
        renderer: &dyn Renderer,
        mesh: &Mesh,
        est: &PoseEstimate,
        rotation: &Matrix3<f64>,
        opts: &FrontBackOptions,
    ) -> Result<(Matrix3<f64>, FrontBack), FrontBackError> {
        let side = self.card.input_size;
        if est.crop_size != side {
            return Err(FrontBackError::Run(format!(
                "the pose network's crop is {} px, the check takes {side}",
                est.crop_size
            )));
        }
        let stretched = framing::mesh_with_dims(mesh, est.dims.map(|d| d as f32));
        let twin = turned(rotation, 180.0);
        let k = &est.crop_k;
        let cams: Vec<_> = [*rotation, twin]
            .iter()
            .map(|r| {
                framing::full_pose_camera(
                    Pose::new(*r, est.pose.translation),
                    k.fx,
                    k.fy,
                    k.cx,
                    k.cy,
                    side,
                    side,
                )
            })
            .collect();
        let depths = renderer
            .depth(&stretched, &cams)
            .map_err(|e| FrontBackError::Run(format!("render: {e}")))?;
        let ious: Vec<Option<f32>> = match est.silhouette() {
            Some(m) => depths
                .iter()
                .map(|d| {
                    Some(
                        crate::silhouette::from_depth(d)
                            .map_or(0.0, |s| crate::silhouette::iou(&m, &s)),
                    )
                })
                .collect(),
            None => vec![None, None],
        };
        let planes: Vec<Vec<f32>> = depths.into_iter().map(|d| d.data).collect();
        if std::env::var_os("VIEWDEX_FB_DEBUG").is_some() {
            for p in &planes {
                let n = p.iter().filter(|&&v| v > 0.0).count();
                let m = p.iter().copied().fold(0.0f32, f32::max);
                eprintln!(
                    "fb-debug: {n} px, max z {m}, t {:?}, k {:?}, dims {:?}",
                    est.pose.translation, est.crop_k, est.dims
                );
            }
        }
        let s = self.scores(&est.input, &planes)?;
        let flipped = s[1] > s[0] + opts.margin;
        Ok((
            if flipped { twin } else { *rotation },
            FrontBack {
                score: s[0],
                twin_score: s[1],
                iou: ious[0],
                twin_iou: ious[1],
                flipped,
            },
        ))
    }
}

/// Refinement against `rows` (best first; `verify::refine_any`) with the
/// front–back check when `check` is given, as `query`, `serve` and `eval`
/// run it: the refined pose is checked against the model it was refined
/// with (or, with `opts.front_back_first`, the network's pose against the
/// first row's model before refinement, which then starts from the winner).
/// `None` without rows.
pub fn refine_checked(
    index: &Index,
    reranker: &Reranker,
    rows: &[u64],
    evidence: &Evidence,
    est: &PoseEstimate,
    check: Option<&FrontBackNet>,
    opts: &RefineOptions,
) -> Result<(Option<Refined>, Option<FrontBack>), FrontBackError> {
    let fb_opts = FrontBackOptions {
        margin: opts.front_back_margin,
    };
    let run = |net: &FrontBackNet, row: u64, rot: &Matrix3<f64>| {
        let mesh = reranker.mesh(index, row)?;
        net.check(reranker.renderer(), &mesh, est, rot, &fb_opts)
    };
    let (start, first) = match (check, rows.first()) {
        (Some(net), Some(&row)) if opts.front_back_first => {
            let (rot, d) = run(net, row, &est.pose.rotation)?;
            (Pose::new(rot, est.pose.translation), Some(d))
        }
        _ => (est.pose, None),
    };
    let Some(mut f) = verify::refine_any(index, reranker, rows, evidence, &start, opts)? else {
        return Ok((None, first));
    };
    if first.as_ref().is_some_and(|d| d.flipped) {
        // The twin is the network's pose now: say so even where the
        // silhouettes did not move it.
        f.moved = true;
    }
    let decision = match check {
        Some(net) if !opts.front_back_first => {
            let (rot, d) = run(net, f.row, &f.rotation)?;
            if d.flipped {
                let vp = pascal::viewpoint_from_opencv_rotation(&rot, est.pose.translation.norm());
                f.rotation = rot;
                f.viewpoint_deg = [vp.azimuth, vp.elevation, vp.theta].map(f64::to_degrees);
                f.moved = true;
            }
            Some(d)
        }
        _ => first,
    };
    Ok((Some(f), decision))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn half_turns_negate_x_and_y_and_compose() {
        let h = turned(&Matrix3::identity(), 180.0);
        assert!((h - Matrix3::from_diagonal(&Vector3::new(-1.0, -1.0, 1.0))).norm() < 1e-12);
        let q = turned(&turned(&Matrix3::identity(), 90.0), 90.0);
        assert!((q - h).norm() < 1e-12);
        assert!((turned(&Matrix3::identity(), 90.0) * Vector3::x() - Vector3::y()).norm() < 1e-12);
    }
}
