//! Loading a model file into a normalised canonical `Mesh`: the entry point
//! that checks the file, picks the parser by extension, validates, changes
//! the frame and normalises. Parsers live in `obj` and `gltf`.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};

use super::problem::{Problem, ProblemKind};
use super::{frame::FrameSpec, validate, Aabb, Mesh};

/// How to load a model.
#[derive(Clone, Debug)]
pub struct LoadOptions {
    /// The source file's up and front axes.
    pub frame: FrameSpec,
    /// Files larger than this are refused.
    pub max_file_bytes: u64,
    /// Decode diffuse textures (needed for RGB renders, not for depth);
    /// when off, texture files are only checked for existence.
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

/// File formats the loader understands.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Format {
    Obj,
    Gltf,
    Glb,
}

impl Format {
    /// By extension (case-insensitive); `None` for anything else.
    pub fn from_path(path: &Path) -> Option<Format> {
        let ext = path.extension()?.to_str()?.to_ascii_lowercase();
        match ext.as_str() {
            "obj" => Some(Format::Obj),
            "gltf" => Some(Format::Gltf),
            "glb" => Some(Format::Glb),
            _ => None,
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
    pub path: PathBuf,
    pub format: Format,
    pub file_bytes: u64,
    /// Texture files referenced by materials and found (decoded when asked).
    pub textures_found: Vec<PathBuf>,
    /// Texture files referenced by materials but absent.
    pub textures_missing: Vec<PathBuf>,
    /// Problems that did not stop the load (all of warning severity).
    pub warnings: Vec<Problem>,
    /// Zero-area triangles removed (`mesh.triangles` no longer holds them).
    pub triangles_dropped: usize,
}

/// Why a model could not be loaded; `kind()` names it for summaries.
#[derive(Debug, thiserror::Error)]
pub enum MeshError {
    #[error("{path}: cannot read: {source}", path = .path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: {message}", path = .path.display())]
    Parse { path: PathBuf, message: String },
    #[error("{path}: no triangles", path = .path.display())]
    NoTriangles { path: PathBuf },
    #[error("{path}: empty file (0 bytes)", path = .path.display())]
    ZeroByte { path: PathBuf },
    #[error("{path}: truncated: {message}", path = .path.display())]
    Truncated { path: PathBuf, message: String },
    #[error("{path}: file is {bytes} bytes, over the limit of {limit}", path = .path.display())]
    TooLarge {
        path: PathBuf,
        bytes: u64,
        limit: u64,
    },
    #[error("{path}: unsupported: {message}", path = .path.display())]
    Unsupported { path: PathBuf, message: String },
    #[error("{path}: {count} vertices with NaN or infinite coordinates", path = .path.display())]
    NonFinite { path: PathBuf, count: usize },
    #[error("{path}: index out of range: {message}", path = .path.display())]
    IndexOutOfRange { path: PathBuf, message: String },
    #[error("{path}: degenerate geometry: {message}", path = .path.display())]
    Degenerate { path: PathBuf, message: String },
    #[error("{path}: buffer {uri} not available: {message}", path = .path.display())]
    MissingBuffer {
        path: PathBuf,
        uri: String,
        message: String,
    },
    #[error("{path}: the parser panicked: {message}", path = .path.display())]
    Panic { path: PathBuf, message: String },
}

impl MeshError {
    pub fn kind(&self) -> ProblemKind {
        match self {
            MeshError::Io { .. } => ProblemKind::UnreadableFile,
            MeshError::Parse { .. } => ProblemKind::ParseError,
            MeshError::NoTriangles { .. } => ProblemKind::NoTriangles,
            MeshError::ZeroByte { .. } => ProblemKind::ZeroByteFile,
            MeshError::Truncated { .. } => ProblemKind::TruncatedFile,
            MeshError::TooLarge { .. } => ProblemKind::FileTooLarge,
            MeshError::Unsupported { .. } => ProblemKind::UnsupportedFormat,
            MeshError::NonFinite { .. } => ProblemKind::NonFiniteVertices,
            MeshError::IndexOutOfRange { .. } => ProblemKind::IndexOutOfRange,
            MeshError::Degenerate { .. } => ProblemKind::DegenerateGeometry,
            MeshError::MissingBuffer { .. } => ProblemKind::MissingBuffer,
            MeshError::Panic { .. } => ProblemKind::LoaderPanic,
        }
    }

    /// The model file the error is about.
    pub fn path(&self) -> &Path {
        match self {
            MeshError::Io { path, .. }
            | MeshError::Parse { path, .. }
            | MeshError::NoTriangles { path }
            | MeshError::ZeroByte { path }
            | MeshError::Truncated { path, .. }
            | MeshError::TooLarge { path, .. }
            | MeshError::Unsupported { path, .. }
            | MeshError::NonFinite { path, .. }
            | MeshError::IndexOutOfRange { path, .. }
            | MeshError::Degenerate { path, .. }
            | MeshError::MissingBuffer { path, .. }
            | MeshError::Panic { path, .. } => path,
        }
    }

    /// As a `Problem` (message without the leading path).
    pub fn to_problem(&self) -> Problem {
        let full = self.to_string();
        let prefix = format!("{}: ", self.path().display());
        let message = full.strip_prefix(&prefix).unwrap_or(&full).to_string();
        Problem::new(self.kind(), self.path(), message)
    }
}

/// What a format parser hands back before validation and normalisation.
pub(crate) struct Parsed {
    pub mesh: Mesh,
    pub textures_found: Vec<PathBuf>,
    pub textures_missing: Vec<PathBuf>,
    pub warnings: Vec<Problem>,
}

/// Loads `path` into the canonical frame. Never panics: a panic inside a
/// third-party parser comes back as `MeshError::Panic`.
pub fn load(path: &Path, opts: &LoadOptions) -> Result<LoadedModel, MeshError> {
    guarded(path, || load_inner(path, opts))
}

/// Runs `f`, turning a panic into `MeshError::Panic` about `path`.
fn guarded<T>(path: &Path, f: impl FnOnce() -> Result<T, MeshError>) -> Result<T, MeshError> {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(r) => r,
        Err(payload) => {
            let message = payload
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".into());
            Err(MeshError::Panic {
                path: path.to_path_buf(),
                message,
            })
        }
    }
}

/// Reads a whole file after the size checks every format shares.
/// Reads a file a model refers to (MTL, texture, glTF buffer or image) under
/// the same size limit as model files, so no side file can exhaust memory.
pub(crate) fn read_side_file(path: &Path, max_bytes: u64) -> std::io::Result<Vec<u8>> {
    let len = std::fs::metadata(path)?.len();
    if len > max_bytes {
        return Err(std::io::Error::other(format!(
            "{len} bytes is over the {max_bytes}-byte limit"
        )));
    }
    std::fs::read(path)
}

pub(crate) fn read_checked(path: &Path, max_bytes: u64) -> Result<Vec<u8>, MeshError> {
    let io = |source| MeshError::Io {
        path: path.to_path_buf(),
        source,
    };
    let meta = std::fs::metadata(path).map_err(io)?;
    if meta.is_dir() {
        return Err(io(std::io::Error::other("is a directory")));
    }
    let bytes = meta.len();
    if bytes > max_bytes {
        return Err(MeshError::TooLarge {
            path: path.to_path_buf(),
            bytes,
            limit: max_bytes,
        });
    }
    if bytes == 0 {
        return Err(MeshError::ZeroByte {
            path: path.to_path_buf(),
        });
    }
    std::fs::read(path).map_err(io)
}

fn load_inner(path: &Path, opts: &LoadOptions) -> Result<LoadedModel, MeshError> {
    let Some(format) = Format::from_path(path) else {
        let ext = path
            .extension()
            .map(|e| e.to_string_lossy().into_owned())
            .unwrap_or_default();
        return Err(MeshError::Unsupported {
            path: path.to_path_buf(),
            message: if ext.is_empty() {
                "unsupported format (no file extension)".into()
            } else {
                format!("unsupported format .{ext} (obj, gltf, glb are supported)")
            },
        });
    };
    let data = read_checked(path, opts.max_file_bytes)?;
    let file_bytes = data.len() as u64;
    let mut parsed = match format {
        Format::Obj => super::obj::parse(path, &data, opts)?,
        Format::Gltf | Format::Glb => super::gltf::parse(path, &data, opts)?,
    };
    drop(data);
    let triangles_dropped = validate::validate(path, &mut parsed.mesh, &mut parsed.warnings)?;
    let raw_bounds = parsed.mesh.bounds().ok_or_else(|| MeshError::NoTriangles {
        path: path.to_path_buf(),
    })?;
    let mut mesh = parsed.mesh;
    opts.frame.to_canonical(&mut mesh);
    super::frame::normalise(&mut mesh);
    let dims = mesh.dims();
    Ok(LoadedModel {
        mesh,
        raw_bounds,
        dims,
        path: path.to_path_buf(),
        format,
        file_bytes,
        textures_found: parsed.textures_found,
        textures_missing: parsed.textures_missing,
        warnings: parsed.warnings,
        triangles_dropped,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_panicking_parser_becomes_a_loader_panic_problem() {
        let r: Result<(), MeshError> = guarded(Path::new("m.obj"), || {
            let v: Vec<u32> = Vec::new();
            let i = v.len() + 3;
            Err(MeshError::NoTriangles {
                path: PathBuf::from(format!("{}", v[i])),
            })
        });
        let e = r.unwrap_err();
        assert_eq!(e.kind(), ProblemKind::LoaderPanic);
        assert_eq!(e.path(), Path::new("m.obj"));
        let p = e.to_problem();
        assert!(p.message.contains("panicked"), "{}", p.message);
        assert!(p.message.contains("index out of bounds"), "{}", p.message);
    }

    #[test]
    fn problem_message_drops_the_path_prefix() {
        let e = MeshError::ZeroByte {
            path: PathBuf::from("/d/a.obj"),
        };
        assert_eq!(e.to_string(), "/d/a.obj: empty file (0 bytes)");
        let p = e.to_problem();
        assert_eq!(p.message, "empty file (0 bytes)");
        assert_eq!(p.kind.kind(), "zero_byte_file");
    }
}
