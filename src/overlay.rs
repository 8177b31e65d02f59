//! The picture `viewdex query --overlay OUT.png` writes: the source photo
//! with the answer drawn on top, so that a person can judge pose and
//! retrieval at a glance.
//!
//! On a copy of the photo, [`draw`] puts
//!
//! 1. **the retrieved model** (when one is given), stretched to the predicted
//!    box dimensions (`render::framing::mesh_with_dims`) and rendered at the
//!    full image size under the predicted 6-DoF pose and the photo's
//!    intrinsics (`render::framing::full_pose_camera`). Its shaded render is
//!    multiplied by a tint and alpha-blended over the photo wherever the
//!    model's depth render covers a pixel, so the photo stays visible through
//!    it and the silhouette can be compared with the object's;
//! 2. **the predicted 3D box**: its 12 edges between the 8 predicted corner
//!    projections (`PoseEstimate::corners_px`, i.e. what the pose network
//!    said *before* PnP, so a disagreement between box and model shows a
//!    bad PnP fit) as anti-aliased thick lines, and a filled dot at each
//!    corner. The **front face** — the four corners with negative y in the
//!    canonical frame (bit value 2 clear in the `pose::box_corners` order;
//!    the canonical front is −Y) — is drawn in a second colour so that the
//!    viewer can tell which way the object faces, which the box alone cannot
//!    show for symmetric boxes.
//!
//! Corners may lie far outside the image or be non-finite: segments are
//! clipped to the image, non-finite ones are skipped, nothing panics.
//! Images larger than [`MAX_MODEL_SIDE`] on a side get the box only (with a
//! `log::warn!`), since a full-size render of those costs far more than the
//! rest of a query.

use crate::mesh::Mesh;
use crate::pose::estimate::PoseEstimate;
use crate::pose::pnp::Intrinsics;
use crate::render::framing::{full_pose_camera, mesh_with_dims};
use crate::render::{Background, RenderError, Renderer, RgbImage, Shading};

/// Above this many pixels on either side the model is not rendered, only
/// the box is drawn.
pub const MAX_MODEL_SIDE: u32 = 4096;

/// The 12 edges of the box as pairs of corner indices (`pose::box_corners`
/// order) that differ in exactly one bit.
pub const BOX_EDGES: [(usize, usize); 12] = [
    (0, 1),
    (2, 3),
    (4, 5),
    (6, 7),
    (0, 2),
    (1, 3),
    (4, 6),
    (5, 7),
    (0, 4),
    (1, 5),
    (2, 6),
    (3, 7),
];

/// True for the corners of the front face: negative canonical y (bit value
/// 2 clear), the canonical front being −Y.
pub fn is_front_corner(i: usize) -> bool {
    i & 2 == 0
}

/// How the overlay looks.
#[derive(Clone, Debug, PartialEq)]
pub struct OverlayStyle {
    /// Opacity of the model over the photo, 0 (invisible) ..= 1 (opaque);
    /// clamped, NaN counts as 0.
    pub alpha: f32,
    /// Per-channel multiplier of the model's shaded render (255 = keep the
    /// channel): the render is Lambert-shaded from the camera side, so its
    /// brightness shows the shape and the tint sets the hue. `[255; 3]`
    /// keeps the model's own (material or texture) colours.
    pub tint: [u8; 3],
    /// Colour of the back and side edges and of the back corners' dots.
    pub box_color: [u8; 3],
    /// Colour of the front face's 4 edges and 4 corner dots.
    pub front_color: [u8; 3],
    /// Edge thickness in pixels (0 counts as 1); corner dots have radius
    /// `line_width + 1`.
    pub line_width: u32,
}

impl Default for OverlayStyle {
    fn default() -> Self {
        OverlayStyle {
            alpha: 0.6,
            tint: [110, 190, 255],
            box_color: [0, 255, 0],
            front_color: [255, 48, 48],
            line_width: 2,
        }
    }
}

