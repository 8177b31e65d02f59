//! The silhouette table (`silhouettes.vdx`, `index-format.md` §5a): per model
//! and viewpoint the rendered silhouette, framed to its tight square box and
//! bit-packed (`crate::silhouette`), for render-and-compare verification.
//!
//! ```text
//! 128 (data_offset)  n_rows × n_viewpoints × bytes_per_view
//!                    row-major: row r's views are contiguous,
//!                    view v of row r at data_offset + (r·n_viewpoints + v)·bytes_per_view
//! ```
//!
//! Model-major, unlike the viewpoint-major shards: verification reads many
//! viewpoints of a few candidates, so one candidate's views are one run of
//! bytes (324 views × 128 B = 41 KB).

use super::error::{IndexError, Result};
use super::format::{self, FileWriter, MappedFile, SilhouettesMeta, MAGIC_SILHOUETTES};
use crate::silhouette::{self, Bits};
use std::path::Path;

/// Framing code of tight-square silhouettes.
pub const FRAMING_TIGHT_SQUARE: u32 = 1;

/// Writes rows `live` of `raw` (all rows of the build, each `n_viewpoints ×
/// silhouette::BYTES`) in that order.
pub fn write_silhouettes(
    path: &Path,
    raw: &[u8],
    live: &[u32],
    n_viewpoints: u32,
) -> Result<format::FileHeader> {
    let row_bytes = n_viewpoints as usize * silhouette::BYTES;
    let mut w = FileWriter::create(path)?;
    let data_offset = w.pos();
    for &r in live {
        let s = r as usize * row_bytes;
        let b = raw.get(s..s + row_bytes).ok_or_else(|| {
            IndexError::inconsistent(path, format!("raw silhouettes lack row {r}"))
        })?;
        w.write(b)?;
    }
    let meta = SilhouettesMeta {
        n_rows: live.len() as u64,
        n_viewpoints,
        side: silhouette::SIDE as u32,
        bytes_per_view: silhouette::BYTES as u32,
        framing: FRAMING_TIGHT_SQUARE,
        data_offset,
        _reserved: [0; 4],
    };
    w.finish(MAGIC_SILHOUETTES, format::meta_bytes(&meta))
}

/// The mapped silhouette table.
pub struct SilhouetteTable {
    pub file: MappedFile,
    pub meta: SilhouettesMeta,
}

impl SilhouetteTable {
    /// Opens and checks the header against the rows and viewpoints expected.
    pub fn open(path: &Path, n_rows: u64, n_viewpoints: u32) -> Result<Self> {
        let file = MappedFile::open(path, MAGIC_SILHOUETTES, "silhouette table")?;
        let meta: SilhouettesMeta = format::read_meta(&file.header);
        let bad = |what: String| Err(IndexError::inconsistent(path, what));
        if meta.n_rows != n_rows || meta.n_viewpoints != n_viewpoints {
            return bad(format!(
                "{} rows × {} viewpoints, manifest says {n_rows} × {n_viewpoints}",
                meta.n_rows, meta.n_viewpoints
            ));
        }
        if meta.side as usize != silhouette::SIDE
            || meta.bytes_per_view as usize != silhouette::BYTES
            || meta.framing != FRAMING_TIGHT_SQUARE
        {
            return bad(format!(
                "silhouettes of side {}, {} bytes, framing {} (this reader knows side {}, {} bytes, framing {FRAMING_TIGHT_SQUARE})",
                meta.side,
                meta.bytes_per_view,
                meta.framing,
                silhouette::SIDE,
                silhouette::BYTES
            ));
        }
        let len = n_rows
            .checked_mul(n_viewpoints as u64)
            .and_then(|x| x.checked_mul(silhouette::BYTES as u64))
            .unwrap_or(u64::MAX);
        file.slice(meta.data_offset, len, "silhouettes")?;
        Ok(SilhouetteTable { file, meta })
    }

    /// Every view of `row`, viewpoint order, `BYTES` each; the blocks they
    /// lie in are checked against their checksums on first use.
    pub fn row(&self, row: u64) -> Result<&[u8]> {
        if row >= self.meta.n_rows {
            return Err(IndexError::inconsistent(
                &self.file.path,
                format!("row {row} out of range ({} rows)", self.meta.n_rows),
            ));
        }
        let rb = self.meta.n_viewpoints as u64 * silhouette::BYTES as u64;
        let start = self.meta.data_offset + row * rb;
        let bytes = self.file.slice(start, rb, "silhouettes")?;
        // Checked on first use, block by block (a table holds every view of
        // every model; a query touches a few candidates' rows).
        self.file
            .check_blocks(start, start + rb)
            .map_err(|b| IndexError::CorruptBlock {
                path: self.file.path.clone(),
                region: "silhouettes".into(),
                block: b.block,
                start: b.start,
                end: b.end,
            })?;
        Ok(bytes)
    }

    /// The silhouette of `row` at viewpoint `v`.
    pub fn get(&self, row: u64, v: u32) -> Result<Bits> {
        let r = self.row(row)?;
        let s = v as usize * silhouette::BYTES;
        r.get(s..s + silhouette::BYTES)
            .map(silhouette::from_bytes)
            .ok_or_else(|| {
                IndexError::inconsistent(&self.file.path, format!("viewpoint {v} out of range"))
            })
    }
}
