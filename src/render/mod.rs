//! Rendering meshes into depth and RGB images.
//!
//! Two implementations of one `Renderer` trait share every convention of
//! `crate::camera`: `cpu` (a rayon rasterizer) and `gpu` (wgpu, headless).
//!
//! * **Depth** is linear camera-frame z (distance along the optical axis,
//!   in object units), `f32`; **0.0 means background** (no surface).
//! * **RGB** is 8-bit sRGB-encoded, three bytes per pixel, row 0 on top.

pub mod cpu;
pub mod framing;
pub mod image_io;

pub use cpu::CpuRenderer;

use crate::camera::PinholeCamera;
use crate::mesh::Mesh;

/// A depth image: row-major, top row first; 0.0 = background.
#[derive(Clone, Debug, PartialEq)]
pub struct DepthImage {
    pub width: u32,
    pub height: u32,
    pub data: Vec<f32>,
}

/// An RGB8 image: row-major, top row first, 3 bytes per pixel.
#[derive(Clone, Debug, PartialEq)]
pub struct RgbImage {
    pub width: u32,
    pub height: u32,
    pub data: Vec<u8>,
}

/// What is behind the object in an RGB render.
#[derive(Clone, Debug, PartialEq)]
pub enum Background {
    Color([u8; 3]),
    /// Stretched to the output size (nearest neighbour).
    Image(RgbImage),
}

/// Lambert plus ambient shading for RGB renders.
#[derive(Clone, Debug, PartialEq)]
pub struct Shading {
    /// Direction *towards* the light, in the camera frame (normalised by the renderer).
    pub light_dir: [f32; 3],
    /// Diffuse (Lambert) strength.
    pub diffuse: f32,
    /// Ambient strength.
    pub ambient: f32,
    pub background: Background,
}

impl Default for Shading {
    fn default() -> Self {
        Shading {
            light_dir: [-0.3, -0.5, -1.0],
            diffuse: 0.75,
            ambient: 0.3,
            background: Background::Color([255, 255, 255]),
        }
    }
}

/// Why a render failed.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    #[error(
        "no GPU adapter found (wgpu found neither a hardware GPU nor a software Vulkan/GL driver)"
    )]
    NoAdapter,
    #[error("GPU device error: {0}")]
    Device(String),
    #[error("invalid render request: {0}")]
    Invalid(String),
}

/// A renderer of many views of one mesh per call (so a GPU uploads the mesh once).
pub trait Renderer: Send + Sync {
    /// A short human-readable name, e.g. "cpu (2 threads)" or "gpu: llvmpipe (Vulkan)".
    fn name(&self) -> String;
    /// One depth image per camera.
    fn depth(&self, mesh: &Mesh, cameras: &[PinholeCamera])
        -> Result<Vec<DepthImage>, RenderError>;
    /// One shaded RGB image per camera.
    fn rgb(
        &self,
        mesh: &Mesh,
        cameras: &[PinholeCamera],
        shading: &Shading,
    ) -> Result<Vec<RgbImage>, RenderError>;
}
