//! Choosing a renderer: `--renderer auto|gpu|cpu`.
//!
//! `auto` takes a hardware GPU when wgpu finds one. A software adapter
//! (lavapipe/llvmpipe) is not assumed to be faster than the CPU rasterizer:
//! both render a small probe (32 views of a ~5k-triangle sphere at 128 px)
//! and the faster wins. The CPU renderer is passed in as a constructor so
//! this module does not depend on it.

use std::time::Instant;

use nalgebra::{Matrix3, Vector3};

use crate::camera::{PinholeCamera, Pose};
use crate::mesh::Mesh;
use crate::render::gpu::{GpuOptions, GpuRenderer};
use crate::render::{RenderError, Renderer};

/// Which renderer to use.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum RendererChoice {
    /// A hardware GPU if present, else whichever of GPU (software) and CPU is faster here.
    #[default]
    Auto,
    /// The wgpu renderer; an error when no adapter is found.
    Gpu,
    /// The CPU rasterizer.
    Cpu,
}

impl std::str::FromStr for RendererChoice {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.trim().to_ascii_lowercase().as_str() {
            "auto" => Ok(RendererChoice::Auto),
            "gpu" => Ok(RendererChoice::Gpu),
            "cpu" => Ok(RendererChoice::Cpu),
            other => Err(format!(
                "unknown renderer {other:?} (expected auto, gpu or cpu)"
            )),
        }
    }
}

impl std::fmt::Display for RendererChoice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            RendererChoice::Auto => "auto",
            RendererChoice::Gpu => "gpu",
            RendererChoice::Cpu => "cpu",
        })
    }
}

/// A chosen renderer and why it was chosen (for logs and `--json` reports).
pub struct Selection {
    pub renderer: Box<dyn Renderer>,
    pub reason: String,
}

/// Builds the renderer for `choice`; see [`select_renderer_explained`].
pub fn select_renderer<F>(
    choice: RendererChoice,
    gpu_options: GpuOptions,
    make_cpu: F,
) -> Result<Box<dyn Renderer>, RenderError>
where
    F: FnOnce() -> Result<Box<dyn Renderer>, RenderError>,
{
    select_renderer_explained(choice, gpu_options, make_cpu).map(|s| s.renderer)
}

/// Builds the renderer for `choice` and says why; logs the decision at info level.
pub fn select_renderer_explained<F>(
    choice: RendererChoice,
    gpu_options: GpuOptions,
    make_cpu: F,
) -> Result<Selection, RenderError>
where
    F: FnOnce() -> Result<Box<dyn Renderer>, RenderError>,
{
    let selection = match choice {
        RendererChoice::Cpu => Selection {
            renderer: make_cpu()?,
            reason: "CPU renderer requested".into(),
        },
        RendererChoice::Gpu => {
            let gpu = GpuRenderer::new(gpu_options)?;
            let reason = format!("GPU renderer requested: {}", gpu.adapter_info());
            Selection {
                renderer: Box::new(gpu),
                reason,
            }
        }
        RendererChoice::Auto => auto(gpu_options, make_cpu)?,
    };
    log::info!(
        "renderer: {} ({})",
        selection.renderer.name(),
        selection.reason
    );
    Ok(selection)
}

