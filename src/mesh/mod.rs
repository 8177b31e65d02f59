//! Triangle meshes in viewdex's one canonical frame.
//!
//! # The canonical frame
//! Right-handed, **+Z up, the object's front facing −Y**, +X to the
//! viewer's right when the front is seen (Pascal3D+'s CAD frame, so that
//! azimuth 0, elevation 0 looks at the front). Every loaded model is moved
//! into it from its source convention (`Axes`), centred on its
//! axis-aligned bounding box and scaled uniformly so that the longest box
//! side is 1 (the paper's unit cube). `Mesh::dims()` are then the box
//! dimensions the pose network predicts, each in [0, 1].
//!
//! Loading lives in the submodules (`obj`, `gltf`), the checks on the files
//! a model names (confined to its folder, regular files, bounded reads) in
//! `side`, validation in `validate`, the frame change in `frame`; this file
//! holds the plain types every later stage consumes.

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
    /// The centred box of dimensions `dims`: 8 corners in the box-corner order
    /// of `pose::box_corners` (x sign from bit 1, y from bit 2, z from bit 4),
    /// 12 outward (counter-clockwise) triangles; closed.
    pub fn cuboid(dims: [f32; 3]) -> Self {
        let positions = (0..8)
            .map(|i| {
                let s = |bit: usize, d: f32| if i & bit != 0 { 0.5 * d } else { -0.5 * d };
                [s(1, dims[0]), s(2, dims[1]), s(4, dims[2])]
            })
            .collect();
        let triangles = vec![
            [0, 2, 1],
            [1, 2, 3],
            [4, 5, 6],
            [5, 7, 6],
            [0, 1, 4],
            [1, 5, 4],
            [2, 6, 3],
            [3, 6, 7],
            [0, 4, 2],
            [2, 4, 6],
            [1, 3, 5],
            [3, 7, 5],
        ];
        Mesh::from_triangles(positions, triangles)
    }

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

    /// True when back faces can never be seen, so culling them is safe: every
    /// directed edge a→b has its reverse b→a (vertices compared by position,
    /// to 2⁻²⁰ of the box, so uv seams are no holes) and the signed volume is positive (outward
    /// winding). Open, single-sided or inside-out meshes give false.
    pub fn is_closed(&self) -> bool {
        let Some(b) = self.bounds() else {
            return false;
        };
        // Positions on a grid of 2^-20 of the box: seams whose copies differ
        // by float noise (sin(2π) ≠ 0) still pair up.
        let s = b.size();
        let extent = s[0].max(s[1]).max(s[2]).max(f32::MIN_POSITIVE) as f64;
        let q = |v: f32, k: usize| {
            (((v - b.min[k]) as f64 / extent) * (1u64 << 20) as f64).round() as i64
        };
        let key = |i: u32| {
            let p = self.positions[i as usize];
            (q(p[0], 0), q(p[1], 1), q(p[2], 2))
        };
        let mut edges = Vec::with_capacity(self.triangles.len() * 3);
        let mut volume = 0.0f64;
        for t in &self.triangles {
            for k in 0..3 {
                let (a, b) = (key(t[k]), key(t[(k + 1) % 3]));
                match a.cmp(&b) {
                    std::cmp::Ordering::Less => edges.push((a, b, 1i32)),
                    std::cmp::Ordering::Greater => edges.push((b, a, -1i32)),
                    std::cmp::Ordering::Equal => {}
                }
            }
            let [a, b, c] = t.map(|i| self.positions[i as usize].map(|v| v as f64));
            volume += a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0])
                + a[2] * (b[0] * c[1] - b[1] * c[0]);
        }
        if volume <= 0.0 {
            return false;
        }
        edges.sort_unstable_by_key(|e| (e.0, e.1));
        let mut i = 0;
        while i < edges.len() {
            let mut j = i;
            let mut sum = 0;
            while j < edges.len() && edges[j].0 == edges[i].0 && edges[j].1 == edges[i].1 {
                sum += edges[j].2;
                j += 1;
            }
            if sum != 0 {
                return false;
            }
            i = j;
        }
        true
    }

    /// Material of triangle `t` (the default material when there is none).
    pub fn material_of(&self, t: usize) -> Option<&Material> {
        let id = *self.material_ids.get(t)? as usize;
        self.materials.get(id)
    }
}

pub mod axes;
mod gltf;
pub mod load;
mod obj;
pub mod problem;
pub mod side;
pub mod texture;
pub mod validate;

pub use axes::{Axes, Axis};
pub use load::{load, load_bytes, Format, Limits, LoadOptions, LoadedModel, MeshError};
pub use problem::{Problem, ProblemKind, Severity};

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn closedness_needs_paired_edges_and_outward_winding() {
        let c = Mesh::cuboid([1.0; 3]);
        assert!(c.is_closed());
        let mut open = c.clone();
        open.triangles.pop();
        assert!(!open.is_closed());
        let mut inside_out = c.clone();
        inside_out.triangles.iter_mut().for_each(|t| t.swap(1, 2));
        assert!(!inside_out.is_closed());
        // A uv seam duplicates positions: still closed.
        let mut seam = c.clone();
        seam.positions.push(seam.positions[0]);
        seam.triangles[0][0] = 8;
        assert!(seam.is_closed());
        assert!(!Mesh::default().is_closed());
    }
}
