//! Wavefront OBJ + MTL via `tobj` (triangulated, single index so uvs are per
//! vertex). Material-library and texture trouble are warnings: the geometry
//! still loads.

use std::cell::RefCell;
use std::collections::HashMap;
use std::io::Cursor;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use super::load::{LoadOptions, MeshError, Parsed};
use super::problem::{Problem, ProblemKind};
use super::side::{SideError, SideFiles, SidePath};
use super::{texture, Material, Mesh};

const TOBJ_OPTS: tobj::LoadOptions = tobj::LoadOptions {
    single_index: true,
    triangulate: true,
    ignore_points: true,
    ignore_lines: true,
};

/// Parses OBJ text already read from `path`; material libraries and
/// textures are read only from inside the model's trees (`side`).
pub(crate) fn parse(
    path: &Path,
    data: &[u8],
    opts: &LoadOptions,
    side: &SideFiles,
) -> Result<Parsed, MeshError> {
    let cx = Ctx {
        path,
        dir: path.parent().unwrap_or(Path::new(".")),
        opts,
        side,
    };
    let read = cx.read_obj(data)?;
    let mut textures = Textures {
        found: Vec::new(),
        missing: Vec::new(),
        cache: HashMap::new(),
        pixel_budget: opts.limits.max_texture_pixels,
        warnings: read.warnings,
    };
    let mut mesh = Mesh::default();
    for (i, m) in read.materials.iter().enumerate() {
        let mat = textures.material(&cx, m, read.mtl_dirs.get(i));
        mesh.materials.push(mat);
    }
    append_models(&mut mesh, &read.models);
    Ok(Parsed {
        mesh,
        textures_found: textures.found,
        textures_missing: textures.missing,
        warnings: textures.warnings,
    })
}

/// The model file being parsed and how.
struct Ctx<'a> {
    path: &'a Path,
    /// The model file's folder: where relative side files start.
    dir: &'a Path,
    opts: &'a LoadOptions,
    side: &'a SideFiles,
}

/// What `tobj` read.
struct TobjRead {
    models: Vec<tobj::Model>,
    materials: Vec<tobj::Material>,
    /// The folder of each material's library (its textures' base).
    mtl_dirs: Vec<PathBuf>,
    /// Material-library and text-encoding warnings.
    warnings: Vec<Problem>,
}

impl Ctx<'_> {
    /// Runs `tobj` over `data`, again re-encoded when it is not UTF-8 and
    /// again without nameless `usemtl` lines when `tobj` refuses them.
    fn read_obj(&self, data: &[u8]) -> Result<TobjRead, MeshError> {
        let libs = MtlLibraries::default();
        let loader = |mtl: &Path| libs.load(self, mtl);
        let mut result = tobj::load_obj_buf(&mut Cursor::new(data), &TOBJ_OPTS, loader);
        let mut encoding_warning = None;
        if matches!(result, Err(tobj::LoadError::ReadError)) {
            // tobj reads UTF-8 only; real files come in UTF-16 (with a BOM) and
            // Latin-1 (e.g. `usemtl Terraindæk`): re-encode and try again.
            if let Some((text, what)) = reencode(data) {
                libs.clear();
                result = tobj::load_obj_buf(&mut Cursor::new(text.as_bytes()), &TOBJ_OPTS, loader);
                if result.is_ok() {
                    encoding_warning = Some(Problem::new(
                        ProblemKind::LegacyTextEncoding,
                        self.path,
                        format!("read as {what} (OBJ should be UTF-8)"),
                    ));
                }
            }
        }
        if matches!(result, Err(tobj::LoadError::MaterialParseError)) {
            // tobj refuses `usemtl` without a name (Blender writes it for an
            // unnamed material): read it as "no material" instead.
            if let Some(fixed) = drop_empty_usemtl(data) {
                libs.clear();
                result = tobj::load_obj_buf(&mut Cursor::new(fixed), &TOBJ_OPTS, loader);
            }
        }
        let (models, materials) = match result {
            Ok(r) => r,
            Err(e) => return Err(classify(self.path, data, e)),
        };
        let mut warnings = libs.warnings.into_inner();
        warnings.extend(encoding_warning);
        Ok(TobjRead {
            models,
            materials: materials.unwrap_or_default(),
            mtl_dirs: libs.dirs.into_inner(),
            warnings,
        })
    }
}

/// The material libraries one `tobj` pass has read (`tobj`'s loader is a
/// `Fn`, hence the cells).
#[derive(Default)]
struct MtlLibraries {
    warnings: RefCell<Vec<Problem>>,
    /// The library folder of each material read, in order.
    dirs: RefCell<Vec<PathBuf>>,
    /// Libraries already read: a second `mtllib` of the same file adds
    /// nothing (thousands of them would otherwise each read the file again).
    seen: RefCell<Vec<PathBuf>>,
}

