//! Synset ids → category names: the 12 Pascal3D+ categories built in,
//! extendable from a ShapeNet `taxonomy.json`.

use std::collections::BTreeMap;
use std::path::Path;

use super::DatasetError;

/// The Pascal3D+ categories and their ShapeNet synsets (watercraft counts
/// as boat: ShapeNetCore v2 has no boat synset).
pub const PASCAL3D: [(&str, &str); 13] = [
    ("02691156", "aeroplane"),
    ("02834778", "bicycle"),
    ("02858304", "boat"),
    ("04530566", "boat"),
    ("02876657", "bottle"),
    ("02924116", "bus"),
    ("02958343", "car"),
    ("03001627", "chair"),
    ("04379243", "diningtable"),
    ("03790512", "motorbike"),
    ("04256520", "sofa"),
    ("04468005", "train"),
    ("03211117", "tvmonitor"),
];

/// A synset → name table.
#[derive(Clone, Debug)]
pub struct Taxonomy {
    names: BTreeMap<String, String>,
}

#[derive(serde::Deserialize)]
struct Entry {
    #[serde(rename = "synsetId")]
    synset_id: String,
    name: String,
}

impl Default for Taxonomy {
    fn default() -> Self {
        Taxonomy {
            names: PASCAL3D
                .iter()
                .map(|(s, n)| (s.to_string(), n.to_string()))
                .collect(),
        }
    }
}

impl Taxonomy {
    /// Adds the entries of a ShapeNet `taxonomy.json` (array of
    /// `{synsetId, name, children, numInstances}`); the built-in Pascal3D+
    /// names win, others take the first comma-separated word of `name`.
    pub fn extend_from_file(&mut self, path: &Path) -> Result<usize, DatasetError> {
        let bytes = std::fs::read(path).map_err(|source| DatasetError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let entries: Vec<Entry> =
            serde_json::from_slice(&bytes).map_err(|e| DatasetError::Taxonomy {
                path: path.to_path_buf(),
                message: e.to_string(),
            })?;
        let mut added = 0;
        for e in entries {
            let name = e.name.split(',').next().unwrap_or("").trim().to_string();
            if name.is_empty() || self.names.contains_key(&e.synset_id) {
                continue;
            }
            self.names.insert(e.synset_id, name);
            added += 1;
        }
        Ok(added)
    }

    /// The category name of a synset; unknown synsets keep their id.
    pub fn name<'a>(&'a self, synset: &'a str) -> &'a str {
        self.names.get(synset).map(String::as_str).unwrap_or(synset)
    }

    /// Whether `name` looks like a WordNet synset id (8 digits).
    pub fn is_synset_id(name: &str) -> bool {
        name.len() == 8 && name.bytes().all(|b| b.is_ascii_digit())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtin_names_and_unknown_ids() {
        let t = Taxonomy::default();
        assert_eq!(t.name("03001627"), "chair");
        assert_eq!(t.name("04530566"), "boat");
        assert_eq!(t.name("99999999"), "99999999");
        assert!(Taxonomy::is_synset_id("02691156"));
        assert!(!Taxonomy::is_synset_id("chair"));
    }

    #[test]
    fn taxonomy_file_extends_but_does_not_override() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("taxonomy.json");
        std::fs::write(
            &p,
            r#"[{"synsetId":"02747177","name":"ashcan,trash can,garbage can","children":[],"numInstances":343},
               {"synsetId":"02691156","name":"airplane,aeroplane,plane","children":["1"],"numInstances":4045}]"#,
        )
        .unwrap();
        let mut t = Taxonomy::default();
        assert_eq!(t.extend_from_file(&p).unwrap(), 1);
        assert_eq!(t.name("02747177"), "ashcan");
        assert_eq!(t.name("02691156"), "aeroplane");
        std::fs::write(&p, "{not json").unwrap();
        assert!(matches!(
            t.extend_from_file(&p),
            Err(DatasetError::Taxonomy { .. })
        ));
    }
}
