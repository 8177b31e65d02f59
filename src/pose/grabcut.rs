//! GrabCut-style mask cleaning: the colour-refined mask's per-pixel evidence
//! as the unary term, a contrast-sensitive smoothness term between
//! 4-neighbours, and an exact minimum cut, with the colour histograms
//! re-estimated from each cut (Rother, Kolmogorov, Blake, *GrabCut*, 2004;
//! histograms instead of its GMMs, the network's mask instead of a box).
//!
//! ```text
//!  unary u(i) = logit p(i) + w · llr(colour(i))   (llr from the current labels)
//!  E(L) = Σ softplus(∓u(i)) + λ Σ_{i~j} [L_i ≠ L_j] · exp(−β ‖c_i − c_j‖²)
//!         β = 1 / (2 · mean ‖c_i − c_j‖² over neighbours)
//!  source ─ softplus(u) ─► i ─ softplus(−u) ─► sink;  i ◄─ λ·e^(−β‖Δc‖²) ─► j
//!  min cut (Dinic, integer capacities) ─► labels ─► histograms ─► again
//! ```
//!
//! The network's mask is blotchy where the background has the object's
//! texture and leaks along soft edges; the smoothness term closes holes and
//! snaps the boundary to colour edges, which the per-pixel colour ratio of
//! [`super::mask::colour_refine`] cannot.

use crate::render::RgbImage;

/// Capacities are costs × this, rounded (exact integer flow).
const SCALE: f32 = 256.0;
/// Logits written for the cut's labels: object +, background −.
pub const LABEL_LOGIT: f32 = 4.0;

/// A flow network with integer capacities, solved by Dinic's algorithm
/// (BFS levels, then blocking flows by an iterative DFS, so that long paths
/// across a grid need no deep recursion).
pub struct FlowGraph {
    head: Vec<u32>,
    next: Vec<u32>,
    to: Vec<u32>,
    cap: Vec<i64>,
}

const NONE: u32 = u32::MAX;

impl FlowGraph {
    pub fn new(nodes: usize) -> Self {
        FlowGraph {
            head: vec![NONE; nodes],
            next: Vec::new(),
            to: Vec::new(),
            cap: Vec::new(),
        }
    }

    fn arc(&mut self, a: usize, b: usize, c: i64) {
        self.to.push(b as u32);
        self.cap.push(c);
        self.next.push(self.head[a]);
        self.head[a] = (self.to.len() - 1) as u32;
    }

    /// An edge `a → b` of capacity `ab` and `b → a` of capacity `ba`.
    pub fn edge(&mut self, a: usize, b: usize, ab: i64, ba: i64) {
        self.arc(a, b, ab.max(0));
        self.arc(b, a, ba.max(0));
    }

    /// The maximum flow from `s` to `t`; afterwards [`FlowGraph::source_side`]
    /// tells the minimum cut.
    pub fn max_flow(&mut self, s: usize, t: usize) -> i64 {
        let n = self.head.len();
        let mut total = 0i64;
        let mut level = vec![u32::MAX; n];
        let mut iter = vec![NONE; n];
        let mut queue = Vec::with_capacity(n);
        let mut path: Vec<u32> = Vec::with_capacity(n);
        loop {
            // Levels by BFS over arcs with capacity left.
            level.iter_mut().for_each(|l| *l = u32::MAX);
            level[s] = 0;
            queue.clear();
            queue.push(s as u32);
            let mut qi = 0;
            while qi < queue.len() {
                let v = queue[qi] as usize;
                qi += 1;
                let mut e = self.head[v];
                while e != NONE {
                    let w = self.to[e as usize] as usize;
                    if self.cap[e as usize] > 0 && level[w] == u32::MAX {
                        level[w] = level[v] + 1;
                        queue.push(w as u32);
                    }
                    e = self.next[e as usize];
                }
            }
            if level[t] == u32::MAX {
                return total;
            }
            iter.copy_from_slice(&self.head);
            // Blocking flow: advance along level-increasing arcs, retreat
            // (and drop the arc) at dead ends, augment on reaching t.
            path.clear();
            let mut v = s;
            loop {
                if v == t {
                    let f = path
                        .iter()
                        .map(|&e| self.cap[e as usize])
                        .min()
                        .unwrap_or(0);
                    total += f;
                    let mut cut_at = path.len();
                    for (k, &e) in path.iter().enumerate() {
                        self.cap[e as usize] -= f;
                        self.cap[(e ^ 1) as usize] += f;
                        if self.cap[e as usize] == 0 && cut_at == path.len() {
                            cut_at = k;
                        }
                    }
                    // Resume from the tail of the first saturated arc.
                    path.truncate(cut_at);
                    v = path
                        .last()
                        .map(|&e| self.to[e as usize] as usize)
                        .unwrap_or(s);
                    continue;
                }
                let mut advanced = false;
                while iter[v] != NONE {
                    let e = iter[v] as usize;
                    let w = self.to[e] as usize;
                    if self.cap[e] > 0 && level[w] == level[v] + 1 {
                        path.push(e as u32);
                        v = w;
                        advanced = true;
                        break;
                    }
                    iter[v] = self.next[e];
                }
                if advanced {
                    continue;
                }
                // Dead end: v leaves this phase.
                level[v] = u32::MAX;
                match path.pop() {
                    None => break,
                    Some(e) => {
                        v = self.to[(e ^ 1) as usize] as usize;
                        iter[v] = self.next[iter[v] as usize];
                    }
                }
            }
        }
    }

