//! Loading a model file into a normalised canonical `Mesh`: the entry point
//! that checks the file, picks the parser by extension, validates, changes
//! the frame and normalises. Parsers live in `obj` and `gltf`.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};

use super::problem::{Problem, ProblemKind};
use super::side::{ReadError, SideFiles};
use super::{axes::Axes, validate, Aabb, Mesh};

/// How to load a model.
#[derive(Clone, Debug)]
pub struct LoadOptions {
    /// The source file's up and front axes.
    pub axes: Axes,
    /// Files larger than this are refused (the model file and each side
    /// file: MTL, texture, glTF buffer or image).
    pub max_file_bytes: u64,
    /// Decode diffuse textures (needed for RGB renders, not for depth);
    /// when off, texture files are only checked for existence.
    pub load_textures: bool,
    /// The collection root, when the model is part of one: side files may
    /// lie anywhere under it as well as in the model's own folder tree
    /// (`mesh::side::model_tree`). `None`: the model's tree only.
    pub root: Option<PathBuf>,
    /// Caps on what a model may make the loader allocate.
    pub limits: Limits,
}

impl Default for LoadOptions {
    fn default() -> Self {
        LoadOptions {
            axes: Axes::SHAPENET,
            max_file_bytes: 512 << 20,
            load_textures: false,
            root: None,
            limits: Limits::default(),
        }
    }
}

/// Default [`Limits::max_vertices`]: 50 M vertices (600 MB of positions).
pub const MAX_VERTICES: u64 = 50_000_000;
/// Default [`Limits::max_triangles`]: 100 M triangles (1.2 GB of indices).
pub const MAX_TRIANGLES: u64 = 100_000_000;
/// Default [`Limits::max_node_depth`].
pub const MAX_NODE_DEPTH: usize = 256;
/// Default [`Limits::max_node_visits`]: 4 Mi.
pub const MAX_NODE_VISITS: u64 = 1 << 22;
/// Default [`Limits::max_buffer_bytes`]: 1 GiB.
pub const MAX_BUFFER_BYTES: u64 = 1 << 30;
/// Default [`Limits::max_texture_pixels`]: 200 M pixels (600 MB of RGB).
pub const MAX_TEXTURE_PIXELS: u64 = 200_000_000;

/// Caps on what one model may make the loader allocate. Counts in a file
/// (a glTF accessor's `count`, a node tree that instances a mesh many
/// times over, an image header's size) can ask for far more memory than
/// the file holds, and a failed allocation aborts the whole process: each
/// cap is checked *before* allocating, and a model over one fails with
/// [`MeshError::LimitExceeded`] (textures: a warning, the texture dropped).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Limits {
    /// Vertices of the loaded mesh, counted over every instance a glTF
    /// node tree makes (never more than 2³² − 1: indices are `u32`).
    pub max_vertices: u64,
    /// Triangles of the loaded mesh, counted the same way.
    pub max_triangles: u64,
    /// Deepest glTF node (the scene's roots are at depth 0).
    pub max_node_depth: usize,
    /// glTF node instances over the whole tree, each instance's mesh
    /// primitives counted too: the walk's work (shared children make a
    /// small file expand exponentially even without vertices).
    pub max_node_visits: u64,
    /// Bytes of all glTF buffers together (a buffer named many times
    /// counts once).
    pub max_buffer_bytes: u64,
    /// Decoded texture pixels of all a model's textures together; each
    /// texture is also capped at `texture::MAX_IMAGE_PIXELS`.
    pub max_texture_pixels: u64,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_vertices: MAX_VERTICES,
            max_triangles: MAX_TRIANGLES,
            max_node_depth: MAX_NODE_DEPTH,
            max_node_visits: MAX_NODE_VISITS,
            max_buffer_bytes: MAX_BUFFER_BYTES,
            max_texture_pixels: MAX_TEXTURE_PIXELS,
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
    /// The model asks for more than a [`Limits`] cap allows (checked
    /// before allocating).
    #[error("{path}: over a limit: {message}", path = .path.display())]
    LimitExceeded { path: PathBuf, message: String },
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
            MeshError::LimitExceeded { .. } => ProblemKind::LimitExceeded,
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
            | MeshError::Panic { path, .. }
            | MeshError::LimitExceeded { path, .. } => path,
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
    guarded(path, || {
        let format = format_of(path)?;
        let data = read_checked(path, opts.max_file_bytes)?;
        load_inner(path, format, &data, opts)
    })
}

