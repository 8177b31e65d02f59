//! glTF 2.0 (`.gltf` JSON and `.glb` binary) via the `gltf` crate without its
//! `import` feature: buffers and images are resolved here (GLB binary chunk,
//! `data:` base64 URIs, files beside the model), the default scene's node
//! tree is walked with its transforms applied, and triangle, strip and fan
//! primitives are gathered into one mesh.
//!
//! Files beside the model are read only from inside its trees
//! (`super::side`). Before anything is read, `Plan` checks every accessor
//! the walk will read against its buffer view, and counts the vertices and
//! triangles the node tree instances: a small file can otherwise ask for
//! gigabytes (a node whose children are one node many times over, several
//! levels deep; a sparse accessor of 3·10⁹ zeros), and a failed allocation
//! aborts the process.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use base64::Engine as _;
use gltf::mesh::Mode;

use super::load::{Limits, LoadOptions, MeshError, Parsed};
use super::problem::{Problem, ProblemKind};
use super::side::{SideError, SideFiles};
use super::{texture, Material, Mesh, Texture};

type Mat4 = [[f32; 4]; 4];
const IDENTITY: Mat4 = [
    [1.0, 0.0, 0.0, 0.0],
    [0.0, 1.0, 0.0, 0.0],
    [0.0, 0.0, 1.0, 0.0],
    [0.0, 0.0, 0.0, 1.0],
];
const CHUNK_JSON: u32 = 0x4E4F_534A;
const CHUNK_BIN: u32 = 0x004E_4942;

/// Parses glTF/GLB bytes already read from `path`; buffers and images
/// beside it are read only from inside the model's trees (`side`).
pub(crate) fn parse(
    path: &Path,
    data: &[u8],
    opts: &LoadOptions,
    side: &SideFiles,
) -> Result<Parsed, MeshError> {
    let p = || path.to_path_buf();
    let (json, blob) = if data.starts_with(b"glTF") {
        split_glb(path, data)?
    } else {
        (data, None)
    };
    let value: serde_json::Value = serde_json::from_slice(json).map_err(|e| {
        if e.is_eof() {
            MeshError::Truncated {
                path: p(),
                message: format!("JSON ends early: {e}"),
            }
        } else {
            MeshError::Parse {
                path: p(),
                message: format!("glTF JSON: {e}"),
            }
        }
    })?;
    let version = value
        .get("asset")
        .and_then(|a| a.get("version"))
        .map(|v| match v {
            serde_json::Value::String(s) => s.clone(),
            other => other.to_string(),
        });
    match version.as_deref() {
        Some(v) if v.starts_with('2') => {}
        Some(v) if v.starts_with('1') || v.starts_with("0.") => {
            return Err(MeshError::Unsupported {
                path: p(),
                message: format!("glTF 1.0 (asset.version {v}); only glTF 2.0 is read"),
            })
        }
        Some(v) => {
            return Err(MeshError::Unsupported {
                path: p(),
                message: format!("glTF asset.version {v}; only glTF 2.0 is read"),
            })
        }
        // glTF 1.0 files often have no asset block at all, and 1.0's
        // top-level collections are objects rather than arrays.
        None if value.get("meshes").is_some_and(|m| m.is_object()) => {
            return Err(MeshError::Unsupported {
                path: p(),
                message: "glTF 1.0 (no asset.version, object-style collections)".into(),
            })
        }
        None => {
            return Err(MeshError::Parse {
                path: p(),
                message: "glTF JSON has no asset.version".into(),
            })
        }
    }
    let root: gltf::json::Root = serde_json::from_value(value).map_err(|e| MeshError::Parse {
        path: p(),
        message: format!("glTF schema: {e}"),
    })?;
    validate_json(path, &root)?;
    let doc = gltf::Document::from_json_without_validation(root);
    let dir = path.parent().unwrap_or(Path::new("."));
    let buffers = load_buffers(path, dir, &doc, blob, opts, side)?;
    let scene = doc.default_scene().or_else(|| doc.scenes().next());
    let roots: Vec<gltf::Node> = match &scene {
        Some(scene) => scene.nodes().collect(),
        None => {
            // No scene: every node that is nobody's child is a root.
            let mut is_child = vec![false; doc.nodes().len()];
            for n in doc.nodes() {
                for c in n.children() {
                    is_child[c.index()] = true;
                }
            }
            doc.nodes().filter(|n| !is_child[n.index()]).collect()
        }
    };
    Plan::new(path, &doc, &buffers, &opts.limits).check(&roots)?;
    let mut b = Builder {
        path,
        dir,
        opts,
        side,
        buffers: &buffers,
        mesh: Mesh::default(),
        uvs: Vec::new(),
        any_uv: false,
        mat_map: HashMap::new(),
        tex_cache: HashMap::new(),
        file_tex: HashMap::new(),
        textures_found: Vec::new(),
        textures_missing: Vec::new(),
        warnings: Vec::new(),
        skipped: Vec::new(),
        visits: 0,
        pixel_budget: opts.limits.max_texture_pixels,
    };
    for node in &roots {
        b.walk(node, IDENTITY, 0)?;
    }
    if !b.skipped.is_empty() {
        let list = b.skipped.join(", ");
        b.warnings.push(Problem::new(
            ProblemKind::SkippedPrimitives,
            path,
            format!("skipped {} primitives: {list}", b.skipped.len()),
        ));
    }
    let mut mesh = b.mesh;
    if b.any_uv {
        mesh.uvs = b.uvs;
    }
    if mesh.materials.len() <= 1 && mesh.materials.iter().all(|m| *m == Material::default()) {
        mesh.materials.clear();
        mesh.material_ids.clear();
    }
    Ok(Parsed {
        mesh,
        textures_found: b.textures_found,
        textures_missing: b.textures_missing,
        warnings: b.warnings,
    })
}

