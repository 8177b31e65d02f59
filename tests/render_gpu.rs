//! The wgpu renderer against analytic scenes (exact coverage, ray-cast depth).
//!
//! Without an adapter every test prints SKIP and passes, unless
//! `VIEWDEX_REQUIRE_GPU=1` (CI with lavapipe installed) makes it fail.

use std::sync::{Arc, OnceLock};

use nalgebra::{Matrix3, Vector3};
use viewdex::camera::{PinholeCamera, Pose};
use viewdex::mesh::{Material, Mesh, Texture};
use viewdex::render::gpu::{GpuOptions, GpuRenderer};
use viewdex::render::select::{probe_mesh, select_renderer_explained, RendererChoice};
use viewdex::render::{Background, RenderError, Renderer, RgbImage, Shading};

fn make(options: GpuOptions) -> Option<GpuRenderer> {
    crate::quiet_device_select();
    match GpuRenderer::new(options) {
        Ok(r) => {
            eprintln!("adapter: {}", r.adapter_info());
            Some(r)
        }
        Err(RenderError::NoAdapter) => {
            if std::env::var("VIEWDEX_REQUIRE_GPU").as_deref() == Ok("1") {
                panic!("VIEWDEX_REQUIRE_GPU=1 but wgpu found no adapter");
            }
            eprintln!("SKIP: no GPU adapter (set VIEWDEX_REQUIRE_GPU=1 to fail instead)");
            None
        }
        Err(e) => panic!("GPU renderer failed to start: {e}"),
    }
}

/// One shared renderer per configuration (device creation is the slow part).
fn gpu() -> Option<&'static GpuRenderer> {
    static R: OnceLock<Option<GpuRenderer>> = OnceLock::new();
    R.get_or_init(|| make(GpuOptions::default())).as_ref()
}

fn gpu_culling() -> Option<&'static GpuRenderer> {
    static R: OnceLock<Option<GpuRenderer>> = OnceLock::new();
    R.get_or_init(|| {
        make(GpuOptions {
            cull_back_faces: true,
            ..Default::default()
        })
    })
    .as_ref()
}

/// A small atlas limit so that many cameras need several atlases.
fn gpu_small_atlas() -> Option<&'static GpuRenderer> {
    static R: OnceLock<Option<GpuRenderer>> = OnceLock::new();
    R.get_or_init(|| {
        make(GpuOptions {
            max_atlas_dim: 512,
            ..Default::default()
        })
    })
    .as_ref()
}

/// Camera frame = object frame.
fn camera(w: u32, h: u32, fx: f64, fy: f64, cx: f64, cy: f64) -> PinholeCamera {
    PinholeCamera {
        pose: Pose::new(Matrix3::identity(), Vector3::zeros()),
        fx,
        fy,
        cx,
        cy,
        width: w,
        height: h,
    }
}

/// A camera at `eye` looking at `target` with +Z up (OpenCV axes).
fn look_at(eye: Vector3<f64>, target: Vector3<f64>, w: u32, h: u32, f: f64) -> PinholeCamera {
    let fwd = (target - eye).normalize();
    let right = fwd.cross(&Vector3::z()).normalize();
    let down = fwd.cross(&right);
    let r = Matrix3::from_rows(&[right.transpose(), down.transpose(), fwd.transpose()]);
    PinholeCamera {
        pose: Pose::new(r, -(r * eye)),
        fx: f,
        fy: f,
        cx: w as f64 / 2.0,
        cy: h as f64 / 2.0,
        width: w,
        height: h,
    }
}

/// The camera-frame rectangle x∈[x0,x1], y∈[y0,y1] at depth z (or on a plane
/// z(x, y) given by `zf`), facing the camera (CCW seen from it).
fn quad(x0: f32, x1: f32, y0: f32, y1: f32, zf: impl Fn(f32, f32) -> f32) -> Mesh {
    let p = |x: f32, y: f32| [x, y, zf(x, y)];
    Mesh::from_triangles(
        vec![p(x0, y0), p(x0, y1), p(x1, y0), p(x1, y1)],
        vec![[0, 1, 2], [2, 1, 3]],
    )
}

