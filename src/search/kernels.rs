//! Distance kernels: squared L2 and dot product over f32 slices.
//!
//! The loops keep 16 independent accumulators over `chunks_exact(16)` so LLVM
//! vectorises them without fast-math; on x86-64 an AVX2 copy of the same code
//! is picked once at run time (the crate is built for baseline SSE2).

use std::sync::OnceLock;

#[inline(always)]
fn l2_body(a: &[f32], b: &[f32]) -> f32 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0.0f32; 16];
    let ca = a.chunks_exact(16);
    let cb = b.chunks_exact(16);
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for i in 0..16 {
            let d = x[i] - y[i];
            acc[i] += d * d;
        }
    }
    let mut tail = 0.0f32;
    for (x, y) in ra.iter().zip(rb) {
        let d = x - y;
        tail += d * d;
    }
    reduce16(&acc) + tail
}

#[inline(always)]
fn dot_body(a: &[f32], b: &[f32]) -> f32 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0.0f32; 16];
    let ca = a.chunks_exact(16);
    let cb = b.chunks_exact(16);
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for i in 0..16 {
            acc[i] += x[i] * y[i];
        }
    }
    let mut tail = 0.0f32;
    for (x, y) in ra.iter().zip(rb) {
        tail += x * y;
    }
    reduce16(&acc) + tail
}

/// Squared L2 of one row against up to 8 queries, reading the row once.
#[inline(always)]
fn l2_multi_body(qs: &[&[f32]], row: &[f32], out: &mut [f32]) {
    for (q, o) in qs.iter().zip(out.iter_mut()) {
        *o = l2_body(q, row);
    }
}

#[inline(always)]
fn reduce16(acc: &[f32; 16]) -> f32 {
    let mut s = [0.0f32; 8];
    for i in 0..8 {
        s[i] = acc[i] + acc[i + 8];
    }
    (s[0] + s[4]) + (s[1] + s[5]) + ((s[2] + s[6]) + (s[3] + s[7]))
}

/// Decodes f16 bits to f32 into `out` (same length).
#[inline(always)]
fn f16_body(src: &[half::f16], out: &mut [f32]) {
    for (o, s) in out.iter_mut().zip(src) {
        *o = s.to_f32();
    }
}

/// Decodes i8 times a scale into `out`.
#[inline(always)]
fn i8_body(src: &[i8], scale: f32, out: &mut [f32]) {
    for (o, &s) in out.iter_mut().zip(src) {
        *o = s as f32 * scale;
    }
}

/// The kernels of one instruction set.
pub struct Kernels {
    pub l2: fn(&[f32], &[f32]) -> f32,
    pub dot: fn(&[f32], &[f32]) -> f32,
    pub l2_multi: fn(&[&[f32]], &[f32], &mut [f32]),
    pub f16_decode: fn(&[half::f16], &mut [f32]),
    pub i8_decode: fn(&[i8], f32, &mut [f32]),
    pub name: &'static str,
}

fn l2_base(a: &[f32], b: &[f32]) -> f32 {
    l2_body(a, b)
}
fn dot_base(a: &[f32], b: &[f32]) -> f32 {
    dot_body(a, b)
}
fn l2_multi_base(qs: &[&[f32]], row: &[f32], out: &mut [f32]) {
    l2_multi_body(qs, row, out)
}
fn f16_base(src: &[half::f16], out: &mut [f32]) {
    f16_body(src, out)
}
fn i8_base(src: &[i8], scale: f32, out: &mut [f32]) {
    i8_body(src, scale, out)
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    #[target_feature(enable = "avx2,f16c")]
    unsafe fn l2_t(a: &[f32], b: &[f32]) -> f32 {
        super::l2_body(a, b)
    }
    #[target_feature(enable = "avx2,f16c")]
    unsafe fn dot_t(a: &[f32], b: &[f32]) -> f32 {
        super::dot_body(a, b)
    }
    #[target_feature(enable = "avx2,f16c")]
    unsafe fn l2_multi_t(qs: &[&[f32]], row: &[f32], out: &mut [f32]) {
        super::l2_multi_body(qs, row, out)
    }
    #[target_feature(enable = "avx2,f16c")]
    unsafe fn f16_t(src: &[half::f16], out: &mut [f32]) {
        super::f16_body(src, out)
    }
    #[target_feature(enable = "avx2,f16c")]
    unsafe fn i8_t(src: &[i8], scale: f32, out: &mut [f32]) {
        super::i8_body(src, scale, out)
    }
    // SAFETY (all five): only installed after `is_x86_feature_detected!`
    // confirmed AVX2 and F16C on this CPU.
    pub(super) fn l2(a: &[f32], b: &[f32]) -> f32 {
        unsafe { l2_t(a, b) }
    }
    pub(super) fn dot(a: &[f32], b: &[f32]) -> f32 {
        unsafe { dot_t(a, b) }
    }
    pub(super) fn l2_multi(qs: &[&[f32]], row: &[f32], out: &mut [f32]) {
        unsafe { l2_multi_t(qs, row, out) }
    }
    pub(super) fn f16(src: &[half::f16], out: &mut [f32]) {
        unsafe { f16_t(src, out) }
    }
    pub(super) fn i8(src: &[i8], scale: f32, out: &mut [f32]) {
        unsafe { i8_t(src, scale, out) }
    }
}

