//! Loading a model file into a normalised canonical `Mesh`.
//!
//! PROVISIONAL minimal OBJ-only loader so that other stages can be built in
//! parallel; the full loader (MTL, glTF/GLB, validation, problems) replaces
//! this file while keeping `load`, `LoadOptions`, `LoadedModel`, `MeshError`.

use std::path::{Path, PathBuf};

use super::{frame::FrameSpec, Aabb, Mesh};

/// How to load a model.
#[derive(Clone, Debug)]
pub struct LoadOptions {
    /// The source file's up and front axes.
    pub frame: FrameSpec,
    /// Files larger than this are refused.
    pub max_file_bytes: u64,
    /// Decode diffuse textures (needed for RGB renders, not for depth).
    pub load_textures: bool,
}

impl Default for LoadOptions {
    fn default() -> Self {
        LoadOptions {
            frame: FrameSpec::SHAPENET,
            max_file_bytes: 512 << 20,
            load_textures: false,
        }
    }
}

/// A model in the canonical frame, with what was learnt loading it.
#[derive(Clone, Debug)]
pub struct LoadedModel {
    /// Normalised: centred on its box, longest side 1, canonical frame.
    pub mesh: Mesh,
    /// Bounding box of the raw (source-frame, unscaled) vertices.
    pub raw_bounds: Aabb,
    /// Box dimensions after normalisation (x, y, z in the canonical frame).
    pub dims: [f32; 3],
}

/// Why a model could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum MeshError {
    #[error("{path}: cannot read: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("{path}: no triangles")]
    NoTriangles { path: PathBuf },
}

/// Loads `path` into the canonical frame.
pub fn load(path: &Path, opts: &LoadOptions) -> Result<LoadedModel, MeshError> {
    let (models, _) = tobj::load_obj(
        path,
        &tobj::LoadOptions {
            triangulate: true,
            single_index: true,
            ..Default::default()
        },
    )
    .map_err(|e| MeshError::Parse {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    let mut mesh = Mesh::default();
    for m in models {
        let base = mesh.positions.len() as u32;
        for p in m.mesh.positions.chunks_exact(3) {
            mesh.positions.push([p[0], p[1], p[2]]);
        }
        for t in m.mesh.indices.chunks_exact(3) {
            mesh.triangles.push([base + t[0], base + t[1], base + t[2]]);
        }
    }
    let raw_bounds = mesh.bounds().ok_or_else(|| MeshError::NoTriangles {
        path: path.to_path_buf(),
    })?;
    opts.frame.to_canonical(&mut mesh);
    super::frame::normalise(&mut mesh);
    let dims = mesh.dims();
    Ok(LoadedModel {
        mesh,
        raw_bounds,
        dims,
    })
}
