//! HNSW (Malkov & Yashunin) over one set of rows: deterministic sequential
//! build, beam search over flat neighbour lists. The lists are plain slices
//! ([`GraphRef`]), borrowed from a [`Graph`] just built or from a shard's
//! mapped bytes (`index::graph` owns that byte layout), so a mapped graph
//! is searched in place.
//!
//! The arrays of a graph of `n` nodes:
//! ```text
//! levels:      n × u8            (top level of each node)
//! upper_start: n × u32           (first upper list of each node)
//! level0:      n × (1+m0) u32    ([count, ids…] fixed stride)
//! upper:       lists × (1+m) u32 (node's levels 1..=L, contiguous)
//! ```

use super::rows::{distance, RowSource};
use super::topk::{Hit, TopK};
use super::Metric;
use crate::rng::Rng;
use std::cmp::Reverse;
use std::collections::BinaryHeap;

/// Build parameters, stored in the manifest and in each graph header.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct HnswParams {
    /// Links per node on upper levels (level 0 has 2·m).
    pub m: u32,
    pub ef_construction: u32,
    /// Seed of the level draws; the build is sequential, so fixed seed =
    /// same bytes.
    pub seed: u64,
}

impl Default for HnswParams {
    fn default() -> Self {
        HnswParams {
            m: 16,
            ef_construction: 200,
            seed: 0x5eed,
        }
    }
}

/// Highest level a node is drawn at.
pub const MAX_LEVEL: u32 = 24;

/// Why a graph cannot be used.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("HNSW graph is corrupt: {0}")]
pub struct GraphError(pub String);

/// Borrowed graph arrays (from a build or from the mapped shard). A mapped
/// graph is validated in its sizes and parameters, not in every link:
/// search checks links as it follows them.
#[derive(Clone, Copy)]
pub struct GraphRef<'a> {
    /// Links per node on upper levels.
    pub m: u32,
    /// Links per node on level 0.
    pub m0: u32,
    pub max_level: u32,
    pub entry_point: u32,
    pub levels: &'a [u8],
    pub upper_start: &'a [u32],
    pub level0: &'a [u32],
    pub upper: &'a [u32],
}

impl<'a> GraphRef<'a> {
    pub fn n(&self) -> usize {
        self.levels.len()
    }

    /// Neighbours of `node` at `level`, or None if the stored list is corrupt.
    #[inline(always)]
    fn links(&self, node: usize, level: u32) -> Option<&'a [u32]> {
        let (list, cap) = if level == 0 {
            let s = 1 + self.m0 as usize;
            (self.level0.get(node * s..(node + 1) * s)?, self.m0)
        } else {
            if (*self.levels.get(node)? as u32) < level {
                return None;
            }
            let s = 1 + self.m as usize;
            let idx = *self.upper_start.get(node)? as usize + level as usize - 1;
            (self.upper.get(idx * s..(idx + 1) * s)?, self.m)
        };
        let c = list[0];
        if c > cap {
            return None;
        }
        Some(&list[1..1 + c as usize])
    }
}

/// Generation-stamped visited set, reused across searches.
#[derive(Default)]
pub struct Visited {
    stamp: Vec<u32>,
    gen: u32,
}

impl Visited {
    fn reset(&mut self, n: usize) {
        if self.stamp.len() < n {
            self.stamp = vec![0; n];
            self.gen = 0;
        }
        self.gen = self.gen.wrapping_add(1);
        if self.gen == 0 {
            self.stamp.iter_mut().for_each(|s| *s = 0);
            self.gen = 1;
        }
    }
    /// Marks `i`; true if it was not yet visited.
    #[inline(always)]
    fn insert(&mut self, i: usize) -> bool {
        let s = &mut self.stamp[i];
        if *s == self.gen {
            false
        } else {
            *s = self.gen;
            true
        }
    }
}

