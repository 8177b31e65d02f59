//! A CPU rasterizer: rayon over views (and row bands when views are few),
//! fixed-point edge functions with a top-left fill rule, perspective-correct
//! depth and uv.
//!
//! * **Coverage**: a pixel is covered when its centre (i + 0.5, j + 0.5) is
//!   inside the triangle; vertices are snapped to 1/256 pixel and edge
//!   functions are exact `i64`, so shared edges are covered exactly once
//!   (top-left rule: a centre on a top or left edge belongs to the triangle).
//! * **Winding**: triangles are counter-clockwise seen from outside in the
//!   object frame. `x_cam = R·x + t` is proper, so a front face stays CCW
//!   seen from the camera, which in the y-down image is a *negative* signed
//!   area `(x1−x0)(y2−y0) − (y1−y0)(x2−x0)`. Back faces (positive area) are
//!   dropped when `cull_backfaces` is on (the default).
//! * **Depth**: 1/z is interpolated in screen space (exact for planar
//!   triangles under perspective) and the stored value is linear camera z;
//!   0.0 is background.
//! * **Near plane**: triangles crossing z = `near` are clipped in camera
//!   space (Sutherland–Hodgman), as are those reaching beyond a guard band of
//!   ±2¹⁹ pixels, which keeps the fixed-point arithmetic exact.
//! * **RGB**: flat Lambert + ambient per triangle in the camera frame,
//!   two-sided (a back face seen with culling off is lit with its normal
//!   turned to the camera); colour = material diffuse × texture (nearest
//!   texel at the perspective-correct uv; sRGB texels are linearised) ×
//!   light, written sRGB-encoded over the background.

use rayon::prelude::*;

use super::{Background, DepthImage, RenderError, Renderer, RgbImage, Shading};
use crate::camera::PinholeCamera;
use crate::mesh::{Material, Mesh};

/// Sub-pixel bits of the fixed-point vertex positions.
const SUB_BITS: u32 = 8;
const SUB: i64 = 1 << SUB_BITS;
const HALF: i64 = SUB / 2;
/// Guard band (pixels): vertices beyond it are clipped so products fit in i64.
const GUARD: f32 = (1 << 19) as f32;
const MAX_SIDE: u32 = 16384;

/// The CPU renderer.
#[derive(Clone, Debug)]
pub struct CpuRenderer {
    /// Drop triangles facing away from the camera, about twice as fast; only
    /// applied to meshes where that is invisible (`Mesh::is_closed`).
    pub cull_backfaces: bool,
    /// Cull open meshes too (when their winding is known to be right).
    pub cull_open_meshes: bool,
    /// Near clipping plane, camera z in object units.
    pub near: f32,
}

impl Default for CpuRenderer {
    fn default() -> Self {
        CpuRenderer {
            cull_backfaces: true,
            cull_open_meshes: false,
            near: 1e-3,
        }
    }
}

/// A camera in f32, as the inner loops want it.
#[derive(Clone, Copy)]
struct Cam {
    r: [[f32; 3]; 3],
    t: [f32; 3],
    fx: f32,
    fy: f32,
    cx: f32,
    cy: f32,
    w: usize,
    h: usize,
}

impl Cam {
    fn new(c: &PinholeCamera) -> Cam {
        let m = c.pose.rotation;
        Cam {
            r: [
                [m[(0, 0)] as f32, m[(0, 1)] as f32, m[(0, 2)] as f32],
                [m[(1, 0)] as f32, m[(1, 1)] as f32, m[(1, 2)] as f32],
                [m[(2, 0)] as f32, m[(2, 1)] as f32, m[(2, 2)] as f32],
            ],
            t: [
                c.pose.translation.x as f32,
                c.pose.translation.y as f32,
                c.pose.translation.z as f32,
            ],
            fx: c.fx as f32,
            fy: c.fy as f32,
            cx: c.cx as f32,
            cy: c.cy as f32,
            w: c.width as usize,
            h: c.height as usize,
        }
    }

