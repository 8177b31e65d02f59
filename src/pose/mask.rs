//! How the silhouette is made from the pose network's mask output: the
//! network's logits as they are, their mean with the mirrored crop's, and a
//! refinement by the crop's own colours.
//!
//! ```text
//!  mask logits n×n (n = crop/2) ──► bilinear, as probabilities, to the crop's s×s
//!        │                              │
//!        │        colour histograms: 8 levels a channel (512 bins), +1 each,
//!        │        of the pixels the network is sure of: p > 0.8 object, p < 0.2 not
//!        ▼                              ▼
//!  logit(p) + weight · (ln P(colour | object) − ln P(colour | background))  ─► s×s logits
//! ```
//!
//! The network's mask is coarse (half the crop's resolution) and blurred at
//! the edges; where the object's colours differ from the background's, they
//! sharpen it. Through `eval` with the shipped networks at weight 1 (README,
//! *Render and compare*), the tight-box mask IoU on real val crops rose 0.602 →
//! 0.640 and on generated ones 0.744 → 0.761, and *Off+Sil* on every val set.

use crate::render::RgbImage;

/// How the mask is made (`query`/`eval`/`serve` flags `--mirror-mask`, `--mask-colour`).
/// `Default` is the network's mask as it is; verification's default
/// (`VerifyOptions::default().mask`) refines it by colour.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct MaskOptions {
    /// Also run the mirrored crop (in the same batch) and take the mean logits.
    pub mirror: bool,
    /// Weight of the colour log-likelihood ratio added to the logits (0 = off).
    pub colour_weight: f32,
    /// Smoothness weight of a GrabCut-style minimum cut over the refined mask
    /// (0 = off; [`super::grabcut`]).
    pub cut_weight: f32,
    /// Rounds of colour histograms and cut, when the cut is on.
    pub cut_iterations: u32,
}

/// Colour levels per channel of the histograms.
const LEVELS: usize = 8;
const SHIFT: u32 = 8 - LEVELS.trailing_zeros();
/// Pixels the network is sure of: their colours make the histograms.
const SURE_OBJECT: f32 = 0.8;
const SURE_BACKGROUND: f32 = 0.2;

/// The mean of `logits` and `mirrored` (both `n × n`), the second mirrored back.
pub fn mirror_mean(logits: &mut [f32], mirrored: &[f32], n: usize) {
    for (row, other) in logits.chunks_exact_mut(n).zip(mirrored.chunks_exact(n)) {
        for (v, w) in row.iter_mut().zip(other.iter().rev()) {
            *v = 0.5 * (*v + w);
        }
    }
}

fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

/// `logits` (`n × n` over the crop) resampled bilinearly as probabilities to
/// the crop's `side × side` pixel centres (edges clamped); empty unless
/// `logits` holds `n × n > 0` values.
pub fn upsample_probabilities(logits: &[f32], n: usize, side: usize) -> Vec<f32> {
    if n == 0 || logits.len() != n * n {
        return Vec::new();
    }
    let p: Vec<f32> = logits.iter().map(|&l| sigmoid(l)).collect();
    let at = |x: i64, y: i64| {
        let (x, y) = (x.clamp(0, n as i64 - 1), y.clamp(0, n as i64 - 1));
        p[y as usize * n + x as usize]
    };
    let f = n as f32 / side as f32;
    let mut out = Vec::with_capacity(side * side);
    for y in 0..side {
        let sy = (y as f32 + 0.5) * f - 0.5;
        let (fy, ay) = (sy.floor(), sy - sy.floor());
        for x in 0..side {
            let sx = (x as f32 + 0.5) * f - 0.5;
            let (fx, ax) = (sx.floor(), sx - sx.floor());
            let (ix, iy) = (fx as i64, fy as i64);
            out.push(
                (1.0 - ay) * ((1.0 - ax) * at(ix, iy) + ax * at(ix + 1, iy))
                    + ay * ((1.0 - ax) * at(ix, iy + 1) + ax * at(ix + 1, iy + 1)),
            );
        }
    }
    out
}

/// The mask refined by the crop's colours: `side × side` logits over `crop`
/// (`side × side`), from the network's `n × n` logits. `None` when the crop's
/// size is not `side` (nothing to refine with).
pub fn colour_refine(crop: &RgbImage, logits: &[f32], n: usize, weight: f32) -> Option<Vec<f32>> {
    let (prior, llr) = colour_evidence(crop, logits, n)?;
    Some(
        prior
            .iter()
            .zip(&llr)
            .map(|(&l, &r)| l + weight * r)
            .collect(),
    )
}

/// What [`colour_refine`] adds up, each `side × side` over `crop`: the
/// network's mask as logits at the crop's resolution (probabilities clamped
/// to [10⁻⁴, 1 − 10⁻⁴]), and each pixel's colour ratio from the pixels the
/// network is sure of; `None` as there.
pub fn colour_evidence(crop: &RgbImage, logits: &[f32], n: usize) -> Option<(Vec<f32>, Vec<f32>)> {
    let side = crop.width as usize;
    if n == 0
        || side == 0
        || crop.height as usize != side
        || crop.data.len() != 3 * side * side
        || logits.len() != n * n
    {
        return None;
    }
    let p = upsample_probabilities(logits, n, side);
    let llr = colour_ratio(crop, |i| {
        if p[i] > SURE_OBJECT {
            Some(true)
        } else if p[i] < SURE_BACKGROUND {
            Some(false)
        } else {
            None
        }
    });
    let prior = p
        .iter()
        .map(|&q| {
            let q = q.clamp(1e-4, 1.0 - 1e-4);
            (q / (1.0 - q)).ln()
        })
        .collect();
    Some((prior, llr))
}