/// Why an overlay could not be drawn.
#[derive(Debug, thiserror::Error)]
pub enum OverlayError {
    #[error("image is {width}x{height} but has {len} bytes (3 per pixel expected)")]
    Image { width: u32, height: u32, len: usize },
    #[error("rendering the model: {0}")]
    Render(#[from] RenderError),
    #[error("the renderer returned {0}")]
    RenderOutput(String),
}

/// Draws the model (if `mesh` is given) under `estimate`'s pose and
/// dimensions, and `estimate`'s 3D box, on a copy of `image` whose
/// intrinsics are `k`. `mesh` is the normalised, canonical-frame model as
/// loaded by `mesh::load`. With `mesh = None`, a non-finite pose, or an
/// image over [`MAX_MODEL_SIDE`] on a side, only the box is drawn.
pub fn draw(
    image: &RgbImage,
    k: &Intrinsics,
    estimate: &PoseEstimate,
    mesh: Option<&Mesh>,
    renderer: &dyn Renderer,
    style: &OverlayStyle,
) -> Result<RgbImage, OverlayError> {
    let (w, h) = check_image(image)?;
    let mut out = image.clone();
    if w == 0 || h == 0 {
        return Ok(out);
    }
    if let Some(mesh) = mesh {
        let finite = [k.fx, k.fy, k.cx, k.cy].iter().all(|v| v.is_finite())
            && estimate.pose.rotation.iter().all(|v| v.is_finite())
            && estimate.pose.translation.iter().all(|v| v.is_finite());
        if image.width > MAX_MODEL_SIDE || image.height > MAX_MODEL_SIDE {
            log::warn!(
                "overlay: the image is {}x{}, over {MAX_MODEL_SIDE} px on a side: \
                 drawing the 3D box only, not the model",
                image.width,
                image.height
            );
        } else if !finite {
            log::warn!("overlay: non-finite pose or intrinsics: drawing the 3D box only");
        } else {
            blend_model(&mut out, k, estimate, mesh, renderer, style)?;
        }
    }
    draw_mask_outline(&mut out, k, estimate, style);
    draw_box(&mut out, &estimate.corners_px, style);
    Ok(out)
}

/// The top-1 model of a query's answer, loaded again from where the index
/// found it, in the index's source frame (`frame`), to draw with [`draw`].
/// `None` when there is no hit or it no longer loads (the reason is logged):
/// the box alone is drawn then.
pub fn top_model(r: &crate::query::QueryResult, axes: crate::mesh::Axes) -> Option<Mesh> {
    r.results.first().and_then(|h| {
        crate::mesh::load(
            std::path::Path::new(&h.source_path),
            &crate::mesh::LoadOptions {
                axes,
                ..Default::default()
            },
        )
        .map_err(|e| log::warn!("overlay: box only: {e}"))
        .ok()
        .map(|m| m.mesh)
    })
}

/// As [`draw`], on a copy of `image` first enlarged (bilinear, by a whole
/// factor) so that its longer side is at least `min_side`: a 64 px crop gives
/// a picture one can judge. Returns the picture and the factor.
pub fn draw_enlarged(
    image: &RgbImage,
    k: &Intrinsics,
    estimate: &PoseEstimate,
    mesh: Option<&Mesh>,
    renderer: &dyn Renderer,
    style: &OverlayStyle,
    min_side: u32,
) -> Result<(RgbImage, u32), OverlayError> {
    let long = image.width.max(image.height).max(1);
    let f = min_side.div_ceil(long).max(1);
    if f == 1 {
        return Ok((draw(image, k, estimate, mesh, renderer, style)?, 1));
    }
    check_image(image)?;
    let big = enlarge(image, f);
    let ff = f as f64;
    let kk = Intrinsics {
        fx: k.fx * ff,
        fy: k.fy * ff,
        cx: k.cx * ff,
        cy: k.cy * ff,
    };
    let mut e = estimate.clone();
    e.corners_px = e.corners_px.map(|c| [c[0] * ff, c[1] * ff]);
    let style = OverlayStyle {
        line_width: style.line_width.max(1) * f.min(3),
        ..style.clone()
    };
    Ok((draw(&big, &kk, &e, mesh, renderer, &style)?, f))
}

/// The image's width and height, if its buffer holds 3 bytes per pixel.
fn check_image(image: &RgbImage) -> Result<(usize, usize), OverlayError> {
    let (w, h) = (image.width as usize, image.height as usize);
    if w.checked_mul(h).and_then(|n| n.checked_mul(3)) != Some(image.data.len()) {
        return Err(OverlayError::Image {
            width: image.width,
            height: image.height,
            len: image.data.len(),
        });
    }
    Ok((w, h))
}

/// Bilinear enlargement by a whole factor (pixel centres at +0.5).
fn enlarge(image: &RgbImage, f: u32) -> RgbImage {
    let (w, h) = (image.width as usize, image.height as usize);
    let (bw, bh) = (w * f as usize, h * f as usize);
    let mut data = vec![0u8; bw * bh * 3];
    let px = |x: i64, y: i64, c: usize| {
        image.data
            [((y.clamp(0, h as i64 - 1) as usize * w) + x.clamp(0, w as i64 - 1) as usize) * 3 + c]
            as f64
    };
    for y in 0..bh {
        for x in 0..bw {
            let sx = (x as f64 + 0.5) / f as f64 - 0.5;
            let sy = (y as f64 + 0.5) / f as f64 - 0.5;
            let (x0, y0) = (sx.floor(), sy.floor());
            let (ax, ay) = (sx - x0, sy - y0);
            let (x0, y0) = (x0 as i64, y0 as i64);
            for c in 0..3 {
                let v = (1.0 - ay) * ((1.0 - ax) * px(x0, y0, c) + ax * px(x0 + 1, y0, c))
                    + ay * ((1.0 - ax) * px(x0, y0 + 1, c) + ax * px(x0 + 1, y0 + 1, c));
                data[(y * bw + x) * 3 + c] = v.round().clamp(0.0, 255.0) as u8;
            }
        }
    }
    RgbImage {
        width: bw as u32,
        height: bh as u32,
        data,
    }
}

/// Colour of the predicted silhouette's outline.
const MASK_COLOR: [u8; 3] = [255, 220, 0];

/// Outlines the pose network's predicted silhouette (when it has one): its
/// cells map back through the crop frame, which `estimate.crop_k` and the
/// source intrinsics `k` determine.
fn draw_mask_outline(out: &mut RgbImage, k: &Intrinsics, e: &PoseEstimate, style: &OverlayStyle) {
    let Some(mask) = &e.mask else { return };
    let m = e.mask_size as usize;
    if m == 0 || mask.len() != m * m || k.fx.abs() < 1e-12 || e.crop_size == 0 {
        return;
    }
    let scale = e.crop_k.fx / k.fx;
    let (ox, oy) = (e.crop_k.cx - scale * k.cx, e.crop_k.cy - scale * k.cy);
    let cell = e.crop_size as f64 / m as f64;
    let set = |i: i64, j: i64| {
        i >= 0 && j >= 0 && i < m as i64 && j < m as i64 && mask[j as usize * m + i as usize] > 0.0
    };
    let (w, h) = (out.width as usize, out.height as usize);
    let r = (style.line_width.max(1) as f64 * 0.5).max(0.75);
    for y in 0..h {
        for x in 0..w {
            let cx = scale * (x as f64 + 0.5) + ox;
            let cy = scale * (y as f64 + 0.5) + oy;
            let (i, j) = ((cx / cell).floor() as i64, (cy / cell).floor() as i64);
            if !set(i, j) {
                continue;
            }
            // Distance (in output pixels) to the nearest edge of this cell that borders an unset cell.
            let (fx, fy) = (cx / cell - i as f64, cy / cell - j as f64);
            let px = cell / scale;
            let mut d = f64::INFINITY;
            if !set(i - 1, j) {
                d = d.min(fx * px);
            }
            if !set(i + 1, j) {
                d = d.min((1.0 - fx) * px);
            }
            if !set(i, j - 1) {
                d = d.min(fy * px);
            }
            if !set(i, j + 1) {
                d = d.min((1.0 - fy) * px);
            }
            if d <= r {
                let p = (y * w + x) * 3;
                out.data[p..p + 3].copy_from_slice(&MASK_COLOR);
            }
        }
    }
}

/// Renders the model at the image's size and blends it over `out`.
fn blend_model(
    out: &mut RgbImage,
    k: &Intrinsics,
    estimate: &PoseEstimate,
    mesh: &Mesh,
    renderer: &dyn Renderer,
    style: &OverlayStyle,
) -> Result<(), OverlayError> {
    let alpha = if style.alpha.is_nan() {
        0.0
    } else {
        style.alpha.clamp(0.0, 1.0)
    };
    if alpha == 0.0 || mesh.triangles.is_empty() {
        return Ok(());
    }
    let cam = full_pose_camera(estimate.pose, k.fx, k.fy, k.cx, k.cy, out.width, out.height);
    let model = mesh_with_dims(mesh, estimate.dims.map(|d| d as f32));
    let shading = Shading {
        background: Background::Color([0, 0, 0]),
        ..Shading::default()
    };
    let depth = renderer.depth(&model, &[cam])?.pop();
    let rgb = renderer.rgb(&model, &[cam], &shading)?.pop();
    let n = out.width as usize * out.height as usize;
    let (Some(depth), Some(rgb)) = (depth, rgb) else {
        return Err(OverlayError::RenderOutput("no image".into()));
    };
    if depth.data.len() != n || rgb.data.len() != 3 * n {
        return Err(OverlayError::RenderOutput(format!(
            "{} depth and {} rgb values for a {}x{} image",
            depth.data.len(),
            rgb.data.len(),
            out.width,
            out.height
        )));
    }
    let tint = style.tint.map(|t| t as f32 / 255.0);
    for (i, _) in depth.data.iter().enumerate().filter(|(_, &z)| z > 0.0) {
        for c in 0..3 {
            let m = rgb.data[3 * i + c] as f32 * tint[c];
            let p = &mut out.data[3 * i + c];
            *p = (*p as f32 + (m - *p as f32) * alpha)
                .round()
                .clamp(0.0, 255.0) as u8;
        }
    }
    Ok(())
}

/// Back and side edges, then the front face's edges on top, then the dots.
fn draw_box(out: &mut RgbImage, corners: &[[f64; 2]; 8], style: &OverlayStyle) {
    let lw = style.line_width.max(1) as f64;
    let (r, dot) = (lw / 2.0, lw + 1.0);
    let mut canvas = Canvas {
        w: out.width as usize,
        h: out.height as usize,
        data: &mut out.data,
    };
    let front_edge = |&(a, b): &(usize, usize)| is_front_corner(a) && is_front_corner(b);
    for &(a, b) in BOX_EDGES.iter().filter(|e| !front_edge(e)) {
        canvas.segment(corners[a], corners[b], r, style.box_color);
    }
    for &(a, b) in BOX_EDGES.iter().filter(|e| front_edge(e)) {
        canvas.segment(corners[a], corners[b], r, style.front_color);
    }
    for front in [false, true] {
        let color = if front {
            style.front_color
        } else {
            style.box_color
        };
        for (i, &c) in corners.iter().enumerate() {
            if is_front_corner(i) == front {
                canvas.disc(c, dot, color);
            }
        }
    }
}

/// An RGB8 buffer to draw on; pixel (x, y) covers [x, x+1) × [y, y+1).
struct Canvas<'a> {
    w: usize,
    h: usize,
    data: &'a mut [u8],
}

