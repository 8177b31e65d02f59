//! Crop framing and PNG I/O.

use crate::render_cpu_common::*;
use nalgebra::{Matrix3, Vector3};
use viewdex::camera::{GridSpec, PinholeCamera, Pose, Viewpoint};
use viewdex::render::framing::{self, Box2};
use viewdex::render::image_io;
use viewdex::render::{CpuRenderer, DepthImage, Renderer, RgbImage};

fn silhouette_box(d: &DepthImage) -> (usize, usize, usize, usize) {
    let w = d.width as usize;
    let (mut x0, mut x1, mut y0, mut y1) = (usize::MAX, 0, usize::MAX, 0);
    for (i, v) in d.data.iter().enumerate() {
        if *v > 0.0 {
            x0 = x0.min(i % w);
            x1 = x1.max(i % w);
            y0 = y0.min(i / w);
            y1 = y1.max(i / w);
        }
    }
    (x0, x1 + 1, y0, y1 + 1)
}

#[test]
fn silhouette_touches_the_margin_and_is_centred() {
    let r = CpuRenderer::default();
    let meshes = [
        marked_box(),
        sphere(0.5, [0.1, 0.0, -0.2], 24, 48),
        cube(0.5),
    ];
    let g = GridSpec::default();
    for m in &meshes {
        for &(size, margin) in &[(128u32, 0.05f64), (224, 0.1), (64, 0.0)] {
            let cams: Vec<PinholeCamera> = (0..g.len())
                .step_by(13)
                .map(|i| framing::frame_viewpoint(m, &g.viewpoint(i), size, margin).unwrap())
                .collect();
            for (c, d) in cams.iter().zip(r.depth(m, &cams).unwrap()) {
                assert_eq!(c.fx, c.fy);
                let s = size as f64;
                let (lo, hi) = (s * margin, s * (1.0 - margin));
                // Exact in continuous coordinates: the projected vertices'
                // box touches the margin on its long side and is centred.
                let (mut bx0, mut bx1, mut by0, mut by1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
                for p in &m.positions {
                    let q = c
                        .project(&Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64))
                        .unwrap();
                    bx0 = bx0.min(q[0]);
                    bx1 = bx1.max(q[0]);
                    by0 = by0.min(q[1]);
                    by1 = by1.max(q[1]);
                }
                let long = (bx1 - bx0).max(by1 - by0);
                assert!((long - (hi - lo)).abs() < 1e-6, "{long}");
                assert!(((bx0 + bx1) / 2.0 - s / 2.0).abs() < 1e-6);
                assert!(((by0 + by1) / 2.0 - s / 2.0).abs() < 1e-6);
                // The rendered silhouette (pixel centres covered) within a
                // pixel of that box, on every side.
                let (x0, x1, y0, y1) = silhouette_box(&d);
                let near = |px: usize, want: f64| (px as f64 - want).abs() <= 1.0;
                assert!(
                    near(x0, bx0) && near(x1, bx1),
                    "x {x0}..{x1} vs {bx0}..{bx1}"
                );
                assert!(
                    near(y0, by0) && near(y1, by1),
                    "y {y0}..{y1} vs {by0}..{by1}"
                );
                let rendered_long = (x1 - x0).max(y1 - y0) as f64;
                assert!((rendered_long - (hi - lo)).abs() <= 2.0);
            }
        }
    }
}

#[test]
fn detection_boxes_are_framed_by_the_same_rule() {
    // A 100×40 box at (300, 200) in a 640×480 image → a 128 crop.
    let b = Box2 {
        x0: 300.0,
        y0: 200.0,
        x1: 400.0,
        y1: 240.0,
    };
    let f = framing::fit_box(&b, 128, 0.05).unwrap();
    let tl = f.apply([300.0, 200.0]);
    let br = f.apply([400.0, 240.0]);
    assert!((tl[0] - 6.4).abs() < 1e-9 && (br[0] - 121.6).abs() < 1e-9);
    assert!(((tl[1] + br[1]) / 2.0 - 64.0).abs() < 1e-9);
    assert!(((br[1] - tl[1]) - 40.0 * f.scale).abs() < 1e-9);
    let back = f.invert(br);
    assert!((back[0] - 400.0).abs() < 1e-9 && (back[1] - 240.0).abs() < 1e-9);
    // The crop camera sees a point where the original pixel maps to.
    let cam = framing::full_pose_camera(
        Pose::new(Matrix3::identity(), Vector3::new(0.1, -0.2, 5.0)),
        600.0,
        600.0,
        320.0,
        240.0,
        640,
        480,
    );
    let crop = f.crop_camera(&cam);
    let p = Vector3::new(0.3, 0.1, 0.2);
    let a = f.apply(cam.project(&p).unwrap());
    let c = crop.project(&p).unwrap();
    assert!((a[0] - c[0]).abs() < 1e-9 && (a[1] - c[1]).abs() < 1e-9);
    assert_eq!((crop.width, crop.height), (128, 128));
    // Invalid requests are errors.
    assert!(framing::fit_box(&b, 128, 0.5).is_err());
    assert!(framing::fit_box(
        &Box2 {
            x0: 1.0,
            y0: 1.0,
            x1: 1.0,
            y1: 1.0
        },
        128,
        0.05
    )
    .is_err());
    assert!(framing::fit_box(&b, 0, 0.05).is_err());
}

