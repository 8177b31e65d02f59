//! The manifest (`MANIFEST.vdx`): build parameters, counts, category ranges
//! and the list of files it binds (`index-format.md` §3). Small, so its data
//! region is JSON; the container gives it magic, version and checksums.

use super::error::{IndexError, Result};
use super::format::{self, Dtype, FileWriter, ManifestMeta, MappedFile, Metric, MAGIC_MANIFEST};
use crate::camera::grid::GridSpec;
use crate::search::hnsw::HnswParams;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

pub const MANIFEST_FILE: &str = "MANIFEST.vdx";
pub const MODELS_FILE: &str = "models.vdx";
pub const SILHOUETTES_FILE: &str = "silhouettes.vdx";
pub const SOURCES_FILE: &str = "sources.vdx";

/// `format_version` of a manifest that lists segments or deleted rows
/// (`index-format.md` §3a). A reader of version 1 refuses it rather than
/// answer without the segments' models.
pub const SEGMENTED_VERSION: u32 = 2;

/// Which embedding network produced the descriptors (supplied by the caller).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EmbeddingId {
    pub name: String,
    /// e.g. hex SHA-256 or crc32 of the ONNX file.
    pub checksum: String,
}

/// Build parameters of an index.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct IndexParams {
    pub grid: GridSpec,
    pub render_size: u32,
    pub framing_margin: f32,
    pub embedding: EmbeddingId,
    /// Descriptor dimension.
    pub dim: u32,
    /// Stored element type (the writer takes f32 and quantises at finish).
    pub dtype: Dtype,
    pub metric: Metric,
    /// The source axes the models were read with (`build-index --up/--front`),
    /// so that whoever reloads a model (re-ranking, overlays) turns it the same
    /// way. Absent for ShapeNet's own axes and in indexes written before it was
    /// recorded (both read as ShapeNet's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source_frame: Option<crate::mesh::Axes>,
    /// Side of the per-view silhouettes stored beside the descriptors
    /// (`silhouettes.vdx`, for render-and-compare verification); absent when
    /// the index has none (every index written before they existed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub silhouette_side: Option<u32>,
}

/// A build setting that a resume must keep.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Setting {
    Grid,
    Size,
    DepthNetwork,
    SourceAxes,
    Silhouettes,
    Margin,
    Dtype,
    Metric,
}

impl Setting {
    /// Its name in messages.
    pub fn name(self) -> &'static str {
        match self {
            Setting::Grid => "grid",
            Setting::Size => "size",
            Setting::DepthNetwork => "depth network",
            Setting::SourceAxes => "source axes",
            Setting::Silhouettes => "silhouettes",
            Setting::Margin => "margin",
            Setting::Dtype => "dtype",
            Setting::Metric => "metric",
        }
    }
}

impl IndexParams {
    /// The settings in which `self` and `other` differ (none: indexes built
    /// with them can be searched together, added to and merged).
    pub fn differing(&self, other: &IndexParams) -> Vec<Setting> {
        [
            (self.grid != other.grid, Setting::Grid),
            (self.render_size != other.render_size, Setting::Size),
            (
                self.dim != other.dim || self.embedding != other.embedding,
                Setting::DepthNetwork,
            ),
            (self.axes() != other.axes(), Setting::SourceAxes),
            (
                self.silhouette_side != other.silhouette_side,
                Setting::Silhouettes,
            ),
            (
                (self.framing_margin - other.framing_margin).abs() > 1e-6,
                Setting::Margin,
            ),
            (self.dtype != other.dtype, Setting::Dtype),
            (self.metric != other.metric, Setting::Metric),
        ]
        .into_iter()
        .filter_map(|(d, what)| d.then_some(what))
        .collect()
    }

    /// The source axes to reload this index's models with.
    pub fn axes(&self) -> crate::mesh::Axes {
        self.source_frame.unwrap_or(crate::mesh::Axes::SHAPENET)
    }
}