static KERNELS: OnceLock<Kernels> = OnceLock::new();

/// The fastest kernels this CPU runs (chosen once). `VIEWDEX_SIMD=base`
/// forces the portable ones.
pub fn kernels() -> &'static Kernels {
    KERNELS.get_or_init(|| {
        #[cfg(target_arch = "x86_64")]
        {
            let forced_base = std::env::var("VIEWDEX_SIMD").is_ok_and(|v| v == "base");
            if !forced_base
                && std::is_x86_feature_detected!("avx2")
                && std::is_x86_feature_detected!("f16c")
            {
                return Kernels {
                    l2: avx2::l2,
                    dot: avx2::dot,
                    l2_multi: avx2::l2_multi,
                    f16_decode: avx2::f16,
                    i8_decode: avx2::i8,
                    name: "avx2",
                };
            }
        }
        Kernels {
            l2: l2_base,
            dot: dot_base,
            l2_multi: l2_multi_base,
            f16_decode: f16_base,
            i8_decode: i8_base,
            name: "base",
        }
    })
}

/// Squared L2 distance.
#[inline]
pub fn l2_sq(a: &[f32], b: &[f32]) -> f32 {
    (kernels().l2)(a, b)
}

/// Dot product.
#[inline]
pub fn dot(a: &[f32], b: &[f32]) -> f32 {
    (kernels().dot)(a, b)
}

/// Scales `v` to unit length in place (a zero vector stays zero).
pub fn normalize(v: &mut [f32]) {
    let n = dot_base(v, v).sqrt();
    if n > 0.0 && n.is_finite() {
        for x in v.iter_mut() {
            *x /= n;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive_l2(a: &[f32], b: &[f32]) -> f64 {
        a.iter()
            .zip(b)
            .map(|(x, y)| ((*x as f64) - (*y as f64)).powi(2))
            .sum()
    }

    #[test]
    fn kernels_match_naive_for_all_lengths() {
        let mut rng = crate::rng::Rng::new(3);
        for n in [0usize, 1, 7, 15, 16, 17, 31, 128, 133] {
            let a: Vec<f32> = (0..n).map(|_| rng.normal() as f32).collect();
            let b: Vec<f32> = (0..n).map(|_| rng.normal() as f32).collect();
            let e = naive_l2(&a, &b);
            assert!((l2_sq(&a, &b) as f64 - e).abs() <= 1e-4 * (1.0 + e), "n={n}");
            assert!((l2_base(&a, &b) as f64 - e).abs() <= 1e-4 * (1.0 + e));
            let d: f64 = a.iter().zip(&b).map(|(x, y)| *x as f64 * *y as f64).sum();
            assert!((dot(&a, &b) as f64 - d).abs() <= 1e-4 * (1.0 + d.abs()));
            let mut out = [0.0f32; 2];
            (kernels().l2_multi)(&[&a, &b], &b, &mut out);
            assert_eq!(out[1], 0.0);
            assert!((out[0] as f64 - e).abs() <= 1e-4 * (1.0 + e));
        }
    }
}