/// The `gltf` crate's validation, except that a POSITION accessor without
/// `min`/`max` (required by the spec, often absent in exporters' output) is
/// accepted: we compute boxes from the vertices anyway.
fn validate_json(path: &Path, root: &gltf::json::Root) -> Result<(), MeshError> {
    use gltf::json::validation::{Error, Validate};
    let mut errors = Vec::new();
    let mut unsupported = Vec::new();
    root.validate(root, gltf::json::Path::new, &mut |path, error| {
        let path = path();
        if matches!(error, Error::Unsupported) && path.as_str().starts_with("extensionsRequired") {
            unsupported.push(path.as_str().to_string());
        }
        let lenient = matches!(error, Error::Missing)
            && (path.as_str().ends_with(".min") || path.as_str().ends_with(".max"));
        if !lenient {
            errors.push(format!("{}: {error}", path.as_str()));
        }
    });
    if errors.is_empty() {
        return Ok(());
    }
    if !unsupported.is_empty() {
        // e.g. Draco compression: a format we cannot read, not a broken file.
        let names: Vec<&str> = root
            .extensions_required
            .iter()
            .enumerate()
            .filter(|(i, _)| {
                unsupported
                    .iter()
                    .any(|u| u.starts_with(&format!("extensionsRequired[{i}]")))
            })
            .map(|(_, e)| e.as_str())
            .collect();
        return Err(MeshError::Unsupported {
            path: path.to_path_buf(),
            message: format!("required glTF extension {} not supported", names.join(", ")),
        });
    }
    let n = errors.len();
    errors.truncate(3);
    let more = if n > 3 {
        format!(" (and {} more)", n - 3)
    } else {
        String::new()
    };
    Err(MeshError::Parse {
        path: path.to_path_buf(),
        message: format!("invalid glTF: {}{more}", errors.join("; ")),
    })
}

/// Splits a GLB container into its JSON and BIN chunks, checking lengths
/// (a GLB whose header promises more bytes than the file has is truncated).
fn split_glb<'a>(path: &Path, data: &'a [u8]) -> Result<(&'a [u8], Option<&'a [u8]>), MeshError> {
    let trunc = |message: String| MeshError::Truncated {
        path: path.to_path_buf(),
        message,
    };
    let u32_at = |o: usize| {
        data.get(o..o + 4)
            .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    };
    let version = u32_at(4).ok_or_else(|| trunc("GLB header cut short".into()))?;
    if version == 1 {
        return Err(MeshError::Unsupported {
            path: path.to_path_buf(),
            message: "glTF 1.0 (binary glTF version 1); only glTF 2.0 is read".into(),
        });
    }
    if version != 2 {
        return Err(MeshError::Unsupported {
            path: path.to_path_buf(),
            message: format!("GLB version {version}; only version 2 is read"),
        });
    }
    let length = u32_at(8).ok_or_else(|| trunc("GLB header cut short".into()))? as usize;
    if length > data.len() {
        return Err(trunc(format!(
            "GLB header says {length} bytes, file has {}",
            data.len()
        )));
    }
    let mut off = 12;
    let mut json = None;
    let mut bin = None;
    while off + 8 <= length {
        let clen = u32_at(off).unwrap_or(0) as usize;
        let ctype = u32_at(off + 4).unwrap_or(0);
        let start = off + 8;
        let end = start
            .checked_add(clen)
            .filter(|&e| e <= length)
            .ok_or_else(|| trunc(format!("GLB chunk at byte {off} runs past the end")))?;
        match ctype {
            CHUNK_JSON if json.is_none() => json = Some(&data[start..end]),
            CHUNK_BIN if bin.is_none() => bin = Some(&data[start..end]),
            _ => {}
        }
        off = end;
    }
    let json = json.ok_or_else(|| MeshError::Parse {
        path: path.to_path_buf(),
        message: "GLB has no JSON chunk".into(),
    })?;
    Ok((json, bin))
}