    /// The nodes reachable from `s` over arcs with capacity left (after
    /// [`FlowGraph::max_flow`]: the source side of a minimum cut).
    pub fn source_side(&self, s: usize) -> Vec<bool> {
        let mut seen = vec![false; self.head.len()];
        seen[s] = true;
        let mut stack = vec![s];
        while let Some(v) = stack.pop() {
            let mut e = self.head[v];
            while e != NONE {
                let w = self.to[e as usize] as usize;
                if self.cap[e as usize] > 0 && !seen[w] {
                    seen[w] = true;
                    stack.push(w);
                }
                e = self.next[e as usize];
            }
        }
        seen
    }
}

fn softplus(x: f32) -> f32 {
    if x > 20.0 {
        x
    } else {
        x.exp().ln_1p()
    }
}

/// The labels (`true` = object) minimising `E` above for `unary` logits over
/// `crop` (`side × side`, `unary.len() == side²`) with smoothness weight `lambda`.
pub fn cut(crop: &RgbImage, unary: &[f32], lambda: f32) -> Vec<bool> {
    let side = crop.width as usize;
    let n = side * side;
    debug_assert_eq!(unary.len(), n);
    let colour = |i: usize| {
        let c = &crop.data[3 * i..3 * i + 3];
        [c[0] as f32, c[1] as f32, c[2] as f32]
    };
    let d2 = |a: usize, b: usize| {
        let (x, y) = (colour(a), colour(b));
        (0..3).map(|k| (x[k] - y[k]).powi(2)).sum::<f32>()
    };
    let mut pairs = Vec::with_capacity(2 * n);
    for y in 0..side {
        for x in 0..side {
            let i = y * side + x;
            if x + 1 < side {
                pairs.push((i, i + 1, d2(i, i + 1)));
            }
            if y + 1 < side {
                pairs.push((i, i + side, d2(i, i + side)));
            }
        }
    }
    let mean = pairs.iter().map(|p| p.2).sum::<f32>() / pairs.len().max(1) as f32;
    let beta = if mean > 0.0 { 0.5 / mean } else { 0.0 };
    let (s, t) = (n, n + 1);
    let mut g = FlowGraph::new(n + 2);
    let q = |c: f32| (c * SCALE).round() as i64;
    for (i, &u) in unary.iter().enumerate() {
        let u = if u.is_finite() { u } else { 0.0 };
        // Cut s→i (i on the sink side, background) costs softplus(u).
        g.edge(s, i, q(softplus(u)), 0);
        g.edge(i, t, q(softplus(-u)), 0);
    }
    for &(a, b, d) in &pairs {
        let w = q(lambda * (-beta * d).exp());
        if w > 0 {
            g.edge(a, b, w, w);
        }
    }
    g.max_flow(s, t);
    let mut side_s = g.source_side(s);
    side_s.truncate(n);
    side_s
}