fn auto<F>(gpu_options: GpuOptions, make_cpu: F) -> Result<Selection, RenderError>
where
    F: FnOnce() -> Result<Box<dyn Renderer>, RenderError>,
{
    let gpu = match GpuRenderer::new(gpu_options) {
        Ok(g) => g,
        Err(e) => {
            return Ok(Selection {
                renderer: make_cpu()?,
                reason: format!("auto: no usable GPU ({e})"),
            })
        }
    };
    let info = gpu.adapter_info().clone();
    if info.kind.is_hardware() {
        return Ok(Selection {
            renderer: Box::new(gpu),
            reason: format!("auto: hardware GPU {info}"),
        });
    }
    let cpu = match make_cpu() {
        Ok(c) => c,
        Err(e) => {
            return Ok(Selection {
                renderer: Box::new(gpu),
                reason: format!("auto: software GPU {info}; CPU renderer unavailable ({e})"),
            })
        }
    };
    let mesh = probe_mesh(5000);
    let cams = probe_cameras(32, 128);
    let gpu_vps = views_per_second(&gpu, &mesh, &cams);
    let cpu_vps = views_per_second(cpu.as_ref(), &mesh, &cams);
    let fmt = |r: &Result<f64, RenderError>| match r {
        Ok(v) => format!("{v:.0} views/s"),
        Err(e) => format!("failed: {e}"),
    };
    let detail = format!(
        "software GPU {info}: {}; {}: {} (probe: {} views of {} triangles at 128 px)",
        fmt(&gpu_vps),
        cpu.name(),
        fmt(&cpu_vps),
        cams.len(),
        mesh.triangles.len()
    );
    let gpu_wins = pick_gpu(
        gpu_vps.as_ref().ok().copied(),
        cpu_vps.as_ref().ok().copied(),
    );
    Ok(if gpu_wins {
        Selection {
            renderer: Box::new(gpu),
            reason: format!("auto: GPU is faster; {detail}"),
        }
    } else {
        Selection {
            renderer: cpu,
            reason: format!("auto: CPU is faster; {detail}"),
        }
    })
}

/// Whether the GPU wins the probe: it must have worked and be strictly faster
/// (or the CPU must have failed).
fn pick_gpu(gpu_vps: Option<f64>, cpu_vps: Option<f64>) -> bool {
    match (gpu_vps, cpu_vps) {
        (Some(g), Some(c)) => g > c,
        (Some(_), None) => true,
        _ => false,
    }
}

/// Depth views per second of one call over `cameras`, after a small warm-up call.
pub fn views_per_second(
    renderer: &dyn Renderer,
    mesh: &Mesh,
    cameras: &[PinholeCamera],
) -> Result<f64, RenderError> {
    renderer.depth(mesh, &cameras[..cameras.len().min(2)])?;
    let start = Instant::now();
    renderer.depth(mesh, cameras)?;
    let s = start.elapsed().as_secs_f64().max(1e-9);
    Ok(cameras.len() as f64 / s)
}

/// A closed, CCW-outward UV sphere of radius 0.5 at the origin with about
/// `target_triangles` triangles (at least 8 segments around, 4 rings).
pub fn probe_mesh(target_triangles: usize) -> Mesh {
    // 2·s·(r−1) triangles for s segments and r rings, with s = 2r.
    let rings = ((target_triangles as f64 / 4.0).sqrt().round() as usize).max(4);
    let segs = 2 * rings;
    let mut positions = vec![[0.0, 0.0, 0.5]];
    for i in 1..rings {
        let th = std::f64::consts::PI * i as f64 / rings as f64;
        for j in 0..segs {
            let ph = 2.0 * std::f64::consts::PI * j as f64 / segs as f64;
            positions.push([
                (0.5 * th.sin() * ph.cos()) as f32,
                (0.5 * th.sin() * ph.sin()) as f32,
                (0.5 * th.cos()) as f32,
            ]);
        }
    }
    positions.push([0.0, 0.0, -0.5]);
    let south = (positions.len() - 1) as u32;
    let ring = |i: usize, j: usize| (1 + (i - 1) * segs + j % segs) as u32;
    let mut triangles = Vec::new();
    for j in 0..segs {
        triangles.push([0, ring(1, j), ring(1, j + 1)]);
        triangles.push([south, ring(rings - 1, j + 1), ring(rings - 1, j)]);
    }
    for i in 1..rings - 1 {
        for j in 0..segs {
            let (a, b, c, d) = (
                ring(i, j),
                ring(i, j + 1),
                ring(i + 1, j),
                ring(i + 1, j + 1),
            );
            triangles.push([a, c, d]);
            triangles.push([a, d, b]);
        }
    }
    Mesh::from_triangles(positions, triangles)
}

