//! Bounded top-k: keeps the k smallest (distance, row) pairs, ties broken by
//! the smaller row, so results equal a full sort of brute-force distances.

use std::collections::BinaryHeap;

/// One search result.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Hit {
    pub row: u64,
    pub distance: f32,
}

#[derive(Clone, Copy, PartialEq)]
struct Entry(f32, u64);
impl Eq for Entry {}
impl PartialOrd for Entry {
    fn partial_cmp(&self, o: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Entry {
    fn cmp(&self, o: &Self) -> std::cmp::Ordering {
        self.0.total_cmp(&o.0).then(self.1.cmp(&o.1))
    }
}

/// A max-heap of at most k entries.
pub struct TopK {
    k: usize,
    heap: BinaryHeap<Entry>,
}

impl TopK {
    pub fn new(k: usize) -> Self {
        TopK {
            k,
            // Reserve for a typical k only: a huge k from a caller must not
            // allocate before a single row is seen (the heap grows as needed).
            heap: BinaryHeap::with_capacity(k.min(1024) + 1),
        }
    }

    /// Distance a new row must beat (∞ until full).
    #[inline(always)]
    pub fn threshold(&self) -> f32 {
        if self.heap.len() < self.k {
            f32::INFINITY
        } else {
            self.heap.peek().map_or(f32::NEG_INFINITY, |e| e.0)
        }
    }

    /// Offers a candidate; any row order is fine.
    #[inline(always)]
    pub fn push(&mut self, d: f32, row: u64) {
        if self.k == 0 {
            return;
        }
        let e = Entry(d, row);
        if self.heap.len() < self.k {
            self.heap.push(e);
        } else if let Some(top) = self.heap.peek() {
            if e < *top {
                self.heap.pop();
                self.heap.push(e);
            }
        }
    }

    /// Results, nearest first.
    pub fn into_sorted(self) -> Vec<Hit> {
        self.heap
            .into_sorted_vec()
            .into_iter()
            .map(|e| Hit {
                row: e.1,
                distance: e.0,
            })
            .collect()
    }
}
