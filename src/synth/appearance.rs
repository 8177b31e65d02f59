//! What a query crop looks like: background (procedural or photo) with
//! clutter of other models behind, the object lit and recoloured at random,
//! an optional occluder in front, then the photo effects (low resolution,
//! blur, tone, sensor noise). Rendered at supersample × S and box-filtered.

use super::background::{self, fractal_noise, photo_colour, Shape};
use super::image::{hsv_to_rgb, rgb_to_hsv, Img};
use super::jpeg;
use super::{lighting, Collection, LightingMode, QueryConfig, Streams};
use crate::camera::{pascal, PinholeCamera, Viewpoint};
use crate::mesh::{Material, Mesh};
use crate::render::{framing, Background, CpuRenderer, RenderError, Renderer, Shading};
use crate::rng::Rng;

/// Random Lambert + ambient lighting from the upper hemisphere on the
/// camera's side (camera frame: y down, z forward; the vector points to the light).
pub fn random_shading(rng: &mut Rng) -> Shading {
    let x = rng.range(-1.0, 1.0) as f32;
    let y = -rng.range(0.05, 1.0) as f32;
    let z = -rng.range(0.15, 1.0) as f32;
    Shading {
        light_dir: [x, y, z],
        diffuse: rng.range(0.35, 0.9) as f32,
        ambient: rng.range(0.12, 0.45) as f32,
        background: Background::Color([0, 0, 0]),
    }
}

/// A copy of the mesh with its material colours jittered in hue,
/// saturation and brightness (sometimes recoloured entirely).
pub fn jitter_colours(mesh: &Mesh, rng: &mut Rng) -> Mesh {
    let mut m = mesh.clone();
    if m.materials.is_empty() {
        m.materials.push(Material::default());
        m.material_ids = vec![0; m.triangles.len()];
    }
    let hue_shift = rng.range(-0.04, 0.04) as f32;
    let recolour = rng.chance(0.3);
    let sat = rng.range(0.6, 1.4) as f32;
    let val = rng.range(0.6, 1.3) as f32;
    for mat in m.materials.iter_mut() {
        let (h, s, v) = rgb_to_hsv(mat.diffuse);
        let (h, s) = if recolour && rng.chance(0.6) {
            (rng.f32(), rng.range(0.2, 0.9) as f32)
        } else {
            (h + hue_shift + rng.range(-0.02, 0.02) as f32, s * sat)
        };
        let v = (v * val * rng.range(0.9, 1.1) as f32).clamp(0.04, 1.0);
        mat.diffuse = hsv_to_rgb(h, s.clamp(0.0, 1.0), v);
    }
    m
}

/// Modulates the object's pixels with a pattern fixed to its surface
/// (stripes, 3-D checks or noise in object coordinates, found by
/// back-projecting the depth), as a cheap stand-in for textures.
fn surface_pattern(img: &mut Img, depth: &[f32], cam: &PinholeCamera, rng: &mut Rng) {
    let kind = rng.below(3);
    let freq = rng.range(4.0, 16.0);
    let amp = rng.range(0.15, 0.4) as f32;
    let axis = rng.below(3) as usize;
    let seed = rng.next_u64();
    let tint = photo_colour(rng);
    let rt = cam.pose.rotation.transpose();
    let w = cam.width as usize;
    for (p, &z) in depth.iter().enumerate() {
        if z <= 0.0 {
            continue;
        }
        let (u, v) = ((p % w) as f64 + 0.5, (p / w) as f64 + 0.5);
        let z = z as f64;
        let c = cam.back_project(u, v, z);
        let x = rt * (c - cam.pose.translation);
        let t = match kind {
            0 => ((x[axis] * freq * std::f64::consts::TAU).sin() > 0.0) as u8 as f32,
            1 => {
                let s = (x * freq * 0.5).map(|q| q.floor() as i64).sum();
                s.rem_euclid(2) as f32
            }
            _ => fractal_noise(
                seed,
                (x[0] * freq * 8.0) as f32 + 1000.0,
                (x[1] * freq * 8.0 + x[2] * freq * 5.0) as f32 + 1000.0,
                8.0,
                3,
            ),
        };
        let px = img.px(p % w, p / w);
        let k = 1.0 - amp * t;
        img.set(
            p % w,
            p / w,
            [
                px[0] * k + amp * t * tint[0] * 0.5,
                px[1] * k + amp * t * tint[1] * 0.5,
                px[2] * k + amp * t * tint[2] * 0.5,
            ],
        );
    }
}

