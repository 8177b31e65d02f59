//! One shard file per viewpoint (`index-format.md` §5): that viewpoint's
//! descriptors of all models as one row-major matrix, then (i8-row only)
//! per-row scales, then optionally the HNSW graph.
//!
//! ```text
//! 128             matrix: n_rows × dim × elem (f32 | f16 | i8), row = model
//! scales_offset   n_rows × f32            (dtype i8-row only)
//! graph_offset    HNSW graph section      (see index::graph)
//! table_offset    block checksum table
//! ```

use super::error::{IndexError, Result};
use super::format::{
    self, align_up, BadBlock, Dtype, FileHeader, FileWriter, MappedFile, Metric, ShardMeta,
    MAGIC_SHARD,
};
use super::graph;
use crate::search::hnsw::{Graph, GraphRef, HnswParams};
use crate::search::kernels::normalize;
use crate::search::rows::{F16Rows, F32Rows, I8RowRows, I8ShardRows, RowsView};
use std::path::Path;

/// What the writer needs to produce one shard.
pub struct ShardSpec<'a> {
    pub viewpoint: u32,
    pub dim: usize,
    pub dtype: Dtype,
    pub metric: Metric,
    /// Raw f32 rows as put by the caller (build order).
    pub raw: &'a [f32],
    /// Build rows to keep, in final row order.
    pub live: &'a [u32],
    pub hnsw: Option<HnswParams>,
}

fn quant_i8(x: f32, scale: f32) -> i8 {
    if scale > 0.0 {
        (x / scale).round().clamp(-127.0, 127.0) as i8
    } else {
        0
    }
}

/// Writes a shard (temp file, fsync, rename); returns its header.
pub fn write_shard(path: &Path, s: &ShardSpec<'_>) -> Result<FileHeader> {
    let dim = s.dim;
    let mut w = FileWriter::create(path)?;
    let matrix_offset = w.pos();
    let mut buf = vec![0.0f32; dim];
    let load = |r: u32, buf: &mut [f32]| {
        buf.copy_from_slice(&s.raw[r as usize * dim..(r as usize + 1) * dim]);
        if s.metric == Metric::Cosine {
            normalize(buf);
        }
    };
    let mut shard_scale = 0.0f32;
    if s.dtype == Dtype::I8Shard {
        let mut mx = 0.0f32;
        for &r in s.live {
            load(r, &mut buf);
            mx = buf.iter().fold(mx, |m, v| m.max(v.abs()));
        }
        shard_scale = mx / 127.0;
    }
    let mut scales = Vec::new();
    let mut bytes: Vec<u8> = Vec::with_capacity(dim * 4);
    for &r in s.live {
        load(r, &mut buf);
        bytes.clear();
        match s.dtype {
            Dtype::F32 => bytes.extend_from_slice(bytemuck::cast_slice(&buf)),
            Dtype::F16 => {
                for &v in &buf {
                    bytes.extend_from_slice(&half::f16::from_f32(v).to_le_bytes());
                }
            }
            Dtype::I8Row => {
                let sc = buf.iter().fold(0.0f32, |m, v| m.max(v.abs())) / 127.0;
                scales.push(sc);
                bytes.extend(buf.iter().map(|&v| quant_i8(v, sc) as u8));
            }
            Dtype::I8Shard => bytes.extend(buf.iter().map(|&v| quant_i8(v, shard_scale) as u8)),
        }
        w.write(&bytes)?;
    }
    let mut scales_offset = 0;
    if s.dtype == Dtype::I8Row {
        scales_offset = w.align()?;
        w.write(bytemuck::cast_slice(&scales))?;
    }
    let mut graph_offset = 0;
    let mut graph_len = 0;
    if let Some(p) = s.hnsw {
        graph_offset = w.align()?;
        let map = w.map_written()?;
        let n = s.live.len();
        let mlen = n * dim * s.dtype.elem_size();
        let mbytes = &map[matrix_offset as usize..matrix_offset as usize + mlen];
        let sbytes = &map[scales_offset as usize
            ..scales_offset as usize + if scales_offset > 0 { n * 4 } else { 0 }];
        let view = view_of(mbytes, sbytes, s.dtype, dim, shard_scale)
            .ok_or_else(|| IndexError::inconsistent(path, "matrix just written is misaligned"))?;
        let g = crate::with_rows!(view, r => Graph::build(&r, s.metric, p));
        drop(map);
        graph_len = graph::byte_len(&g);
        let mut err = None;
        graph::write_to(&g, |b| {
            if let Err(e) = w.write(b) {
                err = Some(e);
                return Err(std::io::Error::other("write failed"));
            }
            Ok(())
        })
        .ok();
        if let Some(e) = err {
            return Err(e);
        }
    }
    let meta = ShardMeta {
        viewpoint: s.viewpoint,
        dim: dim as u32,
        dtype: s.dtype.code(),
        metric: s.metric.code(),
        n_rows: s.live.len() as u64,
        matrix_offset,
        scales_offset,
        shard_scale,
        _pad0: 0,
        graph_offset,
        graph_len,
    };
    w.finish(MAGIC_SHARD, format::meta_bytes(&meta))
}

