//! Rich lighting of the object in a query crop (`--lighting rich`): what
//! photographs and Blender's Cycles show and flat Lambert colour does not.
//!
//! The renderer draws the object's albedo (material × texture, no light);
//! this module lights it per pixel from its depth render:
//!
//! * **normals** from the back-projected depth, each axis taking the
//!   one-sided difference on the side where the surface continues
//!   straightest (smaller second difference, else smaller step), so flat
//!   faces stay exactly flat up to a crease and silhouettes do not bleed
//!   into the background;
//! * optional **smooth shading**: a depth-aware Gaussian over the normals
//!   (neighbours more than 2 % of the depth away do not count), so curved
//!   meshes lose their facets the way vertex-normal shading does;
//! * one to three coloured directional **lights**, Lambert plus
//!   Blinn–Phong **highlights**, over an ambient term, in linear light.

use super::image::Img;
use crate::camera::PinholeCamera;
use crate::render::cpu::{linear_to_srgb, srgb_to_linear};
use crate::rng::Rng;

/// A directional light in the camera frame (y down, z forward).
#[derive(Clone, Debug, PartialEq)]
pub struct Light {
    /// Unit vector towards the light.
    pub dir: [f32; 3],
    /// Linear RGB tint (about 1).
    pub colour: [f32; 3],
    pub diffuse: f32,
    pub specular: f32,
}

/// Everything that lights one object.
#[derive(Clone, Debug, PartialEq)]
pub struct Lighting {
    pub ambient: f32,
    pub lights: Vec<Light>,
    /// Blinn–Phong exponent of every light's highlight.
    pub shininess: f32,
    /// Normal blur σ in pixels of the render (0: flat faces).
    pub smooth_sigma: f32,
}

fn unit(v: [f32; 3]) -> [f32; 3] {
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    if n > 0.0 {
        [v[0] / n, v[1] / n, v[2] / n]
    } else {
        [0.0, 0.0, -1.0]
    }
}

fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

impl Lighting {
    /// A key light from the upper hemisphere on the camera's side, up to two
    /// weaker fill lights from random directions, mostly above, warm or cool
    /// tints, matte to glossy highlights, flat or smooth normals.
    pub fn random(rng: &mut Rng) -> Lighting {
        let n = 1 + (rng.chance(0.6) as usize) + (rng.chance(0.4) as usize);
        let tint = |rng: &mut Rng| {
            let t = rng.range(-0.12, 0.12) as f32;
            [1.0 + t, 1.0, 1.0 - t]
        };
        let glossy = rng.chance(0.7);
        let mut lights = Vec::with_capacity(n);
        for k in 0..n {
            let dir = if k == 0 {
                [
                    rng.range(-1.0, 1.0) as f32,
                    -rng.range(0.05, 1.0) as f32,
                    -rng.range(0.15, 1.0) as f32,
                ]
            } else {
                [
                    rng.range(-1.0, 1.0) as f32,
                    rng.range(-1.0, 0.3) as f32,
                    rng.range(-1.0, 0.6) as f32,
                ]
            };
            let diffuse = if k == 0 {
                rng.range(0.5, 1.0)
            } else {
                rng.range(0.1, 0.45)
            } as f32;
            let specular = if glossy {
                rng.range(0.05, 0.6) as f32
            } else {
                0.0
            };
            lights.push(Light {
                dir: unit(dir),
                colour: tint(rng),
                diffuse,
                specular,
            });
        }
        Lighting {
            ambient: rng.range(0.04, 0.35) as f32,
            lights,
            shininess: rng.range(8f64.ln(), 200f64.ln()).exp() as f32,
            smooth_sigma: if rng.chance(0.5) {
                rng.range(0.8, 2.2) as f32
            } else {
                0.0
            },
        }
    }
}