/// One model as the caller describes it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModelEntry {
    pub id: String,
    pub category: String,
    pub source_path: String,
    /// Box dimensions (x, y, z) in the canonical frame.
    pub box_dims: [f32; 3],
    /// The source file's length and CRC-32 when known (`sources.vdx`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source_sum: Option<super::sources::SourceSum>,
}

/// Rows `[start, end)` of one category, the same in every shard.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CategoryRange {
    pub name: String,
    pub start: u64,
    pub end: u64,
}

/// A model left out of the index, and why.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SkippedModel {
    pub id: String,
    pub reason: String,
}

/// A file bound to this manifest: its name, length and header checksum, so
/// a shard of another index swapped in is caught at open.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FileRef {
    pub name: String,
    pub file_len: u64,
    pub header_crc: u32,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    pub format_version: u32,
    pub params: IndexParams,
    pub n_models: u64,
    pub n_viewpoints: u32,
    pub categories: Vec<CategoryRange>,
    pub skipped: Vec<SkippedModel>,
    pub hnsw: Option<HnswParams>,
    pub models_file: FileRef,
    /// One per viewpoint, in viewpoint order.
    pub shards: Vec<FileRef>,
    /// The silhouette table, when `params.silhouette_side` is set.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub silhouettes_file: Option<FileRef>,
    /// Each row's source-file checksum (`sources.vdx`), so that `build-index
    /// --add` can tell changed models; absent in indexes built before it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sources_file: Option<FileRef>,
    /// Further segments, each a complete index in a sub-folder built with
    /// the same parameters (`build-index --add`); this manifest's own files
    /// are the base segment. Empty for a one-segment index.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub segments: Vec<SegmentRef>,
    /// Rows no search returns (models replaced by a later segment).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub deleted: Vec<DeletedRows>,
}

/// A segment of a segmented index: sub-folder `dir` of the index folder,
/// holding a complete one-segment index whose manifest is bound by length
/// and header checksum.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SegmentRef {
    pub dir: String,
    pub n_models: u64,
    pub manifest: FileRef,
}

/// Rows of one segment (0 = the base, `i` = `segments[i − 1]`) that are
/// deleted, ascending.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DeletedRows {
    pub segment: u32,
    pub rows: Vec<u64>,
}

/// File name of viewpoint `v`'s shard.
pub fn shard_file_name(v: usize) -> String {
    format!("shard-{v:05}.vdx")
}

impl FileRef {
    /// This file's path in index folder `dir` (see [`format::index_file`]:
    /// a plain name, a file inside `dir`); `manifest` is named in errors.
    pub fn path_in(&self, dir: &Path, manifest: &Path) -> Result<PathBuf> {
        format::index_file(dir, &self.name, manifest)
    }
}

/// Largest descriptor dimension and render size a manifest may state.
/// Far above anything built (128-d descriptors, 128-px renders), low enough
/// that no buffer sized by them is absurd.
pub const MAX_DIM: u32 = 1 << 16;
pub const MAX_RENDER_SIZE: u32 = 16384;

impl IndexParams {
    /// The parameter checks every reader applies ([`Manifest::validate`]),
    /// also run by the writer before a build starts, so no build can
    /// write an index that will not open.
    pub fn validate(&self) -> std::result::Result<(), String> {
        if let Err(e) = self.grid.validate() {
            return Err(format!("params.grid: {e}"));
        }
        if !(1..=MAX_DIM).contains(&self.dim) {
            return Err(format!("params.dim {} is outside 1..={MAX_DIM}", self.dim));
        }
        if !(1..=MAX_RENDER_SIZE).contains(&self.render_size) {
            return Err(format!(
                "params.render_size {} is outside 1..={MAX_RENDER_SIZE}",
                self.render_size
            ));
        }
        if !(0.0..=0.5).contains(&self.framing_margin) {
            return Err(format!(
                "params.framing_margin {} is outside [0, 0.5]",
                self.framing_margin
            ));
        }
        if let Some(side) = self.silhouette_side {
            if side as usize != crate::silhouette::SIDE {
                return Err(format!(
                    "silhouette side {side}; this reader knows {}",
                    crate::silhouette::SIDE
                ));
            }
        }
        if let Some(f) = self.source_frame {
            if let Err(e) = crate::mesh::Axes::new(f.up, f.front) {
                return Err(format!("params.source_frame: {e}"));
            }
        }
        Ok(())
    }
}

