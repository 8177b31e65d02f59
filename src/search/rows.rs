//! Read access to a shard's rows as f32, whatever the stored element type.
//!
//! Search code is generic over [`RowSource`] so the element type is matched
//! once per search, not once per row.

use super::kernels::kernels;
use super::Metric;
use half::f16;

/// Rows of one shard.
pub trait RowSource: Sync {
    fn len(&self) -> usize;
    fn dim(&self) -> usize;
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Row `r` as f32; decodes into `scratch` (length `dim`) when needed.
    fn row<'a>(&'a self, r: usize, scratch: &'a mut [f32]) -> &'a [f32];
    /// Hints the CPU to start loading row `r` (graph search knows the next
    /// row before it needs it). Out-of-range rows are ignored.
    #[inline(always)]
    fn prefetch(&self, _r: usize) {}
    /// Distance of `q` to row `r` (fused decode for quantised rows).
    #[inline(always)]
    fn dist(&self, metric: Metric, q: &[f32], r: usize, scratch: &mut [f32]) -> f32 {
        distance(metric, q, self.row(r, scratch))
    }
    /// Rows `[start, end)` as one f32 slice, when stored as f32.
    #[inline(always)]
    fn f32_block(&self, _start: usize, _end: usize) -> Option<&[f32]> {
        None
    }
}

/// Prefetches the first cache lines (at most four) of `bytes` bytes from `s[start]`.
#[inline(always)]
fn prefetch_bytes<T>(s: &[T], start: usize, bytes: usize) {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
        if start < s.len() {
            let p = s[start..].as_ptr() as *const i8;
            let lines = bytes.div_ceil(64).min(4);
            for l in 0..lines {
                // SAFETY: prefetch never faults; the address is in (or just
                // past the end of) a live slice.
                #[allow(unused_unsafe)]
                unsafe {
                    _mm_prefetch(p.wrapping_add(l * 64), _MM_HINT_T0)
                };
            }
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (s, start, bytes);
}

#[derive(Clone, Copy)]
pub struct F32Rows<'a> {
    pub data: &'a [f32],
    pub dim: usize,
}
#[derive(Clone, Copy)]
pub struct F16Rows<'a> {
    pub data: &'a [f16],
    pub dim: usize,
}
#[derive(Clone, Copy)]
pub struct I8RowRows<'a> {
    pub data: &'a [i8],
    pub scales: &'a [f32],
    pub dim: usize,
}
#[derive(Clone, Copy)]
pub struct I8ShardRows<'a> {
    pub data: &'a [i8],
    pub scale: f32,
    pub dim: usize,
}

impl RowSource for F32Rows<'_> {
    fn len(&self) -> usize {
        self.data.len().checked_div(self.dim).unwrap_or(0)
    }
    fn dim(&self) -> usize {
        self.dim
    }
    #[inline(always)]
    fn row<'a>(&'a self, r: usize, _scratch: &'a mut [f32]) -> &'a [f32] {
        &self.data[r * self.dim..(r + 1) * self.dim]
    }
    #[inline(always)]
    fn prefetch(&self, r: usize) {
        prefetch_bytes(self.data, r * self.dim, self.dim * 4)
    }
    #[inline(always)]
    fn f32_block(&self, start: usize, end: usize) -> Option<&[f32]> {
        self.data.get(start * self.dim..end * self.dim)
    }
}

impl RowSource for F16Rows<'_> {
    #[inline(always)]
    fn dist(&self, metric: Metric, q: &[f32], r: usize, _s: &mut [f32]) -> f32 {
        let x = &self.data[r * self.dim..(r + 1) * self.dim];
        let k = kernels();
        match metric {
            Metric::L2 => (k.l2_f16)(q, x),
            Metric::Cosine => 1.0 - (k.dot_f16)(q, x),
        }
    }
    fn len(&self) -> usize {
        self.data.len().checked_div(self.dim).unwrap_or(0)
    }
    fn dim(&self) -> usize {
        self.dim
    }
    #[inline(always)]
    fn row<'a>(&'a self, r: usize, scratch: &'a mut [f32]) -> &'a [f32] {
        (kernels().f16_decode)(&self.data[r * self.dim..(r + 1) * self.dim], scratch);
        &scratch[..self.dim]
    }
    #[inline(always)]
    fn prefetch(&self, r: usize) {
        prefetch_bytes(self.data, r * self.dim, self.dim * 2)
    }
}