fn view_of<'a>(
    m: &'a [u8],
    sc: &'a [u8],
    dtype: Dtype,
    dim: usize,
    scale: f32,
) -> Option<RowsView<'a>> {
    Some(match dtype {
        Dtype::F32 => RowsView::F32(F32Rows {
            data: bytemuck::try_cast_slice(m).ok()?,
            dim,
        }),
        Dtype::F16 => RowsView::F16(F16Rows {
            data: bytemuck::try_cast_slice(m).ok()?,
            dim,
        }),
        Dtype::I8Row => RowsView::I8Row(I8RowRows {
            data: bytemuck::cast_slice(m),
            scales: bytemuck::try_cast_slice(sc).ok()?,
            dim,
        }),
        Dtype::I8Shard => RowsView::I8Shard(I8ShardRows {
            data: bytemuck::cast_slice(m),
            scale,
            dim,
        }),
    })
}

/// A mapped shard whose header was checked against the manifest.
pub struct Shard {
    pub file: MappedFile,
    pub meta: ShardMeta,
    pub dtype: Dtype,
    pub metric: Metric,
}

/// What the manifest says a shard must be.
pub struct ShardExpect {
    pub viewpoint: u32,
    pub dim: u32,
    pub dtype: Dtype,
    pub metric: Metric,
    pub n_rows: u64,
    pub has_graph: bool,
}

impl Shard {
    /// Maps and validates header, section bounds and graph header (O(1)).
    pub fn open(path: &Path, want: Option<&ShardExpect>) -> Result<Self> {
        let file = MappedFile::open(path, MAGIC_SHARD, "shard")?;
        let meta: ShardMeta = format::read_meta(&file.header);
        let bad = |w: String| IndexError::inconsistent(path, w);
        let dtype = Dtype::from_code(meta.dtype)
            .ok_or_else(|| bad(format!("unknown dtype code {}", meta.dtype)))?;
        let metric = Metric::from_code(meta.metric)
            .ok_or_else(|| bad(format!("unknown metric code {}", meta.metric)))?;
        if let Some(e) = want {
            let got = (
                meta.viewpoint,
                meta.dim,
                dtype,
                metric,
                meta.n_rows,
                meta.graph_offset != 0,
            );
            let exp = (e.viewpoint, e.dim, e.dtype, e.metric, e.n_rows, e.has_graph);
            if got != exp {
                return Err(bad(format!(
                    "shard header (viewpoint, dim, dtype, metric, rows, graph) = {got:?}, manifest says {exp:?}"
                )));
            }
        }
        if meta.dim == 0 {
            return Err(bad("dimension 0".into()));
        }
        let shard = Shard {
            file,
            meta,
            dtype,
            metric,
        };
        // Bounds and alignment only: the data blocks are checked when a
        // search first uses them (`rows`, `graph`), not at open.
        shard.rows_unchecked()?;
        shard.graph_unchecked()?;
        Ok(shard)
    }

    pub fn n_rows(&self) -> usize {
        self.meta.n_rows as usize
    }

    pub fn dim(&self) -> usize {
        self.meta.dim as usize
    }