impl Manifest {
    pub fn write(&self, path: &Path) -> Result<()> {
        let json = serde_json::to_vec_pretty(self).map_err(|e| IndexError::Usage {
            path: path.into(),
            what: format!("cannot serialise manifest: {e}"),
        })?;
        write_json_file(path, MAGIC_MANIFEST, &json)
    }

    /// Reads the manifest at `path` and checks it ([`Manifest::validate`]).
    pub fn read(path: &Path) -> Result<Self> {
        let m = Self::parse(path)?;
        m.validate(path)?;
        Ok(m)
    }

    /// Reads the container (every block checked) and parses its JSON,
    /// without the semantic checks of [`Manifest::validate`] (for `verify`,
    /// which reports them and carries on).
    pub fn parse(path: &Path) -> Result<Self> {
        let json = read_json_file(path, MAGIC_MANIFEST, "manifest")?;
        serde_json::from_slice(&json).map_err(|e| {
            IndexError::inconsistent(path, format!("manifest JSON: {}", json_error(&e)))
        })
    }

    /// Everything about the manifest that can be checked without the other
    /// files; `Index::open` and `verify` both run it, so nothing that open
    /// refuses passes `verify`. A manifest comes from whoever made the index:
    /// no value in it may later make grid code, search or rendering panic,
    /// divide by zero or allocate absurdly.
    ///
    /// * `format_version` is one this reader accepts;
    /// * the grid passes [`GridSpec::validate`] (finite, positive steps
    ///   small enough to count, elevation within ±90°, theta within ±180°,
    ///   positive distance, at most 10 million viewpoints), and
    ///   `grid.len() = n_viewpoints = len(shards)`;
    /// * `dim` in `1..=MAX_DIM`, `render_size` in `1..=MAX_RENDER_SIZE`,
    ///   `framing_margin` in `[0, 0.5]` (`build-index` takes `[0, 0.5)` as f64;
    ///   its f32 may round to 0.5);
    /// * `n_models` below 2³² (rows are u32 in graphs and the writer);
    /// * the category ranges tile `[0, n_models)` in order;
    /// * `silhouette_side` and `silhouettes_file` come together, and the
    ///   side is the one this reader knows;
    /// * `source_frame`'s axes are perpendicular.
    ///
    /// File names are checked where they are resolved ([`FileRef::path_in`]).
    pub fn validate(&self, path: &Path) -> Result<()> {
        let bad = |what: String| Err(IndexError::inconsistent(path, what));
        let p = &self.params;
        if !(format::MIN_READ_VERSION..=SEGMENTED_VERSION).contains(&self.format_version) {
            return bad(format!(
                "format_version {} (this reader accepts {}..={SEGMENTED_VERSION})",
                self.format_version,
                format::MIN_READ_VERSION,
            ));
        }
        let segmented = !self.segments.is_empty() || !self.deleted.is_empty();
        if segmented != (self.format_version == SEGMENTED_VERSION) {
            return bad(format!(
                "format_version {} with {} segments and {} deletion lists (segments and deletions come with version {SEGMENTED_VERSION}, and only with them)",
                self.format_version,
                self.segments.len(),
                self.deleted.len()
            ));
        }
        self.validate_segments()
            .map_err(|e| IndexError::inconsistent(path, e))?;
        if let Err(e) = p.validate() {
            return bad(e);
        }
        let n_grid = p.grid.len();
        if self.shards.len() != self.n_viewpoints as usize || n_grid != self.n_viewpoints as usize {
            return bad(format!(
                "{} shards listed, {} viewpoints, grid has {n_grid}",
                self.shards.len(),
                self.n_viewpoints
            ));
        }
        if self.n_models >= u32::MAX as u64 {
            return bad(format!(
                "{} models is more than one index holds",
                self.n_models
            ));
        }
        let mut prev = 0;
        for (i, c) in self.categories.iter().enumerate() {
            if c.start != prev || c.end < c.start || c.end > self.n_models {
                return bad(format!(
                    "category #{i} has rows {}..{}; categories must tile rows 0..{} in order (next start {prev})",
                    c.start, c.end, self.n_models
                ));
            }
            prev = c.end;
        }
        if prev != self.n_models {
            return bad(format!(
                "category ranges cover rows 0..{prev}, not all {} rows",
                self.n_models
            ));
        }
        if p.silhouette_side.is_some() != self.silhouettes_file.is_some() {
            return bad("params.silhouette_side and silhouettes_file must come together".into());
        }
        Ok(())
    }
}

