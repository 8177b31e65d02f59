//! The global row numbering of a segmented index (`index-format.md` §3a).
//!
//! Each segment numbers its rows from 0, grouped by category. The index
//! numbers them category-major: every row of its first category (the base
//! segment's, then each later segment's, in segment order), then the next
//! category, and so on; categories are ordered by first appearance across
//! the segments. So a category is one contiguous range of global rows, as
//! in a one-segment index, whose numbering is the identity.
//!
//! ```text
//! segment 0: chair 0..3  table 3..5        global: chair 0..3 (seg 0)
//! segment 1: chair 0..2  lamp 2..4                 chair 3..5 (seg 1)
//!                                                  table 5..7 (seg 0)
//!                                                  lamp  7..9 (seg 1)
//! ```

use super::manifest::CategoryRange;

/// A run of rows of one category in one segment.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Piece {
    pub global_start: u64,
    pub segment: u32,
    pub local_start: u64,
    pub len: u64,
}

/// Maps global rows to (segment, local row) and back.
#[derive(Clone, Debug)]
pub struct RowMap {
    /// In global order.
    pieces: Vec<Piece>,
    /// Per segment, its pieces' positions in `pieces`, in local order.
    by_segment: Vec<Vec<usize>>,
    /// Per segment, its category numbers → the global ones.
    category_of: Vec<Vec<u32>>,
    categories: Vec<CategoryRange>,
    n_rows: u64,
}

impl RowMap {
    /// The numbering of segments whose category ranges are `segments[s]`
    /// (each tiling its rows, as manifest validation checks).
    pub fn new(segments: &[&[CategoryRange]]) -> Self {
        let mut names: Vec<String> = Vec::new();
        let mut category_of = Vec::with_capacity(segments.len());
        for cats in segments {
            let mut map = Vec::with_capacity(cats.len());
            for c in cats.iter() {
                let g = match names.iter().position(|n| n == &c.name) {
                    Some(g) => g,
                    None => {
                        names.push(c.name.clone());
                        names.len() - 1
                    }
                };
                map.push(g as u32);
            }
            category_of.push(map);
        }
        // (global category, segment, local start, len), sorted: global order.
        let mut runs: Vec<(u32, u32, u64, u64)> = Vec::new();
        for (s, cats) in segments.iter().enumerate() {
            for (i, c) in cats.iter().enumerate() {
                if c.end > c.start {
                    runs.push((category_of[s][i], s as u32, c.start, c.end - c.start));
                }
            }
        }
        runs.sort_unstable();
        let mut pieces = Vec::with_capacity(runs.len());
        let mut categories: Vec<CategoryRange> = names
            .iter()
            .map(|n| CategoryRange {
                name: n.clone(),
                start: 0,
                end: 0,
            })
            .collect();
        let mut at = 0u64;
        let mut next_cat = 0usize;
        for &(g, segment, local_start, len) in &runs {
            // Categories without rows sit where their turn comes.
            while next_cat <= g as usize {
                categories[next_cat].start = at;
                categories[next_cat].end = at;
                next_cat += 1;
            }
            categories[g as usize].end = at + len;
            pieces.push(Piece {
                global_start: at,
                segment,
                local_start,
                len,
            });
            at += len;
        }
        for c in categories.iter_mut().skip(next_cat) {
            c.start = at;
            c.end = at;
        }
        let mut by_segment = vec![Vec::new(); segments.len()];
        for (i, p) in pieces.iter().enumerate() {
            by_segment[p.segment as usize].push(i);
        }
        for v in &mut by_segment {
            v.sort_by_key(|&i| pieces[i].local_start);
        }
        RowMap {
            pieces,
            by_segment,
            category_of,
            categories,
            n_rows: at,
        }
    }

    pub fn n_rows(&self) -> u64 {
        self.n_rows
    }

    /// The categories as global row ranges, in global order.
    pub fn categories(&self) -> &[CategoryRange] {
        &self.categories
    }

    /// The global number of segment `s`'s category `c`.
    pub fn global_category(&self, s: u32, c: u32) -> Option<u32> {
        self.category_of.get(s as usize)?.get(c as usize).copied()
    }

