//! Reading an `annotations.jsonl`: the query crops that `eval`, `demo` and
//! `bench --e2e` consume, whoever wrote them (`gen-queries`, the Pascal3D+
//! converter in `tools/train/pascal3d.py`, a Blender script).
//!
//! [`QueryRecord`] holds the fields a reader relies on, typed, so a missing or
//! malformed field is an error that names the file and line instead of a
//! silent empty string. The full record `gen-queries` writes is
//! [`crate::synth::Annotation`]; every one of those is also a `QueryRecord`
//! (a test checks it).

use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Vector3};
use serde::Deserialize;

use crate::pose::pnp::Intrinsics;

/// One annotated query crop.
#[derive(Clone, Debug, Deserialize)]
pub struct QueryRecord {
    /// The crop, relative to the annotations file's folder (or absolute).
    pub image: String,
    pub category: String,
    pub model_id: String,
    /// Rotation object → camera (OpenCV axes).
    #[serde(rename = "R")]
    pub r: [[f64; 3]; 3],
    /// Translation (object origin in the camera frame); `gen-queries` always
    /// writes it, the silhouette setups need it.
    #[serde(default)]
    pub t: Option<[f64; 3]>,
    /// The crop's camera.
    #[serde(rename = "K")]
    pub k: [[f64; 3]; 3],
    /// The rendered depth of the object (its true silhouette), when written.
    #[serde(default)]
    pub depth: Option<String>,
    /// The model's symmetry order about its up axis (object +Z):
    /// 1 none, n an n-fold turn (2, 4, ...), 0 continuous
    /// ([`crate::synth::symmetry::Order`]). `gen-queries` writes it; absent,
    /// `eval` finds it by rendering the model.
    #[serde(default)]
    pub symmetry: Option<u32>,
}

/// The largest discrete symmetry order an annotation may give (a larger
/// one is a corrupt field, not a shape).
pub const MAX_SYMMETRY_ORDER: u32 = 360;

impl QueryRecord {
    pub fn rotation(&self) -> Matrix3<f64> {
        Matrix3::from_fn(|i, j| self.r[i][j])
    }

    pub fn translation(&self) -> Option<Vector3<f64>> {
        self.t.map(Vector3::from)
    }

    pub fn intrinsics(&self) -> Intrinsics {
        Intrinsics {
            fx: self.k[0][0],
            fy: self.k[1][1],
            cx: self.k[0][2],
            cy: self.k[1][2],
        }
    }
}

/// Why an annotations file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum AnnotationError {
    #[error("{}: cannot read: {source}", path.display())]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{}: line {line}: {message}", path.display())]
    Line {
        path: PathBuf,
        line: usize,
        message: String,
    },
}

/// The records of one annotations file.
#[derive(Clone, Debug)]
pub struct Annotations {
    pub path: PathBuf,
    /// (1-based line number, record), in file order; blank lines skipped.
    pub records: Vec<(usize, QueryRecord)>,
}

impl Annotations {
    /// Reads `path` (a file, or a folder holding `annotations.jsonl`), at most
    /// `limit` records; a line that does not parse is an error naming it.
    pub fn read(path: &Path, limit: Option<usize>) -> Result<Self, AnnotationError> {
        let path = if path.is_dir() {
            path.join("annotations.jsonl")
        } else {
            path.to_path_buf()
        };
        let text = std::fs::read_to_string(&path).map_err(|source| AnnotationError::Read {
            path: path.clone(),
            source,
        })?;
        let mut records = Vec::new();
        for (n, line) in text.lines().enumerate() {
            if line.trim().is_empty() {
                continue;
            }
            if limit.is_some_and(|l| records.len() >= l) {
                break;
            }
            let r =
                serde_json::from_str::<QueryRecord>(line).map_err(|e| AnnotationError::Line {
                    path: path.clone(),
                    line: n + 1,
                    message: e.to_string(),
                })?;
            if let Some(o) = r.symmetry.filter(|&o| o > MAX_SYMMETRY_ORDER) {
                return Err(AnnotationError::Line {
                    path: path.clone(),
                    line: n + 1,
                    message: format!(
                        "symmetry {o}: not an order (0 continuous, 1 none, 2..={MAX_SYMMETRY_ORDER})"
                    ),
                });
            }
            records.push((n + 1, r));
        }
        Ok(Annotations { path, records })
    }