    #[inline(always)]
    fn transform(&self, p: &[f32; 3]) -> [f32; 3] {
        let r = &self.r;
        [
            r[0][0] * p[0] + r[0][1] * p[1] + r[0][2] * p[2] + self.t[0],
            r[1][0] * p[0] + r[1][1] * p[1] + r[1][2] * p[2] + self.t[1],
            r[2][0] * p[0] + r[2][1] * p[1] + r[2][2] * p[2] + self.t[2],
        ]
    }
}

/// A vertex projected for the fast path; `iz == 0` marks a vertex behind
/// the near plane or outside the guard band (the triangle takes the
/// clipping path).
#[derive(Clone, Copy, Default)]
struct PVert {
    x: i32,
    y: i32,
    iz: f32,
}

/// A screen vertex of one triangle: fixed-point position, 1/z, uv/z.
#[derive(Clone, Copy, Default)]
struct SVert {
    x: i64,
    y: i64,
    iz: f32,
    uz: f32,
    vz: f32,
}

/// A camera-space vertex for clipping.
#[derive(Clone, Copy, Default)]
struct CVert {
    p: [f32; 3],
    uv: [f32; 2],
}

fn project(cam: &Cam, near: f32, c: [f32; 3]) -> PVert {
    if c[2] <= near {
        return PVert::default();
    }
    let iz = 1.0 / c[2];
    let sx = cam.fx * c[0] * iz + cam.cx;
    let sy = cam.fy * c[1] * iz + cam.cy;
    if !(sx.abs() < GUARD && sy.abs() < GUARD) {
        return PVert::default();
    }
    PVert {
        x: (sx * SUB as f32).round() as i32,
        y: (sy * SUB as f32).round() as i32,
        iz,
    }
}

#[inline(always)]
fn top_left_bias(ax: i64, ay: i64, bx: i64, by: i64) -> i64 {
    let (dx, dy) = (bx - ax, by - ay);
    if (dy == 0 && dx > 0) || dy < 0 {
        0
    } else {
        -1
    }
}