    /// The matrix (and i8-row scales): bounds and alignment validated, and
    /// every data block it covers checked against its checksum on the first
    /// call ([`MappedFile::check_blocks`]), so a flipped bit is an error
    /// naming the file and block instead of a wrong distance.
    pub fn rows(&self) -> Result<RowsView<'_>> {
        let (view, sections) = self.rows_unchecked()?;
        for (start, len) in sections {
            self.check(start, len)?;
        }
        Ok(view)
    }

    /// The matrix with bounds and alignment validated, not its checksums,
    /// and the file ranges `(offset, len)` it reads.
    fn rows_unchecked(&self) -> Result<(RowsView<'_>, [(u64, u64); 2])> {
        let m = &self.meta;
        let p = &self.file.path;
        let len = m
            .n_rows
            .checked_mul(m.dim as u64 * self.dtype.elem_size() as u64)
            .ok_or_else(|| IndexError::inconsistent(p, "matrix size overflows"))?;
        let mb = self.file.slice(m.matrix_offset, len, "matrix")?;
        let (sb, scales) = if self.dtype == Dtype::I8Row {
            let n = m
                .n_rows
                .checked_mul(4)
                .ok_or_else(|| IndexError::inconsistent(p, "scales size overflows"))?;
            (
                self.file.slice(m.scales_offset, n, "scales")?,
                (m.scales_offset, n),
            )
        } else {
            (&[][..], (0, 0))
        };
        if m.matrix_offset != align_up(m.matrix_offset, 64) {
            return Err(IndexError::inconsistent(p, "matrix is not 64-byte aligned"));
        }
        let view = view_of(mb, sb, self.dtype, m.dim as usize, m.shard_scale)
            .ok_or_else(|| IndexError::inconsistent(p, "matrix or scales misaligned"))?;
        Ok((view, [(m.matrix_offset, len), scales]))
    }

    /// The HNSW graph, if the shard has one; its blocks are checked on the
    /// first call, as in [`Shard::rows`].
    pub fn graph(&self) -> Result<Option<GraphRef<'_>>> {
        let g = self.graph_unchecked()?;
        if g.is_some() {
            self.check(self.meta.graph_offset, self.meta.graph_len)?;
        }
        Ok(g)
    }

    fn graph_unchecked(&self) -> Result<Option<GraphRef<'_>>> {
        let m = &self.meta;
        if m.graph_offset == 0 {
            return Ok(None);
        }
        if !m.graph_offset.is_multiple_of(64) {
            return Err(IndexError::inconsistent(
                &self.file.path,
                "graph is not 64-byte aligned",
            ));
        }
        let b = self.file.slice(m.graph_offset, m.graph_len, "graph")?;
        graph::parse(b, m.n_rows)
            .map(Some)
            .map_err(|e| IndexError::inconsistent(&self.file.path, e.to_string()))
    }

    /// Checks the blocks of file bytes `[start, start + len)` (bounds were
    /// validated by the caller); a bad one is a `CorruptBlock` error.
    fn check(&self, start: u64, len: u64) -> Result<()> {
        self.file
            .check_blocks(start, start + len)
            .map_err(|b| IndexError::CorruptBlock {
                path: self.file.path.clone(),
                region: self.region_label(&b),
                block: b.block,
                start: b.start,
                end: b.end,
            })
    }

    /// The section(s) a bad block falls in, e.g. `matrix` or `matrix..graph`.
    pub fn region_label(&self, b: &BadBlock) -> String {
        let first = self.region_of(b.start);
        let last = self.region_of(b.end.saturating_sub(1));
        if first == last {
            first.to_string()
        } else {
            format!("{first}..{last}")
        }
    }

    /// Which section a file offset falls in (for verify reports).
    pub fn region_of(&self, offset: u64) -> &'static str {
        let m = &self.meta;
        let h = &self.file.header;
        if offset < h.data_offset {
            "header"
        } else if m.graph_offset != 0 && offset >= m.graph_offset {
            "graph"
        } else if m.scales_offset != 0 && offset >= m.scales_offset {
            "scales"
        } else if offset >= h.table_offset {
            "block table"
        } else {
            "matrix"
        }
    }
}
