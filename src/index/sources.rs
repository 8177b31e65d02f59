//! The source table (`sources.vdx`, `index-format.md` §5b): each row's
//! source-file length and CRC-32 when it was indexed, so that `build-index
//! --add` can tell a changed model (same id, other bytes) from an unchanged
//! one without reading the old index's renders.
//!
//! ```text
//! 128 (data_offset)  n_rows × SourceRecord (16 B): len u64, crc32 u32, known u32
//! ```

use super::error::{IndexError, Result};
use super::format::{self, FileWriter, MappedFile};
use bytemuck::{Pod, Zeroable};
use serde::{Deserialize, Serialize};
use std::path::Path;

pub const MAGIC_SOURCES: [u8; 8] = *b"VDXSOURC";

/// A source file's length and CRC-32 (of the model file itself; its
/// materials and textures are not included).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct SourceSum {
    pub len: u64,
    pub crc32: u32,
}

impl SourceSum {
    /// The sum of the file at `path`.
    pub fn of_file(path: &Path) -> std::io::Result<Self> {
        let bytes = std::fs::read(path)?;
        Ok(SourceSum {
            len: bytes.len() as u64,
            crc32: crc32fast::hash(&bytes),
        })
    }

    /// Whether the file at `path` now differs from this recorded sum. A file
    /// that cannot be read now counts as unchanged: what was indexed stays
    /// (`build-index --add`, and the demo's reuse of its index).
    pub fn changed_at(&self, path: &Path) -> bool {
        SourceSum::of_file(path).is_ok_and(|now| now != *self)
    }
}

/// One row of the table (16 bytes).
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable, PartialEq)]
pub struct SourceRecord {
    pub len: u64,
    pub crc32: u32,
    /// 1 when the sum is known, 0 when the build could not read the file.
    pub known: u32,
}
const _: () = assert!(std::mem::size_of::<SourceRecord>() == 16);

/// Kind-specific header fields of the source table (64 bytes).
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable, PartialEq)]
pub struct SourcesMeta {
    pub n_rows: u64,
    pub data_offset: u64,
    pub _reserved: [u64; 6],
}
const _: () = assert!(std::mem::size_of::<SourcesMeta>() == 64);

/// Writes the sums of the rows in order.
pub fn write_sources(path: &Path, sums: &[Option<SourceSum>]) -> Result<format::FileHeader> {
    let mut w = FileWriter::create(path)?;
    let data_offset = w.pos();
    for s in sums {
        let r = match s {
            Some(s) => SourceRecord {
                len: s.len,
                crc32: s.crc32,
                known: 1,
            },
            None => SourceRecord::zeroed(),
        };
        w.write(bytemuck::bytes_of(&r))?;
    }
    let meta = SourcesMeta {
        n_rows: sums.len() as u64,
        data_offset,
        _reserved: [0; 6],
    };
    w.finish(MAGIC_SOURCES, format::meta_bytes(&meta))
}

/// The mapped source table.
pub struct SourceTable {
    pub file: MappedFile,
    pub meta: SourcesMeta,
}

impl SourceTable {
    /// Opens and checks the header against the rows expected.
    pub fn open(path: &Path, n_rows: u64) -> Result<Self> {
        let file = MappedFile::open(path, MAGIC_SOURCES, "source table")?;
        let meta: SourcesMeta = format::read_meta(&file.header);
        if meta.n_rows != n_rows {
            return Err(IndexError::inconsistent(
                path,
                format!("{} rows, manifest says {n_rows}", meta.n_rows),
            ));
        }
        file.slice(meta.data_offset, n_rows.saturating_mul(16), "sources")?;
        Ok(SourceTable { file, meta })
    }

    /// Row `row`'s sum (`None` when the build did not know it); its block is
    /// checked against its checksum on first use.
    pub fn get(&self, row: u64) -> Result<Option<SourceSum>> {
        if row >= self.meta.n_rows {
            return Err(IndexError::inconsistent(
                &self.file.path,
                format!("row {row} out of range ({} rows)", self.meta.n_rows),
            ));
        }
        let at = self.meta.data_offset + row * 16;
        let b = self.file.slice(at, 16, "sources")?;
        self.file
            .check_blocks(at, at + 16)
            .map_err(|b| IndexError::CorruptBlock {
                path: self.file.path.clone(),
                region: "sources".into(),
                block: b.block,
                start: b.start,
                end: b.end,
            })?;
        let r: SourceRecord = bytemuck::pod_read_unaligned(b);
        Ok((r.known == 1).then_some(SourceSum {
            len: r.len,
            crc32: r.crc32,
        }))
    }
}