/// Rasterizes one triangle into rows [y0, y1) of a band of width `w`;
/// `frag(i, 1/z, u, v)` gets the band-local pixel index. Returns early for
/// culled, degenerate or off-band triangles.
#[inline(always)]
fn raster<const TEX: bool, F: FnMut(usize, f32, f32, f32)>(
    mut v: [SVert; 3],
    cull: bool,
    w: usize,
    y0: usize,
    y1: usize,
    mut frag: F,
) {
    let area = (v[1].x - v[0].x) * (v[2].y - v[0].y) - (v[1].y - v[0].y) * (v[2].x - v[0].x);
    if area == 0 || (cull && area > 0) {
        return;
    }
    let xmin = v[0].x.min(v[1].x).min(v[2].x);
    let xmax = v[0].x.max(v[1].x).max(v[2].x);
    let ymin = v[0].y.min(v[1].y).min(v[2].y);
    let ymax = v[0].y.max(v[1].y).max(v[2].y);
    // Pixel centres i·SUB + HALF inside the box.
    let px0 = ((xmin - HALF + SUB - 1) >> SUB_BITS).max(0);
    let px1 = ((xmax - HALF) >> SUB_BITS).min(w as i64 - 1);
    let py0 = ((ymin - HALF + SUB - 1) >> SUB_BITS).max(y0 as i64);
    let py1 = ((ymax - HALF) >> SUB_BITS).min(y1 as i64 - 1);
    if px0 > px1 || py0 > py1 {
        return;
    }
    if area < 0 {
        // Front face: reorder so the edge functions are positive inside.
        v.swap(1, 2);
    }
    let area = area.abs();
    // Edge k is opposite vertex k: (a, b) = (v[k+1], v[k+2]).
    let e = |a: usize, b: usize| {
        let (ax, ay, bx, by) = (v[a].x, v[a].y, v[b].x, v[b].y);
        let sx = px0 * SUB + HALF;
        let sy = py0 * SUB + HALF;
        let bias = top_left_bias(ax, ay, bx, by);
        let start = (bx - ax) * (sy - ay) - (by - ay) * (sx - ax) + bias;
        (start, -(by - ay) * SUB, (bx - ax) * SUB, bias)
    };
    let (mut r0, dx0, dy0, b0) = e(1, 2);
    let (mut r1, dx1, dy1, b1) = e(2, 0);
    let (mut r2, dx2, dy2, b2) = e(0, 1);
    // The biased edge functions sum to `area + b0 + b1 + b2` everywhere, and
    // that sum, not the area, makes them barycentric weights: for a
    // sub-pixel triangle (area a few 1/256² units) the bias is a third of
    // the area and dividing by the area stored a pixel 1.5× too deep. (A
    // sum of 0 covers at most one centre, with all weights 0: the clamp
    // below gives it the nearest vertex's depth.)
    let inv_w = 1.0 / (area + b0 + b1 + b2).max(1) as f32;
    // 1/z is affine over the triangle, so the exact value lies between the
    // vertices'; clamping keeps f32 round-off from leaving that range.
    let izlo = v[0].iz.min(v[1].iz).min(v[2].iz);
    let izhi = v[0].iz.max(v[1].iz).max(v[2].iz);
    let k = [v[0].iz * inv_w, v[1].iz * inv_w, v[2].iz * inv_w];
    let ku = [v[0].uz * inv_w, v[1].uz * inv_w, v[2].uz * inv_w];
    let kv = [v[0].vz * inv_w, v[1].vz * inv_w, v[2].vz * inv_w];
    if !TEX {
        // Depth only: 1/z is affine in the pixel position, stepped in f32;
        // wide boxes get each row's covered span solved from the edges.
        let izdx = dx0 as f32 * k[0] + dx1 as f32 * k[1] + dx2 as f32 * k[2];
        let wide = px1 - px0 >= 8;
        for y in py0..=py1 {
            let row = (y as usize - y0) * w;
            let mut iz = r0 as f32 * k[0] + r1 as f32 * k[1] + r2 as f32 * k[2];
            if wide {
                let (mut lo, mut hi) = (0i64, px1 - px0);
                for (r, d) in [(r0, dx0), (r1, dx1), (r2, dx2)] {
                    if d > 0 {
                        if r < 0 {
                            lo = lo.max((-r + d - 1) / d);
                        }
                    } else if d < 0 {
                        if r < 0 {
                            hi = -1;
                        } else {
                            hi = hi.min(r / -d);
                        }
                    } else if r < 0 {
                        hi = -1;
                    }
                }
                iz += lo as f32 * izdx;
                for x in lo..=hi {
                    frag(row + (px0 + x) as usize, iz.clamp(izlo, izhi), 0.0, 0.0);
                    iz += izdx;
                }
            } else {
                let (mut w0, mut w1, mut w2) = (r0, r1, r2);
                for x in px0..=px1 {
                    if (w0 | w1 | w2) >= 0 {
                        frag(row + x as usize, iz.clamp(izlo, izhi), 0.0, 0.0);
                    }
                    iz += izdx;
                    w0 += dx0;
                    w1 += dx1;
                    w2 += dx2;
                }
            }
            r0 += dy0;
            r1 += dy1;
            r2 += dy2;
        }
        return;
    }
    for y in py0..=py1 {
        let (mut w0, mut w1, mut w2) = (r0, r1, r2);
        let row = (y as usize - y0) * w;
        for x in px0..=px1 {
            if (w0 | w1 | w2) >= 0 {
                let (f0, f1, f2) = (w0 as f32, w1 as f32, w2 as f32);
                let iz = (f0 * k[0] + f1 * k[1] + f2 * k[2]).clamp(izlo, izhi);
                let z = 1.0 / iz;
                let u = (f0 * ku[0] + f1 * ku[1] + f2 * ku[2]) * z;
                let vv = (f0 * kv[0] + f1 * kv[1] + f2 * kv[2]) * z;
                frag(row + x as usize, iz, u, vv);
            }
            w0 += dx0;
            w1 += dx1;
            w2 += dx2;
        }
        r0 += dy0;
        r1 += dy1;
        r2 += dy2;
    }
}