/// An RGB render and its coverage mask at the camera's size.
fn render_layer(
    r: &CpuRenderer,
    mesh: &Mesh,
    cam: &PinholeCamera,
    shading: &Shading,
) -> Result<(Img, Vec<bool>), RenderError> {
    let d = r.depth(mesh, &[*cam])?.remove(0);
    let rgb = r.rgb(mesh, &[*cam], shading)?.remove(0);
    Ok((
        Img::from_rgb8(&rgb),
        d.data.iter().map(|&z| z > 0.0).collect(),
    ))
}

/// A camera that shows `mesh` from a random pose with its projected box
/// centred at `centre` with longer side `side` (pixels of a w×w image).
fn placed_camera(
    mesh: &Mesh,
    rng: &mut Rng,
    centre: [f64; 2],
    side: f64,
    w: usize,
) -> Option<PinholeCamera> {
    let v = Viewpoint {
        azimuth: rng.range(0.0, std::f64::consts::TAU),
        elevation: rng.range(-20f64, 60.0).to_radians(),
        theta: (10.0 * rng.normal()).to_radians(),
        distance: rng.range(2.0, 5.0),
    };
    let pose = pascal::pose(&v);
    let b = framing::projected_box(mesh, &pose, 1e-6).ok()?;
    let long = b.width().max(b.height());
    if long <= 1e-9 {
        return None;
    }
    let s = side / long;
    let c = b.centre();
    Some(PinholeCamera {
        pose,
        fx: s,
        fy: s,
        cx: centre[0] - s * c[0],
        cy: centre[1] - s * c[1],
        width: w as u32,
        height: w as u32,
    })
}

/// The crop's colours (S×S) and the fraction of the object an occluder hides.
pub(super) fn compose(
    cfg: &QueryConfig,
    coll: &Collection,
    model: usize,
    cam: &PinholeCamera,
    r: &CpuRenderer,
    st: &mut Streams,
) -> Result<(crate::render::RgbImage, f64), RenderError> {
    let ss = cfg.supersample.max(1) as usize;
    let s = cfg.size as usize;
    let w = s * ss;
    let f = ss as f64;
    let hi = PinholeCamera {
        fx: cam.fx * f,
        fy: cam.fy * f,
        cx: cam.cx * f,
        cy: cam.cy * f,
        width: w as u32,
        height: w as u32,
        ..*cam
    };
    let rng = &mut st.appearance;
    let mut img = backdrop(cfg, coll, r, rng, w);

    // The object (the draws happen even when it is not drawn, so a render
    // without it differs only where it is).
    let mesh = jitter_colours(&coll.models[model].mesh, rng);
    let (obj, obj_mask) = if cfg.lighting == LightingMode::Rich {
        let (mut obj, depth) = rich_object(&mesh, &hi, r, rng)?;
        if rng.chance(cfg.pattern_prob) {
            // Over the lit colour (a multiplicative pattern keeps the
            // shading's gradients, as one drawn into the albedo would).
            surface_pattern(&mut obj, &depth, &hi, rng);
        }
        (obj, depth.iter().map(|&z| z > 0.0).collect())
    } else {
        let (mut obj, obj_mask) = render_layer(r, &mesh, &hi, &random_shading(rng))?;
        if rng.chance(cfg.pattern_prob) {
            let depth = r.depth(&mesh, &[hi])?.remove(0);
            surface_pattern(&mut obj, &depth.data, &hi, rng);
        }
        (obj, obj_mask)
    };
    if cfg.draw_object {
        img.paint(&obj, &obj_mask);
    }

    let occlusion = occlude(cfg, coll, r, &mut st.occluder, &mut img, &obj_mask, w);
    let out = photo_effects(cfg, &mut st.post, &img, s);
    Ok((out.to_rgb8(), occlusion))
}

