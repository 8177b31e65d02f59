//! Distance kernels: squared L2 and dot product over f32 slices.
//!
//! The portable loops keep 16 independent accumulators over
//! `chunks_exact(16)` so LLVM vectorises them without fast-math. On x86-64
//! with AVX2+FMA+F16C, explicit intrinsics (4 × 8-lane accumulators, a
//! 4-query register-blocked batch kernel) are picked once at run time; the
//! crate itself is built for baseline SSE2. The two paths can differ in the
//! last bits (FMA), so HNSW graphs are byte-identical per CPU kind.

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
    /// Distances of `q` to consecutive rows of `dim` (`rows.len() / dim` of
    /// them) into `out`: squared L2, or dot products.
    pub l2_rows: fn(&[f32], &[f32], usize, &mut [f32]),
    pub dot_rows: fn(&[f32], &[f32], usize, &mut [f32]),
    /// Fused decode + distance for quantised rows (no scratch round trip):
    /// squared L2 and dot of `q` against an f16 row, and against an i8 row
    /// times a scale.
    pub l2_f16: fn(&[f32], &[half::f16]) -> f32,
    pub dot_f16: fn(&[f32], &[half::f16]) -> f32,
    pub l2_i8: fn(&[f32], &[i8], f32) -> f32,
    pub dot_i8: fn(&[f32], &[i8], f32) -> f32,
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
fn l2_rows_base(q: &[f32], rows: &[f32], dim: usize, out: &mut [f32]) {
    for (o, r) in out.iter_mut().zip(rows.chunks_exact(dim)) {
        *o = l2_body(q, r);
    }
}
fn dot_rows_base(q: &[f32], rows: &[f32], dim: usize, out: &mut [f32]) {
    for (o, r) in out.iter_mut().zip(rows.chunks_exact(dim)) {
        *o = dot_body(q, r);
    }
}
fn l2_f16_base(q: &[f32], x: &[half::f16]) -> f32 {
    q.iter()
        .zip(x)
        .map(|(a, b)| (a - b.to_f32()) * (a - b.to_f32()))
        .sum()
}
fn dot_f16_base(q: &[f32], x: &[half::f16]) -> f32 {
    q.iter().zip(x).map(|(a, b)| a * b.to_f32()).sum()
}
fn l2_i8_base(q: &[f32], x: &[i8], s: f32) -> f32 {
    q.iter()
        .zip(x)
        .map(|(a, &b)| (a - b as f32 * s) * (a - b as f32 * s))
        .sum()
}
fn dot_i8_base(q: &[f32], x: &[i8], s: f32) -> f32 {
    s * q.iter().zip(x).map(|(a, &b)| a * b as f32).sum::<f32>()
}
fn f16_base(src: &[half::f16], out: &mut [f32]) {
    f16_body(src, out)
}
fn i8_base(src: &[i8], scale: f32, out: &mut [f32]) {
    i8_body(src, scale, out)
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    //! Explicit AVX2 + FMA + F16C kernels (LLVM's auto-vectorisation of the
    //! portable loop used 128-bit lanes with shuffles in the hot loop).
    use std::arch::x86_64::*;

    #[inline(always)]
    unsafe fn hsum(v: __m256) -> f32 {
        let s = _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps(v, 1));
        let s = _mm_add_ps(s, _mm_movehl_ps(s, s));
        let s = _mm_add_ss(s, _mm_shuffle_ps(s, s, 1));
        _mm_cvtss_f32(s)
    }

    #[target_feature(enable = "avx2,fma,f16c")]
    unsafe fn l2_t(a: &[f32], b: &[f32]) -> f32 {
        let n = a.len().min(b.len());
        let (pa, pb) = (a.as_ptr(), b.as_ptr());
        // SAFETY: every load reads [i, i+8) with i + 8 <= n.
        unsafe {
            let mut acc = [_mm256_setzero_ps(); 4];
            let mut i = 0;
            while i + 32 <= n {
                for (j, a) in acc.iter_mut().enumerate() {
                    let d = _mm256_sub_ps(
                        _mm256_loadu_ps(pa.add(i + 8 * j)),
                        _mm256_loadu_ps(pb.add(i + 8 * j)),
                    );
                    *a = _mm256_fmadd_ps(d, d, *a);
                }
                i += 32;
            }
            while i + 8 <= n {
                let d = _mm256_sub_ps(_mm256_loadu_ps(pa.add(i)), _mm256_loadu_ps(pb.add(i)));
                acc[0] = _mm256_fmadd_ps(d, d, acc[0]);
                i += 8;
            }
            let v = _mm256_add_ps(_mm256_add_ps(acc[0], acc[1]), _mm256_add_ps(acc[2], acc[3]));
            let mut s = hsum(v);
            while i < n {
                let d = *pa.add(i) - *pb.add(i);
                s += d * d;
                i += 1;
            }
            s
        }
    }

    #[target_feature(enable = "avx2,fma,f16c")]
    unsafe fn dot_t(a: &[f32], b: &[f32]) -> f32 {
        let n = a.len().min(b.len());
        let (pa, pb) = (a.as_ptr(), b.as_ptr());
        // SAFETY: every load reads [i, i+8) with i + 8 <= n.
        unsafe {
            let mut acc = [_mm256_setzero_ps(); 4];
            let mut i = 0;
            while i + 32 <= n {
                for (j, a) in acc.iter_mut().enumerate() {
                    *a = _mm256_fmadd_ps(
                        _mm256_loadu_ps(pa.add(i + 8 * j)),
                        _mm256_loadu_ps(pb.add(i + 8 * j)),
                        *a,
                    );
                }
                i += 32;
            }
            while i + 8 <= n {
                acc[0] = _mm256_fmadd_ps(
                    _mm256_loadu_ps(pa.add(i)),
                    _mm256_loadu_ps(pb.add(i)),
                    acc[0],
                );
                i += 8;
            }
            let v = _mm256_add_ps(_mm256_add_ps(acc[0], acc[1]), _mm256_add_ps(acc[2], acc[3]));
            let mut s = hsum(v);
            while i < n {
                s += *pa.add(i) * *pb.add(i);
                i += 1;
            }
            s
        }
    }

    /// Four queries against one row: the row is loaded once per 8 lanes.
    #[target_feature(enable = "avx2,fma,f16c")]
    unsafe fn l2_x4(q: [&[f32]; 4], row: &[f32], out: &mut [f32]) {
        let n = q.iter().fold(row.len(), |m, x| m.min(x.len()));
        let pr = row.as_ptr();
        // SAFETY: every load reads [i, i+8) with i + 8 <= n, n ≤ each length.
        unsafe {
            let mut acc = [_mm256_setzero_ps(); 4];
            let mut i = 0;
            while i + 8 <= n {
                let x = _mm256_loadu_ps(pr.add(i));
                for j in 0..4 {
                    let d = _mm256_sub_ps(_mm256_loadu_ps(q[j].as_ptr().add(i)), x);
                    acc[j] = _mm256_fmadd_ps(d, d, acc[j]);
                }
                i += 8;
            }
            for j in 0..4 {
                let mut s = hsum(acc[j]);
                for t in i..n {
                    let d = q[j][t] - row[t];
                    s += d * d;
                }
                out[j] = s;
            }
        }
    }

    #[target_feature(enable = "avx2,fma,f16c")]
    unsafe fn l2_multi_t(qs: &[&[f32]], row: &[f32], out: &mut [f32]) {
        let mut j = 0;
        while j + 4 <= qs.len().min(out.len()) {
            // SAFETY: same target features as this function.
            unsafe {
                l2_x4(
                    [qs[j], qs[j + 1], qs[j + 2], qs[j + 3]],
                    row,
                    &mut out[j..j + 4],
                )
            };
            j += 4;
        }
        while j < qs.len().min(out.len()) {
            // SAFETY: as above.
            out[j] = unsafe { l2_t(qs[j], row) };
            j += 1;
        }
    }

    #[target_feature(enable = "avx2,fma,f16c")]
    unsafe fn l2_rows_t(q: &[f32], rows: &[f32], dim: usize, out: &mut [f32]) {
        for (o, r) in out.iter_mut().zip(rows.chunks_exact(dim)) {
            // SAFETY: same target features as this function.
            *o = unsafe { l2_t(q, r) };
        }
    }

    #[target_feature(enable = "avx2,fma,f16c")]
    unsafe fn dot_rows_t(q: &[f32], rows: &[f32], dim: usize, out: &mut [f32]) {
        for (o, r) in out.iter_mut().zip(rows.chunks_exact(dim)) {
            // SAFETY: same target features as this function.
            *o = unsafe { dot_t(q, r) };
        }
    }

    #[inline(always)]
    unsafe fn load_f16(p: *const half::f16) -> __m256 {
        _mm256_cvtph_ps(_mm_loadu_si128(p as *const __m128i))
    }

    #[inline(always)]
    unsafe fn load_i8(p: *const i8) -> __m256 {
        _mm256_cvtepi32_ps(_mm256_cvtepi8_epi32(_mm_loadl_epi64(p as *const __m128i)))
    }

    /// One fused kernel body: `load` decodes 8 lanes of the row at `i`.
    macro_rules! fused {
        ($name:ident, $t:ty, $load:ident, l2) => {
            #[target_feature(enable = "avx2,fma,f16c")]
            unsafe fn $name(q: &[f32], x: &[$t], scale: f32) -> f32 {
                let n = q.len().min(x.len());
                // SAFETY: loads read [i, i+8) with i + 8 <= n.
                unsafe {
                    let sv = _mm256_set1_ps(scale);
                    let mut acc = [_mm256_setzero_ps(); 2];
                    let mut i = 0;
                    while i + 16 <= n {
                        for j in 0..2 {
                            let xv = _mm256_mul_ps($load(x.as_ptr().add(i + 8 * j)), sv);
                            let d = _mm256_sub_ps(_mm256_loadu_ps(q.as_ptr().add(i + 8 * j)), xv);
                            acc[j] = _mm256_fmadd_ps(d, d, acc[j]);
                        }
                        i += 16;
                    }
                    while i + 8 <= n {
                        let xv = _mm256_mul_ps($load(x.as_ptr().add(i)), sv);
                        let d = _mm256_sub_ps(_mm256_loadu_ps(q.as_ptr().add(i)), xv);
                        acc[0] = _mm256_fmadd_ps(d, d, acc[0]);
                        i += 8;
                    }
                    let mut s = hsum(_mm256_add_ps(acc[0], acc[1]));
                    for t in i..n {
                        let d = q[t] - to_f32(x[t]) * scale;
                        s += d * d;
                    }
                    s
                }
            }
        };
        ($name:ident, $t:ty, $load:ident, dot) => {
            #[target_feature(enable = "avx2,fma,f16c")]
            unsafe fn $name(q: &[f32], x: &[$t], scale: f32) -> f32 {
                let n = q.len().min(x.len());
                // SAFETY: loads read [i, i+8) with i + 8 <= n.
                unsafe {
                    let mut acc = [_mm256_setzero_ps(); 2];
                    let mut i = 0;
                    while i + 16 <= n {
                        for j in 0..2 {
                            let xv = $load(x.as_ptr().add(i + 8 * j));
                            acc[j] = _mm256_fmadd_ps(
                                _mm256_loadu_ps(q.as_ptr().add(i + 8 * j)),
                                xv,
                                acc[j],
                            );
                        }
                        i += 16;
                    }
                    while i + 8 <= n {
                        let xv = $load(x.as_ptr().add(i));
                        acc[0] = _mm256_fmadd_ps(_mm256_loadu_ps(q.as_ptr().add(i)), xv, acc[0]);
                        i += 8;
                    }
                    let mut s = hsum(_mm256_add_ps(acc[0], acc[1]));
                    for t in i..n {
                        s += q[t] * to_f32(x[t]);
                    }
                    s * scale
                }
            }
        };
    }

    trait ToF32: Copy {
        fn f(self) -> f32;
    }
    impl ToF32 for half::f16 {
        #[inline(always)]
        fn f(self) -> f32 {
            self.to_f32()
        }
    }
    impl ToF32 for i8 {
        #[inline(always)]
        fn f(self) -> f32 {
            self as f32
        }
    }
    #[inline(always)]
    fn to_f32<T: ToF32>(x: T) -> f32 {
        x.f()
    }

    fused!(l2_f16_t, half::f16, load_f16, l2);
    fused!(dot_f16_t, half::f16, load_f16, dot);
    fused!(l2_i8_t, i8, load_i8, l2);
    fused!(dot_i8_t, i8, load_i8, dot);

    // SAFETY (these four): installed only after feature detection (below).
    pub(super) fn l2_f16(q: &[f32], x: &[half::f16]) -> f32 {
        unsafe { l2_f16_t(q, x, 1.0) }
    }
    pub(super) fn dot_f16(q: &[f32], x: &[half::f16]) -> f32 {
        unsafe { dot_f16_t(q, x, 1.0) }
    }
    pub(super) fn l2_i8(q: &[f32], x: &[i8], s: f32) -> f32 {
        unsafe { l2_i8_t(q, x, s) }
    }
    pub(super) fn dot_i8(q: &[f32], x: &[i8], s: f32) -> f32 {
        unsafe { dot_i8_t(q, x, s) }
    }

    #[target_feature(enable = "avx2,fma,f16c")]
    unsafe fn f16_t(src: &[half::f16], out: &mut [f32]) {
        let n = src.len().min(out.len());
        let mut i = 0;
        while i + 8 <= n {
            // SAFETY: i + 8 <= n bounds both the 16-byte load and the 32-byte store.
            unsafe {
                let h = _mm_loadu_si128(src.as_ptr().add(i) as *const _);
                _mm256_storeu_ps(out.as_mut_ptr().add(i), _mm256_cvtph_ps(h));
            }
            i += 8;
        }
        super::f16_body(&src[i..n], &mut out[i..n])
    }

    #[target_feature(enable = "avx2,fma,f16c")]
    unsafe fn i8_t(src: &[i8], scale: f32, out: &mut [f32]) {
        super::i8_body(src, scale, out)
    }

    // SAFETY (all seven): only installed after `is_x86_feature_detected!`
    // confirmed AVX2, FMA and F16C on this CPU.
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
    pub(super) fn l2_rows(q: &[f32], rows: &[f32], dim: usize, out: &mut [f32]) {
        unsafe { l2_rows_t(q, rows, dim, out) }
    }
    pub(super) fn dot_rows(q: &[f32], rows: &[f32], dim: usize, out: &mut [f32]) {
        unsafe { dot_rows_t(q, rows, dim, out) }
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
                && std::is_x86_feature_detected!("fma")
                && std::is_x86_feature_detected!("f16c")
            {
                return Kernels {
                    l2: avx2::l2,
                    dot: avx2::dot,
                    l2_multi: avx2::l2_multi,
                    l2_rows: avx2::l2_rows,
                    l2_f16: avx2::l2_f16,
                    dot_f16: avx2::dot_f16,
                    l2_i8: avx2::l2_i8,
                    dot_i8: avx2::dot_i8,
                    dot_rows: avx2::dot_rows,
                    f16_decode: avx2::f16,
                    i8_decode: avx2::i8,
                    name: "avx2+fma",
                };
            }
        }
        Kernels {
            l2: l2_base,
            dot: dot_base,
            l2_multi: l2_multi_base,
            l2_rows: l2_rows_base,
            l2_f16: l2_f16_base,
            dot_f16: dot_f16_base,
            l2_i8: l2_i8_base,
            dot_i8: dot_i8_base,
            dot_rows: dot_rows_base,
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
            assert!(
                (l2_sq(&a, &b) as f64 - e).abs() <= 1e-4 * (1.0 + e),
                "n={n}"
            );
            assert!((l2_base(&a, &b) as f64 - e).abs() <= 1e-4 * (1.0 + e));
            let d: f64 = a.iter().zip(&b).map(|(x, y)| *x as f64 * *y as f64).sum();
            assert!((dot(&a, &b) as f64 - d).abs() <= 1e-4 * (1.0 + d.abs()));
            let h: Vec<half::f16> = a.iter().map(|&x| half::f16::from_f32(x)).collect();
            let mut d1 = vec![0.0f32; n];
            let mut d2 = vec![0.0f32; n];
            (kernels().f16_decode)(&h, &mut d1);
            f16_base(&h, &mut d2);
            assert_eq!(d1, d2);
            let k = kernels();
            let e16 = naive_l2(&a, &d2);
            assert!(
                ((k.l2_f16)(&a, &h) as f64 - e16).abs() <= 1e-4 * (1.0 + e16),
                "n={n}"
            );
            assert!(((k.l2_f16)(&a, &h) - l2_f16_base(&a, &h)).abs() <= 1e-4 * (1.0 + e16 as f32));
            let dd: f32 = a.iter().zip(&d2).map(|(x, y)| x * y).sum();
            assert!(((k.dot_f16)(&a, &h) - dot_f16_base(&a, &h)).abs() <= 1e-4 * (1.0 + dd.abs()));
            let q8: Vec<i8> = (0..n).map(|i| (i as i32 * 37 % 255 - 127) as i8).collect();
            let dec: Vec<f32> = q8.iter().map(|&x| x as f32 * 0.01).collect();
            let e8 = naive_l2(&a, &dec);
            assert!(
                ((k.l2_i8)(&a, &q8, 0.01) as f64 - e8).abs() <= 1e-4 * (1.0 + e8),
                "n={n}"
            );
            assert!(
                ((k.l2_i8)(&a, &q8, 0.01) - l2_i8_base(&a, &q8, 0.01)).abs()
                    <= 1e-4 * (1.0 + e8 as f32)
            );
            let d8: f32 = a.iter().zip(&dec).map(|(x, y)| x * y).sum();
            assert!(((k.dot_i8)(&a, &q8, 0.01) - d8).abs() <= 1e-4 * (1.0 + d8.abs()));
            assert!((dot_i8_base(&a, &q8, 0.01) - d8).abs() <= 1e-4 * (1.0 + d8.abs()));
            let mut out = [0.0f32; 6];
            (kernels().l2_multi)(&[&a, &b, &a, &b, &a, &b], &b, &mut out);
            for j in 0..6 {
                let want = if j % 2 == 1 { 0.0 } else { e };
                assert!(
                    (out[j] as f64 - want).abs() <= 1e-4 * (1.0 + want),
                    "n={n} j={j}"
                );
            }
        }
    }
}