/// Clips a camera-space triangle against the near plane and the guard band.
/// Returns the polygon's vertex count (0 when nothing is left).
fn clip(cam: &Cam, near: f32, tri: [CVert; 3], out: &mut [CVert; 9]) -> usize {
    let g = GUARD * 0.5;
    let planes: [[f32; 4]; 5] = [
        [0.0, 0.0, 1.0, -near],
        [-cam.fx, 0.0, g - cam.cx, 0.0],
        [cam.fx, 0.0, g + cam.cx, 0.0],
        [0.0, -cam.fy, g - cam.cy, 0.0],
        [0.0, cam.fy, g + cam.cy, 0.0],
    ];
    let mut a = [CVert::default(); 9];
    let mut na = 3;
    a[..3].copy_from_slice(&tri);
    for pl in &planes {
        let d = |v: &CVert| pl[0] * v.p[0] + pl[1] * v.p[1] + pl[2] * v.p[2] + pl[3];
        let mut b = [CVert::default(); 9];
        let mut nb = 0;
        for i in 0..na {
            let (p, q) = (a[i], a[(i + 1) % na]);
            let (dp, dq) = (d(&p), d(&q));
            if dp >= 0.0 {
                b[nb] = p;
                nb += 1;
            }
            if (dp >= 0.0) != (dq >= 0.0) && nb < 9 {
                let s = dp / (dp - dq);
                let lerp = |x: f32, y: f32| x + s * (y - x);
                b[nb] = CVert {
                    p: [
                        lerp(p.p[0], q.p[0]),
                        lerp(p.p[1], q.p[1]),
                        lerp(p.p[2], q.p[2]),
                    ],
                    uv: [lerp(p.uv[0], q.uv[0]), lerp(p.uv[1], q.uv[1])],
                };
                nb += 1;
            }
        }
        a = b;
        na = nb;
        if na < 3 {
            return 0;
        }
    }
    out.copy_from_slice(&a);
    na
}

/// Screen vertex of a clipped camera-space vertex (z > near guaranteed).
fn screen(cam: &Cam, c: &CVert) -> SVert {
    let iz = 1.0 / c.p[2].max(f32::MIN_POSITIVE);
    let sx = (cam.fx * c.p[0] * iz + cam.cx).clamp(-GUARD, GUARD);
    let sy = (cam.fy * c.p[1] * iz + cam.cy).clamp(-GUARD, GUARD);
    SVert {
        x: (sx * SUB as f32).round() as i64,
        y: (sy * SUB as f32).round() as i64,
        iz,
        uz: c.uv[0] * iz,
        vz: c.uv[1] * iz,
    }
}

/// Calls `emit` with the screen triangles of mesh triangle `t` after clipping.
fn clipped_triangles(
    mesh: &Mesh,
    cam: &Cam,
    near: f32,
    t: usize,
    mut emit: impl FnMut([SVert; 3]),
) {
    let tri = mesh.triangles[t];
    let mut cv = [CVert::default(); 3];
    for k in 0..3 {
        let i = tri[k] as usize;
        cv[k] = CVert {
            p: cam.transform(&mesh.positions[i]),
            uv: mesh.uvs.get(i).copied().unwrap_or([0.0, 0.0]),
        };
    }
    let mut poly = [CVert::default(); 9];
    let n = clip(cam, near, cv, &mut poly);
    for k in 1..n.saturating_sub(1) {
        emit([
            screen(cam, &poly[0]),
            screen(cam, &poly[k]),
            screen(cam, &poly[k + 1]),
        ]);
    }
}

fn check(mesh: &Mesh, cameras: &[PinholeCamera]) -> Result<(), RenderError> {
    let n = mesh.positions.len();
    if let Some((t, tri)) = mesh
        .triangles
        .iter()
        .enumerate()
        .find(|(_, tri)| tri.iter().any(|&i| i as usize >= n))
    {
        return Err(RenderError::Invalid(format!(
            "triangle {t} uses vertex {:?} but the mesh has {n} vertices",
            tri
        )));
    }
    if mesh.positions.iter().flatten().any(|v| !v.is_finite()) {
        return Err(RenderError::Invalid("mesh has a non-finite vertex".into()));
    }
    for (i, c) in cameras.iter().enumerate() {
        let finite = [c.fx, c.fy, c.cx, c.cy].iter().all(|v| v.is_finite())
            && c.pose.rotation.iter().all(|v| v.is_finite())
            && c.pose.translation.iter().all(|v| v.is_finite());
        if c.width == 0 || c.height == 0 || c.width > MAX_SIDE || c.height > MAX_SIDE || !finite {
            return Err(RenderError::Invalid(format!(
                "camera {i}: image {}x{} (1..={MAX_SIDE} per side) with finite parameters needed",
                c.width, c.height
            )));
        }
    }
    Ok(())
}