/// The pixel rectangle u∈[u0,u1), v∈[v0,v1) at depth z, as a camera-frame quad.
fn pixel_quad(c: &PinholeCamera, u0: f64, u1: f64, v0: f64, v1: f64, z: f64) -> Mesh {
    let x = |u: f64| ((u - c.cx) * z / c.fx) as f32;
    let y = |v: f64| ((v - c.cy) * z / c.fy) as f32;
    quad(x(u0), x(u1), y(v0), y(v1), |_, _| z as f32)
}

/// An axis-aligned box, triangles CCW seen from outside.
fn boxed(min: [f32; 3], max: [f32; 3]) -> Mesh {
    let mut positions = Vec::new();
    for i in 0..8 {
        positions.push([
            if i & 1 == 0 { min[0] } else { max[0] },
            if i & 2 == 0 { min[1] } else { max[1] },
            if i & 4 == 0 { min[2] } else { max[2] },
        ]);
    }
    // Each face as a quad a b c d, CCW seen from outside.
    let faces = [
        [0, 2, 3, 1], // z = min, normal −z
        [4, 5, 7, 6], // z = max, +z
        [0, 1, 5, 4], // y = min, −y
        [2, 6, 7, 3], // y = max, +y
        [0, 4, 6, 2], // x = min, −x
        [1, 3, 7, 5], // x = max, +x
    ];
    let mut triangles = Vec::new();
    for [a, b, c, d] in faces {
        triangles.push([a, b, c]);
        triangles.push([a, c, d]);
    }
    let m = Mesh::from_triangles(positions, triangles);
    // The winding the tests rely on: every face normal points away from the centre.
    let centre = Vector3::from([0, 1, 2].map(|k| 0.5 * (min[k] + max[k]) as f64));
    for t in &m.triangles {
        let [a, b, c] = t.map(|i| Vector3::from(m.positions[i as usize]).cast::<f64>());
        let n = (b - a).cross(&(c - a));
        assert!(n.dot(&((a + b + c) / 3.0 - centre)) > 0.0, "box winding");
    }
    m
}

/// Ray-cast depth of a box at pixel position (u, v).
fn box_depth_at(c: &PinholeCamera, min: [f32; 3], max: [f32; 3], u: f64, v: f64) -> Option<f64> {
    let d_cam = Vector3::new((u - c.cx) / c.fx, (v - c.cy) / c.fy, 1.0);
    let rt = c.pose.rotation.transpose();
    let origin = -(rt * c.pose.translation);
    let d = rt * d_cam;
    let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
    for k in 0..3 {
        let (lo, hi) = (min[k] as f64, max[k] as f64);
        if d[k].abs() < 1e-15 {
            if origin[k] < lo || origin[k] > hi {
                return None;
            }
            continue;
        }
        let (a, b) = ((lo - origin[k]) / d[k], (hi - origin[k]) / d[k]);
        t0 = t0.max(a.min(b));
        t1 = t1.min(a.max(b));
    }
    // d_cam has z = 1, so the ray parameter is the camera z.
    (t0 <= t1).then_some(t0)
}

/// Compares a render with ray-cast depth. Rasterizers snap vertices to a
/// sub-pixel grid (1/256 px in lavapipe), so the truth is sampled at the
/// pixel centre and 1/64 px around it: coverage must be exact where all
/// samples agree, depth within `tol` plus the depth change over those 1/64 px
/// (large on grazing faces).
fn check_box(c: &PinholeCamera, min: [f32; 3], max: [f32; 3], data: &[f32], tol: f64, what: &str) {
    let e = 1.0 / 64.0;
    let offsets = [
        (e, 0.0),
        (-e, 0.0),
        (0.0, e),
        (0.0, -e),
        (e, e),
        (-e, -e),
        (e, -e),
        (-e, e),
    ];
    let mut hits = 0;
    for j in 0..c.height {
        for i in 0..c.width {
            let got = data[(j * c.width + i) as usize] as f64;
            let (u, v) = (i as f64 + 0.5, j as f64 + 0.5);
            let centre = box_depth_at(c, min, max, u, v);
            let around: Vec<Option<f64>> = offsets
                .iter()
                .map(|&(du, dv)| box_depth_at(c, min, max, u + du, v + dv))
                .collect();
            match centre {
                Some(want) if around.iter().all(Option::is_some) => {
                    let slope = around
                        .iter()
                        .map(|z| (z.unwrap() - want).abs())
                        .fold(0.0, f64::max);
                    assert!(
                        (got - want).abs() < tol + slope,
                        "{what}: pixel ({i},{j}) depth {got} want {want}"
                    );
                    hits += 1;
                }
                None if around.iter().all(Option::is_none) => {
                    assert_eq!(got, 0.0, "{what}: pixel ({i},{j}) should be background")
                }
                _ => {}
            }
        }
    }
    assert!(hits > 0, "{what}: the box is not in view");
}