#[test]
fn camera_inside_the_mesh_is_an_error() {
    let m = cube(0.5);
    let v = Viewpoint {
        azimuth: 0.0,
        elevation: 0.0,
        theta: 0.0,
        distance: 0.3,
    };
    let e = framing::frame_viewpoint(&m, &v, 64, 0.05)
        .unwrap_err()
        .to_string();
    assert!(e.contains("0.3"), "{e}");
    assert!(framing::frame_viewpoint(
        &viewdex::mesh::Mesh::default(),
        &Viewpoint { distance: 3.0, ..v },
        64,
        0.05
    )
    .is_err());
}

#[test]
fn depth_png_round_trips_at_the_documented_scale() {
    let dir = tempfile::tempdir().unwrap();
    let m = sphere(0.5, [0.0; 3], 16, 32);
    let v = Viewpoint {
        azimuth: 0.3,
        elevation: 0.2,
        theta: 0.0,
        distance: 3.0,
    };
    let c = framing::frame_viewpoint(&m, &v, 64, 0.05).unwrap();
    let d = CpuRenderer::default().depth(&m, &[c]).unwrap().remove(0);
    let p = dir.path().join("d.png");
    image_io::write_depth_png(&p, &d, image_io::DEPTH_PNG_SCALE).unwrap();
    let (back, scale) = image_io::read_depth_png(&p).unwrap();
    assert_eq!(scale, 10000.0);
    assert_eq!((back.width, back.height), (64, 64));
    for (a, b) in d.data.iter().zip(&back.data) {
        assert_eq!(*a == 0.0, *b == 0.0);
        assert!((a - b).abs() <= 0.5 / 10000.0 + 1e-6);
    }
    // A custom scale is stored and used on reading.
    image_io::write_depth_png(&p, &d, 1000.0).unwrap();
    let (back, scale) = image_io::read_depth_png(&p).unwrap();
    assert_eq!(scale, 1000.0);
    assert!(d
        .data
        .iter()
        .zip(&back.data)
        .all(|(a, b)| (a - b).abs() <= 0.5e-3 + 1e-6));
    // Deeper than 6.5535 units does not fit at the default scale.
    let deep = DepthImage {
        width: 1,
        height: 1,
        data: vec![7.0],
    };
    let e = image_io::write_depth_png(&p, &deep, 10000.0)
        .unwrap_err()
        .to_string();
    assert!(e.contains("d.png") && e.contains("6.5535"), "{e}");
    // Reading garbage names the file.
    std::fs::write(&p, b"not a png").unwrap();
    assert!(image_io::read_depth_png(&p)
        .unwrap_err()
        .to_string()
        .contains("d.png"));
}

#[test]
fn rgb_png_and_contact_sheet() {
    let dir = tempfile::tempdir().unwrap();
    let tile = |v: u8| RgbImage {
        width: 3,
        height: 2,
        data: vec![v; 18],
    };
    let tiles = [tile(10), tile(20), tile(30)];
    let refs: Vec<&[u8]> = tiles.iter().map(|t| t.data.as_slice()).collect();
    let (w, h, px) = image_io::contact_sheet(&refs, 3, 2, 3, 2, 1, 255u8);
    assert_eq!((w, h), (7, 5));
    let at = |x: usize, y: usize| px[3 * (y * w + x)];
    assert_eq!(
        (at(0, 0), at(3, 0), at(4, 1), at(0, 3), at(4, 3), at(0, 2)),
        (10, 255, 20, 30, 255, 255)
    );
    let sheet = RgbImage {
        width: w as u32,
        height: h as u32,
        data: px,
    };
    let p = dir.path().join("s.png");
    image_io::write_rgb_png(&p, &sheet).unwrap();
    assert_eq!(image_io::read_rgb_png(&p).unwrap(), sheet);
    // Gray PNGs read back as RGB.
    image_io::write_gray_png(&p, 2, 1, &[0, 200]).unwrap();
    assert_eq!(
        image_io::read_rgb_png(&p).unwrap().data,
        vec![0, 0, 0, 200, 200, 200]
    );
    // Depth visualisation: near white, far dark, background black.
    let d = DepthImage {
        width: 3,
        height: 1,
        data: vec![2.0, 0.0, 3.0],
    };
    assert_eq!(image_io::depth_vis(&d), vec![255, 0, 48]);
}