/// How many row bands to split each view into so that both cores work
/// even when only a few views are asked for.
fn bands_per_view(n_views: usize, height: usize) -> usize {
    let threads = rayon::current_num_threads().max(1);
    if n_views >= 2 * threads {
        1
    } else {
        (2 * threads)
            .div_ceil(n_views.max(1))
            .min(height.div_ceil(16))
            .max(1)
    }
}

impl CpuRenderer {
    /// Projects every vertex once for a view.
    fn project_all(&self, mesh: &Mesh, cam: &Cam, out: &mut Vec<PVert>) {
        out.clear();
        out.extend(
            mesh.positions
                .iter()
                .map(|p| project(cam, self.near, cam.transform(p))),
        );
    }

    /// Depth (stored as 1/z, background 0) of rows [y0, y1) into `buf`.
    fn depth_band(&self, mesh: &Mesh, cam: &Cam, y0: usize, y1: usize, buf: &mut [f32]) {
        let mut pv = Vec::new();
        self.project_all(mesh, cam, &mut pv);
        let w = cam.w;
        let cull = self.cull_backfaces;
        for (t, tri) in mesh.triangles.iter().enumerate() {
            let (a, b, c) = (
                pv[tri[0] as usize],
                pv[tri[1] as usize],
                pv[tri[2] as usize],
            );
            let mut frag = |i: usize, iz: f32, _: f32, _: f32| {
                let d = &mut buf[i];
                if iz > *d {
                    *d = iz;
                }
            };
            if a.iz > 0.0 && b.iz > 0.0 && c.iz > 0.0 {
                let s = |p: PVert| SVert {
                    x: p.x as i64,
                    y: p.y as i64,
                    iz: p.iz,
                    uz: 0.0,
                    vz: 0.0,
                };
                raster::<false, _>([s(a), s(b), s(c)], cull, w, y0, y1, &mut frag);
            } else {
                clipped_triangles(mesh, cam, self.near, t, |sv| {
                    raster::<false, _>(sv, cull, w, y0, y1, &mut frag)
                });
            }
        }
    }

    fn depth_view(&self, mesh: &Mesh, c: &PinholeCamera, bands: usize) -> DepthImage {
        let cam = Cam::new(c);
        let (w, h) = (cam.w, cam.h);
        let mut data = vec![0.0f32; w * h];
        let rows = h.div_ceil(bands);
        if bands > 1 {
            data.par_chunks_mut(rows * w)
                .enumerate()
                .for_each(|(b, chunk)| {
                    let y0 = b * rows;
                    self.depth_band(mesh, &cam, y0, y0 + chunk.len() / w, chunk)
                });
        } else {
            self.depth_band(mesh, &cam, 0, h, &mut data);
        }
        for d in &mut data {
            if *d > 0.0 {
                *d = 1.0 / *d;
            }
        }
        DepthImage {
            width: c.width,
            height: c.height,
            data,
        }
    }

