//! Procedural models of the 12 Pascal3D+ categories, written as a
//! ShapeNetCore v2 layout (`viewdex gen-models`), so every later stage can be
//! built and tested without the real ShapeNet.
//!
//! Models are assembled from closed, outward-wound parts (boxes, lofts,
//! revolves, tubes) with one MTL material per kind of part. They are designed
//! in the canonical frame (+Z up, front −Y, metres) and handed out, like
//! ShapeNet's `model_normalized.obj`, in ShapeNet's source convention
//! (**up +Y, front −Z**), centred on their bounding box and scaled to a box
//! diagonal of 1, with coordinates rounded to 1e-5 so that the in-memory mesh
//! is exactly what the OBJ says.

use crate::mesh::{Material, Mesh};
use crate::rng::Rng;

mod craft;
mod cycles;
mod furniture;
pub mod geom;
mod objects;
mod refine;
mod vehicles;
mod writer;

pub use refine::{mesh_with_triangles, refine_to};
pub use writer::{
    json_text, mtl_text, obj_text, taxonomy_text, write_collection, write_collection_of,
    write_model, CollectionSpec, GenError, WrittenModel,
};

use geom::Solid;

/// The 12 Pascal3D+ categories.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Category {
    Aeroplane,
    Bicycle,
    Boat,
    Bottle,
    Bus,
    Car,
    Chair,
    DiningTable,
    Motorbike,
    Sofa,
    Train,
    TvMonitor,
}

impl Category {
    pub const ALL: [Category; 12] = [
        Category::Aeroplane,
        Category::Bicycle,
        Category::Boat,
        Category::Bottle,
        Category::Bus,
        Category::Car,
        Category::Chair,
        Category::DiningTable,
        Category::Motorbike,
        Category::Sofa,
        Category::Train,
        Category::TvMonitor,
    ];

    /// Pascal3D+ name.
    pub fn name(self) -> &'static str {
        match self {
            Category::Aeroplane => "aeroplane",
            Category::Bicycle => "bicycle",
            Category::Boat => "boat",
            Category::Bottle => "bottle",
            Category::Bus => "bus",
            Category::Car => "car",
            Category::Chair => "chair",
            Category::DiningTable => "diningtable",
            Category::Motorbike => "motorbike",
            Category::Sofa => "sofa",
            Category::Train => "train",
            Category::TvMonitor => "tvmonitor",
        }
    }

    /// ShapeNet (WordNet) synset id.
    pub fn synset(self) -> &'static str {
        match self {
            Category::Aeroplane => "02691156",
            Category::Bicycle => "02834778",
            Category::Boat => "02858304",
            Category::Bottle => "02876657",
            Category::Bus => "02924116",
            Category::Car => "02958343",
            Category::Chair => "03001627",
            Category::DiningTable => "04379243",
            Category::Motorbike => "03790512",
            Category::Sofa => "04256520",
            Category::Train => "04468005",
            Category::TvMonitor => "03211117",
        }
    }

    /// The synset's name as ShapeNet's `taxonomy.json` spells it.
    pub fn taxonomy_name(self) -> &'static str {
        match self {
            Category::Aeroplane => "airplane,aeroplane,plane",
            Category::Bicycle => "bicycle,bike,wheel,cycle",
            Category::Boat => "boat",
            Category::Bottle => "bottle",
            Category::Bus => "bus,autobus,coach,charabanc,double-decker,jitney,motorbus,motorcoach,omnibus,passenger vehicle",
            Category::Car => "car,auto,automobile,machine,motorcar",
            Category::Chair => "chair",
            Category::DiningTable => "table",
            Category::Motorbike => "motorcycle,bike",
            Category::Sofa => "sofa,couch,lounge",
            Category::Train => "train,railroad train",
            Category::TvMonitor => "display,video display",
        }
    }

    /// Parses a Pascal3D+ name (also a few aliases) or a synset id.
    pub fn parse(s: &str) -> Option<Category> {
        let s = s.trim().to_ascii_lowercase();
        let alias = match s.as_str() {
            "airplane" | "plane" => "aeroplane",
            "bike" => "bicycle",
            "table" => "diningtable",
            "motorcycle" => "motorbike",
            "couch" => "sofa",
            "tv" | "monitor" | "display" => "tvmonitor",
            other => other,
        };
        Category::ALL
            .into_iter()
            .find(|c| c.name() == alias || c.synset() == alias)
    }
}

/// One part of a generated model: a closed solid whose vertices and
/// triangles are contiguous ranges of `GeneratedModel::mesh`.
#[derive(Clone, Debug, PartialEq)]
pub struct Part {
    pub name: String,
    pub material: u32,
    pub first_vertex: usize,
    pub vertex_count: usize,
    pub first_triangle: usize,
    pub triangle_count: usize,
}