/// Decodes a `data:` URI (base64 only) or `None` when `uri` is not one.
fn data_uri(uri: &str) -> Option<Result<Vec<u8>, String>> {
    let rest = uri.strip_prefix("data:")?;
    let Some((meta, payload)) = rest.split_once(',') else {
        return Some(Err("data URI without a comma".into()));
    };
    if !meta.ends_with(";base64") {
        return Some(Err("data URI is not base64".into()));
    }
    Some(
        base64::engine::general_purpose::STANDARD
            .decode(payload.trim())
            .map_err(|e| format!("base64: {e}")),
    )
}

/// Undoes %XX escapes in a relative URI.
fn percent_decode(uri: &str) -> String {
    let hex = |c: u8| (c as char).to_digit(16).map(|d| d as u8);
    let b = uri.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'%' && i + 2 < b.len() {
            if let (Some(h), Some(l)) = (hex(b[i + 1]), hex(b[i + 2])) {
                out.push(h * 16 + l);
                i += 3;
                continue;
            }
        }
        out.push(b[i]);
        i += 1;
    }
    String::from_utf8_lossy(&out).into_owned()
}

/// Why a URI with a scheme other than `data:` is not followed (`file:`,
/// `http:`, …), or `None` for a relative reference.
fn foreign_scheme(uri: &str) -> Option<String> {
    let (scheme, _) = uri.split_once(':')?;
    let is_scheme = scheme.len() >= 2
        && scheme.starts_with(|c: char| c.is_ascii_alphabetic())
        && scheme
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '+' | '-' | '.'));
    is_scheme.then(|| format!("a {scheme}: URI (only data: URIs and relative paths are read)"))
}

/// The bytes of every buffer. The GLB BIN chunk and a file named by several
/// buffers are held once; all of them together are capped at
/// `Limits::max_buffer_bytes`.
fn load_buffers(
    path: &Path,
    dir: &Path,
    doc: &gltf::Document,
    blob: Option<&[u8]>,
    opts: &LoadOptions,
    side: &SideFiles,
) -> Result<Vec<Arc<[u8]>>, MeshError> {
    let max_total = opts.limits.max_buffer_bytes;
    let mut total = 0u64;
    let mut bin: Option<Arc<[u8]>> = None;
    let mut files: HashMap<PathBuf, Arc<[u8]>> = HashMap::new();
    let mut out = Vec::new();
    for buf in doc.buffers() {
        let missing = |uri: &str, message: String| MeshError::MissingBuffer {
            path: path.to_path_buf(),
            uri: uri.to_string(),
            message,
        };
        let mut add = |n: usize| {
            total = total.saturating_add(n as u64);
            if total > max_total {
                Err(MeshError::LimitExceeded {
                    path: path.to_path_buf(),
                    message: format!(
                        "buffer {}: the buffers hold more than {max_total} bytes together",
                        buf.index()
                    ),
                })
            } else {
                Ok(())
            }
        };
        let bytes: Arc<[u8]> = match buf.source() {
            gltf::buffer::Source::Bin => {
                let blob = blob
                    .ok_or_else(|| missing("GLB BIN chunk", "the file has no BIN chunk".into()))?;
                match &bin {
                    Some(b) => b.clone(),
                    None => {
                        add(blob.len())?;
                        let b: Arc<[u8]> = blob.into();
                        bin = Some(b.clone());
                        b
                    }
                }
            }
            gltf::buffer::Source::Uri(uri) => match data_uri(uri) {
                Some(r) => {
                    let v = r.map_err(|e| MeshError::Parse {
                        path: path.to_path_buf(),
                        message: format!("buffer {}: {e}", buf.index()),
                    })?;
                    add(v.len())?;
                    v.into()
                }
                None => {
                    let checked = match foreign_scheme(uri) {
                        Some(reason) => Err(SideError::Refused {
                            shown: PathBuf::from(uri),
                            reason,
                        }),
                        None => side.check(dir, &percent_decode(uri)),
                    };
                    let p = checked.map_err(|e| {
                        missing(uri, format!("{}: {}", e.shown().display(), e.describe()))
                    })?;
                    match files.get(&p.open) {
                        Some(b) => b.clone(),
                        None => {
                            let v = super::side::read_regular(&p.open, opts.max_file_bytes, true)
                                .map_err(|e| {
                                let e = e.into_side(p.shown.clone());
                                missing(uri, format!("{}: {}", e.shown().display(), e.describe()))
                            })?;
                            add(v.len())?;
                            let b: Arc<[u8]> = v.into();
                            files.insert(p.open, b.clone());
                            b
                        }
                    }
                }
            },
        };
        if bytes.len() < buf.length() {
            return Err(MeshError::Truncated {
                path: path.to_path_buf(),
                message: format!(
                    "buffer {} has {} bytes, {} declared",
                    buf.index(),
                    bytes.len(),
                    buf.length()
                ),
            });
        }
        out.push(bytes);
    }
    Ok(out)
}

