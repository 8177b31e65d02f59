//! Float RGB images for compositing (sRGB values in [0, 1]) and the photo
//! effects applied to a crop: resampling, blur, sensor noise, tone jitter.

use crate::render::RgbImage;
use crate::rng::Rng;

/// A float RGB image, row-major, 3 floats per pixel.
#[derive(Clone, Debug, PartialEq)]
pub struct Img {
    pub w: usize,
    pub h: usize,
    pub data: Vec<f32>,
}

impl Img {
    pub fn new(w: usize, h: usize) -> Img {
        Img {
            w,
            h,
            data: vec![0.0; w * h * 3],
        }
    }

    pub fn from_rgb8(img: &RgbImage) -> Img {
        Img {
            w: img.width as usize,
            h: img.height as usize,
            data: img.data.iter().map(|&v| v as f32 / 255.0).collect(),
        }
    }

    pub fn to_rgb8(&self) -> RgbImage {
        RgbImage {
            width: self.w as u32,
            height: self.h as u32,
            data: self
                .data
                .iter()
                .map(|&v| (v.clamp(0.0, 1.0) * 255.0).round() as u8)
                .collect(),
        }
    }

    #[inline]
    pub fn px(&self, x: usize, y: usize) -> [f32; 3] {
        let i = (y * self.w + x) * 3;
        [self.data[i], self.data[i + 1], self.data[i + 2]]
    }

    #[inline]
    pub fn set(&mut self, x: usize, y: usize, c: [f32; 3]) {
        let i = (y * self.w + x) * 3;
        self.data[i..i + 3].copy_from_slice(&c);
    }

    /// Copies `src`'s pixels where `mask` is set (same size).
    pub fn paint(&mut self, src: &Img, mask: &[bool]) {
        for (p, &m) in mask.iter().enumerate() {
            if m {
                self.data[p * 3..p * 3 + 3].copy_from_slice(&src.data[p * 3..p * 3 + 3]);
            }
        }
    }

    /// Bilinear sample at continuous pixel coordinates (centres at +0.5), clamped.
    /// (`pose::estimate::crop` samples with its own border rule and
    /// precision; its doc says why the two are kept apart.)
    pub fn sample(&self, x: f32, y: f32) -> [f32; 3] {
        let fx = (x - 0.5).clamp(0.0, (self.w - 1) as f32);
        let fy = (y - 0.5).clamp(0.0, (self.h - 1) as f32);
        let (x0, y0) = (fx.floor() as usize, fy.floor() as usize);
        let (x1, y1) = ((x0 + 1).min(self.w - 1), (y0 + 1).min(self.h - 1));
        let (ax, ay) = (fx - x0 as f32, fy - y0 as f32);
        let (a, b, c, d) = (
            self.px(x0, y0),
            self.px(x1, y0),
            self.px(x0, y1),
            self.px(x1, y1),
        );
        let mut o = [0.0; 3];
        for k in 0..3 {
            let top = a[k] + (b[k] - a[k]) * ax;
            let bot = c[k] + (d[k] - c[k]) * ax;
            o[k] = top + (bot - top) * ay;
        }
        o
    }

    /// Resamples the source rectangle `rect` = [x0, y0, width, height]
    /// (source pixels) to a `w`×`h` image, bilinear, optionally mirrored.
    pub fn crop_resize(&self, rect: [f32; 4], w: usize, h: usize, flip: bool) -> Img {
        let [x0, y0, sw, sh] = rect;
        let mut o = Img::new(w, h);
        for y in 0..h {
            for x in 0..w {
                let xx = if flip { w - 1 - x } else { x };
                let sx = x0 + (xx as f32 + 0.5) * sw / w as f32;
                let sy = y0 + (y as f32 + 0.5) * sh / h as f32;
                o.set(x, y, self.sample(sx, sy));
            }
        }
        o
    }

    /// Whole image resized (bilinear) to `w`×`h`.
    pub fn resize(&self, w: usize, h: usize) -> Img {
        self.crop_resize([0.0, 0.0, self.w as f32, self.h as f32], w, h, false)
    }

    /// Box-filter downsampling by an integer factor (anti-aliasing of a
    /// supersampled render).
    pub fn downsample(&self, f: usize) -> Img {
        if f <= 1 {
            return self.clone();
        }
        let (w, h) = (self.w / f, self.h / f);
        let mut o = Img::new(w, h);
        let n = (f * f) as f32;
        for y in 0..h {
            for x in 0..w {
                let mut s = [0.0f32; 3];
                for dy in 0..f {
                    for dx in 0..f {
                        let p = self.px(x * f + dx, y * f + dy);
                        for k in 0..3 {
                            s[k] += p[k];
                        }
                    }
                }
                o.set(x, y, [s[0] / n, s[1] / n, s[2] / n]);
            }
        }
        o
    }