impl Manifest {
    /// Segment folder names are plain names (as file names are), each
    /// listed once; deletion lists name an existing segment once, with
    /// ascending rows inside it.
    fn validate_segments(&self) -> std::result::Result<(), String> {
        let mut seen = std::collections::HashSet::new();
        for s in &self.segments {
            if let Some(why) = format::file_name_problem(&s.dir) {
                return Err(format!("segment folder name refused: {why}"));
            }
            if !seen.insert(&s.dir) {
                return Err(format!("segment {} listed twice", s.dir));
            }
            if s.n_models >= u32::MAX as u64 {
                return Err(format!("segment {} holds {} models", s.dir, s.n_models));
            }
        }
        let mut seen = std::collections::HashSet::new();
        for d in &self.deleted {
            let n = match d.segment {
                0 => self.n_models,
                i => match self.segments.get(i as usize - 1) {
                    Some(s) => s.n_models,
                    None => {
                        return Err(format!("deleted rows of segment {i}, which is not listed"))
                    }
                },
            };
            if !seen.insert(d.segment) {
                return Err(format!("two deletion lists for segment {}", d.segment));
            }
            if d.rows.windows(2).any(|w| w[0] >= w[1]) || d.rows.last().is_some_and(|&r| r >= n) {
                return Err(format!(
                    "deleted rows of segment {} must ascend and lie below its {n} rows",
                    d.segment
                ));
            }
        }
        Ok(())
    }
}

/// A JSON error in words that never quote the document: serde's messages
/// for bad values include the value (`invalid type: string "…"`), so only
/// messages about the schema (missing or duplicate fields) are kept whole.
fn json_error(e: &serde_json::Error) -> String {
    use serde_json::error::Category;
    let msg = e.to_string();
    if msg.starts_with("missing field") || msg.starts_with("duplicate field") {
        return msg;
    }
    let what = match e.classify() {
        Category::Io => "read error",
        Category::Syntax => "syntax error",
        Category::Data => "a value of the wrong type or out of range",
        Category::Eof => "unexpected end of the document",
    };
    format!("{what} at line {} column {}", e.line(), e.column())
}

/// Writes a container whose data region is one JSON document.
pub(crate) fn write_json_file(path: &Path, magic: [u8; 8], json: &[u8]) -> Result<()> {
    let mut w = FileWriter::create(path)?;
    let off = w.pos();
    w.write(json)?;
    let meta = ManifestMeta {
        json_offset: off,
        json_len: json.len() as u64,
        _reserved: [0; 6],
    };
    w.finish(magic, format::meta_bytes(&meta))?;
    Ok(())
}

/// Reads a JSON container, checking every block (these files are small).
pub(crate) fn read_json_file(path: &Path, magic: [u8; 8], kind: &'static str) -> Result<Vec<u8>> {
    let f = MappedFile::open(path, magic, kind)?;
    if let Some(b) = f.verify_blocks().first() {
        return Err(IndexError::Checksum {
            path: path.into(),
            region: format!("data block {} (bytes {}..{})", b.block, b.start, b.end),
        });
    }
    let m: ManifestMeta = format::read_meta(&f.header);
    Ok(f.slice(m.json_offset, m.json_len, "JSON")?.to_vec())
}
