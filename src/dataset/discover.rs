//! Discovery: which model files a collection holds, their ids and
//! categories, in a deterministic order. Never opens a mesh.

use std::path::{Path, PathBuf};

use super::{DatasetError, Taxonomy};
use crate::mesh::{Format, Problem, ProblemKind};

/// Folder trees deeper than this are not followed (symlink loops).
const MAX_DEPTH: usize = 32;

/// How the collection is laid out.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Layout {
    /// `<synset>/<model_id>/models/model_normalized.obj`
    #[serde(rename = "shapenet_v2")]
    ShapeNetV2,
    /// `<synset>/<model_id>/model.obj`
    #[serde(rename = "shapenet_v1")]
    ShapeNetV1,
    /// Any tree of `.obj`, `.gltf`, `.glb` files.
    Tree,
}

impl Layout {
    pub fn as_str(self) -> &'static str {
        match self {
            Layout::ShapeNetV2 => "shapenet_v2",
            Layout::ShapeNetV1 => "shapenet_v1",
            Layout::Tree => "tree",
        }
    }
}

/// What to look for.
#[derive(Clone, Debug, Default)]
pub struct DiscoverOptions {
    /// A ShapeNet `taxonomy.json`; without one, `<root>/taxonomy.json` is
    /// used when present.
    pub taxonomy: Option<PathBuf>,
    /// Keep only these categories (names or synset ids, case-insensitive);
    /// empty keeps all.
    pub categories: Vec<String>,
}

/// One model found (or a model folder that should have held one).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct DiscoveredModel {
    /// ShapeNet: the model folder name; trees: the relative path without
    /// extension, `/`-separated.
    pub id: String,
    /// Category name ("" for files at a tree's root).
    pub category: String,
    /// The ShapeNet synset id, when the layout has one.
    pub synset: Option<String>,
    /// The model file (or, with a problem, the model folder).
    #[serde(serialize_with = "crate::mesh::problem::serialize_path_lossy")]
    pub path: PathBuf,
    /// Set when the folder is there but its model file is not.
    pub problem: Option<Problem>,
}

/// The models of a collection, sorted by category, then id.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Discovered {
    #[serde(serialize_with = "crate::mesh::problem::serialize_path_lossy")]
    pub root: PathBuf,
    pub layout: Layout,
    pub models: Vec<DiscoveredModel>,
}

fn io_err(path: &Path) -> impl Fn(std::io::Error) -> DatasetError + '_ {
    move |source| DatasetError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Sorted names of a folder's entries.
fn list(dir: &Path) -> Result<Vec<(String, PathBuf)>, std::io::Error> {
    let mut v: Vec<(String, PathBuf)> = std::fs::read_dir(dir)?
        .filter_map(|e| e.ok())
        .map(|e| (e.file_name().to_string_lossy().into_owned(), e.path()))
        .collect();
    v.sort();
    Ok(v)
}