/// Camera-frame points of the covered pixels (depth > 0), `[0, 0, 0]` elsewhere.
fn points(depth: &[f32], cam: &PinholeCamera) -> Vec<[f32; 3]> {
    let w = cam.width as usize;
    assert_eq!(depth.len(), w * cam.height as usize, "depth image size");
    depth
        .iter()
        .enumerate()
        .map(|(p, &z)| {
            if z > 0.0 {
                let (u, v) = ((p % w) as f64 + 0.5, (p / w) as f64 + 0.5);
                cam.back_project(u, v, z as f64).map(|c| c as f32).into()
            } else {
                [0.0; 3]
            }
        })
        .collect()
}

/// Unit camera-frame normals of the covered pixels (depth > 0), turned
/// towards the camera; `[0, 0, 0]` where nothing was drawn.
pub fn normals(depth: &[f32], cam: &PinholeCamera) -> Vec<[f32; 3]> {
    normals_of(&points(depth, cam), depth, cam.width as usize)
}

/// [`normals`] from the pixels' camera-frame points.
fn normals_of(pts: &[[f32; 3]], depth: &[f32], w: usize) -> Vec<[f32; 3]> {
    let h = depth.len() / w;
    let sub = |a: [f32; 3], b: [f32; 3]| [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    // The one-sided difference along an axis on the side where the surface
    // continues straightest: the smaller second difference of depth (a
    // crease or an edge bends the other side), else the smaller depth step.
    let diff = |p: usize,
                prev2: Option<usize>,
                prev: Option<usize>,
                next: Option<usize>,
                next2: Option<usize>| {
        let ok = |q: Option<usize>| q.filter(|&q| depth[q] > 0.0);
        match (ok(prev), ok(next)) {
            (Some(a), Some(b)) => {
                let bend = |q: Option<usize>, m: usize| {
                    ok(q).map(|q| (depth[q] - 2.0 * depth[m] + depth[p]).abs())
                };
                let forward = match (bend(prev2, a), bend(next2, b)) {
                    (Some(ea), Some(eb)) if ea != eb => eb < ea,
                    _ => (depth[b] - depth[p]).abs() <= (depth[p] - depth[a]).abs(),
                };
                if forward {
                    Some(sub(pts[b], pts[p]))
                } else {
                    Some(sub(pts[p], pts[a]))
                }
            }
            (None, Some(b)) => Some(sub(pts[b], pts[p])),
            (Some(a), None) => Some(sub(pts[p], pts[a])),
            (None, None) => None,
        }
    };
    (0..w * h)
        .map(|p| {
            if depth[p] <= 0.0 {
                return [0.0; 3];
            }
            let (x, y) = (p % w, p / w);
            let dx = diff(
                p,
                (x > 1).then(|| p - 2),
                (x > 0).then(|| p - 1),
                (x + 1 < w).then_some(p + 1),
                (x + 2 < w).then_some(p + 2),
            );
            let dy = diff(
                p,
                (y > 1).then(|| p - 2 * w),
                (y > 0).then(|| p - w),
                (y + 1 < h).then_some(p + w),
                (y + 2 < h).then_some(p + 2 * w),
            );
            let towards_camera = unit([-pts[p][0], -pts[p][1], -pts[p][2]]);
            let n = match (dx, dy) {
                (Some(a), Some(b)) => [
                    a[1] * b[2] - a[2] * b[1],
                    a[2] * b[0] - a[0] * b[2],
                    a[0] * b[1] - a[1] * b[0],
                ],
                _ => towards_camera,
            };
            let n = unit(n);
            if dot(n, towards_camera) < 0.0 {
                [-n[0], -n[1], -n[2]]
            } else {
                n
            }
        })
        .collect()
}

/// Depth-aware Gaussian blur of the normals (σ in pixels): a neighbour
/// counts only when its depth is within 2 % of the pixel's.
pub fn smooth_normals(n: &[[f32; 3]], depth: &[f32], w: usize, sigma: f32) -> Vec<[f32; 3]> {
    if sigma <= 0.0 {
        return n.to_vec();
    }
    let h = depth.len() / w;
    let r = (2.0 * sigma).ceil() as i64;
    let g: Vec<f32> = (-r..=r)
        .map(|d| (-((d * d) as f32) / (2.0 * sigma * sigma)).exp())
        .collect();
    (0..w * h)
        .map(|p| {
            let z = depth[p];
            if z <= 0.0 {
                return [0.0; 3];
            }
            let (x, y) = ((p % w) as i64, (p / w) as i64);
            let mut s = [0.0f32; 3];
            for dy in -r..=r {
                let yy = y + dy;
                if yy < 0 || yy >= h as i64 {
                    continue;
                }
                for dx in -r..=r {
                    let xx = x + dx;
                    if xx < 0 || xx >= w as i64 {
                        continue;
                    }
                    let q = yy as usize * w + xx as usize;
                    let zq = depth[q];
                    if zq <= 0.0 || (zq - z).abs() > 0.02 * z {
                        continue;
                    }
                    let k = g[(dx + r) as usize] * g[(dy + r) as usize];
                    for c in 0..3 {
                        s[c] += k * n[q][c];
                    }
                }
            }
            unit(s)
        })
        .collect()
}

/// Lights the albedo render `albedo` (sRGB, the camera's size) where
/// `depth` > 0; other pixels are left as they are.
pub fn shade(albedo: &Img, depth: &[f32], cam: &PinholeCamera, l: &Lighting) -> Img {
    let w = cam.width as usize;
    assert_eq!(
        (albedo.w, albedo.h),
        (w, cam.height as usize),
        "albedo size"
    );
    let pts = points(depth, cam);
    let n = smooth_normals(&normals_of(&pts, depth, w), depth, w, l.smooth_sigma);
    let mut out = albedo.clone();
    for (p, &z) in depth.iter().enumerate() {
        if z <= 0.0 {
            continue;
        }
        let v = unit([-pts[p][0], -pts[p][1], -pts[p][2]]);
        let mut diffuse = [l.ambient; 3];
        let mut spec = [0.0f32; 3];
        for li in &l.lights {
            let cos = dot(n[p], li.dir);
            if cos <= 0.0 {
                continue;
            }
            let half = unit([li.dir[0] + v[0], li.dir[1] + v[1], li.dir[2] + v[2]]);
            let s = li.specular * dot(n[p], half).max(0.0).powf(l.shininess);
            for c in 0..3 {
                diffuse[c] += li.diffuse * cos * li.colour[c];
                spec[c] += s * li.colour[c];
            }
        }
        let px = &mut out.data[3 * p..3 * p + 3];
        for c in 0..3 {
            px[c] = linear_to_srgb(srgb_to_linear(px[c]) * diffuse[c] + spec[c]);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Pose;

    fn cam(w: u32) -> PinholeCamera {
        PinholeCamera {
            pose: Pose::new(nalgebra::Matrix3::identity(), nalgebra::Vector3::zeros()),
            fx: 50.0,
            fy: 50.0,
            cx: w as f64 / 2.0,
            cy: w as f64 / 2.0,
            width: w,
            height: w,
        }
    }

    /// Depth of the plane n·x = d seen by `c` (0 where it is behind).
    fn plane_depth(c: &PinholeCamera, n: [f64; 3], d: f64) -> Vec<f32> {
        let w = c.width as usize;
        (0..w * w)
            .map(|p| {
                let r = [
                    ((p % w) as f64 + 0.5 - c.cx) / c.fx,
                    ((p / w) as f64 + 0.5 - c.cy) / c.fy,
                    1.0,
                ];
                let z = d / (n[0] * r[0] + n[1] * r[1] + n[2] * r[2]);
                if z > 0.0 {
                    z as f32
                } else {
                    0.0
                }
            })
            .collect()
    }

    #[test]
    fn a_tilted_plane_gets_its_own_normal_everywhere() {
        let c = cam(24);
        let true_n = unit([0.3, -0.2, -1.0]);
        let n64 = true_n.map(|v| v as f64);
        // n·x = d with d < 0 puts the plane in front (z > 0) for n_z < 0.
        let depth = plane_depth(&c, n64, -3.0);
        assert!(depth.iter().all(|&z| z > 0.0));
        for sigma in [0.0, 1.5] {
            let n = smooth_normals(&normals(&depth, &c), &depth, 24, sigma);
            for v in &n {
                assert!(dot(*v, true_n) > 0.9999, "{v:?} against {true_n:?}");
            }
        }
    }

    #[test]
    fn a_crease_stays_sharp_without_smoothing_and_softens_with_it() {
        // Two planes meeting along a vertical ridge near the image centre
        // (a roof seen from the front): each pixel, even those beside the
        // ridge, takes the normal of its own plane.
        let c = cam(24);
        let nl = unit([0.5, 0.0, -1.0]);
        let nr = unit([-0.5, 0.0, -1.0]);
        let left = plane_depth(&c, nl.map(|v| v as f64), -3.0);
        let right = plane_depth(&c, nr.map(|v| v as f64), -3.0);
        // The nearer plane is what the camera sees: a ridge pointing at it.
        let depth: Vec<f32> = (0..24 * 24).map(|p| left[p].min(right[p])).collect();
        let flat = normals(&depth, &c);
        let row = 12 * 24;
        let side = |x: usize| {
            if left[row + x] <= right[row + x] {
                nl
            } else {
                nr
            }
        };
        for x in 1..23 {
            let got = flat[row + x];
            assert!(
                dot(got, side(x)) > 0.999,
                "x {x}: {got:?} against {:?}",
                side(x)
            );
        }
        let ridge = (1..24).find(|&x| side(x) != side(x - 1)).unwrap();
        let smooth = smooth_normals(&flat, &depth, 24, 2.0);
        // Beside the ridge the smoothed normal lies between the two faces'.
        for x in [ridge - 1, ridge] {
            let s = smooth[row + x];
            assert!(dot(s, nl) < 0.995 && dot(s, nr) < 0.995, "x {x}: {s:?}");
            assert!(
                dot(s, flat[row + x]) < 0.995,
                "smoothing changed nothing at x {x}"
            );
        }
        // Far from it smoothing keeps the face's own normal.
        assert!(dot(smooth[row + 2], side(2)) > 0.999);
    }

    #[test]
    fn lambert_and_highlight_match_hand_computed_values() {
        // A plane facing the camera, one light from the camera: cos = 1 and
        // the half vector equals the normal at the image centre.
        let c = cam(8);
        let depth = vec![2.0f32; 64];
        let mut albedo = Img::new(8, 8);
        for v in albedo.data.iter_mut() {
            *v = 0.5;
        }
        let l = Lighting {
            ambient: 0.1,
            lights: vec![Light {
                dir: [0.0, 0.0, -1.0],
                colour: [1.0, 1.0, 1.0],
                diffuse: 0.6,
                specular: 0.0,
            }],
            shininess: 32.0,
            smooth_sigma: 0.0,
        };
        let out = shade(&albedo, &depth, &c, &l);
        let want = linear_to_srgb(srgb_to_linear(0.5) * 0.7);
        let centre = out.px(4, 4);
        assert!((centre[0] - want).abs() < 1e-4, "{centre:?} against {want}");
        let mut glossy = l.clone();
        glossy.lights[0].specular = 0.3;
        let g = shade(&albedo, &depth, &c, &glossy).px(4, 4);
        // Pixel (4,4) is at (0.5/50, 0.5/50) off axis: the highlight is ~0.3.
        let want = linear_to_srgb(srgb_to_linear(0.5) * 0.7 + 0.3);
        assert!((g[0] - want).abs() < 2e-3, "{g:?} against {want}");
        // Background (depth 0) is untouched.
        let mut d2 = depth.clone();
        d2[0] = 0.0;
        assert_eq!(shade(&albedo, &d2, &c, &glossy).px(0, 0), [0.5; 3]);
    }

    #[test]
    fn random_lighting_is_in_range_and_seeded() {
        let mut a = Rng::new(5);
        let mut b = Rng::new(5);
        for _ in 0..50 {
            let l = Lighting::random(&mut a);
            assert_eq!(l, Lighting::random(&mut b));
            assert!((1..=3).contains(&l.lights.len()));
            assert!(
                l.lights[0].dir[1] < 0.0 && l.lights[0].dir[2] < 0.0,
                "key from above, camera side"
            );
            assert!((8.0..=200.0).contains(&l.shininess));
        }
    }
}
