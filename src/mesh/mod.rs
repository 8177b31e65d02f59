//! Triangle meshes in viewdex's one canonical frame.
//!
//! # The canonical frame
//! Right-handed, **+Z up, the object's front facing −Y**, +X to the
//! viewer's right when the front is seen (Pascal3D+'s CAD frame, so that
//! azimuth 0, elevation 0 looks at the front). Every loaded model is moved
//! into it from its source convention (`FrameSpec`), centred on its
//! axis-aligned bounding box and scaled uniformly so that the longest box
//! side is 1 (the paper's unit cube). `Mesh::dims()` are then the box
//! dimensions the pose network predicts, each in [0, 1].
//!
//! Loading lives in the submodules (`obj`, `gltf`), validation in `validate`,
//! the frame change in `frame`; this file holds the plain types every later
//! stage consumes.

use std::sync::Arc;

/// A decoded RGB8 texture, row-major, top row first.
#[derive(Clone, Debug, PartialEq)]
pub struct Texture {
    pub width: u32,
    pub height: u32,
    /// `width * height * 3` bytes.
    pub rgb: Vec<u8>,
}

impl Texture {
    /// Nearest-texel lookup with wrap-around (uv outside [0,1] repeats, as
    /// ShapeNet's broken uvs expect); v = 0 is the bottom row (OBJ/OpenGL).
    pub fn sample(&self, u: f32, v: f32) -> [u8; 3] {
        if self.width == 0 || self.height == 0 {
            return [255, 255, 255];
        }
        let fu = u - u.floor();
        let fv = v - v.floor();
        let x = ((fu * self.width as f32) as u32).min(self.width - 1);
        let y = (((1.0 - fv) * self.height as f32) as u32).min(self.height - 1);
        let i = ((y * self.width + x) * 3) as usize;
        [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
    }
}

/// A surface material: a diffuse colour and an optional diffuse texture.
#[derive(Clone, Debug, PartialEq)]
pub struct Material {
    pub name: String,
    /// Diffuse colour, each channel in [0, 1].
    pub diffuse: [f32; 3],
    /// Decoded diffuse texture, when one was found and decoding was asked for.
    pub texture: Option<Arc<Texture>>,
}

impl Default for Material {
    fn default() -> Self {
        Material {
            name: "default".into(),
            diffuse: [0.7, 0.7, 0.7],
            texture: None,
        }
    }
}

/// An indexed triangle mesh.
///
/// Invariants (checked by `validate`, relied on by renderers): every index
/// is `< positions.len()`; every coordinate is finite; `uvs` is empty or has
/// one entry per position; `material_ids` is empty or has one entry per
/// triangle, each `< materials.len()`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Mesh {
    pub positions: Vec<[f32; 3]>,
    pub triangles: Vec<[u32; 3]>,
    pub uvs: Vec<[f32; 2]>,
    pub material_ids: Vec<u32>,
    pub materials: Vec<Material>,
}

/// An axis-aligned bounding box.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Aabb {
    pub min: [f32; 3],
    pub max: [f32; 3],
}

impl Aabb {
    pub fn size(&self) -> [f32; 3] {
        [
            self.max[0] - self.min[0],
            self.max[1] - self.min[1],
            self.max[2] - self.min[2],
        ]
    }
    pub fn center(&self) -> [f32; 3] {
        [
            0.5 * (self.max[0] + self.min[0]),
            0.5 * (self.max[1] + self.min[1]),
            0.5 * (self.max[2] + self.min[2]),
        ]
    }
}

impl Mesh {
    /// A single-material mesh from positions and triangles.
    pub fn from_triangles(positions: Vec<[f32; 3]>, triangles: Vec<[u32; 3]>) -> Self {
        Mesh {
            positions,
            triangles,
            ..Default::default()
        }
    }

    /// Bounding box of the vertices that triangles use; `None` when there are none.
    pub fn bounds(&self) -> Option<Aabb> {
        let mut it = self
            .triangles
            .iter()
            .flat_map(|t| t.iter())
            .map(|&i| self.positions[i as usize]);
        let first = it.next()?;
        let mut b = Aabb {
            min: first,
            max: first,
        };
        for p in it {
            for k in 0..3 {
                b.min[k] = b.min[k].min(p[k]);
                b.max[k] = b.max[k].max(p[k]);
            }
        }
        Some(b)
    }

    /// Box dimensions (x, y, z); for a normalised mesh each is in [0, 1]
    /// and the largest is 1.
    pub fn dims(&self) -> [f32; 3] {
        self.bounds().map(|b| b.size()).unwrap_or([0.0; 3])
    }

    /// Material of triangle `t` (the default material when there is none).
    pub fn material_of(&self, t: usize) -> Option<&Material> {
        let id = *self.material_ids.get(t)? as usize;
        self.materials.get(id)
    }
}

pub mod frame;
mod gltf;
pub mod load;
mod obj;
pub mod problem;
pub mod texture;
pub mod validate;

pub use frame::{Axis, FrameSpec};
pub use load::{load, Format, LoadOptions, LoadedModel, MeshError};
pub use problem::{Problem, ProblemKind, Severity};
