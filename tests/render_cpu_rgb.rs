//! RGB shading, textures and backgrounds of the CPU renderer.

use std::sync::Arc;

use crate::render_cpu_common::*;
use nalgebra::{Matrix3, Vector3};
use viewdex::camera::{PinholeCamera, Pose};
use viewdex::mesh::{Material, Mesh, Texture};
use viewdex::render::{Background, CpuRenderer, Renderer, RgbImage, Shading};

fn cam(size: u32, f: f64) -> PinholeCamera {
    PinholeCamera {
        pose: Pose::new(Matrix3::identity(), Vector3::zeros()),
        fx: f,
        fy: f,
        cx: size as f64 / 2.0,
        cy: size as f64 / 2.0,
        width: size,
        height: size,
    }
}

fn px(img: &RgbImage, x: usize, y: usize) -> [u8; 3] {
    let i = 3 * (y * img.width as usize + x);
    [img.data[i], img.data[i + 1], img.data[i + 2]]
}

fn srgb(x: f32) -> u8 {
    let s = if x <= 0.0031308 {
        12.92 * x
    } else {
        1.055 * x.powf(1.0 / 2.4) - 0.055
    };
    (s.clamp(0.0, 1.0) * 255.0 + 0.5) as u8
}

#[test]
fn face_towards_the_light_is_brighter() {
    // Left: a quad facing the camera; right: one turned 60° about y.
    let (c, s) = (60f32.to_radians().cos(), 60f32.to_radians().sin());
    let mut m = Mesh::from_triangles(
        vec![
            [-0.6, -0.2, 2.0],
            [-0.6, 0.2, 2.0],
            [-0.2, 0.2, 2.0],
            [-0.2, -0.2, 2.0],
            [0.2, -0.2, 2.0],
            [0.2, 0.2, 2.0],
            [0.2 + 0.4 * c, 0.2, 2.0 + 0.4 * s],
            [0.2 + 0.4 * c, -0.2, 2.0 + 0.4 * s],
        ],
        vec![[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]],
    );
    m.materials = vec![Material {
        name: "grey".into(),
        diffuse: [0.8, 0.8, 0.8],
        texture: None,
    }];
    m.material_ids = vec![0; 4];
    let shading = Shading {
        light_dir: [0.0, 0.0, -1.0], // towards the camera
        diffuse: 0.6,
        ambient: 0.2,
        background: Background::Color([0, 0, 0]),
    };
    let img = CpuRenderer::default()
        .rgb(&m, &[cam(128, 100.0)], &shading)
        .unwrap()
        .remove(0);
    let lit = px(&img, 64 - 25, 64);
    let turned = px(&img, 64 + 14, 64);
    assert_eq!(lit, [srgb(0.8 * (0.2 + 0.6)); 3]);
    assert_eq!(turned, [srgb(0.8 * (0.2 + 0.6 * 0.5)); 3]);
    assert!(lit[0] > turned[0]);
    assert_eq!(px(&img, 2, 2), [0, 0, 0]);
    // The light behind the quads: ambient only.
    let dark = Shading {
        light_dir: [0.0, 0.0, 1.0],
        ..shading
    };
    let img = CpuRenderer::default()
        .rgb(&m, &[cam(128, 100.0)], &dark)
        .unwrap()
        .remove(0);
    assert_eq!(px(&img, 64 - 25, 64), [srgb(0.8 * 0.2); 3]);
}

#[test]
fn materials_colour_the_faces_and_the_corner_view_shows_three() {
    let m = coloured_cube(0.5);
    let v = viewdex::camera::Viewpoint {
        azimuth: 0.7,
        elevation: 0.5,
        theta: 0.0,
        distance: 4.0,
    };
    let c = viewdex::render::framing::frame_viewpoint(&m, &v, 96, 0.05).unwrap();
    let shading = Shading {
        light_dir: [0.0, 0.0, -1.0],
        diffuse: 0.0,
        ambient: 1.0,
        background: Background::Color([7, 7, 7]),
    };
    let img = CpuRenderer::default()
        .rgb(&m, &[c], &shading)
        .unwrap()
        .remove(0);
    let mut seen = std::collections::BTreeSet::new();
    for p in img.data.chunks_exact(3) {
        seen.insert([p[0], p[1], p[2]]);
    }
    // +X red, −Y yellow, +Z magenta, and the background.
    let want: std::collections::BTreeSet<[u8; 3]> =
        [[255, 0, 0], [255, 255, 0], [255, 0, 255], [7, 7, 7]]
            .into_iter()
            .collect();
    assert_eq!(seen, want);
}

