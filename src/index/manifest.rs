//! The manifest (`MANIFEST.vdx`): build parameters, counts, category ranges
//! and the list of files it binds (`index-format.md` §3). Small, so its data
//! region is JSON; the container gives it magic, version and checksums.

use super::error::{IndexError, Result};
use super::format::{self, Dtype, FileWriter, ManifestMeta, MappedFile, Metric, MAGIC_MANIFEST};
use crate::camera::grid::GridSpec;
use crate::search::hnsw::HnswParams;
use serde::{Deserialize, Serialize};
use std::path::Path;

pub const MANIFEST_FILE: &str = "MANIFEST.vdx";
pub const MODELS_FILE: &str = "models.vdx";
pub const SILHOUETTES_FILE: &str = "silhouettes.vdx";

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
    pub source_frame: Option<crate::mesh::FrameSpec>,
    /// Side of the per-view silhouettes stored beside the descriptors
    /// (`silhouettes.vdx`, for render-and-compare verification); absent when
    /// the index has none (every index written before they existed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub silhouette_side: Option<u32>,
}

impl IndexParams {
    /// The source axes to reload this index's models with.
    pub fn frame(&self) -> crate::mesh::FrameSpec {
        self.source_frame
            .unwrap_or(crate::mesh::FrameSpec::SHAPENET)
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
}

/// File name of viewpoint `v`'s shard.
pub fn shard_file_name(v: usize) -> String {
    format!("shard-{v:05}.vdx")
}

impl Manifest {
    pub fn write(&self, path: &Path) -> Result<()> {
        let json = serde_json::to_vec_pretty(self).map_err(|e| IndexError::Usage {
            path: path.into(),
            what: format!("cannot serialise manifest: {e}"),
        })?;
        write_json_file(path, MAGIC_MANIFEST, &json)
    }

    pub fn read(path: &Path) -> Result<Self> {
        let json = read_json_file(path, MAGIC_MANIFEST, "manifest")?;
        let m: Manifest = serde_json::from_slice(&json)
            .map_err(|e| IndexError::inconsistent(path, format!("manifest JSON: {e}")))?;
        if m.params.silhouette_side.is_some() != m.silhouettes_file.is_some() {
            return Err(IndexError::inconsistent(
                path,
                "params.silhouette_side and silhouettes_file must come together",
            ));
        }
        if let Some(f) = m.params.source_frame {
            crate::mesh::FrameSpec::new(f.up, f.front)
                .map_err(|e| IndexError::inconsistent(path, format!("params.source_frame: {e}")))?;
        }
        Ok(m)
    }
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
