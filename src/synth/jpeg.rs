//! JPEG compression artefacts (`--jpeg P`): a crop goes through what a
//! baseline JPEG encoder and decoder do to it — YCbCr, 4:2:0 chroma
//! subsampling, 8×8 DCT, quantisation by the standard (Annex K) tables
//! scaled to a quality as libjpeg does — without writing a file. Blocking,
//! ringing and colour bleeding are what detectors' photographs carry and
//! lossless renders do not.

use super::image::Img;

/// ITU-T T.81 Annex K luminance quantisation table (natural order).
const LUMA: [u16; 64] = [
    16, 11, 10, 16, 24, 40, 51, 61, 12, 12, 14, 19, 26, 58, 60, 55, 14, 13, 16, 24, 40, 57, 69, 56,
    14, 17, 22, 29, 51, 87, 80, 62, 18, 22, 37, 56, 68, 109, 103, 77, 24, 35, 55, 64, 81, 104, 113,
    92, 49, 64, 78, 87, 103, 121, 120, 101, 72, 92, 95, 98, 112, 100, 103, 99,
];
/// Annex K chrominance table.
const CHROMA: [u16; 64] = [
    17, 18, 24, 47, 99, 99, 99, 99, 18, 21, 26, 66, 99, 99, 99, 99, 24, 26, 56, 99, 99, 99, 99, 99,
    47, 66, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99,
    99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99,
];

/// libjpeg's quality scaling (`jpeg_quality_scaling`), quality in 1..=100.
fn scaled(table: &[u16; 64], quality: u32) -> [f32; 64] {
    let q = quality.clamp(1, 100);
    let scale = if q < 50 { 5000 / q } else { 200 - 2 * q };
    let mut out = [1.0f32; 64];
    for (o, &t) in out.iter_mut().zip(table) {
        *o = ((t as u32 * scale + 50) / 100).clamp(1, 255) as f32;
    }
    out
}

/// cos((2x + 1)uπ / 16) · c(u)/2: the orthonormal 8-point DCT-II basis.
fn basis() -> &'static [[f32; 8]; 8] {
    static B: std::sync::OnceLock<[[f32; 8]; 8]> = std::sync::OnceLock::new();
    B.get_or_init(|| {
        let mut b = [[0.0f32; 8]; 8];
        for (u, row) in b.iter_mut().enumerate() {
            let c = if u == 0 { (0.125f64).sqrt() } else { 0.5 };
            for (x, v) in row.iter_mut().enumerate() {
                *v = (c * (((2 * x + 1) * u) as f64 * std::f64::consts::PI / 16.0).cos()) as f32;
            }
        }
        b
    })
}

/// Quantises one plane (values 0..255, `w`×`h`) block by block in place.
fn quantise_plane(plane: &mut [f32], w: usize, h: usize, q: &[f32; 64]) {
    let b = basis();
    // Padded to whole blocks by repeating the last row and column, as encoders do.
    let (bw, bh) = (w.div_ceil(8), h.div_ceil(8));
    let mut blk = [[0.0f32; 8]; 8];
    let mut tmp = [[0.0f32; 8]; 8];
    for by in 0..bh {
        for bx in 0..bw {
            for (y, row) in blk.iter_mut().enumerate() {
                let sy = (by * 8 + y).min(h - 1);
                for (x, v) in row.iter_mut().enumerate() {
                    let sx = (bx * 8 + x).min(w - 1);
                    *v = plane[sy * w + sx] - 128.0;
                }
            }
            // Forward: F = B·f·Bᵀ.
            for u in 0..8 {
                for x in 0..8 {
                    tmp[u][x] = (0..8).map(|y| b[u][y] * blk[y][x]).sum();
                }
            }
            let mut f = [[0.0f32; 8]; 8];
            for u in 0..8 {
                for v in 0..8 {
                    let c: f32 = (0..8).map(|x| tmp[u][x] * b[v][x]).sum();
                    let step = q[u * 8 + v];
                    f[u][v] = (c / step).round() * step;
                }
            }
            // Inverse: f = Bᵀ·F·B.
            for y in 0..8 {
                for v in 0..8 {
                    tmp[y][v] = (0..8).map(|u| b[u][y] * f[u][v]).sum();
                }
            }
            for y in 0..8 {
                let sy = by * 8 + y;
                if sy >= h {
                    break;
                }
                for x in 0..8 {
                    let sx = bx * 8 + x;
                    if sx >= w {
                        break;
                    }
                    let v: f32 = (0..8).map(|v| tmp[y][v] * b[v][x]).sum();
                    plane[sy * w + sx] = (v + 128.0).clamp(0.0, 255.0);
                }
            }
        }
    }
}