impl Canvas<'_> {
    /// Mixes `color` into pixel (x, y) with weight `cov` in (0, 1].
    fn blend(&mut self, x: usize, y: usize, color: [u8; 3], cov: f64) {
        let i = 3 * (y * self.w + x);
        for (p, &c) in self.data[i..i + 3].iter_mut().zip(&color) {
            *p = (*p as f64 + (c as f64 - *p as f64) * cov)
                .round()
                .clamp(0.0, 255.0) as u8;
        }
    }

    /// An anti-aliased segment of half-width `r` with round caps: a pixel's
    /// weight is its centre's distance d to the segment, as clamp(r + ½ − d).
    fn segment(&mut self, p: [f64; 2], q: [f64; 2], r: f64, color: [u8; 3]) {
        let m = r + 2.0;
        let rect = [-m, -m, self.w as f64 + m, self.h as f64 + m];
        let Some((p, q)) = clip(p, q, rect) else {
            return;
        };
        // March along the major axis: (u, v) = (major, minor) coordinates.
        let steep = (q[1] - p[1]).abs() > (q[0] - p[0]).abs();
        let (pu, pv, qu, qv, nu, nv) = if steep {
            (p[1], p[0], q[1], q[0], self.h, self.w)
        } else {
            (p[0], p[1], q[0], q[1], self.w, self.h)
        };
        let (du, dv) = (qu - pu, qv - pv);
        let slope = if du != 0.0 { dv / du } else { 0.0 };
        // Reach of the band along v at one u, plus a pixel of slack.
        let half = (r + 0.5) * (1.0 + slope * slope).sqrt() + 1.0;
        let u0 = (pu.min(qu) - r - 1.0).floor().max(0.0) as i64;
        let u1 = (pu.max(qu) + r + 1.0).ceil().min(nu as f64 - 1.0) as i64;
        for u in u0..=u1 {
            let uc = u as f64 + 0.5;
            let t = if du != 0.0 {
                ((uc - pu) / du).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let vl = pv + t * dv;
            let v0 = (vl - half).floor().max(0.0) as i64;
            let v1 = (vl + half).ceil().min(nv as f64 - 1.0) as i64;
            for v in v0..=v1 {
                let (x, y) = if steep { (v, u) } else { (u, v) };
                let d = segment_distance([x as f64 + 0.5, y as f64 + 0.5], p, q);
                let cov = (r + 0.5 - d).clamp(0.0, 1.0);
                if cov > 0.0 {
                    self.blend(x as usize, y as usize, color, cov);
                }
            }
        }
    }

    /// An anti-aliased filled disc of radius `r` around `c`; skipped when
    /// `c` is not finite.
    fn disc(&mut self, c: [f64; 2], r: f64, color: [u8; 3]) {
        if !(c[0].is_finite() && c[1].is_finite()) {
            return;
        }
        let x0 = (c[0] - r - 1.0).floor().max(0.0) as i64;
        let x1 = (c[0] + r + 1.0).ceil().min(self.w as f64 - 1.0) as i64;
        let y0 = (c[1] - r - 1.0).floor().max(0.0) as i64;
        let y1 = (c[1] + r + 1.0).ceil().min(self.h as f64 - 1.0) as i64;
        for y in y0..=y1 {
            for x in x0..=x1 {
                let d = (x as f64 + 0.5 - c[0]).hypot(y as f64 + 0.5 - c[1]);
                let cov = (r + 0.5 - d).clamp(0.0, 1.0);
                if cov > 0.0 {
                    self.blend(x as usize, y as usize, color, cov);
                }
            }
        }
    }
}