/// Vertices, triangles, node instances and the depth below, of a node
/// with everything under it (each shared child counted every time).
#[derive(Clone, Copy, Default)]
struct Counts {
    vertices: u64,
    triangles: u64,
    visits: u64,
    height: usize,
}

/// The check before the walk: every accessor the walk reads lies inside
/// its buffer view and buffer, and the node tree's instanced totals, depth
/// and node instances are within `Limits`. Counting is memoised per node
/// and mesh, so a tree that would expand to 10¹⁸ vertices costs only a
/// pass over its nodes.
struct Plan<'a> {
    path: &'a Path,
    bounds: Bounds<'a>,
    limits: &'a Limits,
    meshes: Vec<Option<(u64, u64)>>,
    /// None: not seen; Some(None): on the current path; Some(Some(c)): done.
    nodes: Vec<Option<Option<Counts>>>,
}

impl<'a> Plan<'a> {
    fn new(
        path: &'a Path,
        doc: &gltf::Document,
        buffers: &'a [Arc<[u8]>],
        limits: &'a Limits,
    ) -> Self {
        Plan {
            path,
            bounds: Bounds { path, buffers },
            limits,
            meshes: vec![None; doc.meshes().len()],
            nodes: vec![None; doc.nodes().len()],
        }
    }

    fn limit(&self, message: String) -> MeshError {
        self.bounds.limit(message)
    }

    fn parse_err(&self, message: String) -> MeshError {
        self.bounds.parse_err(message)
    }

    fn check(&mut self, roots: &[gltf::Node]) -> Result<(), MeshError> {
        let mut total = Counts::default();
        for r in roots {
            let c = self.node(r, 0)?;
            total.vertices = total.vertices.saturating_add(c.vertices);
            total.triangles = total.triangles.saturating_add(c.triangles);
            total.visits = total.visits.saturating_add(c.visits);
        }
        let l = self.limits;
        if total.visits > l.max_node_visits {
            return Err(self.limit(format!(
                "the node tree makes {} node instances (primitives included), over the limit of {} (shared children?)",
                total.visits, l.max_node_visits
            )));
        }
        // Triangles index vertices with u32: never more than that, whatever
        // the limit says.
        let max_vertices = l.max_vertices.min(u32::MAX as u64);
        if total.vertices > max_vertices {
            return Err(self.limit(format!(
                "the node tree instances {} vertices, over the limit of {max_vertices}",
                total.vertices
            )));
        }
        if total.triangles > l.max_triangles {
            return Err(self.limit(format!(
                "the node tree instances {} triangles, over the limit of {}",
                total.triangles, l.max_triangles
            )));
        }
        Ok(())
    }

    fn node(&mut self, node: &gltf::Node, depth: usize) -> Result<Counts, MeshError> {
        let max_depth = self.limits.max_node_depth;
        let i = node.index();
        match self.nodes[i] {
            Some(Some(c)) => {
                if depth + c.height > max_depth {
                    return Err(self.limit(format!(
                        "node tree deeper than {max_depth} (node {i} at depth {depth})"
                    )));
                }
                return Ok(c);
            }
            Some(None) => {
                return Err(self.parse_err(format!(
                    "node {i} is its own ancestor (a cycle in the node tree)"
                )))
            }
            None => {}
        }
        if depth > max_depth {
            return Err(self.limit(format!(
                "node tree deeper than {max_depth} (node {i} at depth {depth})"
            )));
        }
        self.nodes[i] = Some(None);
        let mut c = Counts {
            visits: 1,
            ..Default::default()
        };
        if let Some(m) = node.mesh() {
            let (v, t) = self.mesh(&m)?;
            c.vertices = v;
            c.triangles = t;
            // The walk visits every primitive of every instance.
            c.visits += m.primitives().len() as u64;
        }
        for child in node.children() {
            let k = self.node(&child, depth + 1)?;
            c.vertices = c.vertices.saturating_add(k.vertices);
            c.triangles = c.triangles.saturating_add(k.triangles);
            c.visits = c.visits.saturating_add(k.visits);
            c.height = c.height.max(k.height + 1);
        }
        self.nodes[i] = Some(Some(c));
        Ok(c)
    }

    fn mesh(&mut self, m: &gltf::Mesh) -> Result<(u64, u64), MeshError> {
        if let Some(c) = self.meshes[m.index()] {
            return Ok(c);
        }
        let (mut v, mut t) = (0u64, 0u64);
        for prim in m.primitives() {
            let (pv, pt) = self.primitive(m, &prim)?;
            v = v.saturating_add(pv);
            t = t.saturating_add(pt);
        }
        self.meshes[m.index()] = Some((v, t));
        Ok((v, t))
    }

