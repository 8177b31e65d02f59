//! Procedural backgrounds and occluder shapes: value noise at several
//! scales, gradients, stripes and random filled shapes, in muted photo-like
//! colours; and random crops of user-given background photos.

use super::image::{hsv_to_rgb, Img};
use crate::rng::Rng;

/// A random colour biased towards the muted tones of indoor/outdoor photos.
pub fn photo_colour(rng: &mut Rng) -> [f32; 3] {
    let h = rng.f32();
    let s = if rng.chance(0.3) {
        rng.range(0.3, 0.8)
    } else {
        rng.range(0.0, 0.35)
    } as f32;
    let v = rng.range(0.15, 0.95) as f32;
    hsv_to_rgb(h, s, v)
}

fn lerp3(a: [f32; 3], b: [f32; 3], t: f32) -> [f32; 3] {
    [
        a[0] + (b[0] - a[0]) * t,
        a[1] + (b[1] - a[1]) * t,
        a[2] + (b[2] - a[2]) * t,
    ]
}

/// Hash of a lattice point to [0, 1).
fn lattice(seed: u64, x: i64, y: i64) -> f32 {
    let mut h = seed
        ^ (x as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (y as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
    h ^= h >> 33;
    h = h.wrapping_mul(0xFF51_AFD7_ED55_8CCD);
    h ^= h >> 33;
    h = h.wrapping_mul(0xC4CE_B9FE_1A85_EC53);
    h ^= h >> 33;
    (h >> 40) as f32 / (1u64 << 24) as f32
}

/// Smooth value noise in [0, 1) at cell size `cell` pixels.
fn value_noise(seed: u64, x: f32, y: f32, cell: f32) -> f32 {
    let (u, v) = (x / cell, y / cell);
    let (x0, y0) = (u.floor(), v.floor());
    let (fx, fy) = (u - x0, v - y0);
    let s = |t: f32| t * t * (3.0 - 2.0 * t);
    let (sx, sy) = (s(fx), s(fy));
    let (ix, iy) = (x0 as i64, y0 as i64);
    let a = lattice(seed, ix, iy);
    let b = lattice(seed, ix + 1, iy);
    let c = lattice(seed, ix, iy + 1);
    let d = lattice(seed, ix + 1, iy + 1);
    let top = a + (b - a) * sx;
    let bot = c + (d - c) * sx;
    top + (bot - top) * sy
}

/// Fractal value noise (`octaves` scales, halving from `cell`), in [0, 1).
pub fn fractal_noise(seed: u64, x: f32, y: f32, cell: f32, octaves: u32) -> f32 {
    let (mut sum, mut amp, mut norm, mut c) = (0.0, 1.0, 0.0, cell);
    for o in 0..octaves {
        sum += amp * value_noise(seed.wrapping_add(o as u64 * 7919), x, y, c.max(1.0));
        norm += amp;
        amp *= 0.55;
        c *= 0.5;
    }
    sum / norm
}

/// A procedural `w`×`w` background.
pub fn procedural(rng: &mut Rng, w: usize) -> Img {
    let mut img = Img::new(w, w);
    let c0 = photo_colour(rng);
    let c1 = photo_colour(rng);
    let seed = rng.next_u64();
    let wf = w as f32;
    match rng.below(4) {
        0 => {
            // Multi-scale noise between two colours (walls, foliage, floors).
            let cell = rng.range(0.08, 0.6) as f32 * wf;
            let oct = 2 + rng.below(4) as u32;
            let contrast = rng.range(0.5, 2.0) as f32;
            for y in 0..w {
                for x in 0..w {
                    let n = fractal_noise(seed, x as f32, y as f32, cell, oct);
                    let t = ((n - 0.5) * contrast + 0.5).clamp(0.0, 1.0);
                    img.set(x, y, lerp3(c0, c1, t));
                }
            }
        }
        1 => {
            // Linear gradient with low-amplitude noise.
            let a = rng.range(0.0, std::f64::consts::TAU) as f32;
            let (dx, dy) = (a.cos(), a.sin());
            for y in 0..w {
                for x in 0..w {
                    let p = ((x as f32 / wf - 0.5) * dx + (y as f32 / wf - 0.5) * dy + 0.71) / 1.42;
                    let n = fractal_noise(seed, x as f32, y as f32, wf * 0.25, 3) - 0.5;
                    img.set(x, y, lerp3(c0, c1, (p + 0.2 * n).clamp(0.0, 1.0)));
                }
            }
        }
        2 => {
            // Stripes (blinds, tiles, fences), soft or hard.
            let a = rng.range(0.0, std::f64::consts::PI) as f32;
            let period = rng.range(0.05, 0.4) as f32 * wf;
            let hard = rng.chance(0.5);
            let (dx, dy) = (a.cos(), a.sin());
            for y in 0..w {
                for x in 0..w {
                    let p = (x as f32 * dx + y as f32 * dy) / period;
                    let s = (p * std::f32::consts::TAU).sin();
                    let t = if hard {
                        (s > 0.0) as u8 as f32
                    } else {
                        0.5 + 0.5 * s
                    };
                    let n = fractal_noise(seed, x as f32, y as f32, wf * 0.3, 2) - 0.5;
                    img.set(x, y, lerp3(c0, c1, (t + 0.3 * n).clamp(0.0, 1.0)));
                }
            }
        }
        _ => {
            // Flat base with coarse noise; shapes come below.
            for y in 0..w {
                for x in 0..w {
                    let n = fractal_noise(seed, x as f32, y as f32, wf * 0.5, 2);
                    img.set(x, y, lerp3(c0, c1, 0.3 * n));
                }
            }
        }
    }
    if rng.chance(0.5) {
        let n = 1 + rng.below(6);
        for _ in 0..n {
            let shape = Shape::random(rng, [0.0, 0.0, wf, wf], (0.1, 0.6));
            let col = photo_colour(rng);
            shape.fill(&mut img, |_, _| col);
        }
    }
    img
}

/// A random crop of a background photo, resampled to `w`×`w`.
pub fn photo_crop(rng: &mut Rng, photo: &Img, w: usize) -> Img {
    let side = photo.w.min(photo.h) as f32 * rng.range(0.25, 1.0) as f32;
    let x0 = rng.range(0.0, (photo.w as f32 - side).max(0.0) as f64) as f32;
    let y0 = rng.range(0.0, (photo.h as f32 - side).max(0.0) as f64) as f32;
    photo.crop_resize([x0, y0, side, side], w, w, rng.chance(0.5))
}

/// A filled 2-D shape: ellipse, rotated rectangle or triangle.
#[derive(Clone, Debug)]
pub enum Shape {
    Ellipse { c: [f32; 2], r: [f32; 2], a: f32 },
    Rect { c: [f32; 2], half: [f32; 2], a: f32 },
    Tri { p: [[f32; 2]; 3] },
}

impl Shape {
    /// A shape centred in the box [x0, y0, x1, y1] with a size of
    /// `size` (min, max) times the box's longer side.
    pub fn random(rng: &mut Rng, b: [f32; 4], size: (f64, f64)) -> Shape {
        let long = (b[2] - b[0]).max(b[3] - b[1]);
        let c = [
            rng.range(b[0] as f64, b[2] as f64) as f32,
            rng.range(b[1] as f64, b[3] as f64) as f32,
        ];
        let s = long * rng.range(size.0, size.1) as f32;
        let a = rng.range(0.0, std::f64::consts::PI) as f32;
        let asp = rng.range(0.25, 1.0) as f32;
        match rng.below(3) {
            0 => Shape::Ellipse {
                c,
                r: [0.5 * s, 0.5 * s * asp],
                a,
            },
            1 => Shape::Rect {
                c,
                half: [0.5 * s, 0.5 * s * asp],
                a,
            },
            _ => {
                let mut p = [[0.0; 2]; 3];
                for q in p.iter_mut() {
                    let ang = rng.range(0.0, std::f64::consts::TAU) as f32;
                    let rr = 0.5 * s * rng.range(0.4, 1.0) as f32;
                    *q = [c[0] + rr * ang.cos(), c[1] + rr * ang.sin()];
                }
                Shape::Tri { p }
            }
        }
    }

    /// Whether the pixel centre (x, y) is inside.
    pub fn contains(&self, x: f32, y: f32) -> bool {
        match *self {
            Shape::Ellipse { c, r, a } => {
                let (s, co) = a.sin_cos();
                let (dx, dy) = (x - c[0], y - c[1]);
                let (u, v) = (co * dx + s * dy, -s * dx + co * dy);
                (u / r[0]).powi(2) + (v / r[1].max(1e-3)).powi(2) <= 1.0
            }
            Shape::Rect { c, half, a } => {
                let (s, co) = a.sin_cos();
                let (dx, dy) = (x - c[0], y - c[1]);
                let (u, v) = (co * dx + s * dy, -s * dx + co * dy);
                u.abs() <= half[0] && v.abs() <= half[1]
            }
            Shape::Tri { p } => {
                let e = |a: [f32; 2], b: [f32; 2]| {
                    (b[0] - a[0]) * (y - a[1]) - (b[1] - a[1]) * (x - a[0])
                };
                let (d0, d1, d2) = (e(p[0], p[1]), e(p[1], p[2]), e(p[2], p[0]));
                (d0 >= 0.0 && d1 >= 0.0 && d2 >= 0.0) || (d0 <= 0.0 && d1 <= 0.0 && d2 <= 0.0)
            }
        }
    }

    /// The shape's mask over a `w`×`h` image.
    pub fn mask(&self, w: usize, h: usize) -> Vec<bool> {
        let mut m = vec![false; w * h];
        for y in 0..h {
            for x in 0..w {
                m[y * w + x] = self.contains(x as f32 + 0.5, y as f32 + 0.5);
            }
        }
        m
    }

    /// Paints the shape with a colour function of the pixel.
    pub fn fill(&self, img: &mut Img, colour: impl Fn(usize, usize) -> [f32; 3]) {
        for y in 0..img.h {
            for x in 0..img.w {
                if self.contains(x as f32 + 0.5, y as f32 + 0.5) {
                    img.set(x, y, colour(x, y));
                }
            }
        }
    }
}

/// Longer side background photos are reduced to when loaded (memory).
pub const PHOTO_MAX_SIDE: usize = 384;

/// A PNG, or a JPEG through `query`'s photo reader (size-checked before decoding).
fn read_photo(f: &std::path::Path) -> Result<crate::render::RgbImage, String> {
    let is_png = f
        .extension()
        .and_then(|x| x.to_str())
        .is_some_and(|x| x.eq_ignore_ascii_case("png"));
    if is_png {
        return crate::render::image_io::read_rgb_png(f).map_err(|e| e.to_string());
    }
    // The photo reader: regular files only, a size cap, EXIF orientation.
    crate::render::image_io::read_photo(f).map_err(|e| e.to_string())
}

/// Loads every `.png`, `.jpg` and `.jpeg` under `dir` (recursively, sorted by path), reduced to
/// at most `PHOTO_MAX_SIDE`; unreadable files come back as messages.
pub fn load_photos(dir: &std::path::Path) -> Result<(Vec<Img>, Vec<String>), super::SynthError> {
    let io = |p: &std::path::Path| {
        let p = p.to_path_buf();
        move |source| super::SynthError::Io { path: p, source }
    };
    let mut files = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).map_err(io(&d))? {
            let p = e.map_err(io(&d))?.path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().and_then(|x| x.to_str()).is_some_and(|x| {
                ["png", "jpg", "jpeg"]
                    .iter()
                    .any(|e| x.eq_ignore_ascii_case(e))
            }) {
                files.push(p);
            }
        }
    }
    files.sort();
    let mut photos = Vec::new();
    let mut bad = Vec::new();
    for f in files {
        match read_photo(&f) {
            Ok(img) if img.width >= 8 && img.height >= 8 => {
                let im = Img::from_rgb8(&img);
                let long = im.w.max(im.h);
                if long > PHOTO_MAX_SIDE {
                    let k = PHOTO_MAX_SIDE as f32 / long as f32;
                    let (w, h) = (
                        ((im.w as f32 * k).round() as usize).max(1),
                        ((im.h as f32 * k).round() as usize).max(1),
                    );
                    photos.push(im.gaussian_blur(0.4 / k).resize(w, h));
                } else {
                    photos.push(im);
                }
            }
            Ok(_) => bad.push(format!("{}: smaller than 8x8", f.display())),
            Err(e) => bad.push(e),
        }
    }
    Ok((photos, bad))
}