/// Distance from `x` to the segment `p`–`q`.
fn segment_distance(x: [f64; 2], p: [f64; 2], q: [f64; 2]) -> f64 {
    let (dx, dy) = (q[0] - p[0], q[1] - p[1]);
    let len2 = dx * dx + dy * dy;
    let t = if len2 > 0.0 {
        (((x[0] - p[0]) * dx + (x[1] - p[1]) * dy) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (x[0] - p[0] - t * dx).hypot(x[1] - p[1] - t * dy)
}

/// Liang–Barsky clipping of `p`–`q` to `rect` = [x0, y0, x1, y1]; `None`
/// when the segment misses it or is not finite. The clipped points are
/// measured from the endpoint nearer the rectangle, so that a corner
/// predicted at 1e300 px still gives the right line through the image.
fn clip(p: [f64; 2], q: [f64; 2], rect: [f64; 4]) -> Option<([f64; 2], [f64; 2])> {
    if !p.iter().chain(&q).all(|v| v.is_finite()) {
        return None;
    }
    let centre = [0.5 * (rect[0] + rect[2]), 0.5 * (rect[1] + rect[3])];
    let far = |a: [f64; 2]| (a[0] - centre[0]).abs().max((a[1] - centre[1]).abs());
    let (p, q) = if far(p) <= far(q) { (p, q) } else { (q, p) };
    let (dx, dy) = (q[0] - p[0], q[1] - p[1]);
    if !(dx.is_finite() && dy.is_finite()) {
        return None;
    }
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for (pk, qk) in [
        (-dx, p[0] - rect[0]),
        (dx, rect[2] - p[0]),
        (-dy, p[1] - rect[1]),
        (dy, rect[3] - p[1]),
    ] {
        if pk == 0.0 {
            if qk < 0.0 {
                return None;
            }
        } else {
            let t = qk / pk;
            if pk < 0.0 {
                t0 = t0.max(t);
            } else {
                t1 = t1.min(t);
            }
        }
    }
    if t0 > t1 {
        return None;
    }
    let a = [p[0] + t0 * dx, p[1] + t0 * dy];
    let b = [p[0] + t1 * dx, p[1] + t1 * dy];
    a.iter().chain(&b).all(|v| v.is_finite()).then_some((a, b))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Pose;
    use crate::render::CpuRenderer;
    use nalgebra::{Matrix3, Rotation3, Vector2, Vector3};

    const W: u32 = 128;
    const H: u32 = 96;
    const DIMS: [f64; 3] = [0.5, 1.0, 0.25];

    /// The centred unit cube, outward winding, corner order of `box_corners`.
    fn unit_cube() -> Mesh {
        Mesh::cuboid([1.0; 3])
    }

    fn k() -> Intrinsics {
        Intrinsics {
            fx: 250.0,
            fy: 250.0,
            cx: 64.0,
            cy: 48.0,
        }
    }

    /// A pose seen obliquely so that the 8 corners and 12 edges are apart.
    fn pose() -> Pose {
        let r = Rotation3::from_euler_angles(1.5, 1.0, 0.9).into_inner();
        Pose::new(r, Vector3::new(0.0, 0.0, 4.0))
    }

    /// Pinhole projection of the box corners, written out here.
    fn projected_corners(pose: &Pose, k: &Intrinsics, dims: [f64; 3]) -> [[f64; 2]; 8] {
        std::array::from_fn(|i| {
            let s = |bit: usize| if i & bit != 0 { 0.5 } else { -0.5 };
            let x = Vector3::new(s(1) * dims[0], s(2) * dims[1], s(4) * dims[2]);
            let c = pose.rotation * x + pose.translation;
            [k.fx * c.x / c.z + k.cx, k.fy * c.y / c.z + k.cy]
        })
    }

    fn estimate(pose: Pose, corners_px: [[f64; 2]; 8]) -> PoseEstimate {
        PoseEstimate {
            head: "agnostic".into(),
            corners_px,
            dims: DIMS,
            pose,
            viewpoint_deg: [0.0; 3],
            distance: 4.0,
            reprojection_rms_px: 0.0,
            outlier_corner: None,
            descriptor: Vec::new(),
            crop_k: Default::default(),
            crop_size: 0,
            mask: None,
            mask_size: 0,
        }
    }

    fn black(w: u32, h: u32) -> RgbImage {
        RgbImage {
            width: w,
            height: h,
            data: vec![0; (w * h * 3) as usize],
        }
    }

    fn px(img: &RgbImage, x: usize, y: usize) -> [u8; 3] {
        let i = 3 * (y * img.width as usize + x);
        [img.data[i], img.data[i + 1], img.data[i + 2]]
    }

    fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
        (a[0] - b[0]).hypot(a[1] - b[1])
    }

    fn dist_to_edge(x: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
        // Foot of the perpendicular, kept on the segment (nalgebra vectors).
        let (x, a, b) = (Vector2::from(x), Vector2::from(a), Vector2::from(b));
        let ab = b - a;
        let t = ((x - a).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0);
        (x - (a + ab * t)).norm()
    }

    fn centre_of(x: usize, y: usize) -> [f64; 2] {
        [x as f64 + 0.5, y as f64 + 0.5]
    }

    fn in_image(p: [f64; 2], w: u32, h: u32) -> bool {
        p[0] >= 0.0 && p[1] >= 0.0 && p[0] < w as f64 && p[1] < h as f64
    }

    fn edge_color(style: &OverlayStyle, a: usize, b: usize) -> [u8; 3] {
        if a & 2 == 0 && b & 2 == 0 {
            style.front_color
        } else {
            style.box_color
        }
    }

    fn corner_color(style: &OverlayStyle, i: usize) -> [u8; 3] {
        if i & 2 == 0 {
            style.front_color
        } else {
            style.box_color
        }
    }

    #[test]
    fn edges_are_the_12_one_bit_pairs() {
        let mut seen = std::collections::HashSet::new();
        for &(a, b) in &BOX_EDGES {
            assert!(a < b && b < 8);
            assert_eq!((a ^ b).count_ones(), 1, "{a}-{b}");
            assert!(seen.insert((a, b)));
        }
        assert_eq!(seen.len(), 12);
        assert_eq!(
            (0..8).filter(|&i| is_front_corner(i)).collect::<Vec<_>>(),
            [0, 1, 4, 5]
        );
    }

    #[test]
    fn model_and_box_land_where_the_pose_projects_them() {
        let (k, pose) = (k(), pose());
        let corners = projected_corners(&pose, &k, DIMS);
        let style = OverlayStyle {
            line_width: 3,
            ..OverlayStyle::default()
        };
        let (r, dot) = (1.5, 4.0);
        // The geometry keeps the checks below apart.
        for i in 0..8 {
            assert!(in_image(corners[i], W, H), "corner {i} {:?}", corners[i]);
            for j in 0..i {
                assert!(dist(corners[i], corners[j]) > 2.0 * dot + 2.0, "{i} {j}");
            }
        }
        let img = black(W, H);
        let out = draw(
            &img,
            &k,
            &estimate(pose, corners),
            Some(&unit_cube()),
            &CpuRenderer::default(),
            &style,
        )
        .unwrap();
        assert_eq!(
            (out.width, out.height, out.data.len()),
            (W, H, img.data.len())
        );

        // The box centre projects to the principal point; the model covers it.
        let (cx, cy) = (64usize, 48usize);
        let c = centre_of(cx, cy);
        for &(a, b) in &BOX_EDGES {
            assert!(dist_to_edge(c, corners[a], corners[b]) > r + 2.0);
        }
        let m = px(&out, cx, cy);
        assert_ne!(m, [0, 0, 0], "model not drawn at the centre");
        assert!(m[2] > m[0], "tint (blue over red) not applied: {m:?}");

        // Far outside the projected box: untouched.
        let lo = |k: usize| corners.iter().map(|c| c[k]).fold(f64::INFINITY, f64::min);
        let hi = |k: usize| {
            corners
                .iter()
                .map(|c| c[k])
                .fold(f64::NEG_INFINITY, f64::max)
        };
        let pad = dot + 2.0;
        let mut outside = 0;
        for y in 0..H as usize {
            for x in 0..W as usize {
                let p = centre_of(x, y);
                if p[0] < lo(0) - pad
                    || p[0] > hi(0) + pad
                    || p[1] < lo(1) - pad
                    || p[1] > hi(1) + pad
                {
                    assert_eq!(px(&out, x, y), [0, 0, 0], "({x}, {y}) drawn");
                    outside += 1;
                }
            }
        }
        assert!(outside > 1000);

        // Each corner's pixel has its dot's colour.
        for (i, c) in corners.iter().enumerate() {
            let (x, y) = (c[0] as usize, c[1] as usize);
            assert_eq!(px(&out, x, y), corner_color(&style, i), "corner {i}");
        }

        // Edge midpoints have their line's colour, wherever no primitive of
        // the other colour is near.
        let mut checked = [0; 2];
        for &(a, b) in &BOX_EDGES {
            let mid = [
                0.5 * (corners[a][0] + corners[b][0]),
                0.5 * (corners[a][1] + corners[b][1]),
            ];
            let (x, y) = (mid[0] as usize, mid[1] as usize);
            let p = centre_of(x, y);
            let want = edge_color(&style, a, b);
            let clear = BOX_EDGES
                .iter()
                .filter(|&&(e, f)| edge_color(&style, e, f) != want)
                .all(|&(e, f)| dist_to_edge(p, corners[e], corners[f]) > r + 1.0)
                && (0..8)
                    .filter(|&i| corner_color(&style, i) != want)
                    .all(|i| dist(p, corners[i]) > dot + 1.0);
            if clear {
                assert_eq!(px(&out, x, y), want, "midpoint of edge {a}-{b}");
                checked[(want == style.front_color) as usize] += 1;
            }
        }
        assert!(checked[0] >= 3 && checked[1] >= 2, "{checked:?}");
    }

    #[test]
    fn without_a_mesh_only_lines_and_dots_are_drawn() {
        let (k, pose) = (k(), pose());
        let corners = projected_corners(&pose, &k, DIMS);
        let style = OverlayStyle::default();
        let (r, dot) = (1.0, 3.0);
        let out = draw(
            &black(W, H),
            &k,
            &estimate(pose, corners),
            None,
            &CpuRenderer::default(),
            &style,
        )
        .unwrap();
        assert_eq!(px(&out, 64, 48), [0, 0, 0], "box interior drawn");
        let mut away = 0;
        for y in 0..H as usize {
            for x in 0..W as usize {
                let p = centre_of(x, y);
                let near_edge = BOX_EDGES
                    .iter()
                    .any(|&(a, b)| dist_to_edge(p, corners[a], corners[b]) < r + 0.6);
                let near_dot = corners.iter().any(|&c| dist(p, c) < dot + 0.6);
                if !near_edge && !near_dot {
                    assert_eq!(px(&out, x, y), [0, 0, 0], "({x}, {y}) drawn");
                    away += 1;
                }
            }
        }
        assert!(away > 10000);
        for (i, c) in corners.iter().enumerate() {
            assert_eq!(
                px(&out, c[0] as usize, c[1] as usize),
                corner_color(&style, i)
            );
        }
    }

    #[test]
    fn corners_outside_the_image_or_not_finite_are_clipped_or_skipped() {
        let style = OverlayStyle::default();
        let corners = [
            [f64::NAN, 10.0],
            [f64::INFINITY, 5.0],
            [-1e7, 48.5],
            [1e7, 48.5],
            [32.5, 24.5],
            // Along (2, 1) from corner 4, at 1e290 px.
            [2e290, 1e290],
            [-1e300, 1e300],
            [f64::NEG_INFINITY, f64::NAN],
        ];
        let k = k();
        let cube = unit_cube();
        let bad_pose = Pose::new(Matrix3::identity(), Vector3::new(0.0, f64::NAN, 4.0));
        let behind = Pose::new(Matrix3::identity(), Vector3::new(0.0, 0.0, -4.0));
        for (pose, mesh) in [
            (pose(), None),
            (pose(), Some(&cube)),
            (bad_pose, Some(&cube)),
            (behind, Some(&cube)),
        ] {
            let out = draw(
                &black(W, H),
                &k,
                &estimate(pose, corners),
                mesh,
                &CpuRenderer::default(),
                &style,
            )
            .unwrap();
            assert_eq!((out.width, out.height), (W, H));
            assert_eq!(out.data.len(), (W * H * 3) as usize);
            if mesh.is_none() {
                // Edge 2-3 crosses the image from far left to far right.
                assert_eq!(px(&out, 64, 48), style.box_color);
                assert_eq!(px(&out, 2, 48), style.box_color);
                // Edge 4-5 (front) leaves corner 4 along (2, 1).
                assert_eq!(px(&out, 72, 44), style.front_color);
                assert_eq!(px(&out, 112, 64), style.front_color);
                // Edge 4-6 leaves corner 4 along (−1, 1).
                assert_eq!(px(&out, 22, 34), style.box_color);
                assert_eq!(px(&out, 32, 24), style.front_color);
                assert_eq!(px(&out, 100, 10), [0, 0, 0]);
            }
        }
    }

    #[test]
    fn large_images_get_the_box_only() {
        let (w, h) = (MAX_MODEL_SIDE + 4, 40);
        let k = Intrinsics {
            fx: 100.0,
            fy: 100.0,
            cx: w as f64 / 2.0,
            cy: 20.0,
        };
        let pose = Pose::new(Matrix3::identity(), Vector3::new(0.0, 0.0, 4.0));
        let corners = projected_corners(&pose, &k, DIMS);
        let style = OverlayStyle::default();
        let out = draw(
            &black(w, h),
            &k,
            &estimate(pose, corners),
            Some(&unit_cube()),
            &CpuRenderer::default(),
            &style,
        )
        .unwrap();
        assert_eq!(px(&out, w as usize / 2, 20), [0, 0, 0], "model drawn");
        let c = corners[3];
        assert_eq!(px(&out, c[0] as usize, c[1] as usize), style.box_color);
    }

    #[test]
    fn a_short_image_buffer_is_an_error() {
        let mut img = black(8, 8);
        img.data.pop();
        let e = draw(
            &img,
            &k(),
            &estimate(pose(), [[0.0; 2]; 8]),
            None,
            &CpuRenderer::default(),
            &OverlayStyle::default(),
        );
        assert!(matches!(e, Err(OverlayError::Image { .. })));
    }
}
