//! Online re-rendering: the paper's *Pred* setting.
//!
//! The offline index holds renders on a 10° grid, so a query is compared with
//! views up to ~5° (plus the pose error) away from its own. Here the candidate
//! models are rendered again under the *exact* predicted pose, in the crop's
//! own camera (so the depth image is framed as the RGB crop is), embedded with
//! the depth network the index was built with, and ranked by their distance
//! to the crop's descriptor.
//!
//! ```text
//!  PoseEstimate ──(R, t, crop K, S)──► CpuRenderer::depth ──► ModelCard::encode_depth
//!        │                                   ▲                      │
//!        │ descriptor          candidate meshes (source_path,       ▼
//!        └──────────────► distance ◄──────── loaded once, cached)  OnnxModel::run
//! ```

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use rayon::prelude::*;

use crate::camera::PinholeCamera;
use crate::embed::card::ModelCard;
use crate::embed::{BackendChoice, EmbedError, OnnxModel};
use crate::index::{Index, Metric};
use crate::mesh::{LoadOptions, Mesh};
use crate::pose::estimate::PoseEstimate;
use crate::render::{CpuRenderer, Renderer};
use crate::search::kernels;
use crate::search::rows::distance;

/// How an online render is framed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Framing {
    /// Each candidate's own projected box under the predicted rotation, fitted
    /// with the crop margin (as the index's renders and the crops themselves are
    /// framed): insensitive to errors of the predicted distance and offset.
    #[default]
    Fit,
    /// The crop's camera and the full predicted pose, R and t (exact when t is
    /// right; a wrong distance changes the object's size in the render).
    Crop,
}

/// Meshes kept in memory between queries (a few MB each at most).
const CACHE_MODELS: usize = 4096;

/// Why candidates could not be re-ranked.
#[derive(Debug, thiserror::Error)]
pub enum RerankError {
    #[error(transparent)]
    Embed(#[from] EmbedError),
    #[error("{path}: {message}")]
    Model { path: PathBuf, message: String },
    #[error("{0}")]
    Mismatch(String),
    #[error(transparent)]
    Search(#[from] crate::index::SearchError),
}

/// One candidate after re-ranking.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Reranked {
    pub row: u64,
    /// Distance between the crop's descriptor and the online render's, in
    /// the index's metric (squared L2, or 1 − cosine).
    pub distance: f32,
}

/// The depth network plus a mesh cache, ready to re-render candidates.
pub struct Reranker {
    net: OnnxModel,
    card: ModelCard,
    renderer: CpuRenderer,
    load: LoadOptions,
    /// Keyed by (index folder, row): one re-ranker can serve several indexes.
    cache: Mutex<HashMap<(PathBuf, u64), Arc<Mesh>>>,
    /// How renders are framed ([`Framing::Fit`] by default).
    pub framing: Framing,
}

impl Reranker {
    /// Loads the depth network at `path` (its card is the `.json` beside it).
    pub fn load(path: &Path, backend: BackendChoice, threads: usize) -> Result<Self, RerankError> {
        let card = ModelCard::load(&ModelCard::path_for(path))?;
        let net = OnnxModel::load(path, backend, threads)?;
        Ok(Reranker {
            net,
            card,
            renderer: CpuRenderer::default(),
            load: LoadOptions::default(),
            cache: Mutex::new(HashMap::new()),
            framing: Framing::default(),
        })
    }

    /// Checks that this network's descriptors live in `index`'s space.
    pub fn check_index(&self, index: &Index) -> Result<(), RerankError> {
        let dim = index.manifest.params.dim as usize;
        if self.card.descriptor_dim != dim {
            return Err(RerankError::Mismatch(format!(
                "{}: descriptor dimension {} but the index {} holds {dim}",
                self.net.path().display(),
                self.card.descriptor_dim,
                index.dir.display()
            )));
        }
        Ok(())
    }

    /// The CPU renderer used for online renders.
    pub fn renderer(&self) -> &CpuRenderer {
        &self.renderer
    }

    /// Row `row`'s mesh, loaded from its source path with the index's axes
    /// (cached).
    pub fn mesh(&self, index: &Index, row: u64) -> Result<Arc<Mesh>, RerankError> {
        let key = (index.dir.clone(), row);
        if let Some(m) = self.cache.lock().ok().and_then(|c| c.get(&key).cloned()) {
            return Ok(m);
        }
        let info = index.model(row).map_err(|e| RerankError::Model {
            path: index.dir.clone(),
            message: e.to_string(),
        })?;
        let path = PathBuf::from(info.source_path.to_string());
        let load = LoadOptions {
            axes: index.manifest.params.axes(),
            ..self.load.clone()
        };
        let loaded = crate::mesh::load(&path, &load).map_err(|e| RerankError::Model {
            path: path.clone(),
            message: format!("cannot load the model for re-rendering: {e}"),
        })?;
        let m = Arc::new(loaded.mesh);
        if let Ok(mut c) = self.cache.lock() {
            if c.len() >= CACHE_MODELS {
                c.clear();
            }
            c.insert(key, m.clone());
        }
        Ok(m)
    }