/// [`load`] for a model already in memory (fuzz targets, tests): `path`
/// names it, picks the format by its extension and is where side files
/// (MTL, textures, glTF buffers) are looked for, under the same checks.
pub fn load_bytes(path: &Path, data: &[u8], opts: &LoadOptions) -> Result<LoadedModel, MeshError> {
    guarded(path, || {
        let format = format_of(path)?;
        let bytes = data.len() as u64;
        if bytes > opts.max_file_bytes {
            return Err(MeshError::TooLarge {
                path: path.to_path_buf(),
                bytes,
                limit: opts.max_file_bytes,
            });
        }
        if bytes == 0 {
            return Err(MeshError::ZeroByte {
                path: path.to_path_buf(),
            });
        }
        load_inner(path, format, data, opts)
    })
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

/// Reads a model file: a regular file only (a FIFO would block forever, a
/// device never end), at most `max_bytes` of it, counted while reading.
pub(crate) fn read_checked(path: &Path, max_bytes: u64) -> Result<Vec<u8>, MeshError> {
    let data = super::side::read_regular(path, max_bytes, false).map_err(|e| match e {
        ReadError::Io(source) => MeshError::Io {
            path: path.to_path_buf(),
            source,
        },
        ReadError::NotRegular(kind) => MeshError::Io {
            path: path.to_path_buf(),
            source: std::io::Error::other(format!("not a regular file: {kind}")),
        },
        ReadError::TooLarge { bytes, limit } => MeshError::TooLarge {
            path: path.to_path_buf(),
            bytes,
            limit,
        },
    })?;
    if data.is_empty() {
        return Err(MeshError::ZeroByte {
            path: path.to_path_buf(),
        });
    }
    Ok(data)
}

/// The format from `path`'s extension, or why it has none we read.
fn format_of(path: &Path) -> Result<Format, MeshError> {
    Format::from_path(path).ok_or_else(|| {
        let ext = path
            .extension()
            .map(|e| e.to_string_lossy().into_owned())
            .unwrap_or_default();
        MeshError::Unsupported {
            path: path.to_path_buf(),
            message: if ext.is_empty() {
                "unsupported format (no file extension)".into()
            } else {
                format!("unsupported format .{ext} (obj, gltf, glb are supported)")
            },
        }
    })
}

fn load_inner(
    path: &Path,
    format: Format,
    data: &[u8],
    opts: &LoadOptions,
) -> Result<LoadedModel, MeshError> {
    let file_bytes = data.len() as u64;
    let side = SideFiles::new(path, opts.root.as_deref());
    let mut parsed = match format {
        Format::Obj => super::obj::parse(path, data, opts, &side)?,
        Format::Gltf | Format::Glb => super::gltf::parse(path, data, opts, &side)?,
    };
    let (nv, nt) = (parsed.mesh.positions.len(), parsed.mesh.triangles.len());
    let l = &opts.limits;
    if nv as u64 > l.max_vertices || nt as u64 > l.max_triangles {
        return Err(MeshError::LimitExceeded {
            path: path.to_path_buf(),
            message: format!(
                "{nv} vertices and {nt} triangles; the limits are {} and {}",
                l.max_vertices, l.max_triangles
            ),
        });
    }
    let triangles_dropped = validate::validate(path, &mut parsed.mesh, &mut parsed.warnings)?;
    let raw_bounds = parsed.mesh.bounds().ok_or_else(|| MeshError::NoTriangles {
        path: path.to_path_buf(),
    })?;
    let mut mesh = parsed.mesh;
    opts.axes.to_canonical(&mut mesh);
    super::axes::normalise(&mut mesh);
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