#[derive(Clone, Copy, PartialEq)]
struct Cand(f32, u32);
impl Eq for Cand {}
impl PartialOrd for Cand {
    fn partial_cmp(&self, o: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Cand {
    fn cmp(&self, o: &Self) -> std::cmp::Ordering {
        self.0.total_cmp(&o.0).then(self.1.cmp(&o.1))
    }
}

/// Reusable search state (visited set, heaps, scratch): one per thread.
#[derive(Default)]
pub struct Searcher {
    visited: Visited,
    cand: BinaryHeap<Reverse<Cand>>,
    top: BinaryHeap<Cand>,
    scratch: Vec<f32>,
}

impl Searcher {
    pub fn new() -> Self {
        Self::default()
    }

    /// Beam search at `level` from `entry`; leaves the best `ef` in `self.top`.
    /// Rows outside `filter` are traversed but not admitted to `top`.
    #[allow(clippy::too_many_arguments)]
    fn search_level<R: RowSource>(
        &mut self,
        g: &GraphRef<'_>,
        rows: &R,
        metric: Metric,
        q: &[f32],
        entry: &[Cand],
        ef: usize,
        level: u32,
        filter: Option<(usize, usize)>,
    ) -> Result<(), GraphError> {
        let n = g.n();
        self.visited.reset(n);
        self.cand.clear();
        self.top.clear();
        if self.scratch.len() < rows.dim() {
            self.scratch.resize(rows.dim(), 0.0);
        }
        let admit = |i: u32| filter.is_none_or(|(a, b)| (i as usize) >= a && (i as usize) < b);
        for &c in entry {
            self.visited.insert(c.1 as usize);
            self.cand.push(Reverse(c));
            if admit(c.1) {
                self.top.push(c);
            }
        }
        while let Some(Reverse(c)) = self.cand.pop() {
            if self.top.len() >= ef && c.0 > self.top.peek().map_or(f32::INFINITY, |t| t.0) {
                break;
            }
            let links = g
                .links(c.1 as usize, level)
                .ok_or_else(|| GraphError(format!("links of node {} at level {level}", c.1)))?;
            if let Some(&first) = links.first() {
                rows.prefetch(first as usize);
            }
            for (li, &nb) in links.iter().enumerate() {
                let nbu = nb as usize;
                if nbu >= n {
                    return Err(GraphError(format!(
                        "link {nb} of node {} out of range",
                        c.1
                    )));
                }
                if let Some(&next) = links.get(li + 1) {
                    rows.prefetch(next as usize);
                }
                if !self.visited.insert(nbu) {
                    continue;
                }
                let d = rows.dist(metric, q, nbu, &mut self.scratch);
                let worst = self.top.peek().map_or(f32::INFINITY, |t| t.0);
                if self.top.len() < ef || d < worst {
                    self.cand.push(Reverse(Cand(d, nb)));
                    if admit(nb) {
                        self.top.push(Cand(d, nb));
                        if self.top.len() > ef {
                            self.top.pop();
                        }
                    }
                }
            }
        }
        Ok(())
    }

    /// Greedy descent from the entry point down to level 1.
    fn descend<R: RowSource>(
        &mut self,
        g: &GraphRef<'_>,
        rows: &R,
        metric: Metric,
        q: &[f32],
        to_level: u32,
    ) -> Result<Cand, GraphError> {
        if self.scratch.len() < rows.dim() {
            self.scratch.resize(rows.dim(), 0.0);
        }
        let n = g.n();
        let ep = g.entry_point;
        let mut cur = Cand(
            distance(metric, q, rows.row(ep as usize, &mut self.scratch)),
            ep,
        );
        let mut level = g.max_level;
        while level > to_level {
            let mut changed = true;
            while changed {
                changed = false;
                let links = g.links(cur.1 as usize, level).ok_or_else(|| {
                    GraphError(format!("links of node {} at level {level}", cur.1))
                })?;
                for &nb in links {
                    if nb as usize >= n {
                        return Err(GraphError(format!(
                            "link {nb} of node {} out of range",
                            cur.1
                        )));
                    }
                    let d = rows.dist(metric, q, nb as usize, &mut self.scratch);
                    if d < cur.0 {
                        cur = Cand(d, nb);
                        changed = true;
                    }
                }
            }
            level -= 1;
        }
        Ok(cur)
    }

    /// Top-`k` by HNSW with beam width `max(ef, k)`, optionally restricted to
    /// rows `[start, end)`.
    #[allow(clippy::too_many_arguments)]
    pub fn search<R: RowSource>(
        &mut self,
        g: &GraphRef<'_>,
        rows: &R,
        metric: Metric,
        q: &[f32],
        k: usize,
        ef: usize,
        filter: Option<(usize, usize)>,
    ) -> Result<Vec<Hit>, GraphError> {
        if g.n() == 0 || k == 0 {
            return Ok(Vec::new());
        }
        if g.n() != rows.len() {
            return Err(GraphError(format!(
                "{} nodes for {} rows",
                g.n(),
                rows.len()
            )));
        }
        let ep = self.descend(g, rows, metric, q, 0)?;
        self.search_level(g, rows, metric, q, &[ep], ef.max(k), 0, filter)?;
        let mut t = TopK::new(k);
        for c in self.top.drain() {
            t.push(c.0, c.1 as u64);
        }
        Ok(t.into_sorted())
    }
}

/// A graph being built (owned arrays, laid out as in [`GraphRef`]).
pub struct Graph {
    pub m: u32,
    pub m0: u32,
    pub ef_construction: u32,
    /// Seed of the level draws.
    pub seed: u64,
    pub max_level: u32,
    pub entry_point: u32,
    pub levels: Vec<u8>,
    pub upper_start: Vec<u32>,
    pub level0: Vec<u32>,
    pub upper: Vec<u32>,
}

impl Graph {
    pub fn n(&self) -> usize {
        self.levels.len()
    }

    /// Number of upper-level lists (one per node and level above 0).
    pub fn n_upper_lists(&self) -> u64 {
        (self.upper.len() / (1 + self.m as usize)) as u64
    }

    pub fn as_ref(&self) -> GraphRef<'_> {
        GraphRef {
            m: self.m,
            m0: self.m0,
            max_level: self.max_level,
            entry_point: self.entry_point,
            levels: &self.levels,
            upper_start: &self.upper_start,
            level0: &self.level0,
            upper: &self.upper,
        }
    }

    fn list_mut(&mut self, node: usize, level: u32) -> &mut [u32] {
        if level == 0 {
            let s = 1 + self.m0 as usize;
            &mut self.level0[node * s..(node + 1) * s]
        } else {
            let s = 1 + self.m as usize;
            let idx = self.upper_start[node] as usize + level as usize - 1;
            &mut self.upper[idx * s..(idx + 1) * s]
        }
    }

    fn set_links(&mut self, node: usize, level: u32, ids: &[u32]) {
        let l = self.list_mut(node, level);
        l[0] = ids.len() as u32;
        l[1..1 + ids.len()].copy_from_slice(ids);
    }

    /// Builds over all rows, inserting them in row order.
    pub fn build<R: RowSource>(rows: &R, metric: Metric, p: HnswParams) -> Graph {
        let n = rows.len();
        let m = p.m.max(2);
        let m0 = 2 * m;
        let mut rng = Rng::new(p.seed);
        let mult = 1.0 / (m as f64).ln();
        let levels: Vec<u8> = (0..n)
            .map(|_| {
                let u = 1.0 - rng.f64();
                ((-u.ln() * mult).floor() as u32).min(MAX_LEVEL) as u8
            })
            .collect();
        let mut upper_start = Vec::with_capacity(n);
        let mut acc = 0u64;
        for &l in &levels {
            upper_start.push(acc as u32);
            acc += l as u64;
        }
        let mut g = Graph {
            m,
            m0,
            ef_construction: p.ef_construction,
            seed: p.seed,
            max_level: 0,
            entry_point: 0,
            levels,
            upper_start,
            level0: vec![0; n * (1 + m0 as usize)],
            upper: vec![0; acc as usize * (1 + m as usize)],
        };
        if n == 0 {
            return g;
        }
        g.max_level = g.levels[0] as u32;
        let mut s = Searcher::new();
        let dim = rows.dim();
        let mut qbuf = vec![0.0f32; dim];
        let mut sa = vec![0.0f32; dim];
        let mut sb = vec![0.0f32; dim];
        let mut selected = Vec::new();
        let mut cands: Vec<Cand> = Vec::new();
        for i in 1..n {
            let q: Vec<f32> = rows.row(i, &mut qbuf).to_vec();
            let li = g.levels[i] as u32;
            let maxl = g.max_level;
            let gr = g.as_ref();
            let mut ep = s
                .descend(&gr, rows, metric, &q, li.min(maxl))
                .expect("graph under construction is consistent");
            let mut per_level: Vec<(u32, Vec<u32>)> = Vec::new();
            for level in (0..=li.min(maxl)).rev() {
                let gr = g.as_ref();
                s.search_level(
                    &gr,
                    rows,
                    metric,
                    &q,
                    &[ep],
                    p.ef_construction.max(1) as usize,
                    level,
                    None,
                )
                .expect("graph under construction is consistent");
                cands.clear();
                cands.extend(s.top.drain());
                cands.sort();
                ep = cands[0];
                heuristic(
                    rows,
                    metric,
                    &cands,
                    m as usize,
                    &mut selected,
                    &mut sa,
                    &mut sb,
                );
                per_level.push((level, selected.iter().map(|c| c.1).collect()));
            }
            for (level, ids) in per_level {
                g.set_links(i, level, &ids);
                let cap = if level == 0 { m0 } else { m } as usize;
                for &nb in &ids {
                    let nbu = nb as usize;
                    let list = g.list_mut(nbu, level);
                    let c = list[0] as usize;
                    if c < cap {
                        list[1 + c] = i as u32;
                        list[0] += 1;
                        continue;
                    }
                    let base: Vec<f32> = rows.row(nbu, &mut sa).to_vec();
                    cands.clear();
                    for &x in list[1..1 + c].iter().chain(std::iter::once(&(i as u32))) {
                        cands.push(Cand(
                            distance(metric, &base, rows.row(x as usize, &mut sb)),
                            x,
                        ));
                    }
                    cands.sort();
                    heuristic(rows, metric, &cands, cap, &mut selected, &mut sa, &mut sb);
                    let ids: Vec<u32> = selected.iter().map(|c| c.1).collect();
                    g.set_links(nbu, level, &ids);
                }
            }
            if li > g.max_level {
                g.max_level = li;
                g.entry_point = i as u32;
            }
        }
        g
    }
}

/// hnswlib's neighbour heuristic: keep a candidate (sorted nearest first)
/// only if it is closer to the base than to every neighbour kept so far.
fn heuristic<R: RowSource>(
    rows: &R,
    metric: Metric,
    sorted: &[Cand],
    max: usize,
    out: &mut Vec<Cand>,
    sa: &mut [f32],
    sb: &mut [f32],
) {
    out.clear();
    if sorted.len() <= max {
        out.extend_from_slice(sorted);
        return;
    }
    for &c in sorted {
        if out.len() >= max {
            break;
        }
        let x = rows.row(c.1 as usize, sa);
        let good = out
            .iter()
            .all(|s| distance(metric, x, rows.row(s.1 as usize, sb)) >= c.0);
        if good {
            out.push(c);
        }
    }
}