/// Finds the models under `root`, auto-detecting the layout.
pub fn discover(root: &Path, opts: &DiscoverOptions) -> Result<Discovered, DatasetError> {
    let meta = std::fs::metadata(root).map_err(|e| {
        if e.kind() == std::io::ErrorKind::NotFound {
            DatasetError::NotFound(root.to_path_buf())
        } else {
            io_err(root)(e)
        }
    })?;
    if !meta.is_dir() {
        return Err(DatasetError::NotADirectory(root.to_path_buf()));
    }
    let mut taxonomy = Taxonomy::default();
    match &opts.taxonomy {
        Some(t) => {
            taxonomy.extend_from_file(t)?;
        }
        None => {
            let t = root.join("taxonomy.json");
            if t.is_file() {
                if let Err(e) = taxonomy.extend_from_file(&t) {
                    log::warn!("ignoring {e}");
                }
            }
        }
    }
    let top = list(root).map_err(io_err(root))?;
    let synsets: Vec<&(String, PathBuf)> = top
        .iter()
        .filter(|(n, p)| Taxonomy::is_synset_id(n) && p.is_dir())
        .collect();

    // Which ShapeNet version, if any: count model folders of each kind.
    let (mut v2, mut v1) = (0usize, 0usize);
    let mut shapenet: Vec<(String, Vec<(String, PathBuf)>)> = Vec::new();
    for (syn, dir) in &synsets {
        // An unreadable synset folder is skipped, not fatal.
        let Ok(children) = list(dir) else {
            log::warn!("{}: cannot list, skipped", dir.display());
            continue;
        };
        let models: Vec<(String, PathBuf)> =
            children.into_iter().filter(|(_, p)| p.is_dir()).collect();
        for (_, m) in &models {
            if m.join("models/model_normalized.obj").is_file() {
                v2 += 1;
            } else if m.join("model.obj").is_file() {
                v1 += 1;
            }
        }
        shapenet.push((syn.clone(), models));
    }

    let mut models = Vec::new();
    let layout = if v2 + v1 > 0 {
        let layout = if v2 >= v1 {
            Layout::ShapeNetV2
        } else {
            Layout::ShapeNetV1
        };
        for (syn, dirs) in shapenet {
            let category = taxonomy.name(&syn).to_string();
            for (id, dir) in dirs {
                let v2p = dir.join("models/model_normalized.obj");
                let v1p = dir.join("model.obj");
                let (path, problem) = if v2p.is_file() {
                    (v2p, None)
                } else if v1p.is_file() {
                    (v1p, None)
                } else if layout == Layout::ShapeNetV2 && !dir.join("models").is_dir() {
                    let pr = Problem::new(
                        ProblemKind::MissingModelsFolder,
                        &dir,
                        "ShapeNet v2 model folder has no models/ folder",
                    );
                    (dir, Some(pr))
                } else {
                    let want = if layout == Layout::ShapeNetV2 {
                        "models/model_normalized.obj"
                    } else {
                        "model.obj"
                    };
                    let pr = Problem::new(
                        ProblemKind::MissingModelFile,
                        &dir,
                        format!("model folder has no {want}"),
                    );
                    (dir, Some(pr))
                };
                models.push(DiscoveredModel {
                    id,
                    category: category.clone(),
                    synset: Some(syn.clone()),
                    path,
                    problem,
                });
            }
        }
        layout
    } else {
        let mut seen = std::collections::HashSet::new();
        walk_tree(root, root, 0, &mut seen, &mut models);
        disambiguate(root, &mut models);
        Layout::Tree
    };

    if !opts.categories.is_empty() {
        let want: Vec<String> = opts
            .categories
            .iter()
            .map(|c| c.trim().to_ascii_lowercase())
            .filter(|c| !c.is_empty())
            .collect();
        models.retain(|m| {
            want.iter().any(|w| {
                *w == m.category.to_ascii_lowercase() || m.synset.as_deref().is_some_and(|s| s == w)
            })
        });
    }
    models.sort_by(|a, b| (&a.category, &a.id).cmp(&(&b.category, &b.id)));
    Ok(Discovered {
        root: root.to_path_buf(),
        layout,
        models,
    })
}

fn walk_tree(
    root: &Path,
    dir: &Path,
    depth: usize,
    seen: &mut std::collections::HashSet<PathBuf>,
    out: &mut Vec<DiscoveredModel>,
) {
    // Symlinked folders are followed once each (loops would never end).
    if let Ok(real) = std::fs::canonicalize(dir) {
        if !seen.insert(real) {
            return;
        }
    }
    if depth > MAX_DEPTH {
        log::warn!(
            "{}: deeper than {MAX_DEPTH} folders, not followed",
            dir.display()
        );
        return;
    }
    let entries = match list(dir) {
        Ok(e) => e,
        Err(e) => {
            // The root was listed before; a sub-folder we cannot read is skipped.
            log::warn!("{}: cannot list ({e}), skipped", dir.display());
            return;
        }
    };
    for (name, path) in entries {
        if name.starts_with('.') {
            continue;
        }
        if path.is_dir() {
            walk_tree(root, &path, depth + 1, seen, out);
        } else if Format::from_path(&path).is_some() {
            let rel = path.strip_prefix(root).unwrap_or(&path);
            let parts: Vec<String> = rel
                .components()
                .map(|c| c.as_os_str().to_string_lossy().into_owned())
                .collect();
            let category = if parts.len() > 1 {
                parts[0].clone()
            } else {
                String::new()
            };
            let mut id = parts.join("/");
            if let Some(dot) = id.rfind('.') {
                if dot > id.rfind('/').map_or(0, |s| s + 1) {
                    id.truncate(dot);
                }
            }
            out.push(DiscoveredModel {
                id,
                category,
                synset: None,
                path,
                problem: None,
            });
        }
    }
}

/// `a/x.obj` and `a/x.glb` would share the id `a/x`: such ids keep their
/// extension so every id stays unique.
fn disambiguate(root: &Path, models: &mut [DiscoveredModel]) {
    let mut count = std::collections::HashMap::<String, usize>::new();
    for m in models.iter() {
        *count.entry(m.id.clone()).or_default() += 1;
    }
    for m in models.iter_mut() {
        if count[&m.id] > 1 {
            let rel = m.path.strip_prefix(root).unwrap_or(&m.path);
            m.id = rel
                .components()
                .map(|c| c.as_os_str().to_string_lossy().into_owned())
                .collect::<Vec<_>>()
                .join("/");
        }
    }
}
