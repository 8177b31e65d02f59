//! The models queries are made of: discovered and loaded once, kept in
//! memory (a few hundred small models fit), grouped by category. Models that
//! fail to load are kept aside with their problem so the run can report them.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use rayon::prelude::*;

use super::SynthError;
use crate::dataset::{self, DiscoverOptions};
use crate::mesh::{LoadOptions, Mesh};

/// One usable model.
#[derive(Clone, Debug)]
pub struct CollectionModel {
    pub id: String,
    pub category: String,
    pub path: PathBuf,
    /// Normalised, canonical frame.
    pub mesh: Arc<Mesh>,
    /// Box dimensions of the normalised mesh (longest = 1).
    pub dims: [f32; 3],
    /// Symmetry order about +Z (`symmetry::Order`; 1 = none).
    pub symmetry: super::symmetry::Order,
}

/// A model that could not be used, and why.
#[derive(Clone, Debug, serde::Serialize)]
pub struct SkippedModel {
    pub id: String,
    pub category: String,
    pub path: PathBuf,
    /// Stable problem kind (`mesh::ProblemKind::kind`).
    pub kind: String,
    pub message: String,
}

/// Loaded models by category.
#[derive(Clone, Debug, Default)]
pub struct Collection {
    pub root: PathBuf,
    pub models: Vec<CollectionModel>,
    /// Category name → indices into `models`, sorted by category name.
    pub categories: Vec<(String, Vec<usize>)>,
    pub skipped: Vec<SkippedModel>,
}

impl Collection {
    /// Discovers and loads (in parallel, in the current rayon pool) every
    /// model under `root`; `categories` filters by name or synset (empty: all).
    pub fn load(
        root: &Path,
        categories: &[String],
        load: &LoadOptions,
    ) -> Result<Collection, SynthError> {
        let found = dataset::discover(
            root,
            &DiscoverOptions {
                taxonomy: None,
                categories: categories.to_vec(),
            },
        )
        .map_err(|source| SynthError::Dataset {
            root: root.to_path_buf(),
            source,
        })?;
        let results: Vec<_> = found
            .models
            .par_iter()
            .map(|e| {
                let r = dataset::scan::load_entry(e, load);
                // A model whose test renders fail is treated as asymmetric;
                // rendering it for real reports the failure.
                let sym = match &r {
                    Ok(m) if !m.mesh.triangles.is_empty() => {
                        super::symmetry::detect(&m.mesh).unwrap_or(1)
                    }
                    _ => 1,
                };
                (e, r, sym)
            })
            .collect();
        let mut models = Vec::new();
        let mut skipped = Vec::new();
        for (e, r, symmetry) in results {
            match r {
                Ok(m) if !m.mesh.triangles.is_empty() => models.push(CollectionModel {
                    id: e.id.clone(),
                    category: e.category.clone(),
                    path: e.path.clone(),
                    dims: m.dims,
                    mesh: Arc::new(m.mesh),
                    symmetry,
                }),
                Ok(_) => skipped.push(SkippedModel {
                    id: e.id.clone(),
                    category: e.category.clone(),
                    path: e.path.clone(),
                    kind: "no_triangles".into(),
                    message: format!("{}: no triangles", e.path.display()),
                }),
                Err(p) => skipped.push(SkippedModel {
                    id: e.id.clone(),
                    category: e.category.clone(),
                    path: e.path.clone(),
                    kind: p.kind.kind().to_string(),
                    message: p.to_string(),
                }),
            }
        }
        let mut c = Collection::from_models(models);
        c.root = root.to_path_buf();
        c.skipped = skipped;
        if c.models.is_empty() {
            return Err(SynthError::NoModels {
                root: root.to_path_buf(),
                skipped: c.skipped.len(),
            });
        }
        Ok(c)
    }

    /// A collection of already loaded models (e.g. generated in memory).
    pub fn from_models(models: Vec<CollectionModel>) -> Collection {
        let mut by: BTreeMap<String, Vec<usize>> = BTreeMap::new();
        for (i, m) in models.iter().enumerate() {
            by.entry(m.category.clone()).or_default().push(i);
        }
        Collection {
            root: PathBuf::new(),
            models,
            categories: by.into_iter().collect(),
            skipped: Vec::new(),
        }
    }
}