#[test]
fn background_image_shows_through() {
    let (bw, bh) = (16u32, 8u32);
    let mut data = vec![];
    for y in 0..bh {
        for x in 0..bw {
            data.extend_from_slice(&[(x * 16) as u8, (y * 32) as u8, 99]);
        }
    }
    let bg = RgbImage {
        width: bw,
        height: bh,
        data,
    };
    let shading = Shading {
        background: Background::Image(bg.clone()),
        ..Shading::default()
    };
    let m = cube(0.2);
    let mut c = cam(64, 60.0);
    c.pose.translation = Vector3::new(0.0, 0.0, 3.0);
    let img = CpuRenderer::default()
        .rgb(&m, &[c], &shading)
        .unwrap()
        .remove(0);
    for y in 0..64usize {
        for x in 0..64usize {
            let inside = (28..36).contains(&x) && (28..36).contains(&y);
            if !inside && !(26..38).contains(&x) {
                let b = px(&bg, x * 16 / 64, y * 8 / 64);
                assert_eq!(px(&img, x, y), b, "({x},{y})");
            }
        }
    }
    assert_ne!(px(&img, 32, 32)[2], 99);
    let bad = Shading {
        background: Background::Image(RgbImage {
            width: 4,
            height: 4,
            data: vec![0; 5],
        }),
        ..Shading::default()
    };
    assert!(CpuRenderer::default().rgb(&m, &[c], &bad).is_err());
}

#[test]
fn texture_uv_is_perspective_correct() {
    // A strongly tilted quad with a 2×1 texture: left texel black, right white.
    // The colour boundary (u = 0.5) must sit at the projection of the quad's
    // 3-D midpoint, not at the screen-space midpoint of its edges.
    let tex = Texture {
        width: 2,
        height: 1,
        rgb: vec![0, 0, 0, 255, 255, 255],
    };
    let (x0, z0, x1, z1) = (-0.5f32, 1.5f32, 0.5f32, 4.5f32);
    let mut m = Mesh::from_triangles(
        vec![[x0, -0.3, z0], [x0, 0.3, z0], [x1, 0.3, z1], [x1, -0.3, z1]],
        vec![[0, 1, 2], [0, 2, 3]],
    );
    m.uvs = vec![[0.0, 0.0], [0.0, 1.0], [1.0, 1.0], [1.0, 0.0]];
    m.materials = vec![Material {
        name: "t".into(),
        diffuse: [1.0; 3],
        texture: Some(Arc::new(tex)),
    }];
    m.material_ids = vec![0, 0];
    let shading = Shading {
        light_dir: [0.0, 0.0, -1.0],
        diffuse: 0.0,
        ambient: 1.0,
        background: Background::Color([128, 0, 0]),
    };
    let c = cam(256, 200.0);
    let img = CpuRenderer {
        cull_backfaces: false,
        ..Default::default()
    }
    .rgb(&m, &[c], &shading)
    .unwrap()
    .remove(0);
    let row = 128;
    let mut boundary = None;
    for x in 1..256 {
        if px(&img, x - 1, row) == [0, 0, 0] && px(&img, x, row) == [255, 255, 255] {
            boundary = Some(x);
        }
    }
    let project = |x: f32, z: f32| 200.0 * x / z + 128.0;
    let mid3 = project(0.5 * (x0 + x1), 0.5 * (z0 + z1));
    let mid2 = 0.5 * (project(x0, z0) + project(x1, z1));
    let b = boundary.expect("no black→white boundary") as f32;
    assert!(
        (b - mid3).abs() <= 1.0,
        "boundary {b}, 3-D midpoint {mid3}, screen midpoint {mid2}"
    );
    assert!((mid3 - mid2).abs() > 10.0);
}