/// The object under `--lighting rich`: its albedo (a third of the time in
/// greys, as many real models are), lit per pixel from its depth render,
/// and that depth (its coverage is the object's mask).
fn rich_object(
    mesh: &Mesh,
    cam: &PinholeCamera,
    r: &CpuRenderer,
    rng: &mut Rng,
) -> Result<(Img, Vec<f32>), RenderError> {
    let mut mesh = std::borrow::Cow::Borrowed(mesh);
    if rng.chance(0.35) {
        let m = mesh.to_mut();
        let v = rng.range(0.06, 0.9) as f32;
        for mat in m.materials.iter_mut() {
            let (h, s, _) = rgb_to_hsv(mat.diffuse);
            let vv = (v * rng.range(0.85, 1.15) as f32).clamp(0.03, 1.0);
            mat.diffuse = hsv_to_rgb(h, s * 0.12, vv);
        }
    }
    let albedo = Shading {
        light_dir: [0.0, 0.0, -1.0],
        diffuse: 0.0,
        ambient: 1.0,
        background: Background::Color([0, 0, 0]),
    };
    let depth = r.depth(&mesh, &[*cam])?.remove(0);
    let rgb = r.rgb(&mesh, &[*cam], &albedo)?.remove(0);
    let lit = lighting::shade(
        &Img::from_rgb8(&rgb),
        &depth.data,
        cam,
        &lighting::Lighting::random(rng),
    );
    Ok((lit, depth.data))
}

/// What lies behind the object at w×w: a background (procedural or photo),
/// clutter of other models painted over it, often out of focus.
fn backdrop(cfg: &QueryConfig, coll: &Collection, r: &CpuRenderer, rng: &mut Rng, w: usize) -> Img {
    let ss = cfg.supersample.max(1) as usize;
    // Background.
    let mut img = if !cfg.backgrounds.is_empty() && rng.chance(cfg.photo_prob) {
        let p = &cfg.backgrounds[rng.below(cfg.backgrounds.len() as u64) as usize];
        background::photo_crop(rng, p, w)
    } else {
        background::procedural(rng, w)
    };

    // Clutter: other models behind the object (painted first).
    if rng.chance(cfg.clutter_prob) && cfg.clutter_max > 0 {
        let n = 1 + rng.below(cfg.clutter_max as u64);
        for _ in 0..n {
            let k = rng.below(coll.models.len() as u64) as usize;
            let centre = [rng.range(0.0, w as f64), rng.range(0.0, w as f64)];
            let side = rng.range(0.25, 0.9) * w as f64;
            let mesh = jitter_colours(&coll.models[k].mesh, rng);
            let mut shade = random_shading(rng);
            shade.diffuse *= rng.range(0.5, 1.0) as f32;
            if let Some(c) = placed_camera(&mesh, rng, centre, side, w) {
                if let Ok((layer, mask)) = render_layer(r, &mesh, &c, &shade) {
                    img.paint(&layer, &mask);
                }
            }
        }
    }

    // Depth of field: the background is often out of focus.
    if rng.chance(0.4) {
        img = img.gaussian_blur(rng.range(0.4, 1.5) as f32 * ss as f32);
    }
    img
}