#[test]
fn square_facing_camera_covers_exact_pixels_at_exact_depth() {
    let Some(r) = gpu() else { return };
    // Non-square image, off-centre principal point, fx ≠ fy.
    let c = camera(40, 24, 37.0, 41.0, 17.3, 9.6);
    for (u0, u1, v0, v1, cols, rows) in [
        (10.0, 20.0, 5.0, 15.0, 10..20, 5..15),
        // Edges off the integers: centres 10.5 and 19.5 are outside.
        (10.6, 19.4, 3.2, 21.7, 11..19, 3..22),
    ] {
        let z = 2.5;
        let m = pixel_quad(&c, u0, u1, v0, v1, z);
        let img = &r.depth(&m, &[c]).unwrap()[0];
        assert_eq!((img.width, img.height, img.data.len()), (40, 24, 960));
        for j in 0..24u32 {
            for i in 0..40u32 {
                let d = img.data[(j * 40 + i) as usize];
                if cols.contains(&i) && rows.contains(&j) {
                    assert!((d as f64 - z).abs() < 1e-5, "({i},{j}) depth {d}");
                } else {
                    assert_eq!(d, 0.0, "({i},{j}) should be background for u∈[{u0},{u1})");
                }
            }
        }
    }
}

#[test]
fn tilted_plane_depth_is_perspective_correct() {
    let Some(r) = gpu() else { return };
    let c = camera(48, 32, 30.0, 30.0, 24.0, 16.0);
    let (a, b, z0) = (0.35f64, -0.25f64, 2.0f64);
    let m = quad(-3.0, 3.0, -3.0, 3.0, |x, y| {
        (z0 + a * x as f64 + b * y as f64) as f32
    });
    let img = &r.depth(&m, &[c]).unwrap()[0];
    for j in 0..32u32 {
        for i in 0..48u32 {
            let dx = (i as f64 + 0.5 - c.cx) / c.fx;
            let dy = (j as f64 + 0.5 - c.cy) / c.fy;
            // z = z0 + a·z·dx + b·z·dy on the ray (dx z, dy z, z).
            let want = z0 / (1.0 - a * dx - b * dy);
            let got = img.data[(j * 48 + i) as usize] as f64;
            assert!(
                (got - want).abs() < 1e-4,
                "({i},{j}) depth {got} want {want}"
            );
        }
    }
}

#[test]
fn box_seen_from_corners_matches_ray_casting() {
    let Some(r) = gpu() else { return };
    let (min, max) = ([-0.5, -0.5, -0.5], [0.5, 0.5, 0.5]);
    let m = boxed(min, max);
    let cams: Vec<_> = [
        Vector3::new(1.5, -1.5, 1.5),
        Vector3::new(-1.2, -1.7, 0.9),
        Vector3::new(1.1, 1.4, -1.3),
    ]
    .into_iter()
    .map(|e| look_at(e, Vector3::zeros(), 64, 48, 55.0))
    .collect();
    let imgs = r.depth(&m, &cams).unwrap();
    for (k, (c, img)) in cams.iter().zip(&imgs).enumerate() {
        check_box(c, min, max, &img.data, 1e-4, &format!("camera {k}"));
    }
}