/// A generated model.
#[derive(Clone, Debug, PartialEq)]
pub struct GeneratedModel {
    pub category: Category,
    /// 16 hex digits, fixed by (seed, category, index).
    pub model_id: String,
    /// Which sub-type the generator picked (e.g. "sedan", "pedestal").
    pub variant: String,
    pub parts: Vec<Part>,
    /// The whole model in ShapeNet's source convention (up +Y, front −Z),
    /// centred, box diagonal 1, coordinates rounded to 1e-5; `material_ids`
    /// and `materials` are filled.
    pub mesh: Mesh,
}

impl GeneratedModel {
    /// The mesh as `viewdex::mesh::load` would return it from the written
    /// OBJ: canonical frame (+Z up, front −Y), centred, longest side 1.
    pub fn canonical_mesh(&self) -> Mesh {
        let mut mesh = self.mesh.clone();
        crate::mesh::Axes::SHAPENET.to_canonical(&mut mesh);
        crate::mesh::axes::normalise(&mut mesh);
        mesh
    }
}

/// Model id: 16 hex digits from (seed, category, index).
pub fn model_id(category: Category, seed: u64, index: u64) -> String {
    let cat: u64 = category.synset().parse().unwrap_or(0);
    let mut r = Rng::derive(seed ^ cat.wrapping_mul(0x9E37_79B9_7F4A_7C15), index);
    format!("{:016x}", r.next_u64())
}

/// Generates model `index` of `category` for `seed` at the default tessellation.
pub fn generate(category: Category, seed: u64, index: u64) -> GeneratedModel {
    generate_with_detail(category, seed, index, 1.0)
}

/// The generator's version, the default of `gen-models --generator`. A seed
/// gives the same models only under the same version:
/// - 1: until 2026-12-18, the sub-types the shipped networks were trained on
///   (`tools/train-shipped.sh` asks for it);
/// - 2: adds sailplanes and flying wings to the aeroplanes and galleys to the
///   boats, which changes which sub-type each index of those two categories
///   gets (the others are as in 1).
pub const GENERATOR: u32 = 2;

/// As `generate`, with round parts' segment counts scaled by `detail`
/// (shape choices do not depend on it, only tessellation); clamped to
/// [0.05, 64].
pub fn generate_with_detail(
    category: Category,
    seed: u64,
    index: u64,
    detail: f64,
) -> GeneratedModel {
    generate_as(category, seed, index, detail, GENERATOR)
}

/// As `generate_with_detail`, by version `generator` of the generator
/// (see [`GENERATOR`]; 0 is taken as 1, anything above as the newest).
pub fn generate_as(
    category: Category,
    seed: u64,
    index: u64,
    detail: f64,
    generator: u32,
) -> GeneratedModel {
    let model_id = model_id(category, seed, index);
    let id_bits = u64::from_str_radix(&model_id, 16).unwrap_or(0);
    // Sub-types cycle with the index from a (seed, category) offset, so any
    // run of consecutive indices covers them all; the rest is random.
    let cat: u64 = category.synset().parse().unwrap_or(0);
    let offset = Rng::derive(seed, cat).next_u64() % 720_720;
    let mut b = Builder {
        cycle: offset.wrapping_add(index),
        rng: Rng::new(id_bits ^ 0x0005_EED0_F6E0_u64),
        detail: if detail.is_finite() {
            detail.clamp(0.05, 64.0)
        } else {
            1.0
        },
        materials: Vec::new(),
        parts: Vec::new(),
        variant: String::new(),
        generator: generator.clamp(1, GENERATOR),
    };
    match category {
        Category::Aeroplane => craft::aeroplane(&mut b),
        Category::Boat => craft::boat(&mut b),
        Category::Bicycle => cycles::bicycle(&mut b),
        Category::Motorbike => cycles::motorbike(&mut b),
        Category::Car => vehicles::car(&mut b),
        Category::Bus => vehicles::bus(&mut b),
        Category::Train => vehicles::train(&mut b),
        Category::Chair => furniture::chair(&mut b),
        Category::Sofa => furniture::sofa(&mut b),
        Category::DiningTable => furniture::table(&mut b),
        Category::Bottle => objects::bottle(&mut b),
        Category::TvMonitor => objects::tvmonitor(&mut b),
    }
    b.finish(category, model_id)
}

/// Collects parts and materials while a category generator runs.
pub(crate) struct Builder {
    pub rng: Rng,
    cycle: u64,
    detail: f64,
    materials: Vec<(String, [f64; 3])>,
    parts: Vec<(String, u32, Solid)>,
    pub variant: String,
    /// Version of the generator ([`GENERATOR`]): which sub-types exist.
    pub generator: u32,
}