/// `n` cameras of `size`×`size` px on a ring around the origin at distance
/// 2.5 (elevation 20°), looking at it, the probe sphere filling ~40% of the width.
pub fn probe_cameras(n: usize, size: u32) -> Vec<PinholeCamera> {
    (0..n)
        .map(|i| {
            let az = 2.0 * std::f64::consts::PI * i as f64 / n.max(1) as f64;
            let el = 20f64.to_radians();
            let c = Vector3::new(el.cos() * az.sin(), -el.cos() * az.cos(), el.sin()) * 2.5;
            look_at(c, size)
        })
        .collect()
}

/// A camera at `eye` looking at the origin with +Z up (OpenCV axes).
fn look_at(eye: Vector3<f64>, size: u32) -> PinholeCamera {
    let f = (-eye).normalize();
    let right = f.cross(&Vector3::z()).normalize();
    let down = f.cross(&right);
    let r = Matrix3::from_rows(&[right.transpose(), down.transpose(), f.transpose()]);
    let s = size as f64;
    PinholeCamera {
        pose: Pose::new(r, -(r * eye)),
        fx: 2.0 * s,
        fy: 2.0 * s,
        cx: s / 2.0,
        cy: s / 2.0,
        width: size,
        height: size,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn choice_parses_and_prints() {
        for c in [
            RendererChoice::Auto,
            RendererChoice::Gpu,
            RendererChoice::Cpu,
        ] {
            assert_eq!(c.to_string().parse::<RendererChoice>(), Ok(c));
        }
        assert_eq!(" GPU ".parse::<RendererChoice>(), Ok(RendererChoice::Gpu));
        assert!("vulkan".parse::<RendererChoice>().is_err());
    }

    #[test]
    fn faster_renderer_wins_and_failures_lose() {
        assert!(pick_gpu(Some(300.0), Some(200.0)));
        assert!(!pick_gpu(Some(300.0), Some(680.0)));
        assert!(!pick_gpu(Some(300.0), Some(300.0)));
        assert!(pick_gpu(Some(1.0), None));
        assert!(!pick_gpu(None, Some(1.0)));
        assert!(!pick_gpu(None, None));
    }

    #[test]
    fn probe_mesh_is_a_closed_outward_sphere() {
        let m = probe_mesh(5000);
        assert!((4500..5500).contains(&m.triangles.len()));
        // Closed: every edge is used once in each direction.
        let mut edges = std::collections::HashMap::new();
        for t in &m.triangles {
            for k in 0..3 {
                *edges.entry((t[k], t[(k + 1) % 3])).or_insert(0) += 1;
            }
        }
        for (&(a, b), &n) in &edges {
            assert_eq!(n, 1);
            assert_eq!(edges.get(&(b, a)), Some(&1));
        }
        // Outward: (b−a)×(c−a) points away from the centre.
        for t in &m.triangles {
            let [a, b, c] = t.map(|i| Vector3::from(m.positions[i as usize]).cast::<f64>());
            let n = (b - a).cross(&(c - a));
            assert!(n.dot(&((a + b + c) / 3.0)) > 0.0);
        }
    }

    #[test]
    fn probe_cameras_see_the_origin_at_the_image_centre() {
        for c in probe_cameras(8, 128) {
            let p = c.project(&Vector3::zeros()).unwrap();
            assert!((p[0] - 64.0).abs() < 1e-9 && (p[1] - 64.0).abs() < 1e-9);
            // +Z (up) projects above the centre: smaller v.
            let up = c.project(&Vector3::new(0.0, 0.0, 0.3)).unwrap();
            assert!(up[1] < 64.0);
            assert!((c.pose.rotation.determinant() - 1.0).abs() < 1e-12);
        }
    }
}