#[test]
fn culling_changes_nothing_for_closed_meshes_but_drops_back_faces() {
    let (Some(plain), Some(cull)) = (gpu(), gpu_culling()) else {
        return;
    };
    let cams: Vec<_> = (0..6)
        .map(|k| {
            let a = k as f64;
            look_at(
                Vector3::new(2.0 * a.cos(), 2.0 * a.sin(), 0.8 - 0.3 * a),
                Vector3::zeros(),
                64,
                64,
                70.0,
            )
        })
        .collect();
    for m in [boxed([-0.4, -0.3, -0.5], [0.4, 0.3, 0.5]), probe_mesh(2000)] {
        let a = plain.depth(&m, &cams).unwrap();
        let b = cull.depth(&m, &cams).unwrap();
        assert_eq!(a, b);
        assert!(a.iter().all(|i| i.data.iter().any(|&d| d > 0.0)));
    }
    // A lone quad seen from behind: drawn without culling, dropped with it.
    let c = camera(16, 16, 20.0, 20.0, 8.0, 8.0);
    let mut back = pixel_quad(&c, 2.0, 14.0, 2.0, 14.0, 1.5);
    for t in &mut back.triangles {
        t.swap(1, 2);
    }
    let drawn = plain.depth(&back, &[c]).unwrap();
    let culled = cull.depth(&back, &[c]).unwrap();
    assert_eq!(drawn[0].data.iter().filter(|&&d| d > 0.0).count(), 144);
    assert!(culled[0].data.iter().all(|&d| d == 0.0));
    // …and the front-facing one survives culling.
    let front = pixel_quad(&c, 2.0, 14.0, 2.0, 14.0, 1.5);
    let kept = cull.depth(&front, &[c]).unwrap();
    assert_eq!(kept[0].data.iter().filter(|&&d| d > 0.0).count(), 144);
}

/// 324 cameras on the paper's pose grid spacing, each image checked.
fn many_views(r: &GpuRenderer) {
    let (min, max) = ([-0.15, -0.35, -0.5], [0.25, 0.3, 0.45]);
    let m = boxed(min, max);
    let cams: Vec<_> = (0..324)
        .map(|k| {
            let az = (k % 36) as f64 * 10f64.to_radians();
            let el = ((k / 36) as f64 * 10.0 - 40.0).to_radians();
            let eye = Vector3::new(el.cos() * az.sin(), -el.cos() * az.cos(), el.sin()) * 2.2;
            // Vary the principal point too, so a swapped tile cannot pass.
            let mut c = look_at(eye, Vector3::new(0.02, -0.01, 0.03), 48, 40, 50.0);
            c.cx += (k % 7) as f64 - 3.0;
            c
        })
        .collect();
    let imgs = r.depth(&m, &cams).unwrap();
    assert_eq!(imgs.len(), 324);
    for (k, (c, img)) in cams.iter().zip(&imgs).enumerate() {
        assert_eq!((img.width, img.height), (48, 40));
        check_box(c, min, max, &img.data, 1e-4, &format!("view {k}"));
    }
}

#[test]
fn many_cameras_in_one_atlas_are_each_correct() {
    let Some(r) = gpu() else { return };
    many_views(r);
}

#[test]
fn many_cameras_over_several_atlases_are_each_correct() {
    let Some(r) = gpu_small_atlas() else { return };
    many_views(r);
}

#[test]
fn cameras_of_different_sizes_in_one_call() {
    let Some(r) = gpu() else { return };
    let (min, max) = ([-0.5, -0.4, -0.3], [0.5, 0.4, 0.3]);
    let m = boxed(min, max);
    let sizes = [(32, 32), (80, 20), (17, 61), (64, 48)];
    let cams: Vec<_> = sizes
        .iter()
        .enumerate()
        .map(|(k, &(w, h))| {
            let a = 0.7 + k as f64;
            look_at(
                Vector3::new(2.0 * a.sin(), -2.0 * a.cos(), 1.0),
                Vector3::zeros(),
                w,
                h,
                30.0,
            )
        })
        .collect();
    let imgs = r.depth(&m, &cams).unwrap();
    for (k, (c, img)) in cams.iter().zip(&imgs).enumerate() {
        assert_eq!((img.width, img.height), (c.width, c.height));
        check_box(c, min, max, &img.data, 1e-4, &format!("camera {k}"));
    }
}

