//! Crops rendered by Blender (`tools/blender_crops.py`, Cycles) against
//! viewdex's own camera model and CPU renderer: the independent renderer is
//! only useful if its camera is provably ours.
//!
//! `tests/data/blender/` holds 6 committed 64-px crops of fixture models
//! (`fixtures/shapenet`, `--count 6 --seed 15 --size 64`). For each, the
//! model is loaded by viewdex and rendered under the annotated K, R, t; the
//! Blender depth must match it (silhouette IoU ≥ 0.95, mean |Δz| ≤ 0.01 over
//! the pixels both cover), and the annotation must be internally exact
//! (R = `pascal::opencv_rotation(viewpoint)`, corners = K(R·c + t), dims and
//! box = the loaded mesh's). Set `BLENDER_CROPS_DIR=OUT` to run the same
//! checks on any output folder of the script.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use viewdex::camera::{pascal, Viewpoint};
use viewdex::mesh::{self, LoadOptions, Mesh};
use viewdex::render::framing::projected_box;
use viewdex::render::{image_io, CpuRenderer, DepthImage, Renderer};
use viewdex::synth::{read_annotations, Annotation};

const MIN_IOU: f64 = 0.95;
const MAX_MEAN_DZ: f64 = 0.01;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn data_dir() -> PathBuf {
    std::env::var_os("BLENDER_CROPS_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| repo().join("tests/data/blender"))
}

use crate::gen_queries::{camera_of, m3};

/// An annotation's viewpoint (degrees) in radians, as `camera::pascal` takes it.
fn radians(vp: &viewdex::synth::ViewpointDeg) -> Viewpoint {
    Viewpoint {
        azimuth: vp.azimuth.to_radians(),
        elevation: vp.elevation.to_radians(),
        theta: vp.theta.to_radians(),
        distance: vp.distance,
    }
}

/// The model an annotation names: `model_path` as written (relative to the
/// repository root for the committed crops, or absolute).
fn load_mesh(a: &Annotation) -> Mesh {
    let p = Path::new(&a.model_path);
    let p = if p.is_absolute() {
        p.to_path_buf()
    } else {
        repo().join(p)
    };
    mesh::load(&p, &LoadOptions::default())
        .unwrap_or_else(|e| panic!("{}: {e}", p.display()))
        .mesh
}

/// What the comparison of one sample found.
#[derive(Debug)]
struct Agreement {
    iou: f64,
    mean_dz: f64,
    /// Blender object pixels (centres) outside the annotated box.
    outside_box: usize,
    blender_pixels: usize,
}

impl Agreement {
    fn ok(&self) -> bool {
        self.iou >= MIN_IOU && self.mean_dz <= MAX_MEAN_DZ && self.outside_box == 0
    }
}

/// Blender's depth vs viewdex's render of `mesh` under `a`'s camera.
fn agreement(a: &Annotation, mesh: &Mesh, blender: &DepthImage) -> Agreement {
    let ours = CpuRenderer::default()
        .depth(mesh, &[camera_of(a)])
        .unwrap()
        .remove(0);
    assert_eq!((ours.width, ours.height), (blender.width, blender.height));
    let n = blender.width as usize;
    let (mut inter, mut union, mut both_dz, mut outside, mut theirs) = (0usize, 0usize, 0.0, 0, 0);
    for (p, (&zo, &zb)) in ours.data.iter().zip(&blender.data).enumerate() {
        let (o, b) = (zo > 0.0, zb > 0.0);
        inter += (o && b) as usize;
        union += (o || b) as usize;
        if o && b {
            both_dz += (zo as f64 - zb as f64).abs();
        }
        if b {
            theirs += 1;
            let (x, y) = ((p % n) as f64 + 0.5, (p / n) as f64 + 0.5);
            let [x0, y0, x1, y1] = a.bbox;
            if !(x >= x0 && x <= x1 && y >= y0 && y <= y1) {
                outside += 1;
            }
        }
    }
    Agreement {
        iou: inter as f64 / union.max(1) as f64,
        mean_dz: both_dz / inter.max(1) as f64,
        outside_box: outside,
        blender_pixels: theirs,
    }
}

/// The annotation's own arithmetic: R from the viewpoint, corners from K, R,
/// t and dims, dims and box from the mesh viewdex loads. `Err` names the
/// first field that is off.
fn exact_fields(a: &Annotation, mesh: &Mesh) -> Result<(), String> {
    let v = radians(&a.viewpoint);
    let r = m3(&a.r);
    let dr = (pascal::opencv_rotation(&v) - r).norm();
    if dr > 1e-9 {
        return Err(format!(
            "R differs from opencv_rotation(viewpoint) by {dr:e}"
        ));
    }
    if a.t != [0.0, 0.0, a.viewpoint.distance] {
        return Err(format!("t {:?} is not (0, 0, distance)", a.t));
    }
    if a.k[2] != [0.0, 0.0, 1.0] || a.k[0][0] != a.k[1][1] || a.k[0][1] != 0.0 {
        return Err(format!("K {:?} is not fx = fy, no skew", a.k));
    }
    let k = m3(&a.k);
    for i in 0..8 {
        let c = viewdex::pose::box_corner(a.dims, i);
        let p = k * (r * c + Vector3::from(a.t));
        let (u, w) = (p.x / p.z, p.y / p.z);
        let e = (u - a.corners_2d[i][0])
            .abs()
            .max((w - a.corners_2d[i][1]).abs());
        if e > 1e-9 {
            return Err(format!("corner {i} off K(Rc + t) by {e:e}"));
        }
    }
    let d = mesh.dims();
    for k in 0..3 {
        if (a.dims[k] - d[k] as f64).abs() > 1e-6 {
            return Err(format!("dims {:?} vs the loaded mesh's {d:?}", a.dims));
        }
    }
    let cam = camera_of(a);
    let b = projected_box(mesh, &cam.pose, 1e-6).map_err(|e| e.to_string())?;
    let ours = [
        cam.fx * b.x0 + cam.cx,
        cam.fy * b.y0 + cam.cy,
        cam.fx * b.x1 + cam.cx,
        cam.fy * b.y1 + cam.cy,
    ];
    for k in 0..4 {
        if (ours[k] - a.bbox[k]).abs() > 1e-6 {
            return Err(format!("box {:?} vs projected vertices {ours:?}", a.bbox));
        }
    }
    Ok(())
}

struct Set {
    dir: PathBuf,
    annotations: Vec<Annotation>,
    meshes: HashMap<String, Mesh>,
}

fn committed() -> Set {
    let dir = data_dir();
    let (annotations, dropped) = read_annotations(&dir.join("annotations.jsonl")).unwrap();
    assert_eq!(dropped, 0, "every line is a gen-queries Annotation");
    assert!(!annotations.is_empty(), "{}: no annotations", dir.display());
    let mut meshes = HashMap::new();
    for a in &annotations {
        meshes
            .entry(a.model_path.clone())
            .or_insert_with(|| load_mesh(a));
    }
    Set {
        dir,
        annotations,
        meshes,
    }
}

fn depth_of(set: &Set, a: &Annotation) -> DepthImage {
    let (d, scale) = image_io::read_depth_png(&set.dir.join(&a.depth)).unwrap();
    assert_eq!(scale, a.depth_scale);
    assert_eq!((d.width, d.height), (a.image_size, a.image_size));
    d
}

#[test]
fn blender_crops_agree_with_viewdex_camera_and_renderer() {
    let set = committed();
    let mut worst = (1.0f64, 0.0f64);
    for a in &set.annotations {
        let mesh = &set.meshes[&a.model_path];
        let rgb = image_io::read_rgb_png(&set.dir.join(&a.image)).unwrap();
        assert_eq!((rgb.width, rgb.height), (a.image_size, a.image_size));
        if let Err(e) = exact_fields(a, mesh) {
            panic!("sample {}: {e}", a.index);
        }
        let g = agreement(a, mesh, &depth_of(&set, a));
        eprintln!(
            "sample {} ({}): IoU {:.4}, mean |dz| {:.5}, {} Blender pixels, {} outside the box",
            a.index, a.category, g.iou, g.mean_dz, g.blender_pixels, g.outside_box
        );
        assert!(
            g.blender_pixels > 0,
            "sample {}: empty Blender depth",
            a.index
        );
        assert!(g.ok(), "sample {}: {g:?}", a.index);
        worst = (worst.0.min(g.iou), worst.1.max(g.mean_dz));
    }
    eprintln!(
        "{} samples: worst IoU {:.4}, worst mean |dz| {:.5}",
        set.annotations.len(),
        worst.0,
        worst.1
    );
}

/// The checks above can fail: the same crops with the camera turned 5° in
/// the image plane (θ + 5°, R recomputed consistently), or the principal
/// point moved by 5 % of the crop, no longer match Blender's pixels; θ
/// changed alone breaks R = opencv_rotation(viewpoint).
#[test]
fn a_perturbed_camera_is_caught() {
    let set = committed();
    for a in &set.annotations {
        let mesh = &set.meshes[&a.model_path];
        let blender = depth_of(&set, a);

        let mut turned = a.clone();
        turned.viewpoint.theta += 5.0;
        let v = radians(&turned.viewpoint);
        let r = pascal::opencv_rotation(&v);
        turned.r = std::array::from_fn(|i| std::array::from_fn(|j| r[(i, j)]));
        let g = agreement(&turned, mesh, &blender);
        assert!(!g.ok(), "sample {}: θ + 5° still agrees: {g:?}", a.index);

        let mut shifted = a.clone();
        shifted.k[0][2] += 0.05 * a.image_size as f64;
        let g = agreement(&shifted, mesh, &blender);
        assert!(!g.ok(), "sample {}: cx + 5 % still agrees: {g:?}", a.index);

        let mut theta_only = a.clone();
        theta_only.viewpoint.theta += 5.0;
        assert!(exact_fields(&theta_only, mesh).is_err());
    }
}