    fn rgb_band(
        &self,
        mesh: &Mesh,
        cam: &Cam,
        shade: &ShadeSetup,
        y0: usize,
        y1: usize,
        out: &mut [u8],
    ) {
        let w = cam.w;
        let mut zbuf = vec![0.0f32; w * (y1 - y0)];
        shade.fill_background(out, w, cam.h, y0);
        let mut pv = Vec::new();
        self.project_all(mesh, cam, &mut pv);
        let cull = self.cull_backfaces;
        let default_mat = Material::default();
        let srgb_lut = srgb_to_linear_lut();
        for (t, tri) in mesh.triangles.iter().enumerate() {
            let (a, b, c) = (
                pv[tri[0] as usize],
                pv[tri[1] as usize],
                pv[tri[2] as usize],
            );
            // Flat light from the camera-space face normal.
            let p = tri.map(|i| cam.transform(&mesh.positions[i as usize]));
            let light = shade.light(p[0], p[1], p[2]);
            let mat = mesh.material_of(t).unwrap_or(&default_mat);
            let tex = if mesh.uvs.is_empty() {
                None
            } else {
                mat.texture.as_deref()
            };
            let base = [
                mat.diffuse[0] * light,
                mat.diffuse[1] * light,
                mat.diffuse[2] * light,
            ];
            let flat = [encode(base[0]), encode(base[1]), encode(base[2])];
            let mut frag = |i: usize, iz: f32, u: f32, v: f32| {
                if iz > zbuf[i] {
                    zbuf[i] = iz;
                    let px = &mut out[3 * i..3 * i + 3];
                    match tex {
                        None => px.copy_from_slice(&flat),
                        Some(tx) => {
                            let s = tx.sample(u, v);
                            for ch in 0..3 {
                                px[ch] = encode(base[ch] * srgb_lut[s[ch] as usize]);
                            }
                        }
                    }
                }
            };
            if a.iz > 0.0 && b.iz > 0.0 && c.iz > 0.0 && tex.is_none() {
                let s = |p: PVert| SVert {
                    x: p.x as i64,
                    y: p.y as i64,
                    iz: p.iz,
                    uz: 0.0,
                    vz: 0.0,
                };
                raster::<false, _>([s(a), s(b), s(c)], cull, w, y0, y1, &mut frag);
            } else {
                // Textured or clipped: the general path carries uv/z.
                clipped_triangles(mesh, cam, self.near, t, |sv| {
                    raster::<true, _>(sv, cull, w, y0, y1, &mut frag)
                });
            }
        }
    }

    fn rgb_view(
        &self,
        mesh: &Mesh,
        c: &PinholeCamera,
        shade: &ShadeSetup,
        bands: usize,
    ) -> RgbImage {
        let cam = Cam::new(c);
        let (w, h) = (cam.w, cam.h);
        let mut data = vec![0u8; w * h * 3];
        let rows = h.div_ceil(bands);
        data.par_chunks_mut(rows * w * 3)
            .enumerate()
            .for_each(|(b, chunk)| {
                let y0 = b * rows;
                self.rgb_band(mesh, &cam, shade, y0, y0 + chunk.len() / (3 * w), chunk)
            });
        RgbImage {
            width: c.width,
            height: c.height,
            data,
        }
    }
}

/// sRGB byte → linear [0, 1].
fn srgb_to_linear_lut() -> &'static [f32; 256] {
    static LUT: std::sync::OnceLock<[f32; 256]> = std::sync::OnceLock::new();
    LUT.get_or_init(|| {
        let mut t = [0.0f32; 256];
        for (i, v) in t.iter_mut().enumerate() {
            *v = srgb_to_linear(i as f32 / 255.0);
        }
        t
    })
}