/// GrabCut over the network's `n × n` logits and `crop` (`side × side`):
/// `iterations` rounds of histograms (from the network's sure pixels first,
/// then from the last cut's labels), unary, cut. Logits ±[`LABEL_LOGIT`] at the
/// crop's resolution; `None` where [`super::mask::colour_evidence`] refuses.
pub fn grabcut(
    crop: &RgbImage,
    logits: &[f32],
    n: usize,
    colour_weight: f32,
    lambda: f32,
    iterations: u32,
) -> Option<Vec<f32>> {
    let (prior, mut llr) = super::mask::colour_evidence(crop, logits, n)?;
    let mut unary = vec![0.0f32; prior.len()];
    let mut labels = Vec::new();
    for round in 0..iterations.max(1) {
        if round > 0 {
            llr = super::mask::colour_ratio(crop, |i| Some(labels[i]));
        }
        for ((u, &l), &r) in unary.iter_mut().zip(&prior).zip(&llr) {
            *u = l + colour_weight * r;
        }
        labels = cut(crop, &unary, lambda);
    }
    // Islands the network does not vouch for (background of the object's
    // colour) would stretch the tight box the silhouettes are framed to.
    let side = crop.width as usize;
    keep_supported(&mut labels, side, |i| prior[i] > 0.0);
    Some(
        labels
            .iter()
            .map(|&o| if o { LABEL_LOGIT } else { -LABEL_LOGIT })
            .collect(),
    )
}