    /// Separable Gaussian blur (clamped borders).
    pub fn gaussian_blur(&self, sigma: f32) -> Img {
        if sigma <= 0.0 {
            return self.clone();
        }
        let r = (3.0 * sigma).ceil() as i64;
        let kernel: Vec<f32> = (-r..=r)
            .map(|i| (-(i * i) as f32 / (2.0 * sigma * sigma)).exp())
            .collect();
        let ks: f32 = kernel.iter().sum();
        let kernel: Vec<f32> = kernel.iter().map(|k| k / ks).collect();
        let pass = |src: &Img, horizontal: bool| {
            let mut o = Img::new(src.w, src.h);
            for y in 0..src.h {
                for x in 0..src.w {
                    let mut s = [0.0f32; 3];
                    for (j, kv) in kernel.iter().enumerate() {
                        let d = j as i64 - r;
                        let (sx, sy) = if horizontal {
                            ((x as i64 + d).clamp(0, src.w as i64 - 1) as usize, y)
                        } else {
                            (x, (y as i64 + d).clamp(0, src.h as i64 - 1) as usize)
                        };
                        let p = src.px(sx, sy);
                        for k in 0..3 {
                            s[k] += kv * p[k];
                        }
                    }
                    o.set(x, y, s);
                }
            }
            o
        };
        pass(&pass(self, true), false)
    }

    /// Adds Gaussian noise of standard deviation `sigma` (in [0, 1] units),
    /// partly shared by the channels (luminance) as real sensors do.
    pub fn add_noise(&mut self, sigma: f32, rng: &mut Rng) {
        for p in self.data.chunks_exact_mut(3) {
            let l = rng.normal() as f32 * sigma * 0.7;
            for v in p.iter_mut() {
                *v = (*v + l + rng.normal() as f32 * sigma * 0.5).clamp(0.0, 1.0);
            }
        }
    }

    /// Per-channel gain (white balance), contrast about 0.5, brightness
    /// offset and gamma: the tone of a different camera.
    pub fn tone(&mut self, gain: [f32; 3], contrast: f32, brightness: f32, gamma: f32) {
        for p in self.data.chunks_exact_mut(3) {
            for k in 0..3 {
                let v = ((p[k] * gain[k] - 0.5) * contrast + 0.5 + brightness).clamp(0.0, 1.0);
                p[k] = v.powf(gamma);
            }
        }
    }
}

/// HSV (h in [0, 1)) → RGB.
pub fn hsv_to_rgb(h: f32, s: f32, v: f32) -> [f32; 3] {
    let h = (h - h.floor()) * 6.0;
    let i = h.floor() as i32;
    let f = h - i as f32;
    let (p, q, t) = (v * (1.0 - s), v * (1.0 - s * f), v * (1.0 - s * (1.0 - f)));
    match i {
        0 => [v, t, p],
        1 => [q, v, p],
        2 => [p, v, t],
        3 => [p, q, v],
        4 => [t, p, v],
        _ => [v, p, q],
    }
}

/// RGB → HSV (h in [0, 1)).
pub fn rgb_to_hsv(c: [f32; 3]) -> (f32, f32, f32) {
    let max = c[0].max(c[1]).max(c[2]);
    let min = c[0].min(c[1]).min(c[2]);
    let d = max - min;
    let h = if d <= 1e-6 {
        0.0
    } else if max == c[0] {
        ((c[1] - c[2]) / d).rem_euclid(6.0) / 6.0
    } else if max == c[1] {
        ((c[2] - c[0]) / d + 2.0) / 6.0
    } else {
        ((c[0] - c[1]) / d + 4.0) / 6.0
    };
    let s = if max <= 1e-6 { 0.0 } else { d / max };
    (h, s, max)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hsv_round_trip_and_filters_keep_flat_images() {
        for c in [
            [0.2, 0.5, 0.9],
            [0.9, 0.1, 0.1],
            [0.3, 0.3, 0.3],
            [0.1, 0.8, 0.2],
        ] {
            let (h, s, v) = rgb_to_hsv(c);
            let d = hsv_to_rgb(h, s, v);
            for k in 0..3 {
                assert!((c[k] - d[k]).abs() < 1e-5, "{c:?} -> {d:?}");
            }
        }
        let mut flat = Img::new(8, 8);
        flat.data.iter_mut().for_each(|v| *v = 0.25);
        for o in [flat.gaussian_blur(1.0), flat.downsample(2).resize(8, 8)] {
            assert!(o.data.iter().all(|v| (v - 0.25).abs() < 1e-5));
        }
        // A blur spreads a point.
        let mut dot = Img::new(9, 9);
        dot.set(4, 4, [1.0; 3]);
        let b = dot.gaussian_blur(1.0);
        assert!(b.px(4, 4)[0] < 0.5 && b.px(5, 4)[0] > 0.01);
    }
}
