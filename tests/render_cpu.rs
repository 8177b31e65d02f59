//! The CPU rasterizer against analytic scenes.

use crate::render_cpu_common::*;
use nalgebra::{Matrix3, Vector3};
use viewdex::camera::{pascal, PinholeCamera, Pose, Viewpoint};
use viewdex::mesh::Mesh;
use viewdex::render::{CpuRenderer, DepthImage, Renderer};

fn cam_identity(f: f64, size: u32) -> PinholeCamera {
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

/// A quad facing the camera (normal −z, CCW seen from the camera) at depth z.
fn square(x0: f32, y0: f32, x1: f32, y1: f32, z: f32) -> Mesh {
    // Seen from the camera (x right, y down), CCW about −z is
    // (x0,y0) → (x0,y1) → (x1,y1) → (x1,y0).
    Mesh::from_triangles(
        vec![[x0, y0, z], [x0, y1, z], [x1, y1, z], [x1, y0, z]],
        vec![[0, 1, 2], [0, 2, 3]],
    )
}

fn covered(d: &DepthImage) -> usize {
    d.data.iter().filter(|v| **v > 0.0).count()
}

fn depth1(r: &CpuRenderer, m: &Mesh, c: &PinholeCamera) -> DepthImage {
    r.depth(m, std::slice::from_ref(c)).unwrap().remove(0)
}

#[test]
fn square_facing_camera_has_exact_coverage_and_depth() {
    let r = CpuRenderer::default();
    let cam = cam_identity(64.0, 128);
    // x, y in [-0.5, 0.5] at z = 2 → pixels 48..80 (edges on pixel borders).
    let d = depth1(&r, &square(-0.5, -0.5, 0.5, 0.5, 2.0), &cam);
    assert_eq!(covered(&d), 32 * 32);
    for y in 0..128 {
        for x in 0..128 {
            let v = d.data[y * 128 + x];
            let inside = (48..80).contains(&x) && (48..80).contains(&y);
            if inside {
                assert_eq!(v, 2.0, "({x},{y})");
            } else {
                assert_eq!(v, 0.0, "({x},{y})");
            }
        }
    }
    // Edges exactly on pixel centres: left/top included, right/bottom not.
    let s = 0.5 / 32.0; // half a pixel in object units at z = 2
    let d = depth1(&r, &square(-0.5 + s, -0.5 + s, 0.5 + s, 0.5 + s, 2.0), &cam);
    assert_eq!(covered(&d), 32 * 32);
    assert!(d.data[48 * 128 + 48] > 0.0 && d.data[80 * 128 + 80] == 0.0);
}

#[test]
fn top_left_rule_covers_shared_edges_once() {
    let r = CpuRenderer::default();
    let cam = cam_identity(64.0, 128);
    let s = 0.5 / 32.0;
    // Two squares sharing a vertical edge that runs through pixel centres,
    // and a horizontal one: the counts add up to the union exactly.
    let a = square(-0.5 + s, -0.5 + s, 0.0 + s, 0.5 + s, 2.0);
    let b = square(0.0 + s, -0.5 + s, 0.5 + s, 0.5 + s, 2.0);
    let u = square(-0.5 + s, -0.5 + s, 0.5 + s, 0.5 + s, 2.0);
    let (ca, cb, cu) = (
        covered(&depth1(&r, &a, &cam)),
        covered(&depth1(&r, &b, &cam)),
        covered(&depth1(&r, &u, &cam)),
    );
    assert_eq!(ca + cb, cu);
    let t = square(-0.5 + s, -0.5 + s, 0.5 + s, 0.0 + s, 2.0);
    let bt = square(-0.5 + s, 0.0 + s, 0.5 + s, 0.5 + s, 2.0);
    assert_eq!(
        covered(&depth1(&r, &t, &cam)) + covered(&depth1(&r, &bt, &cam)),
        cu
    );
    // The diagonal of each square (shared by its two triangles) is not
    // double counted either: a fan of thin triangles around a centre.
    let mut fan = Mesh::default();
    let n = 37;
    fan.positions.push([0.013, -0.007, 2.0]);
    for k in 0..=n {
        let a = std::f32::consts::TAU * k as f32 / n as f32;
        fan.positions
            .push([0.45 * a.cos() + 0.013, 0.45 * a.sin() - 0.007, 2.0]);
    }
    // Fan triangles CCW about −z seen from the camera: angle decreasing.
    let tris: Vec<[u32; 3]> = (0..n as u32).map(|k| [0, k + 2, k + 1]).collect();
    fan.triangles = tris.clone();
    let total = covered(&depth1(&r, &fan, &cam));
    let mut sum = 0;
    for t in &tris {
        let mut one = fan.clone();
        one.triangles = vec![*t];
        sum += covered(&depth1(&r, &one, &cam));
    }
    assert_eq!(sum, total);
}

#[test]
fn tilted_plane_depth_is_perspective_correct() {
    let r = CpuRenderer {
        cull_backfaces: false,
        ..Default::default()
    };
    let cam = cam_identity(100.0, 128);
    // Plane z = 2 + 0.8·x over x, y in [-0.6, 0.6].
    let z = |x: f32| 2.0 + 0.8 * x;
    let m = Mesh::from_triangles(
        vec![
            [-0.6, -0.6, z(-0.6)],
            [-0.6, 0.6, z(-0.6)],
            [0.6, 0.6, z(0.6)],
            [0.6, -0.6, z(0.6)],
        ],
        vec![[0, 1, 2], [0, 2, 3]],
    );
    let d = depth1(&r, &m, &cam);
    let mut n = 0;
    for y in 0..128 {
        for x in 0..128 {
            let v = d.data[y * 128 + x];
            if v == 0.0 {
                continue;
            }
            let a = (x as f64 + 0.5 - 64.0) / 100.0;
            let want = 2.0 / (1.0 - 0.8 * a);
            assert!((v as f64 - want).abs() < 1e-4, "({x},{y}): {v} vs {want}");
            n += 1;
        }
    }
    assert!(n > 2000, "{n}");
}

#[test]
fn cube_from_a_corner_shows_three_faces() {
    let r = CpuRenderer::default();
    let m = cube(0.5);
    let v = Viewpoint {
        azimuth: 45f64.to_radians(),
        elevation: (1.0f64 / 2f64.sqrt()).atan(),
        theta: 0.0,
        distance: 4.0,
    };
    let cam = pascal::to_pinhole(
        &v,
        &pascal::PascalIntrinsics {
            focal: 1.0,
            viewport: 150.0,
            px: 64.0,
            py: 64.0,
        },
        128,
        128,
    );
    let d = depth1(&r, &m, &cam);
    // The nearest point is the corner (+0.5, −0.5, +0.5) at distance 4 − √3/2,
    // seen at the image centre.
    let centre = d.data[64 * 128 + 64];
    assert!(
        (centre as f64 - (4.0 - 3f64.sqrt() / 2.0)).abs() < 0.05,
        "{centre}"
    );
    let min = d
        .data
        .iter()
        .cloned()
        .filter(|v| *v > 0.0)
        .fold(f32::INFINITY, f32::min);
    assert!((min as f64 - (4.0 - 3f64.sqrt() / 2.0)).abs() < 0.02);
    // Three faces visible: with one face rendered at a time (an open mesh,
    // so culling must be forced), exactly the +X, −Y and +Z faces (those
    // facing the camera) cover any pixel.
    let r = CpuRenderer {
        cull_open_meshes: true,
        ..CpuRenderer::default()
    };
    let mut visible = vec![];
    for f in 0..6 {
        let mut one = m.clone();
        one.triangles = m.triangles[2 * f..2 * f + 2].to_vec();
        if covered(&depth1(&r, &one, &cam)) > 0 {
            visible.push(f);
        }
    }
    assert_eq!(visible, vec![0, 3, 4]);
}

#[test]
fn culling_on_and_off_agree_on_closed_meshes() {
    let on = CpuRenderer::default();
    let off = CpuRenderer {
        cull_backfaces: false,
        ..Default::default()
    };
    let meshes = [cube(0.5), sphere(0.5, [0.0; 3], 12, 24), marked_box()];
    let mut rng = viewdex::rng::Rng::new(9);
    for m in &meshes {
        let cams: Vec<PinholeCamera> = (0..8)
            .map(|_| {
                let v = Viewpoint {
                    azimuth: rng.range(0.0, std::f64::consts::TAU),
                    elevation: rng.range(-1.5, 1.5),
                    theta: rng.range(-1.0, 1.0),
                    distance: rng.range(2.0, 4.0),
                };
                viewdex::render::framing::frame_viewpoint(m, &v, 96, 0.05).unwrap()
            })
            .collect();
        let a = on.depth(m, &cams).unwrap();
        let b = off.depth(m, &cams).unwrap();
        assert_eq!(a, b);
        assert!(a.iter().all(|d| covered(d) > 500));
    }
}

#[test]
fn front_is_seen_at_azimuth_zero() {
    let r = CpuRenderer::default();
    let m = marked_box();
    let view = |az: f64| {
        let v = Viewpoint {
            azimuth: az.to_radians(),
            elevation: 0.0,
            theta: 0.0,
            distance: 3.0,
        };
        let cam = pascal::to_pinhole(
            &v,
            &pascal::PascalIntrinsics {
                focal: 1.0,
                viewport: 200.0,
                px: 64.0,
                py: 64.0,
            },
            128,
            128,
        );
        depth1(&r, &m, &cam)
    };
    let front = view(0.0);
    let back = view(180.0);
    let c = 64 * 128 + 64;
    // The front bump (y = −0.5) is nearest the camera at azimuth 0 …
    assert!((front.data[c] - 2.5).abs() < 1e-4, "{}", front.data[c]);
    let fmin = front
        .data
        .iter()
        .cloned()
        .filter(|v| *v > 0.0)
        .fold(f32::INFINITY, f32::min);
    assert!((fmin - 2.5).abs() < 1e-4);
    // … and hidden behind the box at azimuth 180 (back face y = +0.3).
    assert!((back.data[c] - 2.7).abs() < 1e-4, "{}", back.data[c]);
    // +X is to the right, +Z up: the right and top bumps stick out there.
    let extent = |d: &DepthImage| {
        let (mut x0, mut x1, mut y0, mut y1) = (128, 0, 128, 0);
        for y in 0..128 {
            for x in 0..128 {
                if d.data[y * 128 + x] > 0.0 {
                    x0 = x0.min(x);
                    x1 = x1.max(x);
                    y0 = y0.min(y);
                    y1 = y1.max(y);
                }
            }
        }
        (
            x0 as i32 - 64,
            x1 as i32 - 63,
            y0 as i32 - 64,
            y1 as i32 - 63,
        )
    };
    let (l, rr, t, b) = extent(&front);
    assert!(rr > -l + 2, "right {rr} left {l}");
    assert!(-t > b + 5, "top {t} bottom {b}");
    // From the back, +X is on the left.
    let (l, rr, _, _) = extent(&back);
    assert!(-l > rr + 2, "{l} {rr}");
}

#[test]
fn near_plane_clips_a_floor_through_the_camera() {
    let r = CpuRenderer {
        cull_backfaces: false,
        ..Default::default()
    };
    let cam = cam_identity(64.0, 128);
    // Floor y = 0.5 (below the camera, y down) from z = −1 (behind) to 10.
    let m = Mesh::from_triangles(
        vec![
            [-5.0, 0.5, -1.0],
            [5.0, 0.5, -1.0],
            [5.0, 0.5, 10.0],
            [-5.0, 0.5, 10.0],
        ],
        vec![[0, 1, 2], [0, 2, 3]],
    );
    let d = depth1(&r, &m, &cam);
    let mut checked = 0;
    for y in 0..128 {
        for x in 0..128 {
            let v = d.data[y * 128 + x];
            let b = (y as f64 + 0.5 - 64.0) / 64.0;
            let a = (x as f64 + 0.5 - 64.0) / 64.0;
            if b <= 0.0 {
                assert_eq!(v, 0.0, "above the horizon ({x},{y})");
                continue;
            }
            let z = 0.5 / b;
            if z < 9.8 && (z * a).abs() < 4.9 {
                assert!(((v as f64) - z).abs() < 1e-3 * z, "({x},{y}): {v} vs {z}");
                checked += 1;
            } else if z > 10.2 {
                assert_eq!(v, 0.0);
            }
        }
    }
    assert!(checked > 3000, "{checked}");
    // Entirely behind the camera: nothing, and no panic.
    let behind = square(-0.5, -0.5, 0.5, 0.5, -2.0);
    assert_eq!(covered(&depth1(&r, &behind, &cam)), 0);
}

#[test]
fn many_views_equal_single_views() {
    // Row bands (few views) and whole views (many) give the same pixels.
    let r = CpuRenderer::default();
    let m = sphere(0.5, [0.0; 3], 16, 32);
    let g = viewdex::camera::GridSpec::default();
    let cams: Vec<PinholeCamera> = (0..g.len())
        .step_by(7)
        .map(|i| viewdex::render::framing::frame_viewpoint(&m, &g.viewpoint(i), 64, 0.05).unwrap())
        .collect();
    let all = r.depth(&m, &cams).unwrap();
    for (c, d) in cams.iter().zip(&all) {
        assert_eq!(&depth1(&r, &m, c), d);
    }
}

#[test]
fn bad_input_is_an_error_not_a_panic() {
    let r = CpuRenderer::default();
    let mut m = cube(0.5);
    m.triangles.push([0, 1, 99]);
    let cam = cam_identity(64.0, 64);
    let e = r.depth(&m, &[cam]).unwrap_err().to_string();
    assert!(e.contains("99"), "{e}");
    let mut c0 = cam;
    c0.width = 0;
    assert!(r.depth(&cube(0.5), &[c0]).is_err());
    let mut cn = cam;
    cn.fx = f64::NAN;
    assert!(r.depth(&cube(0.5), &[cn]).is_err());
    assert!(r.depth(&cube(0.5), &[]).unwrap().is_empty());
    assert!(r.depth(&Mesh::default(), &[cam]).unwrap()[0]
        .data
        .iter()
        .all(|v| *v == 0.0));
}

#[test]
fn benchmark_and_test_meshes_count_as_closed_so_culling_applies() {
    for n in [1_000, 10_000, 100_000] {
        assert!(sphere_with_triangles(n).is_closed(), "sphere {n}");
    }
    assert!(cube(0.5).is_closed());
    assert!(marked_box().is_closed());
}

#[test]
fn an_open_mesh_is_not_culled_even_when_culling_is_asked_for() {
    // One quad, seen from the front and from behind: both sides are drawn.
    let m = viewdex::mesh::Mesh::from_triangles(
        vec![
            [-0.5, 0.0, -0.5],
            [0.5, 0.0, -0.5],
            [0.5, 0.0, 0.5],
            [-0.5, 0.0, 0.5],
        ],
        vec![[0, 1, 2], [0, 2, 3]],
    );
    assert!(!m.is_closed());
    let r = CpuRenderer::default();
    assert!(r.cull_backfaces);
    for az in [0.0f64, 180.0] {
        let v = viewdex::camera::Viewpoint {
            azimuth: az.to_radians(),
            elevation: 0.0,
            theta: 0.0,
            distance: 3.0,
        };
        let cam = viewdex::render::framing::frame_viewpoint(&m, &v, 32, 0.05);
        // The quad is edge-on in no view here; framing works on its vertices.
        let cam = cam.unwrap();
        let d = r.depth(&m, &[cam]).unwrap();
        assert!(
            d[0].data.iter().filter(|&&z| z > 0.0).count() > 100,
            "azimuth {az}"
        );
    }
}

/// Every depth lies between the triangle's nearest and farthest vertex (1/z
/// is affine over a triangle). Sub-pixel triangles over a pixel centre
/// once broke this: the top-left bias of the edge functions is a large part
/// of their area, and normalising by the area instead of the weights' sum
/// stored a real aeroplane's pixel at 7.8 units behind a model spanning
/// 4.9–5.4 (then refused by the 16-bit depth PNG).
#[test]
fn depth_of_tiny_and_sliver_triangles_stays_within_their_vertices() {
    let r = CpuRenderer::default();
    let (f, size) = (440.0, 64u32);
    let cam = cam_identity(f, size);
    let c = size as f64 / 2.0;
    let mut rng = viewdex::rng::Rng::new(7);
    let mut worst = 0.0f64;
    let mut covered_px = 0;
    for i in 0..20000 {
        // Screen-space vertices near a pixel centre (tiny) or across the
        // image (slivers), lifted to random depths.
        let (u0, v0) = (
            rng.below(size as u64) as f64 + 0.5,
            rng.below(size as u64) as f64 + 0.5,
        );
        let s = if i % 2 == 0 {
            10f64.powf(rng.range(-2.5, -0.5))
        } else {
            40.0
        };
        let mut vert = || {
            let z = rng.range(4.0, 6.0);
            let (u, v) = (u0 + rng.range(-s, s), v0 + rng.range(-s, s));
            [(u - c) / f * z, (v - c) / f * z, z]
        };
        let (a, b, cc) = (vert(), vert(), vert());
        let (zlo, zhi) = (a[2].min(b[2]).min(cc[2]), a[2].max(b[2]).max(cc[2]));
        let v = |q: [f64; 3]| [q[0] as f32, q[1] as f32, q[2] as f32];
        let m = Mesh::from_triangles(vec![v(a), v(b), v(cc)], vec![[0, 1, 2]]);
        let d = depth1(&r, &m, &cam);
        for &z in d.data.iter().filter(|z| **z > 0.0) {
            covered_px += 1;
            let z = z as f64;
            worst = worst.max((zlo - z).max(z - zhi).max(0.0) / zhi);
        }
    }
    assert!(
        covered_px > 1000,
        "too few covered pixels ({covered_px}) to test anything"
    );
    assert!(
        worst < 1e-5,
        "a depth left its triangle's range by {worst:.2e} (relative)"
    );
}