impl Builder {
    /// A segment count for round parts, scaled by the detail level.
    pub fn seg(&self, n: usize) -> usize {
        ((n as f64 * self.detail).round() as usize).max(3)
    }

    /// Uniform in [lo, hi).
    pub fn r(&mut self, lo: f64, hi: f64) -> f64 {
        self.rng.range(lo, hi)
    }

    pub fn chance(&mut self, p: f64) -> bool {
        self.rng.chance(p)
    }

    /// Uniform integer in [lo, hi].
    pub fn int(&mut self, lo: usize, hi: usize) -> usize {
        lo + self.rng.below((hi - lo + 1) as u64) as usize
    }

    /// The model's sub-type: cycles through `xs` with the model index.
    pub fn kind<T: Copy>(&self, xs: &[T]) -> T {
        xs[(self.cycle % xs.len() as u64) as usize]
    }

    pub fn pick<T: Copy>(&mut self, xs: &[T]) -> T {
        xs[self.rng.below(xs.len() as u64) as usize]
    }

    /// A colour near `rgb` (each channel jittered by up to `jitter`).
    pub fn jitter(&mut self, rgb: [f64; 3], jitter: f64) -> [f64; 3] {
        let mut c = rgb;
        for ch in &mut c {
            *ch = (*ch + self.rng.range(-jitter, jitter)).clamp(0.0, 1.0);
        }
        c
    }

    /// Material id for `name` (created with `rgb` the first time).
    pub fn mat(&mut self, name: &str, rgb: [f64; 3]) -> u32 {
        if let Some(i) = self.materials.iter().position(|m| m.0 == name) {
            return i as u32;
        }
        self.materials.push((name.to_string(), rgb));
        (self.materials.len() - 1) as u32
    }

    pub fn add(&mut self, name: &str, mat: u32, s: Solid) {
        self.parts.push((name.to_string(), mat, s));
    }

    /// Adds `s` and its mirror image in x = 0 (left/right pairs).
    pub fn add_pair(&mut self, name: &str, mat: u32, s: Solid) {
        self.parts.push((format!("{name}_r"), mat, s.clone()));
        self.parts.push((format!("{name}_l"), mat, s.mirror_x()));
    }

    /// Moves design-frame parts into ShapeNet's source frame, normalises and rounds.
    fn finish(self, category: Category, model_id: String) -> GeneratedModel {
        // Canonical (x, y, z) → ShapeNet (−x, z, y): a proper rotation, so
        // winding is kept (see `crate::mesh::axes`).
        let to_src = |p: geom::V3| [-p[0], p[2], p[1]];
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for (_, _, s) in &self.parts {
            for p in &s.positions {
                let q = to_src(*p);
                for k in 0..3 {
                    lo[k] = lo[k].min(q[k]);
                    hi[k] = hi[k].max(q[k]);
                }
            }
        }
        let c = geom::scale(geom::add(lo, hi), 0.5);
        let diag = geom::norm(geom::sub(hi, lo));
        let inv = if diag > 0.0 { 1.0 / diag } else { 1.0 };
        let round = |x: f64| {
            let r = (x * 1e5).round() / 1e5;
            if r == 0.0 {
                0.0
            } else {
                r
            }
        };
        let mut mesh = Mesh {
            materials: self
                .materials
                .iter()
                .map(|(name, rgb)| Material {
                    name: name.clone(),
                    diffuse: [rgb[0] as f32, rgb[1] as f32, rgb[2] as f32],
                    texture: None,
                })
                .collect(),
            ..Default::default()
        };
        let mut parts = Vec::with_capacity(self.parts.len());
        for (name, mat, s) in self.parts {
            let base = mesh.positions.len();
            for p in &s.positions {
                let q = to_src(*p);
                mesh.positions.push([
                    round((q[0] - c[0]) * inv) as f32,
                    round((q[1] - c[1]) * inv) as f32,
                    round((q[2] - c[2]) * inv) as f32,
                ]);
            }
            let first_triangle = mesh.triangles.len();
            for t in &s.triangles {
                mesh.triangles
                    .push([t[0] + base as u32, t[1] + base as u32, t[2] + base as u32]);
                mesh.material_ids.push(mat);
            }
            parts.push(Part {
                name,
                material: mat,
                first_vertex: base,
                vertex_count: s.positions.len(),
                first_triangle,
                triangle_count: s.triangles.len(),
            });
        }
        GeneratedModel {
            category,
            model_id,
            variant: self.variant,
            parts,
            mesh,
        }
    }
}
