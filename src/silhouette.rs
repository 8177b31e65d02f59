//! Binary silhouettes, framed to their tight square box and bit-packed, and
//! their IoU by popcount: what render-and-compare verification (`query
//! --verify`) and silhouette pose refinement compare.
//!
//! ```text
//!  any mask (render depth > 0, or the pose network's mask logits)
//!    │  tight box of the set pixels → square of side max(w, h), same centre
//!    ▼  resampled bilinearly to SIDE × SIDE, ≥ 0.5 is "object"
//!  Bits: SIDE² = 1024 bits = 16 × u64 = 128 bytes
//!        pixel (x, y) → bit p = y·SIDE + x → word p / 64, bit p % 64 (LSB first)
//! ```
//!
//! Framing both masks to their own tight square makes the comparison blind to
//! where the object sits in its crop and how large it is (the pose network's
//! translation and the render's framing differ), but not to its aspect ratio,
//! which is much of what tells one model of a category from another.

/// Side of a packed silhouette.
pub const SIDE: usize = 32;
/// u64 words per silhouette.
pub const WORDS: usize = SIDE * SIDE / 64;
/// Bytes per silhouette (as stored in `silhouettes.vdx`).
pub const BYTES: usize = WORDS * 8;

/// One packed silhouette.
pub type Bits = [u64; WORDS];

/// The tight square framing of the pixels of `values` (row-major `w`×`h`)
/// that exceed `threshold`, resampled to [`SIDE`]²; `None` when no pixel does.
pub fn from_coverage(values: &[f32], w: usize, h: usize, threshold: f32) -> Option<Bits> {
    if values.len() != w * h {
        return None;
    }
    frame(w, h, |i| values[i], threshold)
}

/// [`from_coverage`] over pixel `i`'s value `value(i)` (row-major, `i < w·h`),
/// so callers with another pixel type need no coverage buffer.
fn frame(w: usize, h: usize, value: impl Fn(usize) -> f32, threshold: f32) -> Option<Bits> {
    if w == 0 || h == 0 {
        return None;
    }
    let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0usize, 0usize);
    for y in 0..h {
        for x in 0..w {
            if value(y * w + x) > threshold {
                x0 = x0.min(x);
                y0 = y0.min(y);
                x1 = x1.max(x + 1);
                y1 = y1.max(y + 1);
            }
        }
    }
    if x0 == usize::MAX {
        return None;
    }
    let side = (x1 - x0).max(y1 - y0) as f32;
    let (cx, cy) = ((x0 + x1) as f32 * 0.5, (y0 + y1) as f32 * 0.5);
    let at = |x: i64, y: i64| -> f32 {
        if x < 0 || y < 0 || x >= w as i64 || y >= h as i64 {
            0.0
        } else {
            value(y as usize * w + x as usize)
        }
    };
    let step = side / SIDE as f32;
    let mut bits = [0u64; WORDS];
    for j in 0..SIDE {
        for i in 0..SIDE {
            // Source point in pixel-centre coordinates.
            let sx = cx - 0.5 * side + (i as f32 + 0.5) * step - 0.5;
            let sy = cy - 0.5 * side + (j as f32 + 0.5) * step - 0.5;
            let (fx, fy) = (sx.floor(), sy.floor());
            let (ax, ay) = (sx - fx, sy - fy);
            let (ix, iy) = (fx as i64, fy as i64);
            let v = (1.0 - ay) * ((1.0 - ax) * at(ix, iy) + ax * at(ix + 1, iy))
                + ay * ((1.0 - ax) * at(ix, iy + 1) + ax * at(ix + 1, iy + 1));
            if v > threshold {
                let p = j * SIDE + i;
                bits[p / 64] |= 1 << (p % 64);
            }
        }
    }
    Some(bits)
}

/// The silhouette of a depth render (surface where z > 0).
pub fn from_depth(depth: &crate::render::DepthImage) -> Option<Bits> {
    let (w, h) = (depth.width as usize, depth.height as usize);
    if depth.data.len() != w * h {
        return None;
    }
    let d = &depth.data;
    frame(w, h, |i| if d[i] > 0.0 { 1.0 } else { 0.0 }, 0.5)
}

/// The silhouette of mask logits (`side`×`side`, object where the logit > 0).
pub fn from_logits(logits: &[f32], side: usize) -> Option<Bits> {
    if logits.len() != side * side {
        return None;
    }
    frame(side, side, |i| 1.0 / (1.0 + (-logits[i]).exp()), 0.5)
}

/// Intersection over union; two empty silhouettes give 0.
#[inline]
pub fn iou(a: &Bits, b: &Bits) -> f32 {
    let (mut i, mut u) = (0u32, 0u32);
    for k in 0..WORDS {
        i += (a[k] & b[k]).count_ones();
        u += (a[k] | b[k]).count_ones();
    }
    if u == 0 {
        0.0
    } else {
        i as f32 / u as f32
    }
}

