//! The HNSW graph section of a shard (`index-format.md` §5): its byte
//! layout, serialising a built [`Graph`] and parsing a mapped one into the
//! [`GraphRef`] that `search::hnsw` searches.
//!
//! Graph section inside a shard (offsets relative to its start, 64-aligned):
//! ```text
//! 0        GraphHeader (64 B): magic "VDXHNSW1", n, m, m0, ef_c, max_level,
//!          entry_point, n_upper_lists, seed
//! 64       levels:      n × u8           (top level of each node)
//! A        upper_start: n × u32          (first upper list of each node)
//! B        level0:      n × (1+m0) u32   ([count, ids…] fixed stride)
//! C        upper:       lists × (1+m) u32 (node's levels 1..=L, contiguous)
//! ```

use super::format::align_up;
use crate::search::hnsw::{Graph, GraphError, GraphRef, MAX_LEVEL};
use bytemuck::{Pod, Zeroable};

pub const GRAPH_MAGIC: [u8; 8] = *b"VDXHNSW1";

#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable, PartialEq)]
pub struct GraphHeader {
    pub magic: [u8; 8],
    pub n_nodes: u64,
    pub m: u32,
    pub m0: u32,
    pub ef_construction: u32,
    pub max_level: u32,
    pub entry_point: u32,
    pub _pad0: u32,
    pub n_upper_lists: u64,
    pub seed: u64,
    pub _reserved: u64,
}
const _: () = assert!(std::mem::size_of::<GraphHeader>() == 64);

impl GraphHeader {
    /// The header of a built graph.
    pub fn of(g: &Graph) -> Self {
        GraphHeader {
            magic: GRAPH_MAGIC,
            n_nodes: g.n() as u64,
            m: g.m,
            m0: g.m0,
            ef_construction: g.ef_construction,
            max_level: g.max_level,
            entry_point: g.entry_point,
            _pad0: 0,
            n_upper_lists: g.n_upper_lists(),
            seed: g.seed,
            _reserved: 0,
        }
    }
}

/// Section offsets of a graph with these counts.
pub fn layout(n: u64, m: u32, m0: u32, n_upper: u64) -> (u64, u64, u64, u64) {
    let levels = 64u64;
    let upper_start = align_up(levels + n, 64);
    let level0 = align_up(upper_start + 4 * n, 64);
    let upper = align_up(level0 + 4 * n * (1 + m0 as u64), 64);
    let end = align_up(upper + 4 * n_upper * (1 + m as u64), 64);
    (upper_start, level0, upper, end)
}

/// Size of the serialised section of `g`.
pub fn byte_len(g: &Graph) -> u64 {
    let h = GraphHeader::of(g);
    layout(h.n_nodes, h.m, h.m0, h.n_upper_lists).3
}

/// Serialises the section of `g` (layout in the module doc) through `write`.
pub fn write_to(
    g: &Graph,
    mut write: impl FnMut(&[u8]) -> std::io::Result<()>,
) -> std::io::Result<()> {
    let h = GraphHeader::of(g);
    let (us, l0, up, end) = layout(h.n_nodes, h.m, h.m0, h.n_upper_lists);
    let mut pos = 0u64;
    let mut put = |b: &[u8], at: u64, pos: &mut u64| -> std::io::Result<()> {
        let zeros = [0u8; 64];
        while *pos < at {
            let k = ((at - *pos) as usize).min(64);
            write(&zeros[..k])?;
            *pos += k as u64;
        }
        write(b)?;
        *pos += b.len() as u64;
        Ok(())
    };
    put(bytemuck::bytes_of(&h), 0, &mut pos)?;
    put(&g.levels, 64, &mut pos)?;
    put(bytemuck::cast_slice(&g.upper_start), us, &mut pos)?;
    put(bytemuck::cast_slice(&g.level0), l0, &mut pos)?;
    put(bytemuck::cast_slice(&g.upper), up, &mut pos)?;
    put(&[], end, &mut pos)
}

/// Parses a graph section; validates sizes, alignment and the header,
/// not every link (search checks links as it follows them).
pub fn parse<'a>(bytes: &'a [u8], n_rows: u64) -> Result<GraphRef<'a>, GraphError> {
    let e = |s: &str| GraphError(s.to_string());
    if bytes.len() < 64 {
        return Err(e("section shorter than its header"));
    }
    let header: GraphHeader = bytemuck::pod_read_unaligned(&bytes[..64]);
    if header.magic != GRAPH_MAGIC {
        return Err(e("bad graph magic"));
    }
    if header.n_nodes != n_rows {
        return Err(GraphError(format!(
            "{} nodes for {n_rows} rows",
            header.n_nodes
        )));
    }
    let n = header.n_nodes;
    if header.m == 0 || header.m0 < header.m || header.m0 > 4096 || header.max_level > MAX_LEVEL {
        return Err(e("bad graph parameters"));
    }
    if n > 0 && header.entry_point as u64 >= n {
        return Err(e("entry point out of range"));
    }
    let (us, l0, up, end) = layout(n, header.m, header.m0, header.n_upper_lists);
    if end != bytes.len() as u64 {
        return Err(GraphError(format!(
            "section is {} bytes, counts give {end}",
            bytes.len()
        )));
    }
    let cast = |a: u64, b: u64| -> Result<&'a [u32], GraphError> {
        bytemuck::try_cast_slice(&bytes[a as usize..b as usize])
            .map_err(|_| e("misaligned section"))
    };
    Ok(GraphRef {
        m: header.m,
        m0: header.m0,
        max_level: header.max_level,
        entry_point: header.entry_point,
        levels: &bytes[64..64 + n as usize],
        upper_start: cast(us, us + 4 * n)?,
        level0: cast(l0, l0 + 4 * n * (1 + header.m0 as u64))?,
        upper: cast(up, up + 4 * header.n_upper_lists * (1 + header.m as u64))?,
    })
}