impl MtlLibraries {
    /// Forgets a failed pass before the next.
    fn clear(&self) {
        self.warnings.borrow_mut().clear();
        self.dirs.borrow_mut().clear();
        self.seen.borrow_mut().clear();
    }

    /// `tobj`'s material loader: library `mtl` of the model `cx` parses.
    fn load(&self, cx: &Ctx, mtl: &Path) -> tobj::MTLLoadResult {
        let (path, dir, side) = (cx.path, cx.dir, cx.side);
        let checked = match mtl.to_str() {
            Some(name) => side.check(dir, name),
            None => Err(SideError::NotFound(dir.join(mtl))),
        };
        if let Ok(p) = &checked {
            if self.seen.borrow().contains(&p.open) {
                return Ok((Vec::new(), Default::default()));
            }
            self.seen.borrow_mut().push(p.open.clone());
        }
        let read = checked.and_then(|p| {
            super::side::read_regular(&p.open, cx.opts.max_file_bytes, true)
                .map(|b| (p.shown.clone(), b))
                .map_err(|e| e.into_side(p.shown))
        });
        match read {
            Err(e) => {
                self.warnings.borrow_mut().push(Problem::new(
                    ProblemKind::MissingMtl,
                    path,
                    format!("material library {}: {}", e.shown().display(), e.describe()),
                ));
                Err(tobj::LoadError::OpenFileFailed)
            }
            Ok((full, bytes)) => {
                // tobj panics on some malformed lines (e.g. `Ks 0`).
                let r = std::panic::catch_unwind(|| tobj::load_mtl_buf(&mut Cursor::new(bytes)))
                    .unwrap_or(Err(tobj::LoadError::MaterialParseError));
                match &r {
                    Err(e) => self.warnings.borrow_mut().push(Problem::new(
                        ProblemKind::BrokenMtl,
                        path,
                        format!("material library {}: {e}", full.display()),
                    )),
                    Ok((mats, _)) => {
                        let d = full.parent().unwrap_or(dir).to_path_buf();
                        self.dirs
                            .borrow_mut()
                            .extend(mats.iter().map(|_| d.clone()));
                    }
                }
                r
            }
        }
    }
}

/// The textures of one model's materials: found, missing, decoded.
struct Textures {
    found: Vec<PathBuf>,
    missing: Vec<PathBuf>,
    cache: HashMap<PathBuf, Option<Arc<super::Texture>>>,
    /// Decoded pixels left for this model's textures (`Limits::max_texture_pixels`).
    pixel_budget: u64,
    warnings: Vec<Problem>,
}

impl Textures {
    /// Material `m` (its library in `mtl_dir`), its texture resolved and,
    /// when asked, decoded.
    fn material(&mut self, cx: &Ctx, m: &tobj::Material, mtl_dir: Option<&PathBuf>) -> Material {
        let mut mat = Material {
            name: m.name.clone(),
            ..Default::default()
        };
        if let Some(kd) = m.diffuse {
            mat.diffuse = kd.map(|c| {
                if c.is_finite() {
                    c.clamp(0.0, 1.0)
                } else {
                    0.7
                }
            });
        }
        if let Some(name) = m
            .diffuse_texture
            .as_deref()
            .filter(|n| !n.trim().is_empty())
        {
            let tdir = mtl_dir.map(PathBuf::as_path).unwrap_or(cx.dir);
            match texture::resolve(tdir, name, cx.side) {
                Err(e) => {
                    let missing = e.shown().to_path_buf();
                    if !self.missing.contains(&missing) {
                        self.warnings.push(Problem::new(
                            ProblemKind::MissingTexture,
                            cx.path,
                            format!(
                                "material {}: texture {} {}",
                                m.name,
                                missing.display(),
                                e.describe()
                            ),
                        ));
                        self.missing.push(missing);
                    }
                }
                Ok(found) => {
                    if !self.found.contains(&found.shown) {
                        self.found.push(found.shown.clone());
                    }
                    if cx.opts.load_textures {
                        mat.texture = self.decoded(cx, &found);
                    }
                }
            }
        }
        mat
    }

    /// The texture at `found`, decoded once per file within the pixel budget.
    fn decoded(&mut self, cx: &Ctx, found: &SidePath) -> Option<Arc<super::Texture>> {
        let (budget, warnings) = (&mut self.pixel_budget, &mut self.warnings);
        self.cache
            .entry(found.open.clone())
            .or_insert_with(|| {
                let decoded = super::side::read_regular(&found.open, cx.opts.max_file_bytes, true)
                    .map_err(|e| e.into_side(found.shown.clone()).describe())
                    .and_then(|b| texture::decode_limited(&b, *budget));
                match decoded {
                    Ok(t) => {
                        *budget = budget.saturating_sub(t.width as u64 * t.height as u64);
                        Some(Arc::new(t))
                    }
                    Err(e) => {
                        warnings.push(Problem::new(
                            ProblemKind::UndecodableTexture,
                            cx.path,
                            format!("texture {}: {e}", found.shown.display()),
                        ));
                        None
                    }
                }
            })
            .clone()
    }
}