/// IoU of `a` with a stored silhouette (128 little-endian bytes; fewer
/// count as zeros). Uses the CPU's popcount instruction where it has one
/// (the default x86-64 target does not assume it; detected once at run time).
#[inline]
pub fn iou_bytes(a: &Bits, stored: &[u8]) -> f32 {
    #[cfg(target_arch = "x86_64")]
    {
        if stored.len() >= BYTES && std::arch::is_x86_feature_detected!("popcnt") {
            // SAFETY: the CPU has POPCNT (checked just above).
            return unsafe { iou_bytes_popcnt(a, stored) };
        }
    }
    iou(a, &from_bytes(stored))
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "popcnt")]
unsafe fn iou_bytes_popcnt(a: &Bits, stored: &[u8]) -> f32 {
    let (mut i, mut u) = (0u32, 0u32);
    for (k, c) in stored[..BYTES].chunks_exact(8).enumerate() {
        let w = u64::from_le_bytes(c.try_into().expect("8 bytes"));
        i += (a[k] & w).count_ones();
        u += (a[k] | w).count_ones();
    }
    if u == 0 {
        0.0
    } else {
        i as f32 / u as f32
    }
}

/// The stored form: words little-endian.
pub fn to_bytes(b: &Bits) -> [u8; BYTES] {
    let mut out = [0u8; BYTES];
    for (k, w) in b.iter().enumerate() {
        out[8 * k..8 * k + 8].copy_from_slice(&w.to_le_bytes());
    }
    out
}

/// Reads the stored form (the first [`BYTES`] bytes; missing bytes are 0).
pub fn from_bytes(s: &[u8]) -> Bits {
    let mut b = [0u64; WORDS];
    for (k, w) in b.iter_mut().enumerate() {
        if let Some(c) = s.get(8 * k..8 * k + 8) {
            *w = u64::from_le_bytes(c.try_into().expect("8 bytes"));
        }
    }
    b
}

/// Whether pixel (x, y) of a packed silhouette is set.
pub fn get(b: &Bits, x: usize, y: usize) -> bool {
    let p = y * SIDE + x;
    b[p / 64] >> (p % 64) & 1 == 1
}

/// Number of set pixels.
pub fn area(b: &Bits) -> u32 {
    b.iter().map(|w| w.count_ones()).sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rect(w: usize, h: usize, r: [usize; 4]) -> Vec<f32> {
        let mut v = vec![0.0; w * h];
        for y in r[1]..r[3] {
            for x in r[0]..r[2] {
                v[y * w + x] = 1.0;
            }
        }
        v
    }

    #[test]
    fn a_square_fills_the_frame_and_a_wide_rectangle_keeps_its_aspect() {
        // A 20×20 square anywhere in a 64×64 image fills every bit.
        let s = from_coverage(&rect(64, 64, [7, 30, 27, 50]), 64, 64, 0.5).unwrap();
        assert_eq!(area(&s), (SIDE * SIDE) as u32);
        // A 40×10 rectangle: full width, a quarter of the height, centred.
        let r = from_coverage(&rect(64, 64, [10, 5, 50, 15]), 64, 64, 0.5).unwrap();
        assert_eq!(area(&r), (SIDE * SIDE / 4) as u32);
        assert!(get(&r, 0, SIDE / 2) && get(&r, SIDE - 1, SIDE / 2));
        assert!(!get(&r, SIDE / 2, 0) && !get(&r, SIDE / 2, SIDE - 1));
        // Hand-computed IoU: the 32×8 band inside the full square is 1/4.
        assert!((iou(&s, &r) - 0.25).abs() < 1e-6);
        assert_eq!(iou_bytes(&s, &to_bytes(&r)), iou(&s, &r));
        assert_eq!(iou(&s, &s), 1.0);
        // Moving and scaling the object changes nothing.
        let r2 = from_coverage(&rect(128, 128, [0, 60, 80, 80]), 128, 128, 0.5).unwrap();
        assert_eq!(r, r2);
    }

    #[test]
    fn empty_masks_and_bytes_round_trip() {
        assert!(from_coverage(&[0.0; 16], 4, 4, 0.5).is_none());
        assert!(from_coverage(&[1.0; 3], 4, 4, 0.5).is_none());
        let r = from_coverage(&rect(16, 16, [2, 3, 9, 14]), 16, 16, 0.5).unwrap();
        assert_eq!(from_bytes(&to_bytes(&r)), r);
        assert_eq!(iou(&[0; WORDS], &[0; WORDS]), 0.0);
        // Logits: positive = object.
        let l: Vec<f32> = rect(8, 8, [0, 0, 8, 4])
            .iter()
            .map(|v| v * 8.0 - 4.0)
            .collect();
        let m = from_logits(&l, 8).unwrap();
        // The lower half of the square frame is empty; bilinear resampling of
        // the 8 px band rounds its 4 corner cells off.
        assert_eq!(area(&m), (SIDE * SIDE / 2 - 4) as u32);
        assert!(!get(&m, 0, 8) && get(&m, 1, 8) && get(&m, 0, 9));
    }
}