#[test]
fn nothing_in_front_and_empty_meshes_give_background() {
    let Some(r) = gpu() else { return };
    let c = camera(16, 8, 10.0, 10.0, 8.0, 4.0);
    let behind = quad(-1.0, 1.0, -1.0, 1.0, |_, _| -2.0);
    let empty = Mesh::default();
    for m in [&behind, &empty] {
        let img = &r.depth(m, &[c, c]).unwrap()[1];
        assert_eq!(img.data, vec![0.0; 128]);
    }
    assert!(r.depth(&behind, &[]).unwrap().is_empty());
}

#[test]
fn bad_input_is_an_error_not_a_panic() {
    let Some(r) = gpu() else { return };
    let c = camera(16, 16, 10.0, 10.0, 8.0, 8.0);
    let mut m = quad(-1.0, 1.0, -1.0, 1.0, |_, _| 2.0);
    m.triangles.push([0, 1, 9]);
    assert!(matches!(r.depth(&m, &[c]), Err(RenderError::Invalid(_))));
    let mut nan = quad(-1.0, 1.0, -1.0, 1.0, |_, _| 2.0);
    nan.positions[0][2] = f32::NAN;
    assert!(matches!(r.depth(&nan, &[c]), Err(RenderError::Invalid(_))));
    let ok = quad(-1.0, 1.0, -1.0, 1.0, |_, _| 2.0);
    let mut zero = c;
    zero.width = 0;
    assert!(matches!(
        r.depth(&ok, &[c, zero]),
        Err(RenderError::Invalid(_))
    ));
    let mut huge = c;
    huge.width = 1 << 20;
    assert!(matches!(
        r.depth(&ok, &[huge]),
        Err(RenderError::Invalid(_))
    ));
    let bad_bg = Shading {
        background: Background::Image(RgbImage {
            width: 4,
            height: 4,
            data: vec![0; 5],
        }),
        ..Default::default()
    };
    assert!(matches!(
        r.rgb(&ok, &[c], &bad_bg),
        Err(RenderError::Invalid(_))
    ));
}

fn px(img: &RgbImage, i: u32, j: u32) -> [u8; 3] {
    let o = ((j * img.width + i) * 3) as usize;
    [img.data[o], img.data[o + 1], img.data[o + 2]]
}

/// Linear [0,1] → sRGB [0,1] (the renderers shade in linear light and write sRGB).
fn srgb(x: f64) -> f64 {
    if x <= 0.0031308 {
        12.92 * x
    } else {
        1.055 * x.powf(1.0 / 2.4) - 0.055
    }
}

fn close(a: [u8; 3], b: [f64; 3]) -> bool {
    a.iter()
        .zip(b)
        .all(|(&x, y)| (x as f64 - y * 255.0).abs() <= 1.0)
}

#[test]
fn rgb_lambert_lit_unlit_and_background() {
    let Some(r) = gpu() else { return };
    let c = camera(32, 32, 40.0, 40.0, 16.0, 16.0);
    let mut m = pixel_quad(&c, 8.0, 24.0, 8.0, 24.0, 2.0);
    m.materials = vec![Material {
        name: "m".into(),
        diffuse: [0.5, 0.25, 1.0],
        texture: None,
    }];
    m.material_ids = vec![0, 0];
    let lit = Shading {
        light_dir: [0.0, 0.0, -3.0], // towards the camera: head-on
        diffuse: 0.6,
        ambient: 0.2,
        background: Background::Color([10, 200, 30]),
    };
    let unlit = Shading {
        light_dir: [0.0, 0.0, 1.0], // behind the face: ambient only
        ..lit.clone()
    };
    let grazing = Shading {
        light_dir: [3f32.sqrt(), 0.0, -1.0], // 60° from the normal
        ..lit.clone()
    };
    let imgs: Vec<RgbImage> = [&lit, &unlit, &grazing]
        .iter()
        .map(|s| r.rgb(&m, &[c], s).unwrap().remove(0))
        .collect();
    let d = [0.5, 0.25, 1.0];
    for (img, k) in imgs.iter().zip([0.8, 0.2, 0.5]) {
        let want = d.map(|x| srgb(x * k));
        for j in 0..32 {
            for i in 0..32 {
                let inside = (8..24).contains(&i) && (8..24).contains(&j);
                let p = px(img, i, j);
                if inside {
                    assert!(close(p, want), "({i},{j}) {p:?} want {want:?}·255");
                } else {
                    assert_eq!(p, [10, 200, 30], "({i},{j}) background");
                }
            }
        }
    }
    // The lit face is brighter than the unlit one.
    assert!(px(&imgs[0], 16, 16)[0] > px(&imgs[1], 16, 16)[0]);
    // Two-sided: the same quad wound the other way shades the same.
    let mut flipped = m.clone();
    for t in &mut flipped.triangles {
        t.swap(1, 2);
    }
    let f = r.rgb(&flipped, &[c], &lit).unwrap().remove(0);
    assert!(close(px(&f, 16, 16), d.map(|x| srgb(x * 0.8))));
}

