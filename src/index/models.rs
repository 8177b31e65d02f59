//! The model table (`models.vdx`, `index-format.md` §4): row → model id,
//! category, source path, box dimensions. Fixed-size records plus a string
//! heap, so opening maps it and reading row `r` touches two small slices.
//!
//! ```text
//! 128                 records: n_rows × ModelRecord (32 B)
//! strings_offset      string heap: id bytes then path bytes per row (UTF-8)
//! ```

use super::error::{IndexError, Result};
use super::format::{self, FileWriter, MappedFile, ModelsMeta, MAGIC_MODELS};
use super::manifest::ModelEntry;
use bytemuck::{Pod, Zeroable};
use std::path::Path;

/// One row of the model table (32 bytes).
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable, PartialEq)]
pub struct ModelRecord {
    /// Offset of the id in the string heap; the path follows the id.
    pub str_offset: u64,
    pub id_len: u32,
    pub path_len: u32,
    /// Index into the manifest's category list.
    pub category: u32,
    pub box_dims: [f32; 3],
}
const _: () = assert!(std::mem::size_of::<ModelRecord>() == 32);

/// Writes the table for `models` (already in row order); `cat_of[i]` is the
/// category index of row i.
pub fn write_models(
    path: &Path,
    models: &[&ModelEntry],
    cat_of: &[u32],
    n_cat: u32,
) -> Result<format::FileHeader> {
    let mut w = FileWriter::create(path)?;
    let records_offset = w.pos();
    let mut off = 0u64;
    for (m, &c) in models.iter().zip(cat_of) {
        let r = ModelRecord {
            str_offset: off,
            id_len: m.id.len() as u32,
            path_len: m.source_path.len() as u32,
            category: c,
            box_dims: m.box_dims,
        };
        off += (m.id.len() + m.source_path.len()) as u64;
        w.write(bytemuck::bytes_of(&r))?;
    }
    let strings_offset = w.align()?;
    for m in models {
        w.write(m.id.as_bytes())?;
        w.write(m.source_path.as_bytes())?;
    }
    let meta = ModelsMeta {
        n_rows: models.len() as u64,
        records_offset,
        strings_offset,
        strings_len: off,
        n_categories: n_cat,
        _pad0: 0,
        _reserved: [0; 3],
    };
    w.finish(MAGIC_MODELS, format::meta_bytes(&meta))
}

/// One model as read back.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ModelInfo<'a> {
    pub row: u64,
    pub id: &'a str,
    pub category: u32,
    pub source_path: &'a str,
    pub box_dims: [f32; 3],
}

/// The mapped model table.
pub struct ModelTable {
    pub file: MappedFile,
    pub meta: ModelsMeta,
}

impl ModelTable {
    pub fn open(path: &Path) -> Result<Self> {
        let file = MappedFile::open(path, MAGIC_MODELS, "model table")?;
        let meta: ModelsMeta = format::read_meta(&file.header);
        let rec_len = meta.n_rows.checked_mul(32);
        // Bounds of both sections are validated here; rows are read lazily.
        file.slice(meta.records_offset, rec_len.unwrap_or(u64::MAX), "records")?;
        file.slice(meta.strings_offset, meta.strings_len, "string heap")?;
        Ok(ModelTable { file, meta })
    }

    pub fn len(&self) -> u64 {
        self.meta.n_rows
    }

    pub fn is_empty(&self) -> bool {
        self.meta.n_rows == 0
    }

    /// Row `row`; a corrupt record gives an error naming the file. The
    /// blocks holding the record and its strings are checked against their
    /// checksums the first time any row in them is read (once per block and
    /// open table), so a flipped id or category byte is an error, not a
    /// wrong answer; opening stays O(1) in the number of models.
    pub fn get(&self, row: u64) -> Result<ModelInfo<'_>> {
        if row >= self.meta.n_rows {
            return Err(IndexError::inconsistent(
                &self.file.path,
                format!("row {row} out of range ({} rows)", self.meta.n_rows),
            ));
        }
        let rec_off = self.meta.records_offset + row * 32;
        let b = self.file.slice(rec_off, 32, "record")?;
        self.check(rec_off, rec_off + 32)?;
        let r: ModelRecord = bytemuck::pod_read_unaligned(b);
        let heap = self.file.slice(
            self.meta.strings_offset,
            self.meta.strings_len,
            "string heap",
        )?;
        let bad =
            || IndexError::inconsistent(&self.file.path, format!("record of row {row} is corrupt"));
        let s = usize::try_from(r.str_offset).map_err(|_| bad())?;
        let id_end = s.checked_add(r.id_len as usize).ok_or_else(bad)?;
        let p_end = id_end.checked_add(r.path_len as usize).ok_or_else(bad)?;
        if p_end > heap.len() {
            return Err(bad());
        }
        let at = self.meta.strings_offset;
        self.check(at + s as u64, at + p_end as u64)?;
        if r.category >= self.meta.n_categories {
            return Err(bad());
        }
        let id = std::str::from_utf8(&heap[s..id_end]).map_err(|_| bad())?;
        let source_path = std::str::from_utf8(&heap[id_end..p_end]).map_err(|_| bad())?;
        Ok(ModelInfo {
            row,
            id,
            category: r.category,
            source_path,
            box_dims: r.box_dims,
        })
    }

    /// Checks the blocks of file bytes `[start, end)` (in bounds).
    fn check(&self, start: u64, end: u64) -> Result<()> {
        self.file
            .check_blocks(start, end)
            .map_err(|b| IndexError::CorruptBlock {
                path: self.file.path.clone(),
                region: "model table".into(),
                block: b.block,
                start: b.start,
                end: b.end,
            })
    }
}
