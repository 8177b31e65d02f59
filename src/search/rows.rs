//! Read access to a shard's rows as f32, whatever the stored element type.
//!
//! Search code is generic over [`RowSource`] so the element type is matched
//! once per search, not once per row.

use super::kernels::kernels;
use crate::index::format::Metric;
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
}

impl RowSource for F16Rows<'_> {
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
}

impl RowSource for I8RowRows<'_> {
    fn len(&self) -> usize {
        self.data.len().checked_div(self.dim).unwrap_or(0)
    }
    fn dim(&self) -> usize {
        self.dim
    }
    #[inline(always)]
    fn row<'a>(&'a self, r: usize, scratch: &'a mut [f32]) -> &'a [f32] {
        (kernels().i8_decode)(&self.data[r * self.dim..(r + 1) * self.dim], self.scales[r], scratch);
        &scratch[..self.dim]
    }
}

impl RowSource for I8ShardRows<'_> {
    fn len(&self) -> usize {
        self.data.len().checked_div(self.dim).unwrap_or(0)
    }
    fn dim(&self) -> usize {
        self.dim
    }
    #[inline(always)]
    fn row<'a>(&'a self, r: usize, scratch: &'a mut [f32]) -> &'a [f32] {
        (kernels().i8_decode)(&self.data[r * self.dim..(r + 1) * self.dim], self.scale, scratch);
        &scratch[..self.dim]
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