/// Each pixel's colour log-likelihood ratio, ln P(colour | object) −
/// ln P(colour | background), from histograms (8 levels a channel, +1 each)
/// of the pixels `class` names object (`Some(true)`) or background.
pub fn colour_ratio(crop: &RgbImage, class: impl Fn(usize) -> Option<bool>) -> Vec<f32> {
    let bin: Vec<usize> = crop
        .data
        .chunks_exact(3)
        .map(|c| {
            ((c[0] >> SHIFT) as usize * LEVELS + (c[1] >> SHIFT) as usize) * LEVELS
                + (c[2] >> SHIFT) as usize
        })
        .collect();
    let bins = LEVELS * LEVELS * LEVELS;
    let (mut fg, mut bg) = (vec![1.0f32; bins], vec![1.0f32; bins]);
    for (i, &b) in bin.iter().enumerate() {
        match class(i) {
            Some(true) => fg[b] += 1.0,
            Some(false) => bg[b] += 1.0,
            None => {}
        }
    }
    let (nf, nb) = (fg.iter().sum::<f32>(), bg.iter().sum::<f32>());
    let llr: Vec<f32> = fg
        .iter()
        .zip(&bg)
        .map(|(f, b)| (f / nf).ln() - (b / nb).ln())
        .collect();
    bin.iter().map(|&b| llr[b]).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn upsampling_keeps_constant_masks_and_halves_a_step() {
        let l = vec![2.0f32; 16];
        let p = upsample_probabilities(&l, 4, 8);
        assert_eq!(p.len(), 64);
        assert!(p.iter().all(|&v| (v - sigmoid(2.0)).abs() < 1e-6));
        // Left half object (logit +∞-like), right half not: at the middle
        // two output pixels sit 0.25 cells either side of the edge.
        let l: Vec<f32> = (0..16)
            .map(|i| if i % 4 < 2 { 20.0 } else { -20.0 })
            .collect();
        let p = upsample_probabilities(&l, 4, 8);
        let row: Vec<f32> = p[..8].to_vec();
        assert!(
            (row[3] - 0.75).abs() < 1e-4 && (row[4] - 0.25).abs() < 1e-4,
            "{row:?}"
        );
        assert!(row[0] > 0.999 && row[7] < 0.001);
    }

    #[test]
    fn colour_turns_an_unsure_pixel_of_the_objects_colour_into_object() {
        // 8×8 crop: red object on the left 4 columns, blue background; the
        // network is sure of columns 0–2 (object) and 5–7 (background) and
        // unsure (p = 0.4) of columns 3 and 4. Column 3 is red, column 4 blue.
        let side = 8;
        let mut crop = RgbImage {
            width: side as u32,
            height: side as u32,
            data: vec![0; 3 * side * side],
        };
        for y in 0..side {
            for x in 0..side {
                let c = if x < 4 { [220, 20, 20] } else { [20, 20, 220] };
                crop.data[3 * (y * side + x)..3 * (y * side + x) + 3].copy_from_slice(&c);
            }
        }
        // Logits given at the crop's own resolution (n = side): no resampling.
        let logit = |p: f32| (p / (1.0 - p)).ln();
        let l: Vec<f32> = (0..side * side)
            .map(|i| match i % side {
                0..=2 => logit(0.95),
                3 | 4 => logit(0.4),
                _ => logit(0.05),
            })
            .collect();
        let plain = colour_refine(&crop, &l, side, 0.0).unwrap();
        assert!(plain.iter().zip(&l).all(|(a, b)| (a - b).abs() < 1e-4));
        let r = colour_refine(&crop, &l, side, 0.5).unwrap();
        assert!(r[3] > 0.0, "red unsure pixel becomes object: {}", r[3]);
        assert!(r[4] < l[4], "blue unsure pixel moves away: {}", r[4]);
        assert!(r[0] > l[0] && r[7] < l[7]);
        // A crop of another size than the logits' claims is refused.
        let small = RgbImage {
            width: 4,
            height: 8,
            data: vec![0; 96],
        };
        assert!(colour_refine(&small, &l, side, 0.5).is_none());
        // A card declaring an empty mask: nothing to refine, no panic.
        assert!(colour_refine(&crop, &[], 0, 0.5).is_none());
        assert!(upsample_probabilities(&[], 0, 8).is_empty());
    }

    #[test]
    fn mirror_mean_mirrors_back() {
        let mut a = vec![1.0, 2.0, 3.0, 4.0];
        mirror_mean(&mut a, &[10.0, 20.0, 30.0, 40.0], 2);
        assert_eq!(a, vec![10.5, 6.0, 21.5, 17.0]);
    }
}