/// Appends `tobj`'s models to `mesh` (whose materials are in place): one
/// vertex list, uvs for all when any model has them, and material ids
/// (an extra default material for faces without a valid one).
fn append_models(mesh: &mut Mesh, models: &[tobj::Model]) {
    let n_mats = mesh.materials.len();
    let mut default_id: Option<u32> = None;
    let any_uvs = models.iter().any(|m| !m.mesh.texcoords.is_empty());
    for m in models {
        let tm = &m.mesh;
        let base = mesh.positions.len() as u32;
        let nv = tm.positions.len() / 3;
        mesh.positions
            .extend(tm.positions.chunks_exact(3).map(|p| [p[0], p[1], p[2]]));
        if any_uvs {
            if tm.texcoords.len() == nv * 2 {
                mesh.uvs
                    .extend(tm.texcoords.chunks_exact(2).map(|t| [t[0], t[1]]));
            } else {
                mesh.uvs.extend(std::iter::repeat_n([0.0, 0.0], nv));
            }
        }
        let ntri = tm.indices.len() / 3;
        mesh.triangles.extend(
            tm.indices
                .chunks_exact(3)
                .map(|t| [base + t[0], base + t[1], base + t[2]]),
        );
        if n_mats > 0 {
            let id = match tm.material_id.filter(|&i| i < n_mats) {
                Some(i) => i as u32,
                None => *default_id.get_or_insert_with(|| {
                    mesh.materials.push(Material::default());
                    (mesh.materials.len() - 1) as u32
                }),
            };
            mesh.material_ids.extend(std::iter::repeat_n(id, ntri));
        }
    }
}

/// The OBJ text without its nameless `usemtl` lines; `None` if it has none.
fn drop_empty_usemtl(data: &[u8]) -> Option<Vec<u8>> {
    let mut out = Vec::with_capacity(data.len());
    let mut changed = false;
    for line in data.split_inclusive(|&b| b == b'\n') {
        let t = line.trim_ascii();
        if t == b"usemtl" {
            changed = true;
            continue;
        }
        out.extend_from_slice(line);
    }
    changed.then_some(out)
}

/// Text of a non-UTF-8 OBJ: UTF-16 when it starts with a byte-order mark,
/// else Latin-1 (every byte is a character). `None` for valid UTF-8.
fn reencode(data: &[u8]) -> Option<(String, &'static str)> {
    if std::str::from_utf8(data).is_ok() {
        return None;
    }
    let utf16 = |be: bool| -> Option<String> {
        let units: Vec<u16> = data[2..]
            .chunks_exact(2)
            .map(|c| {
                if be {
                    u16::from_be_bytes([c[0], c[1]])
                } else {
                    u16::from_le_bytes([c[0], c[1]])
                }
            })
            .collect();
        String::from_utf16(&units).ok()
    };
    match data {
        [0xFE, 0xFF, ..] => utf16(true).map(|s| (s, "UTF-16BE")),
        [0xFF, 0xFE, ..] => utf16(false).map(|s| (s, "UTF-16LE")),
        _ => Some((data.iter().map(|&b| b as char).collect(), "Latin-1")),
    }
}

/// Names a `tobj` failure; a parse error on a last line without its newline
/// after which the rest parses is a truncated file.
fn classify(path: &Path, data: &[u8], e: tobj::LoadError) -> MeshError {
    use tobj::LoadError as E;
    let p = path.to_path_buf();
    match e {
        E::FaceVertexOutOfBounds
        | E::FaceTexCoordOutOfBounds
        | E::FaceNormalOutOfBounds
        | E::FaceColorOutOfBounds => {
            return MeshError::IndexOutOfRange {
                path: p,
                message: e.to_string(),
            }
        }
        E::ReadError => {
            return MeshError::Parse {
                path: p,
                message: "not UTF-8 text (read error)".into(),
            }
        }
        _ => {}
    }
    if !data.ends_with(b"\n") {
        if let Some(cut) = data.iter().rposition(|&b| b == b'\n') {
            let head = &data[..=cut];
            let noop = |_: &Path| Err(tobj::LoadError::OpenFileFailed);
            if tobj::load_obj_buf(&mut Cursor::new(head), &TOBJ_OPTS, noop).is_ok() {
                return MeshError::Truncated {
                    path: p,
                    message: format!("last line is incomplete ({e})"),
                };
            }
        }
    }
    MeshError::Parse {
        path: p,
        message: format!("OBJ: {e}"),
    }
}