#[test]
fn rgb_background_image_and_texture() {
    let Some(r) = gpu() else { return };
    let c = camera(32, 32, 40.0, 40.0, 16.0, 16.0);
    let mut m = pixel_quad(&c, 8.0, 24.0, 8.0, 24.0, 2.0);
    // Vertices: (x0,y0) top-left, (x0,y1) bottom-left, (x1,y0), (x1,y1).
    // OBJ uv: v = 0 at the bottom.
    m.uvs = vec![[0.0, 1.0], [0.0, 0.0], [1.0, 1.0], [1.0, 0.0]];
    let tex = Texture {
        width: 2,
        height: 2,
        // Top row red, green; bottom row blue, white.
        rgb: vec![255, 0, 0, 0, 255, 0, 0, 0, 255, 255, 255, 255],
    };
    m.materials = vec![Material {
        name: "t".into(),
        // White diffuse: the texel passes through (diffuse × texel × light).
        diffuse: [1.0, 1.0, 1.0],
        texture: Some(Arc::new(tex.clone())),
    }];
    m.material_ids = vec![0, 0];
    let bg = RgbImage {
        width: 2,
        height: 2,
        data: vec![1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12],
    };
    let s = Shading {
        light_dir: [0.0, 0.0, -1.0],
        diffuse: 0.0,
        ambient: 1.0,
        background: Background::Image(bg),
    };
    let img = r.rgb(&m, &[c], &s).unwrap().remove(0);
    for j in 0..32u32 {
        for i in 0..32u32 {
            let p = px(&img, i, j);
            if (8..24).contains(&i) && (8..24).contains(&j) {
                let u = (i as f32 + 0.5 - 8.0) / 16.0;
                let v = 1.0 - (j as f32 + 0.5 - 8.0) / 16.0;
                assert_eq!(p, tex.sample(u, v), "texel at ({i},{j})");
            } else {
                let q = ((j / 16) * 2 + i / 16) as u8 * 3;
                assert_eq!(p, [q + 1, q + 2, q + 3], "background at ({i},{j})");
            }
        }
    }
}

#[test]
fn rgb_and_depth_agree_on_coverage() {
    let Some(r) = gpu() else { return };
    let m = boxed([-0.5, -0.3, -0.4], [0.5, 0.3, 0.4]);
    let cams: Vec<_> = (0..5)
        .map(|k| {
            let a = 0.4 + k as f64;
            look_at(
                Vector3::new(2.0 * a.sin(), -2.0 * a.cos(), 0.7),
                Vector3::zeros(),
                40,
                40,
                35.0,
            )
        })
        .collect();
    let s = Shading {
        background: Background::Color([0, 0, 0]),
        ambient: 0.5,
        ..Default::default()
    };
    let depth = r.depth(&m, &cams).unwrap();
    let rgb = r.rgb(&m, &cams, &s).unwrap();
    for (d, c) in depth.iter().zip(&rgb) {
        for k in 0..d.data.len() {
            let lit = c.data[3 * k..3 * k + 3].iter().any(|&x| x > 0);
            assert_eq!(d.data[k] > 0.0, lit, "pixel {k}");
        }
    }
}