    /// Vertices and triangles `Builder::primitive` makes of `prim`, after
    /// checking the accessors it reads.
    fn primitive(&self, m: &gltf::Mesh, prim: &gltf::Primitive) -> Result<(u64, u64), MeshError> {
        use gltf::accessor::{DataType, Dimensions};
        let label = format!("mesh {} primitive {}", m.index(), prim.index());
        let mode = prim.mode();
        if !matches!(
            mode,
            Mode::Triangles | Mode::TriangleStrip | Mode::TriangleFan
        ) {
            return Ok((0, 0));
        }
        let Some(pos) = prim.get(&gltf::Semantic::Positions) else {
            return Ok((0, 0));
        };
        if pos.count() == 0 {
            return Ok((0, 0));
        }
        if pos.data_type() != DataType::F32 || pos.dimensions() != Dimensions::Vec3 {
            return Err(MeshError::Unsupported {
                path: self.path.to_path_buf(),
                message: format!(
                    "{label}: POSITION of {:?} {:?} (only VEC3 float is read)",
                    pos.dimensions(),
                    pos.data_type()
                ),
            });
        }
        let l = self.limits;
        self.bounds
            .accessor(&pos, &format!("{label} POSITION"), l.max_vertices)?;
        let n = match prim.indices() {
            None => pos.count() as u64,
            Some(acc) if acc.count() == 0 => 0,
            Some(acc) => {
                if acc.dimensions() != Dimensions::Scalar
                    || !matches!(
                        acc.data_type(),
                        DataType::U8 | DataType::U16 | DataType::U32
                    )
                {
                    return Err(self.parse_err(format!(
                        "{label}: indices of {:?} {:?} (SCALAR unsigned integers expected)",
                        acc.dimensions(),
                        acc.data_type()
                    )));
                }
                let max = l.max_triangles.saturating_mul(3).saturating_add(2);
                self.bounds
                    .accessor(&acc, &format!("{label} indices"), max)?;
                acc.count() as u64
            }
        };
        let tris = match mode {
            Mode::Triangles => n / 3,
            _ => n.saturating_sub(2),
        };
        Ok((pos.count() as u64, tris))
    }
}

/// Checks that reading accessors stays inside the buffers' bytes.
struct Bounds<'a> {
    path: &'a Path,
    buffers: &'a [Arc<[u8]>],
}

impl Bounds<'_> {
    fn limit(&self, message: String) -> MeshError {
        MeshError::LimitExceeded {
            path: self.path.to_path_buf(),
            message,
        }
    }

    fn parse_err(&self, message: String) -> MeshError {
        MeshError::Parse {
            path: self.path.to_path_buf(),
            message,
        }
    }

    /// Checks that reading `acc` stays inside its buffer view (and the
    /// view inside its buffer), sparse parts included, and that its count
    /// is at most `max_count`, so the reader allocates no more than the
    /// data justifies.
    fn accessor(&self, acc: &gltf::Accessor, what: &str, max_count: u64) -> Result<(), MeshError> {
        let i = acc.index();
        let count = acc.count() as u64;
        if count > max_count {
            return Err(self.limit(format!(
                "{what}: accessor {i} has {count} items, over the limit of {max_count}"
            )));
        }
        if count == 0 {
            return Ok(());
        }
        let elem = acc.size() as u64;
        if let Some(view) = acc.view() {
            let label = format!("{what}: accessor {i}");
            let stride = self.stride(&view, elem, &label)?;
            let need = span(acc.offset() as u64, stride, count, elem);
            self.view(&view, need, &label)?;
        }
        if let Some(sparse) = acc.sparse() {
            let sc = sparse.count() as u64;
            if sc == 0 || sc > count {
                return Err(self.parse_err(format!(
                    "{what}: accessor {i} has {sc} sparse items for {count} items"
                )));
            }
            let ix = sparse.indices();
            let label = format!("{what}: accessor {i} sparse indices");
            let isz = ix.index_type().size() as u64;
            let stride = self.stride(&ix.view(), isz, &label)?;
            self.view(
                &ix.view(),
                span(ix.offset() as u64, stride, sc, isz),
                &label,
            )?;
            let vals = sparse.values();
            let label = format!("{what}: accessor {i} sparse values");
            let stride = self.stride(&vals.view(), elem, &label)?;
            self.view(
                &vals.view(),
                span(vals.offset() as u64, stride, sc, elem),
                &label,
            )?;
        }
        Ok(())
    }

    fn stride(&self, view: &gltf::buffer::View, elem: u64, label: &str) -> Result<u64, MeshError> {
        let stride = view.stride().map_or(elem, |s| s as u64);
        if stride < elem {
            return Err(self.parse_err(format!(
                "{label}: byteStride {stride} of buffer view {} is less than its {elem}-byte items",
                view.index()
            )));
        }
        Ok(stride)
    }

    /// `need` bytes of `view` are read: the view must hold them and lie
    /// inside its buffer's bytes.
    fn view(&self, view: &gltf::buffer::View, need: u64, label: &str) -> Result<(), MeshError> {
        let v = view.index();
        let len = view.length() as u64;
        if need > len {
            return Err(self.parse_err(format!(
                "{label}: needs {need} bytes of buffer view {v}, which has {len}"
            )));
        }
        let b = view.buffer().index();
        let have = self.buffers.get(b).map_or(0, |b| b.len() as u64);
        let end = (view.offset() as u64).saturating_add(len);
        if end > have {
            return Err(self.parse_err(format!(
                "{label}: buffer view {v} ends at byte {end} of buffer {b}, which has {have}"
            )));
        }
        Ok(())
    }
}