/// Drops the 4-connected object regions of `labels` (`side × side`) with no
/// pixel where `support` holds; when none has one, all are kept.
pub fn keep_supported(labels: &mut [bool], side: usize, support: impl Fn(usize) -> bool) {
    let n = labels.len();
    let mut comp = vec![u32::MAX; n];
    let mut supported = Vec::new();
    let mut stack = Vec::new();
    for start in 0..n {
        if !labels[start] || comp[start] != u32::MAX {
            continue;
        }
        let id = supported.len() as u32;
        let mut ok = false;
        comp[start] = id;
        stack.push(start);
        while let Some(i) = stack.pop() {
            ok |= support(i);
            let (x, y) = (i % side, i / side);
            let mut visit = |j: usize| {
                if labels[j] && comp[j] == u32::MAX {
                    comp[j] = id;
                    stack.push(j);
                }
            };
            if x > 0 {
                visit(i - 1);
            }
            if x + 1 < side {
                visit(i + 1);
            }
            if y > 0 {
                visit(i - side);
            }
            if y + 1 < side {
                visit(i + side);
            }
        }
        supported.push(ok);
    }
    if supported.iter().any(|&s| s) {
        for (l, &c) in labels.iter_mut().zip(&comp) {
            if *l && !supported[c as usize] {
                *l = false;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The capacity of the edges from the source side `src` to the other.
    fn cut_value(edges: &[(usize, usize, i64, i64)], src: &[bool]) -> i64 {
        edges
            .iter()
            .map(|&(a, b, ab, ba)| {
                (if src[a] && !src[b] { ab } else { 0 }) + (if src[b] && !src[a] { ba } else { 0 })
            })
            .sum()
    }

    /// The minimum cut by enumerating every labelling of the inner nodes.
    fn brute_min_cut(n: usize, edges: &[(usize, usize, i64, i64)], s: usize, t: usize) -> i64 {
        let inner: Vec<usize> = (0..n).filter(|&v| v != s && v != t).collect();
        let mut best = i64::MAX;
        for m in 0u32..(1 << inner.len()) {
            let mut src = vec![false; n];
            src[s] = true;
            for (k, &v) in inner.iter().enumerate() {
                src[v] = m >> k & 1 == 1;
            }
            best = best.min(cut_value(edges, &src));
        }
        best
    }

    #[test]
    fn max_flow_equals_the_brute_force_minimum_cut() {
        let mut rng = crate::rng::Rng::new(7);
        for trial in 0..200 {
            let n = 3 + (trial % 8);
            let mut edges = Vec::new();
            for _ in 0..(n * 3) {
                let a = (rng.next_u64() % n as u64) as usize;
                let b = (rng.next_u64() % n as u64) as usize;
                if a != b {
                    let ab = (rng.next_u64() % 10) as i64;
                    let ba = (rng.next_u64() % 3) as i64 * (rng.next_u64() % 10) as i64;
                    edges.push((a, b, ab, ba));
                }
            }
            let mut g = FlowGraph::new(n);
            for &(a, b, ab, ba) in &edges {
                g.edge(a, b, ab, ba);
            }
            let f = g.max_flow(0, n - 1);
            assert_eq!(
                f,
                brute_min_cut(n, &edges, 0, n - 1),
                "trial {trial}: {edges:?}"
            );
            // The source side is a cut of that value.
            let src = g.source_side(0);
            assert!(src[0] && !src[n - 1]);
            assert_eq!(cut_value(&edges, &src), f, "trial {trial}");
        }
    }

    fn two_colour_square(side: usize) -> (RgbImage, Vec<bool>) {
        let mut crop = RgbImage {
            width: side as u32,
            height: side as u32,
            data: vec![0; 3 * side * side],
        };
        let mut truth = vec![false; side * side];
        for y in 0..side {
            for x in 0..side {
                let inside =
                    (side / 4..3 * side / 4).contains(&x) && (side / 4..3 * side / 4).contains(&y);
                truth[y * side + x] = inside;
                let c = if inside { [200, 60, 40] } else { [40, 90, 180] };
                crop.data[3 * (y * side + x)..3 * (y * side + x) + 3].copy_from_slice(&c);
            }
        }
        (crop, truth)
    }

    #[test]
    fn islands_without_support_go_unless_nothing_has_support() {
        // 4×4: a region at the left column (supported at its top) and an
        // island at the right (unsupported); diagonal contact is no contact.
        #[rustfmt::skip]
        let mut l = vec![
            true,  false, false, true,
            true,  false, false, false,
            false, true,  false, false,
            false, false, false, false,
        ];
        keep_supported(&mut l, 4, |i| i == 0);
        assert_eq!(l.iter().filter(|&&v| v).count(), 2);
        assert!(l[0] && l[4] && !l[3] && !l[9]);
        let mut l2 = vec![true, false, false, true];
        keep_supported(&mut l2, 2, |_| false);
        assert_eq!(l2, vec![true, false, false, true]);
    }

    #[test]
    fn smoothness_closes_holes_and_snaps_the_boundary_to_the_colour_edge() {
        let side = 32;
        let (crop, truth) = two_colour_square(side);
        // The network's mask at half resolution: the square grown by one
        // cell (a blurred edge) with salt-and-pepper errors.
        let n = side / 2;
        let mut rng = crate::rng::Rng::new(3);
        let logits: Vec<f32> = (0..n * n)
            .map(|i| {
                let (x, y) = (i % n, i / n);
                let inside = (n / 4 - 1..3 * n / 4 + 1).contains(&x)
                    && (n / 4 - 1..3 * n / 4 + 1).contains(&y);
                let flip = rng.next_u64().is_multiple_of(10);
                if inside != flip {
                    2.0
                } else {
                    -2.0
                }
            })
            .collect();
        let errors = |l: &[f32]| {
            l.iter()
                .zip(&truth)
                .filter(|(v, t)| (**v > 0.0) != **t)
                .count()
        };
        let plain = super::super::mask::colour_refine(&crop, &logits, n, 0.0).unwrap();
        let cut = grabcut(&crop, &logits, n, 1.0, 2.0, 2).unwrap();
        assert!(
            errors(&cut) * 4 < errors(&plain),
            "cut {} errors against {} without",
            errors(&cut),
            errors(&plain)
        );
        assert!(cut.iter().all(|&v| v.abs() == LABEL_LOGIT));
        // No smoothness and no colour: the cut is the mask's own sign.
        let same = grabcut(&crop, &logits, n, 0.0, 0.0, 1).unwrap();
        assert!(same
            .iter()
            .zip(&plain)
            .all(|(a, b)| (*a > 0.0) == (*b > 0.0) || b.abs() < 1e-2));
        // Refused like the colour refinement.
        assert!(grabcut(&crop, &[], 0, 1.0, 2.0, 2).is_none());
    }
}