    /// The camera of the network's crop under the predicted pose, at the
    /// depth network's input size.
    pub fn camera(&self, e: &PoseEstimate) -> PinholeCamera {
        let s = self.card.input_size;
        // The network's crop resized to the depth network's input: a crop
        // frame with no offset.
        let resize = crate::render::framing::CropTransform {
            scale: s as f64 / e.crop_size.max(1) as f64,
            offset: [0.0; 2],
            size: s,
        };
        let k = e.crop_k.in_crop(&resize);
        PinholeCamera {
            pose: e.pose,
            fx: k.fx,
            fy: k.fy,
            cx: k.cx,
            cy: k.cy,
            width: s,
            height: s,
        }
    }

    /// Renders each of `rows` under `e`'s pose, embeds the renders and returns
    /// them nearest first.
    pub fn rank(
        &self,
        index: &Index,
        rows: &[u64],
        e: &PoseEstimate,
    ) -> Result<Vec<Reranked>, RerankError> {
        self.check_index(index)?;
        if e.descriptor.len() != self.card.descriptor_dim {
            return Err(RerankError::Mismatch(format!(
                "the pose network's descriptor has {} values, the depth network {} gives {}",
                e.descriptor.len(),
                self.net.path().display(),
                self.card.descriptor_dim
            )));
        }
        let crop_cam = self.camera(e);
        // Fit: the predicted rotation seen from the predicted distance on the
        // optical axis, each model framed by its own box.
        let centred = crate::camera::Pose::new(
            e.pose.rotation,
            nalgebra::Vector3::new(0.0, 0.0, e.distance.max(1.5)),
        );
        let s = self.card.input_size as usize;
        // Errors name the model's file, as the index recorded it.
        let model_err = |row: u64, message: String| RerankError::Model {
            path: PathBuf::from(
                index
                    .model(row)
                    .map(|m| m.source_path.to_string())
                    .unwrap_or_default(),
            ),
            message,
        };
        let renders: Vec<Vec<f32>> = rows
            .par_iter()
            .map(|&row| {
                let mesh = self.mesh(index, row)?;
                let cam = match self.framing {
                    Framing::Crop => crop_cam,
                    Framing::Fit => crate::render::framing::frame_pose(
                        &mesh,
                        &centred,
                        self.card.input_size,
                        index.manifest.params.framing_margin as f64,
                    )
                    .map_err(|err| model_err(row, format!("framing: {err}")))?,
                };
                let d = self
                    .renderer
                    .depth(&mesh, std::slice::from_ref(&cam))
                    .map_err(|err| model_err(row, format!("render: {err}")))?
                    .remove(0);
                let mut input = Vec::with_capacity(s * s);
                self.card.encode_depth(&d, &mut input);
                Ok(input)
            })
            .collect::<Result<_, RerankError>>()?;
        let dim = self.card.descriptor_dim;
        let metric = index.manifest.params.metric;
        let mut q = e.descriptor.clone();
        if metric == Metric::Cosine {
            kernels::normalize(&mut q);
        }
        let mut out = Vec::with_capacity(rows.len());
        for (chunk_rows, chunk) in rows.chunks(64).zip(renders.chunks(64)) {
            let input: Vec<f32> = chunk.concat();
            let descriptors = match self.net.depth_descriptors(&input, chunk.len(), s, dim) {
                Ok(d) => d,
                Err(EmbedError::Descriptors { path, got, n, .. }) => {
                    return Err(RerankError::Mismatch(format!(
                        "{}: {got} values for {n} renders of dimension {dim}",
                        path.display(),
                    )))
                }
                Err(e) => return Err(e.into()),
            };
            for (&row, d) in chunk_rows.iter().zip(descriptors.chunks(dim)) {
                // Rendered descriptors are unit-normalised for cosine, as
                // the index writer stores its rows.
                let distance = match metric {
                    Metric::L2 => distance(metric, &q, d),
                    Metric::Cosine => {
                        let mut d = d.to_vec();
                        kernels::normalize(&mut d);
                        distance(metric, &q, &d)
                    }
                };
                out.push(Reranked { row, distance });
            }
        }
        out.sort_by(|a, b| a.distance.total_cmp(&b.distance).then(a.row.cmp(&b.row)));
        Ok(out)
    }
}