/// Bytes from the start of a view that `count` items of `elem` bytes,
/// `stride` apart from `offset`, reach (saturating: absurd counts stay
/// absurd instead of wrapping).
fn span(offset: u64, stride: u64, count: u64, elem: u64) -> u64 {
    offset
        .saturating_add(stride.saturating_mul(count.saturating_sub(1)))
        .saturating_add(elem)
}

/// Notes an image that could not be used as a texture (the model still
/// loads without it); always `None`, the texture it leaves.
fn undecodable(
    warnings: &mut Vec<Problem>,
    path: &Path,
    label: &str,
    e: impl std::fmt::Display,
) -> Option<Arc<Texture>> {
    warnings.push(Problem::new(
        ProblemKind::UndecodableTexture,
        path,
        format!("{label}: {e}"),
    ));
    None
}

fn mul(a: &Mat4, b: &Mat4) -> Mat4 {
    // Column-major: (a·b)[c][r] = Σ_k a[k][r]·b[c][k].
    let mut m = [[0.0f32; 4]; 4];
    for c in 0..4 {
        for r in 0..4 {
            m[c][r] = (0..4).map(|k| a[k][r] * b[c][k]).sum();
        }
    }
    m
}

fn det3(m: &Mat4) -> f32 {
    m[0][0] * (m[1][1] * m[2][2] - m[2][1] * m[1][2])
        - m[1][0] * (m[0][1] * m[2][2] - m[2][1] * m[0][2])
        + m[2][0] * (m[0][1] * m[1][2] - m[1][1] * m[0][2])
}

struct Builder<'a> {
    path: &'a Path,
    dir: &'a Path,
    opts: &'a LoadOptions,
    side: &'a SideFiles,
    buffers: &'a [Arc<[u8]>],
    mesh: Mesh,
    uvs: Vec<[f32; 2]>,
    any_uv: bool,
    /// glTF material index (None = default) → our material index.
    mat_map: HashMap<Option<usize>, u32>,
    tex_cache: HashMap<usize, Option<Arc<Texture>>>,
    /// By canonical path: images naming one file share its texture.
    file_tex: HashMap<PathBuf, Option<Arc<Texture>>>,
    textures_found: Vec<PathBuf>,
    textures_missing: Vec<PathBuf>,
    warnings: Vec<Problem>,
    skipped: Vec<String>,
    visits: u64,
    /// Decoded texture pixels left (`Limits::max_texture_pixels`).
    pixel_budget: u64,
}