#[test]
fn selection_without_adapter() {
    let none = || GpuOptions {
        backends: Some(wgpu::Backends::empty()),
        ..Default::default()
    };
    let err = select_renderer_explained(RendererChoice::Gpu, none(), || unreachable!())
        .err()
        .expect("gpu without adapter must fail");
    assert!(matches!(err, RenderError::NoAdapter));
    assert!(err.to_string().contains("no GPU adapter"));
    // auto falls back to the CPU constructor (here one that reports itself).
    let mut called = false;
    let res = select_renderer_explained(RendererChoice::Auto, none(), || {
        called = true;
        Err(RenderError::Invalid(
            "cpu renderer not linked in this test".into(),
        ))
    });
    assert!(called);
    assert!(matches!(res, Err(RenderError::Invalid(_))));
}

#[test]
fn auto_selection_benchmarks_a_software_adapter() {
    let Some(probe) = gpu() else { return };
    let sel = select_renderer_explained(RendererChoice::Auto, GpuOptions::default(), || {
        // A second real renderer stands in as the competitor.
        Ok(Box::new(GpuRenderer::new(GpuOptions {
            cull_back_faces: true,
            ..Default::default()
        })?))
    })
    .unwrap();
    if probe.adapter_info().kind.is_hardware() {
        assert!(sel.reason.contains("hardware GPU"), "{}", sel.reason);
    } else {
        assert!(sel.reason.contains("views/s"), "{}", sel.reason);
    }
    let c = camera(8, 8, 8.0, 8.0, 4.0, 4.0);
    let m = quad(-1.0, 1.0, -1.0, 1.0, |_, _| 2.0);
    assert_eq!(sel.renderer.depth(&m, &[c]).unwrap()[0].data, vec![2.0; 64]);
}

#[test]
fn repeated_and_concurrent_calls_do_not_mix_results() {
    let Some(r) = gpu() else { return };
    let c = camera(24, 20, 30.0, 30.0, 12.0, 10.0);
    let cams = vec![c; 9];
    // Same sizes each call, so render targets are reused between calls.
    let left = pixel_quad(&c, 0.0, 12.0, 0.0, 20.0, 1.5);
    let right = pixel_quad(&c, 12.0, 24.0, 0.0, 20.0, 3.0);
    let check = |imgs: &[viewdex::render::DepthImage], lo: u32, z: f32| {
        for img in imgs {
            for (k, &d) in img.data.iter().enumerate() {
                let i = k as u32 % 24;
                let want = if (lo..lo + 12).contains(&i) { z } else { 0.0 };
                assert!((d - want).abs() < 1e-5, "pixel {k}: {d} want {want}");
            }
        }
    };
    check(&r.depth(&left, &cams).unwrap(), 0, 1.5);
    check(&r.depth(&right, &cams).unwrap(), 12, 3.0);
    std::thread::scope(|s| {
        for t in 0..4 {
            let (left, right, cams) = (&left, &right, &cams);
            s.spawn(move || {
                for k in 0..5 {
                    if (t + k) % 2 == 0 {
                        check(&r.depth(left, cams).unwrap(), 0, 1.5);
                    } else {
                        check(&r.depth(right, cams).unwrap(), 12, 3.0);
                    }
                }
            });
        }
    });
}

/// `tools/gpu-check.sh` runs on a machine without a hardware GPU: it names
/// the adapter it found (or none) and exits 0 with "no GPU".
#[test]
fn gpu_check_script_says_no_gpu_here_and_exits_0() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let o = std::process::Command::new("bash")
        .arg(root.join("tools/gpu-check.sh"))
        .arg(env!("CARGO_BIN_EXE_viewdex"))
        .env_remove("GPU_CHECK_SOFTWARE")
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{out}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let hardware = out.contains("wgpu adapter:") && !out.contains("no GPU");
    if hardware {
        // A machine with a real GPU: the measurements ran.
        assert!(out.contains("views/s"), "{out}");
    } else {
        assert!(out.contains("no GPU"), "{out}");
    }
}