    /// (segment, local row) of global row `g`.
    pub fn locate(&self, g: u64) -> Option<(u32, u64)> {
        let i = self.pieces.partition_point(|p| p.global_start <= g);
        let p = self.pieces.get(i.checked_sub(1)?)?;
        (g < p.global_start + p.len).then(|| (p.segment, p.local_start + (g - p.global_start)))
    }

    /// The global row of segment `s`'s local row `r`.
    pub fn global(&self, s: u32, r: u64) -> Option<u64> {
        let ids = self.by_segment.get(s as usize)?;
        let i = ids.partition_point(|&i| self.pieces[i].local_start <= r);
        let p = &self.pieces[*ids.get(i.checked_sub(1)?)?];
        (r < p.local_start + p.len).then(|| p.global_start + (r - p.local_start))
    }

    /// The local row ranges of segment `s` that global rows `range` cover
    /// (`None`: every row), ascending, adjacent ones joined.
    pub fn local_ranges(&self, s: u32, range: Option<(u64, u64)>) -> Vec<(u64, u64)> {
        let (a, b) = range.unwrap_or((0, u64::MAX));
        let mut out: Vec<(u64, u64)> = Vec::new();
        for &i in self.by_segment.get(s as usize).map_or(&[][..], |v| v) {
            let p = &self.pieces[i];
            let (g0, g1) = (p.global_start.max(a), (p.global_start + p.len).min(b));
            if g0 >= g1 {
                continue;
            }
            let l = (
                p.local_start + (g0 - p.global_start),
                p.local_start + (g1 - p.global_start),
            );
            match out.last_mut() {
                Some(last) if last.1 == l.0 => last.1 = l.1,
                _ => out.push(l),
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cats(v: &[(&str, u64, u64)]) -> Vec<CategoryRange> {
        v.iter()
            .map(|&(n, start, end)| CategoryRange {
                name: n.into(),
                start,
                end,
            })
            .collect()
    }

    #[test]
    fn one_segment_is_the_identity() {
        let c = cats(&[("a", 0, 3), ("b", 3, 5)]);
        let m = RowMap::new(&[&c]);
        for r in 0..5 {
            assert_eq!(m.locate(r), Some((0, r)));
            assert_eq!(m.global(0, r), Some(r));
        }
        assert_eq!(m.categories(), &c[..]);
        assert_eq!(m.local_ranges(0, None), vec![(0, 5)]);
        assert_eq!(m.local_ranges(0, Some((3, 5))), vec![(3, 5)]);
        assert_eq!(m.locate(5), None);
    }

    #[test]
    fn segments_interleave_by_category() {
        // The module doc's example, checked by hand.
        let s0 = cats(&[("chair", 0, 3), ("table", 3, 5)]);
        let s1 = cats(&[("chair", 0, 2), ("lamp", 2, 4)]);
        let m = RowMap::new(&[&s0, &s1]);
        assert_eq!(
            m.categories(),
            &cats(&[("chair", 0, 5), ("table", 5, 7), ("lamp", 7, 9)])[..]
        );
        let want = [
            (0, 0),
            (0, 1),
            (0, 2),
            (1, 0),
            (1, 1),
            (0, 3),
            (0, 4),
            (1, 2),
            (1, 3),
        ];
        for (g, &(s, r)) in want.iter().enumerate() {
            assert_eq!(m.locate(g as u64), Some((s, r)), "global {g}");
            assert_eq!(m.global(s, r), Some(g as u64));
        }
        assert_eq!(m.local_ranges(0, Some((0, 5))), vec![(0, 3)]);
        assert_eq!(m.local_ranges(1, Some((0, 5))), vec![(0, 2)]);
        assert_eq!(m.local_ranges(1, Some((7, 9))), vec![(2, 4)]);
        assert_eq!(m.local_ranges(0, Some((7, 9))), vec![]);
        assert_eq!(m.local_ranges(1, None), vec![(0, 4)]);
        assert_eq!(m.global_category(1, 1), Some(2));
        assert_eq!(m.n_rows(), 9);
    }
}