impl Builder<'_> {
    fn parse_err(&self, message: String) -> MeshError {
        MeshError::Parse {
            path: self.path.to_path_buf(),
            message,
        }
    }

    /// Notes a skipped primitive once, however many nodes instance it.
    fn skip(&mut self, what: String) {
        if !self.skipped.contains(&what) {
            self.skipped.push(what);
        }
    }

    /// Walks the tree `Plan::check` has counted; its depth and visit
    /// checks are kept as a second line of defence.
    fn walk(&mut self, node: &gltf::Node, parent: Mat4, depth: usize) -> Result<(), MeshError> {
        let l = self.opts.limits;
        self.visits += 1;
        if depth > l.max_node_depth || self.visits > l.max_node_visits {
            return Err(MeshError::LimitExceeded {
                path: self.path.to_path_buf(),
                message: format!(
                    "node tree deeper than {} or over {} node instances",
                    l.max_node_depth, l.max_node_visits
                ),
            });
        }

        let world = mul(&parent, &node.transform().matrix());
        if let Some(m) = node.mesh() {
            for prim in m.primitives() {
                self.primitive(&m, &prim, &world)?;
            }
        }
        for c in node.children() {
            self.walk(&c, world, depth + 1)?;
        }
        Ok(())
    }

    fn primitive(
        &mut self,
        mesh: &gltf::Mesh,
        prim: &gltf::Primitive,
        world: &Mat4,
    ) -> Result<(), MeshError> {
        let label = || format!("mesh {} primitive {}", mesh.index(), prim.index());
        let mode = prim.mode();
        if !matches!(
            mode,
            Mode::Triangles | Mode::TriangleStrip | Mode::TriangleFan
        ) {
            self.skip(format!("{} ({mode:?})", label()));
            return Ok(());
        }
        let Some(pos_acc) = prim.get(&gltf::Semantic::Positions) else {
            self.skip(format!("{} (no POSITION)", label()));
            return Ok(());
        };
        if pos_acc.count() == 0 {
            return Ok(());
        }
        let buffers = self.buffers;
        let reader = prim.reader(|b| buffers.get(b.index()).map(|b| &b[..]));
        let positions: Vec<[f32; 3]> = reader
            .read_positions()
            .ok_or_else(|| {
                self.parse_err(format!("{}: POSITION data outside its buffer", label()))
            })?
            .collect();
        if positions.len() != pos_acc.count() {
            return Err(self.parse_err(format!(
                "{}: POSITION has {} of {} items",
                label(),
                positions.len(),
                pos_acc.count()
            )));
        }
        let n = positions.len();
        let indices: Vec<u32> = match prim.indices() {
            None => (0..n as u32).collect(),
            Some(acc) if acc.count() == 0 => Vec::new(),
            Some(acc) => {
                let idx: Vec<u32> = reader
                    .read_indices()
                    .ok_or_else(|| {
                        self.parse_err(format!("{}: index data outside its buffer", label()))
                    })?
                    .into_u32()
                    .collect();
                if idx.len() != acc.count() {
                    return Err(self.parse_err(format!(
                        "{}: indices have {} of {} items",
                        label(),
                        idx.len(),
                        acc.count()
                    )));
                }
                idx
            }
        };
        if let Some(&bad) = indices.iter().find(|&&i| i as usize >= n) {
            return Err(MeshError::IndexOutOfRange {
                path: self.path.to_path_buf(),
                message: format!("{}: index {bad} with {n} vertices", label()),
            });
        }
        let mut tris: Vec<[u32; 3]> = match mode {
            Mode::Triangles => indices
                .chunks_exact(3)
                .map(|t| [t[0], t[1], t[2]])
                .collect(),
            Mode::TriangleStrip => (0..indices.len().saturating_sub(2))
                .map(|i| {
                    let (a, b, c) = (indices[i], indices[i + 1], indices[i + 2]);
                    if i % 2 == 0 {
                        [a, b, c]
                    } else {
                        [b, a, c]
                    }
                })
                .collect(),
            _ => (1..indices.len().saturating_sub(1))
                .map(|i| [indices[0], indices[i], indices[i + 1]])
                .collect(),
        };
        if det3(world) < 0.0 {
            // A mirroring transform turns faces inside out: keep the winding.
            for t in &mut tris {
                t.swap(1, 2);
            }
        }
        let has_uv = self.uv_accessor(prim, n);
        let uvs: Option<Vec<[f32; 2]>> = if has_uv {
            reader.read_tex_coords(0).map(|r| r.into_f32().collect())
        } else {
            None
        };
        let mat_id = self.material(prim.material());
        let base = self.mesh.positions.len() as u32;
        let w = world;
        self.mesh.positions.extend(positions.iter().map(|p| {
            let mut q = [0.0f32; 3];
            for r in 0..3 {
                q[r] = w[0][r] * p[0] + w[1][r] * p[1] + w[2][r] * p[2] + w[3][r];
            }
            q
        }));
        match uvs {
            Some(uv) if uv.len() == n => {
                self.any_uv = true;
                self.uvs.extend(uv);
            }
            _ => self.uvs.extend(std::iter::repeat_n([0.0, 0.0], n)),
        }
        self.mesh
            .material_ids
            .extend(std::iter::repeat_n(mat_id, tris.len()));
        self.mesh
            .triangles
            .extend(tris.iter().map(|t| [base + t[0], base + t[1], base + t[2]]));
        Ok(())
    }

    /// Whether TEXCOORD_0 is worth reading for a primitive of `n` vertices:
    /// one uv per vertex (others are dropped anyway, so an absurd count is
    /// never read), a type the reader knows, and inside its buffer view.
    /// Count 0 is skipped too: the crate's reader underflows on it.
    fn uv_accessor(&self, prim: &gltf::Primitive, n: usize) -> bool {
        use gltf::accessor::{DataType, Dimensions};
        let Some(a) = prim.get(&gltf::Semantic::TexCoords(0)) else {
            return false;
        };
        a.count() == n
            && n > 0
            && a.dimensions() == Dimensions::Vec2
            && matches!(a.data_type(), DataType::U8 | DataType::U16 | DataType::F32)
            && Bounds {
                path: self.path,
                buffers: self.buffers,
            }
            .accessor(&a, "TEXCOORD_0", n as u64)
            .is_ok()
    }

    fn material(&mut self, m: gltf::Material) -> u32 {
        if let Some(&id) = self.mat_map.get(&m.index()) {
            return id;
        }
        let pbr = m.pbr_metallic_roughness();
        let f = pbr.base_color_factor();
        let mut mat = Material {
            name: m
                .name()
                .map(str::to_string)
                .unwrap_or_else(|| match m.index() {
                    Some(i) => format!("material{i}"),
                    None => "default".into(),
                }),
            diffuse: if m.index().is_some() {
                [f[0], f[1], f[2]].map(|c| {
                    if c.is_finite() {
                        c.clamp(0.0, 1.0)
                    } else {
                        0.7
                    }
                })
            } else {
                Material::default().diffuse
            },
            texture: None,
        };
        if let Some(info) = pbr.base_color_texture() {
            mat.texture = self.image(info.texture().source());
        }
        let id = self.mesh.materials.len() as u32;
        self.mesh.materials.push(mat);
        self.mat_map.insert(m.index(), id);
        id
    }

    /// Finds (and, when asked, decodes) an image; warnings for missing or
    /// undecodable ones.
    fn image(&mut self, img: gltf::Image) -> Option<Arc<Texture>> {
        if let Some(t) = self.tex_cache.get(&img.index()) {
            return t.clone();
        }
        let label = format!("image {}", img.index());
        let mut file_key = None;
        let bytes: Result<Option<std::borrow::Cow<[u8]>>, String> = match img.source() {
            gltf::image::Source::View { view, .. } => {
                let buf = self.buffers.get(view.buffer().index());
                let end = view.offset().saturating_add(view.length());
                let s = buf.and_then(|b| b.get(view.offset()..end));
                match s {
                    Some(s) => Ok(Some(s.into())),
                    None => Err("buffer view outside its buffer".into()),
                }
            }
            gltf::image::Source::Uri { uri, .. } => match data_uri(uri) {
                Some(r) => r.map(|v| Some(v.into())),
                None => {
                    let checked = match foreign_scheme(uri) {
                        Some(reason) => Err(SideError::Refused {
                            shown: PathBuf::from(uri),
                            reason,
                        }),
                        None => self.side.check(self.dir, &percent_decode(uri)),
                    };
                    let found = match checked {
                        Ok(p) => p,
                        Err(e) => {
                            // Not there, or refused (outside the model's
                            // folder, not a regular file): a warning.
                            let file = e.shown().to_path_buf();
                            self.warnings.push(Problem::new(
                                ProblemKind::MissingTexture,
                                self.path,
                                format!("{label}: texture {} {}", file.display(), e.describe()),
                            ));
                            if !self.textures_missing.contains(&file) {
                                self.textures_missing.push(file);
                            }
                            self.tex_cache.insert(img.index(), None);
                            return None;
                        }
                    };
                    if !self.textures_found.contains(&found.shown) {
                        self.textures_found.push(found.shown.clone());
                    }
                    if let Some(t) = self.file_tex.get(&found.open) {
                        // Another image names the same file: read and
                        // decoded once.
                        let t = t.clone();
                        self.tex_cache.insert(img.index(), t.clone());
                        return t;
                    }
                    file_key = Some(found.open.clone());
                    if self.opts.load_textures {
                        super::side::read_regular(&found.open, self.opts.max_file_bytes, true)
                            .map(|v| Some(v.into()))
                            .map_err(|e| {
                                let e = e.into_side(found.shown);
                                format!("{}: {}", e.shown().display(), e.describe())
                            })
                    } else {
                        Ok(None)
                    }
                }
            },
        };
        let tex = match bytes {
            Ok(Some(b)) if self.opts.load_textures => {
                match texture::decode_limited(&b, self.pixel_budget) {
                    Ok(t) => {
                        self.pixel_budget = self
                            .pixel_budget
                            .saturating_sub(t.width as u64 * t.height as u64);
                        Some(Arc::new(t))
                    }
                    Err(e) => undecodable(&mut self.warnings, self.path, &label, e),
                }
            }
            Ok(_) => None,
            Err(e) => undecodable(&mut self.warnings, self.path, &label, e),
        };
        self.tex_cache.insert(img.index(), tex.clone());
        if let Some(k) = file_key {
            self.file_tex.insert(k, tex.clone());
        }
        tex
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matrix_product_is_column_major() {
        let mut t = IDENTITY;
        t[3] = [1.0, 2.0, 3.0, 1.0]; // translation
        let mut s = IDENTITY;
        s[0][0] = 2.0;
        let m = mul(&t, &s); // scale, then translate
        assert_eq!(m[0][0], 2.0);
        assert_eq!(m[3], [1.0, 2.0, 3.0, 1.0]);
        let m2 = mul(&s, &t); // translate, then scale x
        assert_eq!(m2[3], [2.0, 2.0, 3.0, 1.0]);
    }

    #[test]
    fn percent_and_data_uris() {
        assert_eq!(percent_decode("a%20b.bin"), "a b.bin");
        assert_eq!(percent_decode("100%"), "100%");
        assert_eq!(percent_decode("%aé%4"), "%aé%4");
        assert_eq!(percent_decode("%C3%A9"), "é");
        assert_eq!(
            data_uri("data:application/octet-stream;base64,AAEC")
                .unwrap()
                .unwrap(),
            vec![0, 1, 2]
        );
        assert!(data_uri("x.bin").is_none());
        assert!(data_uri("data:text/plain,hi").unwrap().is_err());
    }
}