/// Maybe paints an occluder in front of the object (`obj_mask`, w×w),
/// hiding at most `max_occlusion` of it; returns the fraction hidden.
fn occlude(
    cfg: &QueryConfig,
    coll: &Collection,
    r: &CpuRenderer,
    rng: &mut Rng,
    img: &mut Img,
    obj_mask: &[bool],
    w: usize,
) -> f64 {
    let area = obj_mask.iter().filter(|&&m| m).count();
    if area == 0 || !rng.chance(cfg.occluder_prob) {
        return 0.0;
    }
    let (mut x0, mut y0, mut x1, mut y1) = (w, w, 0, 0);
    for (p, _) in obj_mask.iter().enumerate().filter(|(_, &m)| m) {
        let (x, y) = (p % w, p / w);
        x0 = x0.min(x);
        y0 = y0.min(y);
        x1 = x1.max(x + 1);
        y1 = y1.max(y + 1);
    }
    let ob = [x0 as f32, y0 as f32, x1 as f32, y1 as f32];
    let long = (x1 - x0).max(y1 - y0) as f64;
    let mut best: Option<(Img, Vec<bool>, f64)> = None;
    for attempt in 0..8 {
        let shrink = 1.0 - 0.1 * attempt as f64;
        let Some((l, mask)) = occluder(coll, r, rng, ob, long, shrink, w) else {
            continue;
        };
        let hidden = mask
            .iter()
            .zip(obj_mask)
            .filter(|(a, b)| **a && **b)
            .count();
        let frac = hidden as f64 / area as f64;
        if frac <= cfg.max_occlusion && frac > best.as_ref().map_or(-1.0, |b| b.2) {
            let good = frac >= 0.03;
            best = Some((l, mask, frac));
            if good {
                break;
            }
        }
    }
    match best {
        Some((l, mask, frac)) => {
            img.paint(&l, &mask);
            frac
        }
        None => 0.0,
    }
}

/// A candidate occluder over the object's box `ob` (longer side `long`),
/// scaled by `shrink`: a noise-filled shape or another model; `None` when
/// the model could not be placed or rendered.
fn occluder(
    coll: &Collection,
    r: &CpuRenderer,
    rng: &mut Rng,
    ob: [f32; 4],
    long: f64,
    shrink: f64,
    w: usize,
) -> Option<(Img, Vec<bool>)> {
    if rng.chance(0.6) {
        let shape = Shape::random(rng, ob, (0.25 * shrink, 0.7 * shrink));
        let col = photo_colour(rng);
        let seed = rng.next_u64();
        let cell = rng.range(0.05, 0.3) as f32 * w as f32;
        let mut l = Img::new(w, w);
        shape.fill(&mut l, |x, y| {
            let n = 0.7 + 0.6 * fractal_noise(seed, x as f32, y as f32, cell, 3);
            [col[0] * n, col[1] * n, col[2] * n]
        });
        Some((l, shape.mask(w, w)))
    } else {
        let k = rng.below(coll.models.len() as u64) as usize;
        let centre = [
            rng.range(ob[0] as f64, ob[2] as f64),
            rng.range(ob[1] as f64, ob[3] as f64),
        ];
        let side = rng.range(0.3, 0.8) * shrink * long;
        let m = jitter_colours(&coll.models[k].mesh, rng);
        let shade = random_shading(rng);
        placed_camera(&m, rng, centre, side, w).and_then(|c| render_layer(r, &m, &c, &shade).ok())
    }
}

/// Photo effects at the output size `s`: box-filtered down from `img`, then
/// low resolution, blur, tone and sensor noise at random.
fn photo_effects(cfg: &QueryConfig, rng: &mut Rng, img: &Img, s: usize) -> Img {
    let ss = cfg.supersample.max(1) as usize;
    let mut out = img.downsample(ss);
    if rng.chance(cfg.lowres_prob) {
        let factor = rng.range(1.5, 3.0);
        let small = ((s as f64 / factor).round() as usize).max(6);
        out = out
            .gaussian_blur((0.35 * factor) as f32)
            .resize(small, small)
            .resize(s, s);
    }
    if rng.chance(cfg.blur_prob) {
        out = out.gaussian_blur(rng.range(0.3, 1.0) as f32);
    }
    let gain = [
        rng.range(0.9, 1.1) as f32,
        rng.range(0.9, 1.1) as f32,
        rng.range(0.9, 1.1) as f32,
    ];
    out.tone(
        gain,
        rng.range(0.85, 1.15) as f32,
        rng.range(-0.06, 0.06) as f32,
        rng.range(0.85, 1.2) as f32,
    );
    if cfg.noise_max > 0.0 {
        let sigma = rng.range(0.0, cfg.noise_max) as f32;
        out.add_noise(sigma, rng);
    }
    // Drawn only when asked for, so sets made without it keep their bytes.
    if cfg.jpeg_prob > 0.0 && rng.chance(cfg.jpeg_prob) {
        let quality = rng.range(25.0, 95.0).round() as u32;
        out = jpeg::compress(&out, quality, true);
    }
    out
}
