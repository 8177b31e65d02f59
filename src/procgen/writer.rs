//! Writes generated models as a ShapeNetCore v2 tree:
//! `OUT/<synset>/<model_id>/models/model_normalized.{obj,mtl,json}` and
//! `OUT/taxonomy.json`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use rayon::prelude::*;

use super::{generate_as, Category, GeneratedModel};

/// Why a collection could not be written.
#[derive(Debug, thiserror::Error)]
pub enum GenError {
    #[error("{path}: cannot write: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{category}: only {found} of {wanted} models of the variants {variants} in the first {scanned} indices (its variants: {known})")]
    Variants {
        category: &'static str,
        variants: String,
        found: u64,
        wanted: u64,
        scanned: u64,
        known: String,
    },
}

/// What was written for one model.
#[derive(Clone, Debug)]
pub struct WrittenModel {
    pub category: Category,
    pub model_id: String,
    pub variant: String,
    pub obj_path: PathBuf,
    pub triangles: usize,
    pub materials: usize,
    pub bytes: u64,
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> GenError + '_ {
    move |source| GenError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn round(x: f64, scale: f64) -> f64 {
    let r = (x * scale).round() / scale;
    if r == 0.0 {
        0.0
    } else {
        r
    }
}

/// The OBJ text of a model (1-based indices, one `g`/`usemtl` per part).
pub fn obj_text(m: &GeneratedModel) -> String {
    let mut s = String::with_capacity(m.mesh.triangles.len() * 32);
    let _ = writeln!(
        s,
        "# viewdex procgen {} {} variant={}\n# up +Y, front -Z (ShapeNet)\nmtllib model_normalized.mtl",
        m.category.name(),
        m.model_id,
        m.variant
    );
    for part in &m.parts {
        let _ = writeln!(s, "g {}", part.name);
        for p in &m.mesh.positions[part.first_vertex..part.first_vertex + part.vertex_count] {
            let _ = writeln!(
                s,
                "v {:.5} {:.5} {:.5}",
                round(p[0] as f64, 1e5),
                round(p[1] as f64, 1e5),
                round(p[2] as f64, 1e5)
            );
        }
        let _ = writeln!(
            s,
            "usemtl {}",
            m.mesh.materials[part.material as usize].name
        );
        for t in &m.mesh.triangles[part.first_triangle..part.first_triangle + part.triangle_count] {
            let _ = writeln!(s, "f {} {} {}", t[0] + 1, t[1] + 1, t[2] + 1);
        }
    }
    s
}

/// The MTL text: one `newmtl` with a diffuse `Kd` per material.
pub fn mtl_text(m: &GeneratedModel) -> String {
    let mut s = String::new();
    for mat in &m.mesh.materials {
        let d = mat.diffuse;
        let _ = writeln!(
            s,
            "newmtl {}\nKa 0.00000 0.00000 0.00000\nKd {:.5} {:.5} {:.5}\nKs 0.10000 0.10000 0.10000\nNs 10.00000\nd 1.00000\nillum 2\n",
            mat.name, d[0], d[1], d[2]
        );
    }
    s
}

/// ShapeNet v2's per-model json: box min/max and vertex centroid of the written mesh.
pub fn json_text(m: &GeneratedModel) -> String {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    let mut sum = [0.0f64; 3];
    for p in &m.mesh.positions {
        for k in 0..3 {
            let x = round(p[k] as f64, 1e5);
            lo[k] = lo[k].min(x);
            hi[k] = hi[k].max(x);
            sum[k] += x;
        }
    }
    let n = m.mesh.positions.len().max(1) as f64;
    let centroid = sum.map(|x| round(x / n, 1e6));
    let v = serde_json::json!({
        "id": m.model_id,
        "numVertices": m.mesh.positions.len(),
        "min": lo,
        "max": hi,
        "centroid": centroid,
    });
    serde_json::to_string(&v).unwrap_or_default()
}

/// Writes one model below `out` (the collection root).
pub fn write_model(out: &Path, m: &GeneratedModel) -> Result<WrittenModel, GenError> {
    let dir = out
        .join(m.category.synset())
        .join(&m.model_id)
        .join("models");
    std::fs::create_dir_all(&dir).map_err(io_err(&dir))?;
    let obj = dir.join("model_normalized.obj");
    let mtl = dir.join("model_normalized.mtl");
    let json = dir.join("model_normalized.json");
    let obj_s = obj_text(m);
    let mtl_s = mtl_text(m);
    let json_s = json_text(m);
    std::fs::write(&obj, &obj_s).map_err(io_err(&obj))?;
    std::fs::write(&mtl, &mtl_s).map_err(io_err(&mtl))?;
    std::fs::write(&json, &json_s).map_err(io_err(&json))?;
    Ok(WrittenModel {
        category: m.category,
        model_id: m.model_id.clone(),
        variant: m.variant.clone(),
        obj_path: obj,
        triangles: m.mesh.triangles.len(),
        materials: m.mesh.materials.len(),
        bytes: (obj_s.len() + mtl_s.len() + json_s.len()) as u64,
    })
}

/// ShapeNet's `taxonomy.json` for the given categories and counts.
pub fn taxonomy_text(categories: &[Category], per_category: u64) -> String {
    let v: Vec<serde_json::Value> = categories
        .iter()
        .map(|c| {
            serde_json::json!({
                "synsetId": c.synset(),
                "name": c.taxonomy_name(),
                "children": [],
                "numInstances": per_category,
            })
        })
        .collect();
    serde_json::to_string_pretty(&v).unwrap_or_default()
}

/// Generates and writes `per_category` models of each category (in parallel;
/// the files do not depend on thread scheduling) plus `taxonomy.json`.
pub fn write_collection(
    out: &Path,
    categories: &[Category],
    per_category: u64,
    seed: u64,
) -> Result<Vec<WrittenModel>, GenError> {
    let spec = CollectionSpec {
        per_category,
        seed,
        variants: &[],
        generator: super::GENERATOR,
    };
    write_collection_of(out, categories, &spec)
}

/// What [`write_collection_of`] writes of each category.
#[derive(Clone, Copy, Debug)]
pub struct CollectionSpec<'a> {
    pub per_category: u64,
    pub seed: u64,
    /// Sub-types to keep (e.g. "glider", "galley"; empty: all).
    pub variants: &'a [String],
    /// Version of the generator ([`super::GENERATOR`]).
    pub generator: u32,
}