impl RowSource for I8RowRows<'_> {
    #[inline(always)]
    fn dist(&self, metric: Metric, q: &[f32], r: usize, _s: &mut [f32]) -> f32 {
        let x = &self.data[r * self.dim..(r + 1) * self.dim];
        let k = kernels();
        match metric {
            Metric::L2 => (k.l2_i8)(q, x, self.scales[r]),
            Metric::Cosine => 1.0 - (k.dot_i8)(q, x, self.scales[r]),
        }
    }
    fn len(&self) -> usize {
        self.data.len().checked_div(self.dim).unwrap_or(0)
    }
    fn dim(&self) -> usize {
        self.dim
    }
    #[inline(always)]
    fn row<'a>(&'a self, r: usize, scratch: &'a mut [f32]) -> &'a [f32] {
        (kernels().i8_decode)(
            &self.data[r * self.dim..(r + 1) * self.dim],
            self.scales[r],
            scratch,
        );
        &scratch[..self.dim]
    }
    #[inline(always)]
    fn prefetch(&self, r: usize) {
        prefetch_bytes(self.data, r * self.dim, self.dim)
    }
}

impl RowSource for I8ShardRows<'_> {
    #[inline(always)]
    fn dist(&self, metric: Metric, q: &[f32], r: usize, _s: &mut [f32]) -> f32 {
        let x = &self.data[r * self.dim..(r + 1) * self.dim];
        let k = kernels();
        match metric {
            Metric::L2 => (k.l2_i8)(q, x, self.scale),
            Metric::Cosine => 1.0 - (k.dot_i8)(q, x, self.scale),
        }
    }
    fn len(&self) -> usize {
        self.data.len().checked_div(self.dim).unwrap_or(0)
    }
    fn dim(&self) -> usize {
        self.dim
    }
    #[inline(always)]
    fn row<'a>(&'a self, r: usize, scratch: &'a mut [f32]) -> &'a [f32] {
        (kernels().i8_decode)(
            &self.data[r * self.dim..(r + 1) * self.dim],
            self.scale,
            scratch,
        );
        &scratch[..self.dim]
    }
    #[inline(always)]
    fn prefetch(&self, r: usize) {
        prefetch_bytes(self.data, r * self.dim, self.dim)
    }
}

/// A shard's rows in their stored element type.
#[derive(Clone, Copy)]
pub enum RowsView<'a> {
    F32(F32Rows<'a>),
    F16(F16Rows<'a>),
    I8Row(I8RowRows<'a>),
    I8Shard(I8ShardRows<'a>),
}

/// Runs `$body` with `$r` bound to the concrete row source of `$view`.
#[macro_export]
#[doc(hidden)]
macro_rules! with_rows {
    ($view:expr, $r:ident => $body:expr) => {
        match $view {
            $crate::search::rows::RowsView::F32($r) => $body,
            $crate::search::rows::RowsView::F16($r) => $body,
            $crate::search::rows::RowsView::I8Row($r) => $body,
            $crate::search::rows::RowsView::I8Shard($r) => $body,
        }
    };
}

impl RowsView<'_> {
    pub fn len(&self) -> usize {
        with_rows!(self, r => r.len())
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    pub fn dim(&self) -> usize {
        with_rows!(self, r => r.dim())
    }
}

/// Distance under `metric`: squared L2, or `1 − dot` for unit vectors.
#[inline(always)]
pub fn distance(metric: Metric, q: &[f32], x: &[f32]) -> f32 {
    let k = kernels();
    match metric {
        Metric::L2 => (k.l2)(q, x),
        Metric::Cosine => 1.0 - (k.dot)(q, x),
    }
}