/// `img` (sRGB in [0, 1]) as a baseline JPEG of `quality` (1..=100) would
/// decode it; `subsample` halves the chroma planes both ways (4:2:0).
pub fn compress(img: &Img, quality: u32, subsample: bool) -> Img {
    let (w, h) = (img.w, img.h);
    if w == 0 || h == 0 {
        return img.clone();
    }
    let n = w * h;
    let (mut y, mut cb, mut cr) = (vec![0.0f32; n], vec![0.0f32; n], vec![0.0f32; n]);
    for p in 0..n {
        let [r, g, b] = [0, 1, 2].map(|c| img.data[3 * p + c].clamp(0.0, 1.0) * 255.0);
        y[p] = 0.299 * r + 0.587 * g + 0.114 * b;
        cb[p] = 128.0 - 0.168_736 * r - 0.331_264 * g + 0.5 * b;
        cr[p] = 128.0 + 0.5 * r - 0.418_688 * g - 0.081_312 * b;
    }
    quantise_plane(&mut y, w, h, &scaled(&LUMA, quality));
    let cq = scaled(&CHROMA, quality);
    for plane in [&mut cb, &mut cr] {
        if subsample {
            let (cw, ch) = (w.div_ceil(2), h.div_ceil(2));
            let mut small = vec![0.0f32; cw * ch];
            for (i, s) in small.iter_mut().enumerate() {
                let (x, yy) = (2 * (i % cw), 2 * (i / cw));
                let mut sum = 0.0;
                let mut k = 0.0;
                for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                    if x + dx < w && yy + dy < h {
                        sum += plane[(yy + dy) * w + x + dx];
                        k += 1.0;
                    }
                }
                *s = sum / k;
            }
            quantise_plane(&mut small, cw, ch, &cq);
            for (p, v) in plane.iter_mut().enumerate() {
                *v = small[(p / w / 2) * cw + (p % w) / 2];
            }
        } else {
            quantise_plane(plane, w, h, &cq);
        }
    }
    let mut out = Img::new(w, h);
    for p in 0..n {
        let (yy, b, r) = (y[p], cb[p] - 128.0, cr[p] - 128.0);
        let rgb = [
            yy + 1.402 * r,
            yy - 0.344_136 * b - 0.714_136 * r,
            yy + 1.772 * b,
        ];
        for c in 0..3 {
            out.data[3 * p + c] = (rgb[c] / 255.0).clamp(0.0, 1.0);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ramp(w: usize, h: usize) -> Img {
        let mut img = Img::new(w, h);
        for y in 0..h {
            for x in 0..w {
                let t = ((x * 7 + y * 13) % 97) as f32 / 96.0;
                img.set(x, y, [t, 1.0 - t, (x as f32 / w as f32)]);
            }
        }
        img
    }

    fn mean_abs(a: &Img, b: &Img) -> f32 {
        a.data
            .iter()
            .zip(&b.data)
            .map(|(x, y)| (x - y).abs())
            .sum::<f32>()
            / a.data.len() as f32
    }

    #[test]
    fn quality_scaling_matches_libjpeg() {
        // libjpeg: quality 50 keeps the table, 100 makes every step 1,
        // quality 10 multiplies by 5 (clamped to 255).
        assert_eq!(scaled(&LUMA, 50)[0], 16.0);
        assert_eq!(scaled(&LUMA, 100), [1.0; 64]);
        assert_eq!(scaled(&LUMA, 10)[0], 80.0);
        assert_eq!(scaled(&LUMA, 10)[63], 255.0);
        assert_eq!(scaled(&LUMA, 75)[1], 6.0); // (11·50 + 50) / 100
    }

    #[test]
    fn the_dct_round_trips_without_quantisation() {
        let b = basis();
        // Orthonormal rows.
        for u in 0..8 {
            for v in 0..8 {
                let d: f32 = (0..8).map(|x| b[u][x] * b[v][x]).sum();
                assert!((d - (u == v) as u8 as f32).abs() < 1e-5);
            }
        }
        let mut plane: Vec<f32> = (0..13 * 11).map(|i| ((i * 37) % 256) as f32).collect();
        let orig = plane.clone();
        quantise_plane(&mut plane, 13, 11, &[1e-6; 64]);
        for (a, b) in plane.iter().zip(&orig) {
            assert!((a - b).abs() < 0.02, "{a} vs {b}");
        }
    }

    #[test]
    fn colours_survive_quality_100_with_subsampled_chroma() {
        // A smooth colour gradient of odd size: at quality 100 only the
        // 4:2:0 chroma and rounding differ, so every channel comes back.
        let (w, h) = (21, 13);
        let mut img = Img::new(w, h);
        for y in 0..h {
            for x in 0..w {
                let (u, v) = (x as f32 / w as f32, y as f32 / h as f32);
                img.set(x, y, [0.9 * u + 0.05, 0.8 * v + 0.1, 0.9 - 0.6 * u * v]);
            }
        }
        for subsample in [false, true] {
            let out = compress(&img, 100, subsample);
            let e = mean_abs(&out, &img);
            assert!(e < 0.02, "subsample {subsample}: {e}");
            // A flat colour (not grey) keeps its hue.
            let mut red = Img::new(9, 9);
            for p in red.data.chunks_exact_mut(3) {
                p.copy_from_slice(&[0.8, 0.2, 0.1]);
            }
            let r = compress(&red, 60, subsample).px(4, 4);
            assert!(
                (r[0] - 0.8).abs() < 0.02 && (r[1] - 0.2).abs() < 0.02 && (r[2] - 0.1).abs() < 0.02,
                "{r:?}"
            );
        }
    }

    #[test]
    fn flat_images_survive_and_low_quality_loses_more() {
        let mut flat = Img::new(20, 12);
        for v in flat.data.iter_mut() {
            *v = 0.4;
        }
        let f = compress(&flat, 20, true);
        assert!(mean_abs(&f, &flat) < 0.01, "{}", mean_abs(&f, &flat));
        let img = ramp(37, 29);
        let e95 = mean_abs(&compress(&img, 95, false), &img);
        let e50 = mean_abs(&compress(&img, 50, true), &img);
        let e15 = mean_abs(&compress(&img, 15, true), &img);
        assert!(e95 < 0.02, "{e95}");
        assert!(e95 < e50 && e50 < e15, "{e95} {e50} {e15}");
        assert!(e15 > 0.03, "quality 15 must show: {e15}");
    }
}