/// As [`write_collection`], by `spec`: with `variants`, each category writes
/// the first `per_category` indices of those sub-types, so a filtered
/// collection is a subset of an unfiltered one of the same seed, model ids
/// included.
pub fn write_collection_of(
    out: &Path,
    categories: &[Category],
    spec: &CollectionSpec,
) -> Result<Vec<WrittenModel>, GenError> {
    let CollectionSpec {
        per_category,
        seed,
        variants,
        generator,
    } = *spec;
    let mut jobs: Vec<(Category, u64)> = Vec::new();
    for &c in categories {
        if variants.is_empty() {
            jobs.extend((0..per_category).map(|i| (c, i)));
            continue;
        }
        // Sub-types cycle with the index, so a few dozen indices show them all.
        let scanned = per_category.saturating_mul(64).saturating_add(64);
        let mut known = std::collections::BTreeSet::new();
        let mut found = 0;
        for i in 0..scanned {
            if found == per_category {
                break;
            }
            // Shape choices do not depend on the detail level: a coarse model tells the sub-type.
            let v = generate_as(c, seed, i, 0.05, generator).variant;
            if variants.contains(&v) {
                jobs.push((c, i));
                found += 1;
            }
            known.insert(v);
        }
        if found < per_category {
            return Err(GenError::Variants {
                category: c.name(),
                variants: variants.join(","),
                found,
                wanted: per_category,
                scanned,
                known: known.into_iter().collect::<Vec<_>>().join(","),
            });
        }
    }
    std::fs::create_dir_all(out).map_err(io_err(out))?;
    let written: Result<Vec<WrittenModel>, GenError> = jobs
        .par_iter()
        .map(|&(c, i)| write_model(out, &generate_as(c, seed, i, 1.0, generator)))
        .collect();
    let tax = out.join("taxonomy.json");
    std::fs::write(&tax, taxonomy_text(categories, per_category)).map_err(io_err(&tax))?;
    written
}