/// sRGB value in [0, 1] → linear (the IEC 61966-2-1 curve).
pub fn srgb_to_linear(c: f32) -> f32 {
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

/// Linear value → sRGB in [0, 1] (clamped first).
pub fn linear_to_srgb(x: f32) -> f32 {
    let x = x.clamp(0.0, 1.0);
    if x <= 0.003_130_8 {
        12.92 * x
    } else {
        1.055 * x.powf(1.0 / 2.4) - 0.055
    }
}

/// Linear [0, 1] → sRGB byte.
fn encode(x: f32) -> u8 {
    (linear_to_srgb(x) * 255.0 + 0.5) as u8
}

/// Shading parameters prepared once per call.
struct ShadeSetup {
    l: [f32; 3],
    diffuse: f32,
    ambient: f32,
    background: Background,
}

impl ShadeSetup {
    fn new(s: &Shading) -> Result<ShadeSetup, RenderError> {
        let n = (s.light_dir[0].powi(2) + s.light_dir[1].powi(2) + s.light_dir[2].powi(2)).sqrt();
        if !(n.is_finite() && n > 0.0) {
            return Err(RenderError::Invalid(format!(
                "light direction {:?} has no length",
                s.light_dir
            )));
        }
        if let Background::Image(img) = &s.background {
            if img.width == 0
                || img.height == 0
                || img.data.len() != (img.width * img.height * 3) as usize
            {
                return Err(RenderError::Invalid(format!(
                    "background image {}x{} has {} bytes",
                    img.width,
                    img.height,
                    img.data.len()
                )));
            }
        }
        Ok(ShadeSetup {
            l: [s.light_dir[0] / n, s.light_dir[1] / n, s.light_dir[2] / n],
            diffuse: s.diffuse,
            ambient: s.ambient,
            background: s.background.clone(),
        })
    }

    /// Ambient + Lambert of a camera-space triangle, two-sided.
    fn light(&self, p0: [f32; 3], p1: [f32; 3], p2: [f32; 3]) -> f32 {
        let a = [p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]];
        let b = [p2[0] - p0[0], p2[1] - p0[1], p2[2] - p0[2]];
        let mut n = [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ];
        let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        if len == 0.0 {
            return self.ambient;
        }
        // Turn the normal towards the camera (at the origin).
        if n[0] * p0[0] + n[1] * p0[1] + n[2] * p0[2] > 0.0 {
            n = [-n[0], -n[1], -n[2]];
        }
        let cos = (n[0] * self.l[0] + n[1] * self.l[1] + n[2] * self.l[2]) / len;
        self.ambient + self.diffuse * cos.max(0.0)
    }

    fn fill_background(&self, out: &mut [u8], w: usize, h: usize, y0: usize) {
        match &self.background {
            Background::Color(c) => {
                for px in out.chunks_exact_mut(3) {
                    px.copy_from_slice(c);
                }
            }
            Background::Image(img) => {
                let (bw, bh) = (img.width as usize, img.height as usize);
                for (k, px) in out.chunks_exact_mut(3).enumerate() {
                    let (x, y) = (k % w, y0 + k / w);
                    let sx = (x * bw / w).min(bw - 1);
                    let sy = (y * bh / h).min(bh - 1);
                    let i = 3 * (sy * bw + sx);
                    px.copy_from_slice(&img.data[i..i + 3]);
                }
            }
        }
    }
}

impl Renderer for CpuRenderer {
    fn name(&self) -> String {
        format!(
            "cpu ({} threads{})",
            rayon::current_num_threads(),
            if self.cull_backfaces {
                ""
            } else {
                ", no culling"
            }
        )
    }

    fn depth(
        &self,
        mesh: &Mesh,
        cameras: &[PinholeCamera],
    ) -> Result<Vec<DepthImage>, RenderError> {
        check(mesh, cameras)?;
        if self.cull_backfaces && !self.cull_open_meshes && !mesh.is_closed() {
            // Back faces of an open mesh are visible: never cull those.
            let all = CpuRenderer {
                cull_backfaces: false,
                ..self.clone()
            };
            return all.depth(mesh, cameras);
        }
        Ok(cameras
            .par_iter()
            .map(|c| self.depth_view(mesh, c, bands_per_view(cameras.len(), c.height as usize)))
            .collect())
    }

    fn rgb(
        &self,
        mesh: &Mesh,
        cameras: &[PinholeCamera],
        shading: &Shading,
    ) -> Result<Vec<RgbImage>, RenderError> {
        check(mesh, cameras)?;
        if self.cull_backfaces && !self.cull_open_meshes && !mesh.is_closed() {
            let all = CpuRenderer {
                cull_backfaces: false,
                ..self.clone()
            };
            return all.rgb(mesh, cameras, shading);
        }
        let shade = ShadeSetup::new(shading)?;
        Ok(cameras
            .par_iter()
            .map(|c| {
                self.rgb_view(
                    mesh,
                    c,
                    &shade,
                    bands_per_view(cameras.len(), c.height as usize),
                )
            })
            .collect())
    }
}