    /// The folder that relative file names are resolved against.
    pub fn dir(&self) -> &Path {
        self.path.parent().unwrap_or(Path::new("."))
    }

    /// `name` (an image or depth field) resolved against [`Self::dir`].
    pub fn resolve(&self, name: &str) -> PathBuf {
        self.dir().join(name)
    }

    /// An error about record `line` (for its consumers' own checks).
    pub fn error(&self, line: usize, message: impl Into<String>) -> AnnotationError {
        AnnotationError::Line {
            path: self.path.clone(),
            line,
            message: message.into(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(text: &str) -> (tempfile::TempDir, PathBuf) {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("annotations.jsonl");
        std::fs::write(&p, text).unwrap();
        (d, p)
    }

    const LINE: &str = r#"{"image":"images/0.png","category":"chair","model_id":"m1","R":[[1,0,0],[0,1,0],[0,0,1]],"t":[0,0,2.5],"K":[[100,0,32],[0,110,30],[0,0,1]],"extra":1}"#;

    #[test]
    fn typed_fields_and_camera() {
        let (d, p) = write(&format!("{LINE}\n\n{LINE}\n"));
        let a = Annotations::read(d.path(), None).unwrap();
        assert_eq!(a.path, p);
        assert_eq!(a.records.len(), 2);
        assert_eq!(a.records[1].0, 3);
        let r = &a.records[0].1;
        let k = r.intrinsics();
        assert_eq!((k.fx, k.fy, k.cx, k.cy), (100.0, 110.0, 32.0, 30.0));
        assert_eq!(r.translation().unwrap().z, 2.5);
        assert_eq!(r.rotation(), Matrix3::identity());
        assert!(r.depth.is_none());
        assert!(r.symmetry.is_none());
        assert_eq!(a.resolve(&r.image), d.path().join("images/0.png"));
        assert_eq!(Annotations::read(&p, Some(1)).unwrap().records.len(), 1);
    }

    #[test]
    fn a_missing_or_malformed_field_names_file_and_line() {
        let no_model = LINE.replace(r#""model_id":"m1","#, "");
        let (_d, p) = write(&format!("{LINE}\n{no_model}\n"));
        let e = Annotations::read(&p, None).unwrap_err().to_string();
        assert!(
            e.contains("annotations.jsonl: line 2") && e.contains("model_id"),
            "{e}"
        );
        let bad_k = LINE.replace("[0,0,1]]", "[0,0]]");
        let (_d, p) = write(&bad_k);
        let e = Annotations::read(&p, None).unwrap_err().to_string();
        assert!(e.contains("line 1"), "{e}");
        let sym = LINE.replace(r#""extra":1"#, r#""symmetry":4"#);
        let (_d, p) = write(&format!("{sym}\n"));
        assert_eq!(
            Annotations::read(&p, None).unwrap().records[0].1.symmetry,
            Some(4)
        );
        let bad_sym = LINE.replace(r#""extra":1"#, r#""symmetry":100000"#);
        let (_d, p) = write(&format!("{LINE}\n{bad_sym}\n"));
        let e = Annotations::read(&p, None).unwrap_err().to_string();
        assert!(e.contains("line 2") && e.contains("symmetry"), "{e}");
        let e = Annotations::read(Path::new("/nonexistent/a.jsonl"), None).unwrap_err();
        assert!(e.to_string().contains("cannot read"), "{e}");
    }
}
