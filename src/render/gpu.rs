//! Headless wgpu renderer: depth and RGB views of one mesh, many cameras per call.
//!
//! All cameras of a call are packed as viewports into one large render
//! target (an *atlas*), so a call costs one mesh upload and one submission
//! per atlas; a second atlas is only needed when the views do not fit the
//! texture-size limit. Atlases rather than array layers, because a
//! 324-layer array read back zeros on the GL backend (FACTS.md).
//!
//! Depth is written as the bits of an `f32` into an `R32Uint` target, which
//! both Vulkan and GL can render to and copy (GL can neither render
//! `R32Float` nor copy depth textures); a `Depth32Float` attachment does the
//! z-test. RGB goes to an `Rgba8UnormSrgb` target (linear shading, sRGB bytes, as the CPU renderer) with alpha 0 for background,
//! composited over the background colour or image on readback.

use std::sync::{mpsc, Arc};

use wgpu::util::DeviceExt;

use crate::camera::PinholeCamera;
use crate::mesh::Mesh;
use crate::render::{Background, DepthImage, RenderError, Renderer, RgbImage, Shading};

/// Bytes between two cameras' uniforms (the largest dynamic-offset alignment wgpu allows).
const CAM_STRIDE: u64 = 256;
/// Size of the `Cam` struct of `shaders/common.wgsl`.
const CAM_SIZE: u64 = 7 * 16;

/// How to build a [`GpuRenderer`].
#[derive(Clone, Debug)]
pub struct GpuOptions {
    /// Skip triangles seen from behind (CCW seen from outside = front). Off
    /// by default: many real meshes are open or inconsistently wound.
    pub cull_back_faces: bool,
    /// Backends to try; `None` = the `WGPU_BACKEND` variable, else Vulkan and GL.
    pub backends: Option<wgpu::Backends>,
    /// Largest atlas side in pixels (also capped by the adapter's limit).
    pub max_atlas_dim: u32,
    /// Nearest camera-frame z that is drawn (object units); closer geometry is clipped.
    pub near: f32,
}

impl Default for GpuOptions {
    fn default() -> Self {
        GpuOptions {
            cull_back_faces: false,
            backends: None,
            max_atlas_dim: 4096,
            near: 1e-3,
        }
    }
}

/// What kind of device an adapter is: tells a real GPU from a software rasterizer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GpuKind {
    Discrete,
    Integrated,
    Virtual,
    /// A software rasterizer such as Mesa's lavapipe/llvmpipe.
    Cpu,
    Other,
}

impl GpuKind {
    /// True for hardware (or virtualised hardware) GPUs.
    pub fn is_hardware(self) -> bool {
        matches!(
            self,
            GpuKind::Discrete | GpuKind::Integrated | GpuKind::Virtual
        )
    }
}

/// The adapter a [`GpuRenderer`] runs on, for logs and renderer selection.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct GpuAdapterInfo {
    pub name: String,
    /// "Vulkan", "Gl", …
    pub backend: String,
    pub kind: GpuKind,
    pub driver: String,
}

impl std::fmt::Display for GpuAdapterInfo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} ({}, {:?})", self.name, self.backend, self.kind)
    }
}

/// A headless wgpu renderer; see the module docs.
pub struct GpuRenderer {
    device: wgpu::Device,
    queue: wgpu::Queue,
    info: GpuAdapterInfo,
    options: GpuOptions,
    max_dim: u32,
    max_buffer: u64,
    max_tex: u32,
    cam_layout: wgpu::BindGroupLayout,
    tex_layout: wgpu::BindGroupLayout,
    sampler: wgpu::Sampler,
    depth_pipeline: wgpu::RenderPipeline,
    rgb_pipeline: wgpu::RenderPipeline,
    pool: std::sync::Mutex<Vec<Targets>>,
}

impl GpuRenderer {
    /// Finds an adapter (high performance preferred) and builds the pipelines.
    /// `Err(RenderError::NoAdapter)` when wgpu finds none.
    pub fn new(options: GpuOptions) -> Result<Self, RenderError> {
        pollster::block_on(Self::new_async(options))
    }

    async fn new_async(options: GpuOptions) -> Result<Self, RenderError> {
        let (device, queue, info, limits) = open_device(&options).await?;
        // wgpu's default handler panics; errors are caught by scopes instead.
        device.on_uncaptured_error(Arc::new(|e| log::error!("wgpu: {e}")));

        let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
        let (cam_layout, tex_layout) = bind_group_layouts(&device);
        let sampler = device.create_sampler(&wgpu::SamplerDescriptor {
            label: Some("nearest-repeat"),
            address_mode_u: wgpu::AddressMode::Repeat,
            address_mode_v: wgpu::AddressMode::Repeat,
            mag_filter: wgpu::FilterMode::Nearest,
            min_filter: wgpu::FilterMode::Nearest,
            ..Default::default()
        });
        let (depth_pipeline, rgb_pipeline) =
            render_pipelines(&device, &cam_layout, &tex_layout, &options);
        if let Some(e) = scope.pop().await {
            return Err(RenderError::Device(format!(
                "{info}: cannot build render pipelines: {e}"
            )));
        }
        let max_dim = limits
            .max_texture_dimension_2d
            .min(options.max_atlas_dim.max(1));
        Ok(GpuRenderer {
            device,
            queue,
            info,
            max_dim,
            max_buffer: limits.max_buffer_size,
            max_tex: limits.max_texture_dimension_2d,
            options,
            cam_layout,
            tex_layout,
            sampler,
            depth_pipeline,
            rgb_pipeline,
            pool: Default::default(),
        })
    }

    /// The adapter this renderer runs on.
    pub fn adapter_info(&self) -> &GpuAdapterInfo {
        &self.info
    }

    /// The options it was built with.
    pub fn options(&self) -> &GpuOptions {
        &self.options
    }

    /// Draws every camera into atlases and hands each camera's tile (RGBA8 or
    /// u32 texels, 4 bytes each, tightly packed rows) to `sink`.
    fn render_views(
        &self,
        mesh: &Mesh,
        cameras: &[PinholeCamera],
        rgb: Option<&Shading>,
        sink: &mut dyn FnMut(usize, &[u8]),
    ) -> Result<(), RenderError> {
        let plan = plan_atlases(cameras, self.max_dim, self.max_buffer)?;
        let Some(first) = plan.first() else {
            return Ok(());
        };
        let scope = self.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let vscope = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let result = self.render_atlases(mesh, cameras, rgb, &plan, first, sink);
        let verr = pollster::block_on(vscope.pop());
        let oerr = pollster::block_on(scope.pop());
        result?;
        if let Some(e) = verr.or(oerr) {
            return Err(RenderError::Device(format!("{}: {e}", self.info)));
        }
        Ok(())
    }

    fn render_atlases(
        &self,
        mesh: &Mesh,
        cameras: &[PinholeCamera],
        rgb: Option<&Shading>,
        plan: &[Atlas],
        first: &Atlas,
        sink: &mut dyn FnMut(usize, &[u8]),
    ) -> Result<(), RenderError> {
        let geometry = self.upload(mesh, rgb.is_some())?;
        let sphere = bounding_sphere(mesh);
        let format = if rgb.is_some() {
            wgpu::TextureFormat::Rgba8UnormSrgb
        } else {
            wgpu::TextureFormat::R32Uint
        };
        let targets = self.take_targets(format, first, plan.len().min(2));
        let row_bytes = padded_row_bytes(first.width);
        let mut pending: Option<(usize, wgpu::SubmissionIndex)> = None;
        for (ai, atlas) in plan.iter().enumerate() {
            let visible = self.write_uniforms(&targets.uniforms, atlas, cameras, sphere, rgb);
            let mut enc = self.device.create_command_encoder(&Default::default());
            self.draw_atlas(
                &mut enc,
                &targets,
                geometry.as_ref(),
                atlas,
                cameras,
                &visible,
            );
            copy_atlas(
                &mut enc,
                &targets.color,
                &targets.readback[ai % 2],
                row_bytes,
                atlas,
            );
            let index = self.queue.submit([enc.finish()]);
            // Read the previous atlas while this one renders.
            if let Some((prev, prev_index)) = pending.replace((ai, index)) {
                self.read_atlas(
                    &targets.readback[prev % 2],
                    &plan[prev],
                    row_bytes,
                    prev_index,
                    sink,
                )?;
            }
        }
        if let Some((prev, prev_index)) = pending {
            self.read_atlas(
                &targets.readback[prev % 2],
                &plan[prev],
                row_bytes,
                prev_index,
                sink,
            )?;
        }
        self.return_targets(targets);
        Ok(())
    }

    /// Writes the camera uniforms of `atlas`'s tiles (one per `CAM_STRIDE`)
    /// and returns which tiles have anything in front of their camera.
    fn write_uniforms(
        &self,
        uniforms: &wgpu::Buffer,
        atlas: &Atlas,
        cameras: &[PinholeCamera],
        sphere: ([f64; 3], f64),
        rgb: Option<&Shading>,
    ) -> Vec<bool> {
        // Per-camera uniforms of this atlas; `None` = nothing in front of the camera.
        let mut bytes = vec![0u8; (atlas.tiles.len() as u64 * CAM_STRIDE) as usize];
        let mut visible = Vec::with_capacity(atlas.tiles.len());
        for (k, tile) in atlas.tiles.iter().enumerate() {
            let u = camera_uniform(&cameras[tile.camera], sphere, self.options.near, rgb);
            if let Some(u) = u {
                let o = k * CAM_STRIDE as usize;
                bytes[o..o + CAM_SIZE as usize].copy_from_slice(bytemuck::cast_slice(&u));
            }
            visible.push(u.is_some());
        }
        self.queue.write_buffer(uniforms, 0, &bytes);
        visible
    }

    /// Encodes the render pass of one atlas: targets cleared, then the
    /// geometry (if any) drawn into each `visible` tile.
    fn draw_atlas(
        &self,
        enc: &mut wgpu::CommandEncoder,
        targets: &Targets,
        geometry: Option<&Geometry>,
        atlas: &Atlas,
        cameras: &[PinholeCamera],
        visible: &[bool],
    ) {
        let mut pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
            label: Some("views"),
            color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                view: &targets.color_view,
                depth_slice: None,
                resolve_target: None,
                ops: wgpu::Operations {
                    load: wgpu::LoadOp::Clear(wgpu::Color::TRANSPARENT),
                    store: wgpu::StoreOp::Store,
                },
            })],
            depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                view: &targets.depth_view,
                depth_ops: Some(wgpu::Operations {
                    load: wgpu::LoadOp::Clear(1.0),
                    store: wgpu::StoreOp::Discard,
                }),
                stencil_ops: None,
            }),
            timestamp_writes: None,
            occlusion_query_set: None,
            multiview_mask: None,
        });
        let Some(geometry) = geometry else {
            return;
        };
        let cam_group = &targets.cam_group;
        match geometry {
            Geometry::Depth {
                vertices,
                indices,
                count,
            } => {
                pass.set_pipeline(&self.depth_pipeline);
                pass.set_vertex_buffer(0, vertices.slice(..));
                pass.set_index_buffer(indices.slice(..), wgpu::IndexFormat::Uint32);
                for (k, tile) in atlas.tiles.iter().enumerate() {
                    if !visible[k] {
                        continue;
                    }
                    set_tile(&mut pass, tile, &cameras[tile.camera]);
                    pass.set_bind_group(0, cam_group, &[(k as u64 * CAM_STRIDE) as u32]);
                    pass.draw_indexed(0..*count, 0, 0..1);
                }
            }
            Geometry::Rgb { vertices, groups } => {
                pass.set_pipeline(&self.rgb_pipeline);
                pass.set_vertex_buffer(0, vertices.slice(..));
                for (k, tile) in atlas.tiles.iter().enumerate() {
                    if !visible[k] {
                        continue;
                    }
                    set_tile(&mut pass, tile, &cameras[tile.camera]);
                    pass.set_bind_group(0, cam_group, &[(k as u64 * CAM_STRIDE) as u32]);
                    for (range, group) in groups {
                        pass.set_bind_group(1, group, &[]);
                        pass.draw(range.clone(), 0..1);
                    }
                }
            }
        }
    }

    /// Render targets for atlases of `first`'s size: reused from earlier
    /// calls of the same size (allocating and first-touching hundreds of MB
    /// per call is a large share of a software adapter's time), else new.
    fn take_targets(&self, format: wgpu::TextureFormat, first: &Atlas, buffers: usize) -> Targets {
        let tiles = first.tiles.len() as u64;
        let found = {
            let mut pool = self.pool.lock().unwrap_or_else(|e| e.into_inner());
            pool.iter()
                .position(|t| {
                    t.format == format
                        && (t.width, t.height) == (first.width, first.height)
                        && t.tiles >= tiles
                })
                .map(|i| pool.swap_remove(i))
        };
        let mut t =
            found.unwrap_or_else(|| self.make_targets(format, first.width, first.height, tiles));
        while t.readback.len() < buffers {
            t.readback
                .push(self.make_readback(first.width, first.height));
        }
        t
    }

    /// Keeps `t` for the next call (the most recent few sizes only).
    fn return_targets(&self, t: Targets) {
        let mut pool = self.pool.lock().unwrap_or_else(|e| e.into_inner());
        pool.push(t);
        while pool.len() > POOL_SIZE {
            pool.remove(0);
        }
    }

    fn make_readback(&self, width: u32, height: u32) -> wgpu::Buffer {
        self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("readback"),
            size: padded_row_bytes(width) * height as u64,
            usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
            mapped_at_creation: false,
        })
    }

    fn make_targets(
        &self,
        format: wgpu::TextureFormat,
        width: u32,
        height: u32,
        tiles: u64,
    ) -> Targets {
        let dev = &self.device;
        let size = wgpu::Extent3d {
            width,
            height,
            depth_or_array_layers: 1,
        };
        let color = dev.create_texture(&wgpu::TextureDescriptor {
            label: Some("atlas"),
            size,
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format,
            usage: wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
            view_formats: &[],
        });
        let depth = dev.create_texture(&wgpu::TextureDescriptor {
            label: Some("atlas-depth"),
            size,
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: wgpu::TextureFormat::Depth32Float,
            usage: wgpu::TextureUsages::RENDER_ATTACHMENT,
            view_formats: &[],
        });
        let color_view = color.create_view(&Default::default());
        let depth_view = depth.create_view(&Default::default());
        let uniforms = dev.create_buffer(&wgpu::BufferDescriptor {
            label: Some("cameras"),
            size: tiles * CAM_STRIDE,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let cam_group = dev.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("cameras"),
            layout: &self.cam_layout,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                    buffer: &uniforms,
                    offset: 0,
                    size: wgpu::BufferSize::new(CAM_SIZE),
                }),
            }],
        });
        Targets {
            format,
            width,
            height,
            tiles,
            color,
            color_view,
            depth_view,
            readback: Vec::new(),
            uniforms,
            cam_group,
        }
    }

    /// Maps one atlas's readback buffer and cuts it into tiles.
    fn read_atlas(
        &self,
        buf: &wgpu::Buffer,
        atlas: &Atlas,
        row_bytes: u64,
        index: wgpu::SubmissionIndex,
        sink: &mut dyn FnMut(usize, &[u8]),
    ) -> Result<(), RenderError> {
        let used = row_bytes * atlas.height as u64;
        let (tx, rx) = mpsc::channel();
        buf.map_async(wgpu::MapMode::Read, 0..used, move |r| {
            let _ = tx.send(r);
        });
        self.device
            .poll(wgpu::PollType::Wait {
                submission_index: Some(index),
                timeout: None,
            })
            .map_err(|e| RenderError::Device(format!("{}: waiting for the GPU: {e}", self.info)))?;
        rx.recv()
            .map_err(|_| RenderError::Device(format!("{}: readback never completed", self.info)))?
            .map_err(|e| RenderError::Device(format!("{}: readback failed: {e}", self.info)))?;
        {
            let view = buf
                .get_mapped_range(0..used)
                .map_err(|e| RenderError::Device(format!("{}: readback: {e}", self.info)))?;
            let data: &[u8] = &view;
            let mut tile_bytes = Vec::new();
            for tile in &atlas.tiles {
                let w = tile.width as usize * 4;
                tile_bytes.clear();
                tile_bytes.reserve(w * tile.height as usize);
                for y in 0..tile.height as usize {
                    let o = (tile.y as usize + y) * row_bytes as usize + tile.x as usize * 4;
                    tile_bytes.extend_from_slice(&data[o..o + w]);
                }
                sink(tile.camera, &tile_bytes);
            }
        }
        buf.unmap();
        Ok(())
    }

    /// Uploads the mesh: indexed positions for depth, or per-face expanded
    /// vertices grouped by material (one texture bind group each) for RGB.
    /// `None` when there is nothing to draw.
    fn upload(&self, mesh: &Mesh, rgb: bool) -> Result<Option<Geometry>, RenderError> {
        validate_mesh(mesh)?;
        if mesh.triangles.is_empty() {
            return Ok(None);
        }
        let dev = &self.device;
        if !rgb {
            let vertices = dev.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("positions"),
                contents: bytemuck::cast_slice(&mesh.positions),
                usage: wgpu::BufferUsages::VERTEX,
            });
            let indices = dev.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("indices"),
                contents: bytemuck::cast_slice(&mesh.triangles),
                usage: wgpu::BufferUsages::INDEX,
            });
            let count = (mesh.triangles.len() * 3) as u32;
            return Ok(Some(Geometry::Depth {
                vertices,
                indices,
                count,
            }));
        }
        let (verts, ranges) = expand_rgb(mesh);
        let vertices = dev.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("rgb-vertices"),
            contents: bytemuck::cast_slice(&verts),
            usage: wgpu::BufferUsages::VERTEX,
        });
        let white = Arc::new(crate::mesh::Texture {
            width: 1,
            height: 1,
            rgb: vec![255, 255, 255],
        });
        let mut groups = Vec::with_capacity(ranges.len());
        for (range, texture) in ranges {
            let t = texture.as_ref().unwrap_or(&white);
            let view = self.upload_texture(t);
            let group = dev.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("material"),
                layout: &self.tex_layout,
                entries: &[
                    wgpu::BindGroupEntry {
                        binding: 0,
                        resource: wgpu::BindingResource::TextureView(&view),
                    },
                    wgpu::BindGroupEntry {
                        binding: 1,
                        resource: wgpu::BindingResource::Sampler(&self.sampler),
                    },
                ],
            });
            groups.push((range, group));
        }
        Ok(Some(Geometry::Rgb { vertices, groups }))
    }

    /// Uploads an RGB8 texture as RGBA8 (nearest-downsampled past the size limit).
    fn upload_texture(&self, t: &crate::mesh::Texture) -> wgpu::TextureView {
        let (w, h) = (t.width.max(1), t.height.max(1));
        let scale = (w.max(h) as f64 / self.max_tex as f64).max(1.0);
        let (tw, th) = (
            ((w as f64 / scale) as u32).max(1),
            ((h as f64 / scale) as u32).max(1),
        );
        let valid = t.rgb.len() >= (t.width as usize * t.height as usize * 3) && t.width > 0;
        let mut rgba = Vec::with_capacity((tw * th * 4) as usize);
        for y in 0..th {
            let sy = (y as u64 * h as u64 / th as u64) as usize;
            for x in 0..tw {
                let sx = (x as u64 * w as u64 / tw as u64) as usize;
                let i = (sy * t.width as usize + sx) * 3;
                if valid {
                    rgba.extend_from_slice(&[t.rgb[i], t.rgb[i + 1], t.rgb[i + 2], 255]);
                } else {
                    rgba.extend_from_slice(&[255, 255, 255, 255]);
                }
            }
        }
        let size = wgpu::Extent3d {
            width: tw,
            height: th,
            depth_or_array_layers: 1,
        };
        let tex = self.device.create_texture_with_data(
            &self.queue,
            &wgpu::TextureDescriptor {
                label: Some("material-texture"),
                size,
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format: wgpu::TextureFormat::Rgba8UnormSrgb,
                usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
                view_formats: &[],
            },
            wgpu::util::TextureDataOrder::LayerMajor,
            &rgba,
        );
        tex.create_view(&Default::default())
    }
}

/// Finds an adapter of `options.backends` (high performance preferred) and
/// opens a device with all of its limits.
async fn open_device(
    options: &GpuOptions,
) -> Result<(wgpu::Device, wgpu::Queue, GpuAdapterInfo, wgpu::Limits), RenderError> {
    let mut desc = wgpu::InstanceDescriptor::new_without_display_handle_from_env();
    desc.backends = options.backends.unwrap_or_else(|| {
        wgpu::Backends::from_env().unwrap_or(wgpu::Backends::VULKAN | wgpu::Backends::GL)
    });
    let instance = wgpu::Instance::new(desc);
    let adapter = instance
        .request_adapter(&wgpu::RequestAdapterOptions {
            power_preference: wgpu::PowerPreference::HighPerformance,
            force_fallback_adapter: false,
            compatible_surface: None,
            apply_limit_buckets: false,
        })
        .await
        .map_err(|_| RenderError::NoAdapter)?;
    let info = adapter_info(&adapter.get_info());
    log::info!("wgpu adapter: {info}, driver {}", info.driver);
    let limits = adapter.limits();
    let (device, queue) = adapter
        .request_device(&wgpu::DeviceDescriptor {
            label: Some("viewdex"),
            required_features: wgpu::Features::empty(),
            required_limits: limits.clone(),
            experimental_features: wgpu::ExperimentalFeatures::disabled(),
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        })
        .await
        .map_err(|e| RenderError::Device(format!("{info}: cannot open device: {e}")))?;
    Ok((device, queue, info, limits))
}

/// What the logs and renderer selection know of an adapter.
fn adapter_info(ai: &wgpu::AdapterInfo) -> GpuAdapterInfo {
    GpuAdapterInfo {
        name: ai.name.clone(),
        backend: format!("{:?}", ai.backend),
        kind: match ai.device_type {
            wgpu::DeviceType::DiscreteGpu => GpuKind::Discrete,
            wgpu::DeviceType::IntegratedGpu => GpuKind::Integrated,
            wgpu::DeviceType::VirtualGpu => GpuKind::Virtual,
            wgpu::DeviceType::Cpu => GpuKind::Cpu,
            wgpu::DeviceType::Other => GpuKind::Other,
        },
        driver: format!("{} {}", ai.driver, ai.driver_info)
            .trim()
            .to_string(),
    }
}

/// The camera uniform's layout (group 0, a dynamic offset per camera) and
/// the texture + sampler layout of the RGB pipeline (group 1).
fn bind_group_layouts(device: &wgpu::Device) -> (wgpu::BindGroupLayout, wgpu::BindGroupLayout) {
    let cam_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some("camera"),
        entries: &[wgpu::BindGroupLayoutEntry {
            binding: 0,
            visibility: wgpu::ShaderStages::VERTEX,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Uniform,
                has_dynamic_offset: true,
                min_binding_size: wgpu::BufferSize::new(CAM_SIZE),
            },
            count: None,
        }],
    });
    let tex_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some("texture"),
        entries: &[
            wgpu::BindGroupLayoutEntry {
                binding: 0,
                visibility: wgpu::ShaderStages::FRAGMENT,
                ty: wgpu::BindingType::Texture {
                    sample_type: wgpu::TextureSampleType::Float { filterable: true },
                    view_dimension: wgpu::TextureViewDimension::D2,
                    multisampled: false,
                },
                count: None,
            },
            wgpu::BindGroupLayoutEntry {
                binding: 1,
                visibility: wgpu::ShaderStages::FRAGMENT,
                ty: wgpu::BindingType::Sampler(wgpu::SamplerBindingType::Filtering),
                count: None,
            },
        ],
    });
    (cam_layout, tex_layout)
}

/// The depth pipeline (positions → `R32Uint` depth bits) and the RGB one
/// (expanded vertices → `Rgba8UnormSrgb`).
fn render_pipelines(
    device: &wgpu::Device,
    cam_layout: &wgpu::BindGroupLayout,
    tex_layout: &wgpu::BindGroupLayout,
    options: &GpuOptions,
) -> (wgpu::RenderPipeline, wgpu::RenderPipeline) {
    let common = include_str!("shaders/common.wgsl");
    let depth_src = format!("{common}\n{}", include_str!("shaders/depth.wgsl"));
    let rgb_src = format!("{common}\n{}", include_str!("shaders/rgb.wgsl"));
    let depth_module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some("depth.wgsl"),
        source: wgpu::ShaderSource::Wgsl(depth_src.into()),
    });
    let rgb_module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some("rgb.wgsl"),
        source: wgpu::ShaderSource::Wgsl(rgb_src.into()),
    });
    let depth_pipeline = render_pipeline(
        device,
        "depth",
        &[Some(cam_layout)],
        &depth_module,
        wgpu::VertexBufferLayout {
            array_stride: 12,
            step_mode: wgpu::VertexStepMode::Vertex,
            attributes: &wgpu::vertex_attr_array![0 => Float32x3],
        },
        wgpu::TextureFormat::R32Uint,
        options.cull_back_faces,
    );
    let rgb_pipeline = render_pipeline(
        device,
        "rgb",
        &[Some(cam_layout), Some(tex_layout)],
        &rgb_module,
        wgpu::VertexBufferLayout {
            array_stride: std::mem::size_of::<RgbVertex>() as u64,
            step_mode: wgpu::VertexStepMode::Vertex,
            attributes: &wgpu::vertex_attr_array![
                0 => Float32x3, 1 => Float32x3, 2 => Float32x2, 3 => Float32x3
            ],
        },
        wgpu::TextureFormat::Rgba8UnormSrgb,
        options.cull_back_faces,
    );
    (depth_pipeline, rgb_pipeline)
}

/// A pipeline (and its layout) named `label`: `module`'s `vs_main` over one
/// `vertex` buffer, `fs_main` into one `format` target, z-tested on
/// `Depth32Float`.
fn render_pipeline(
    device: &wgpu::Device,
    label: &str,
    bind_group_layouts: &[Option<&wgpu::BindGroupLayout>],
    module: &wgpu::ShaderModule,
    vertex: wgpu::VertexBufferLayout<'_>,
    format: wgpu::TextureFormat,
    cull_back_faces: bool,
) -> wgpu::RenderPipeline {
    let primitive = wgpu::PrimitiveState {
        topology: wgpu::PrimitiveTopology::TriangleList,
        // Object-frame CCW stays CCW in camera space (a rotation) and, since
        // NDC y = -camera y compensates the mirrored image plane, in NDC too.
        front_face: wgpu::FrontFace::Ccw,
        cull_mode: cull_back_faces.then_some(wgpu::Face::Back),
        ..Default::default()
    };
    let depth_stencil = Some(wgpu::DepthStencilState {
        format: wgpu::TextureFormat::Depth32Float,
        depth_write_enabled: Some(true),
        depth_compare: Some(wgpu::CompareFunction::Less),
        stencil: Default::default(),
        bias: Default::default(),
    });
    let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
        label: Some(label),
        bind_group_layouts,
        immediate_size: 0,
    });
    device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
        label: Some(label),
        layout: Some(&layout),
        vertex: wgpu::VertexState {
            module,
            entry_point: Some("vs_main"),
            compilation_options: Default::default(),
            buffers: &[Some(vertex)],
        },
        primitive,
        depth_stencil,
        multisample: Default::default(),
        fragment: Some(wgpu::FragmentState {
            module,
            entry_point: Some("fs_main"),
            compilation_options: Default::default(),
            targets: &[Some(wgpu::ColorTargetState {
                format,
                blend: None,
                write_mask: wgpu::ColorWrites::ALL,
            })],
        }),
        multiview_mask: None,
        cache: None,
    })
}

impl Renderer for GpuRenderer {
    fn name(&self) -> String {
        format!("gpu: {} ({})", self.info.name, self.info.backend)
    }

    fn depth(
        &self,
        mesh: &Mesh,
        cameras: &[PinholeCamera],
    ) -> Result<Vec<DepthImage>, RenderError> {
        let mut out: Vec<DepthImage> = cameras
            .iter()
            .map(|c| DepthImage {
                width: c.width,
                height: c.height,
                data: Vec::new(),
            })
            .collect();
        self.render_views(mesh, cameras, None, &mut |i, bytes| {
            out[i].data = bytes
                .chunks_exact(4)
                .map(|b| f32::from_bits(u32::from_le_bytes([b[0], b[1], b[2], b[3]])))
                .collect();
        })?;
        for img in &mut out {
            if img.data.is_empty() {
                img.data = vec![0.0; img.width as usize * img.height as usize];
            }
        }
        Ok(out)
    }

    fn rgb(
        &self,
        mesh: &Mesh,
        cameras: &[PinholeCamera],
        shading: &Shading,
    ) -> Result<Vec<RgbImage>, RenderError> {
        if let Background::Image(bg) = &shading.background {
            if bg.width == 0
                || bg.height == 0
                || bg.data.len() != bg.width as usize * bg.height as usize * 3
            {
                return Err(RenderError::Invalid(format!(
                    "background image {}x{} has {} bytes, expected width*height*3",
                    bg.width,
                    bg.height,
                    bg.data.len()
                )));
            }
        }
        let mut out: Vec<RgbImage> = cameras
            .iter()
            .map(|c| RgbImage {
                width: c.width,
                height: c.height,
                data: Vec::new(),
            })
            .collect();
        let mut rgba: Vec<Option<Vec<u8>>> = vec![None; cameras.len()];
        self.render_views(mesh, cameras, Some(shading), &mut |i, bytes| {
            rgba[i] = Some(bytes.to_vec());
        })?;
        for (img, px) in out.iter_mut().zip(rgba) {
            img.data = composite(img.width, img.height, px.as_deref(), &shading.background);
        }
        Ok(out)
    }
}

/// How many sets of render targets stay allocated between calls.
const POOL_SIZE: usize = 2;

/// An atlas-sized colour and depth target with its readback buffers and
/// camera uniforms, kept between calls of the same size.
struct Targets {
    format: wgpu::TextureFormat,
    width: u32,
    height: u32,
    tiles: u64,
    color: wgpu::Texture,
    color_view: wgpu::TextureView,
    depth_view: wgpu::TextureView,
    readback: Vec<wgpu::Buffer>,
    uniforms: wgpu::Buffer,
    cam_group: wgpu::BindGroup,
}

/// Uploaded geometry of one call.
enum Geometry {
    Depth {
        vertices: wgpu::Buffer,
        indices: wgpu::Buffer,
        count: u32,
    },
    Rgb {
        vertices: wgpu::Buffer,
        groups: Vec<(std::ops::Range<u32>, wgpu::BindGroup)>,
    },
}

/// One vertex of the expanded RGB mesh.
#[repr(C)]
#[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable)]
struct RgbVertex {
    pos: [f32; 3],
    normal: [f32; 3],
    uv: [f32; 2],
    color: [f32; 3],
}

/// Expands the mesh to three vertices per face (face normal, material colour,
/// uv), sorted by material; returns the vertex ranges with each range's texture.
fn expand_rgb(mesh: &Mesh) -> (Vec<RgbVertex>, Vec<RangeTexture>) {
    let default = crate::mesh::Material::default();
    let has_uv = mesh.uvs.len() == mesh.positions.len();
    let mut order: Vec<usize> = (0..mesh.triangles.len()).collect();
    let mat_key = |t: usize| mesh.material_ids.get(t).copied().unwrap_or(u32::MAX);
    order.sort_by_key(|&t| mat_key(t));
    let mut verts = Vec::with_capacity(order.len() * 3);
    let mut ranges: Vec<RangeTexture> = Vec::new();
    let mut current: Option<u32> = None;
    for &t in &order {
        let key = mat_key(t);
        let mat = mesh.material_of(t).unwrap_or(&default);
        let texture = if has_uv { mat.texture.clone() } else { None };
        if current != Some(key) {
            let start = verts.len() as u32;
            ranges.push((start..start, texture.clone()));
            current = Some(key);
        }
        // Same as the CPU renderer: diffuse × texel (linearised by the sRGB
        // texture format) × light, encoded to sRGB by the target format.
        let color = mat.diffuse;
        let [a, b, c] = mesh.triangles[t].map(|i| mesh.positions[i as usize]);
        let normal = face_normal(a, b, c);
        for (k, p) in [a, b, c].into_iter().enumerate() {
            let uv = if has_uv {
                mesh.uvs[mesh.triangles[t][k] as usize]
            } else {
                [0.0; 2]
            };
            verts.push(RgbVertex {
                pos: p,
                normal,
                uv,
                color,
            });
        }
        let end = verts.len() as u32;
        if let Some(r) = ranges.last_mut() {
            r.0.end = end;
        }
    }
    (verts, ranges)
}

type RangeTexture = (std::ops::Range<u32>, Option<Arc<crate::mesh::Texture>>);

/// Unit normal of a CCW triangle (zero for a degenerate one).
fn face_normal(a: [f32; 3], b: [f32; 3], c: [f32; 3]) -> [f32; 3] {
    let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    let v = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
    let n = [
        u[1] * v[2] - u[2] * v[1],
        u[2] * v[0] - u[0] * v[2],
        u[0] * v[1] - u[1] * v[0],
    ];
    let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
    if len > 0.0 && len.is_finite() {
        [n[0] / len, n[1] / len, n[2] / len]
    } else {
        [0.0; 3]
    }
}

/// Background where alpha is 0 (nothing drawn), the render elsewhere.
fn composite(w: u32, h: u32, rgba: Option<&[u8]>, bg: &Background) -> Vec<u8> {
    let (w, h) = (w as usize, h as usize);
    let mut out = vec![0u8; w * h * 3];
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            let px = rgba.map(|p| &p[i * 4..i * 4 + 4]);
            let rgb = match px {
                Some(p) if p[3] != 0 => [p[0], p[1], p[2]],
                _ => background_at(bg, x, y, w, h),
            };
            out[i * 3..i * 3 + 3].copy_from_slice(&rgb);
        }
    }
    out
}

/// Background colour of output pixel (x, y): the colour, or the image
/// stretched to w×h by nearest neighbour (source pixel floor(x·bw/w)).
fn background_at(bg: &Background, x: usize, y: usize, w: usize, h: usize) -> [u8; 3] {
    match bg {
        Background::Color(c) => *c,
        Background::Image(img) => {
            let (bw, bh) = (img.width as usize, img.height as usize);
            let sx = (x * bw / w).min(bw - 1);
            let sy = (y * bh / h).min(bh - 1);
            let i = (sy * bw + sx) * 3;
            [img.data[i], img.data[i + 1], img.data[i + 2]]
        }
    }
}

/// Rejects meshes that would index out of bounds or carry non-finite vertices.
fn validate_mesh(mesh: &Mesh) -> Result<(), RenderError> {
    let n = mesh.positions.len() as u64;
    if let Some((t, tri)) = mesh
        .triangles
        .iter()
        .enumerate()
        .find(|(_, tri)| tri.iter().any(|&i| i as u64 >= n))
    {
        return Err(RenderError::Invalid(format!(
            "mesh triangle {t} indexes {tri:?} but the mesh has {n} vertices"
        )));
    }
    if let Some(i) = mesh
        .positions
        .iter()
        .position(|p| p.iter().any(|c| !c.is_finite()))
    {
        return Err(RenderError::Invalid(format!(
            "mesh vertex {i} is not finite: {:?}",
            mesh.positions[i]
        )));
    }
    Ok(())
}

/// Centre and radius of a sphere around the mesh (from its box), for near/far planes.
fn bounding_sphere(mesh: &Mesh) -> ([f64; 3], f64) {
    match mesh.bounds() {
        Some(b) => {
            let c = b.center().map(f64::from);
            let s = b.size().map(f64::from);
            let r = 0.5 * (s[0] * s[0] + s[1] * s[1] + s[2] * s[2]).sqrt();
            (c, r)
        }
        None => ([0.0; 3], 0.0),
    }
}

/// The `Cam` uniform of one camera (28 floats), or `None` when the whole mesh
/// lies behind the near plane.
fn camera_uniform(
    cam: &PinholeCamera,
    (center, radius): ([f64; 3], f64),
    near_min: f32,
    rgb: Option<&Shading>,
) -> Option<[f32; 28]> {
    let r = &cam.pose.rotation;
    let t = &cam.pose.translation;
    let zc = (0..3).map(|k| r[(2, k)] * center[k]).sum::<f64>() + t[2];
    let margin = 1e-3 * radius + 1e-6;
    let near = (zc - radius - margin).max(near_min as f64);
    let far = zc + radius + margin;
    if far <= near {
        return None;
    }
    let (w, h) = (cam.width as f64, cam.height as f64);
    let mut u = [0f32; 28];
    for row in 0..3 {
        for k in 0..3 {
            u[row * 4 + k] = r[(row, k)] as f32;
        }
        u[row * 4 + 3] = t[row] as f32;
    }
    u[12] = (2.0 * cam.fx / w) as f32;
    u[13] = (2.0 * cam.cx / w - 1.0) as f32;
    u[14] = (-2.0 * cam.fy / h) as f32;
    u[15] = (1.0 - 2.0 * cam.cy / h) as f32;
    u[16] = near as f32;
    u[17] = far as f32;
    u[18] = (far / (far - near)) as f32;
    if let Some(s) = rgb {
        let l = s.light_dir.map(f64::from);
        let len = (l[0] * l[0] + l[1] * l[1] + l[2] * l[2]).sqrt();
        if len > 0.0 && len.is_finite() {
            for k in 0..3 {
                u[20 + k] = (l[k] / len) as f32;
            }
        }
        u[24] = s.ambient;
        u[25] = s.diffuse;
    }
    Some(u)
}

/// Encodes the copy of an atlas's colour target into readback buffer `buf`
/// (rows of `row_bytes`).
fn copy_atlas(
    enc: &mut wgpu::CommandEncoder,
    color: &wgpu::Texture,
    buf: &wgpu::Buffer,
    row_bytes: u64,
    atlas: &Atlas,
) {
    enc.copy_texture_to_buffer(
        wgpu::TexelCopyTextureInfo {
            texture: color,
            mip_level: 0,
            origin: wgpu::Origin3d::ZERO,
            aspect: wgpu::TextureAspect::All,
        },
        wgpu::TexelCopyBufferInfo {
            buffer: buf,
            layout: wgpu::TexelCopyBufferLayout {
                offset: 0,
                bytes_per_row: Some(row_bytes as u32),
                rows_per_image: Some(atlas.height),
            },
        },
        wgpu::Extent3d {
            width: atlas.width,
            height: atlas.height,
            depth_or_array_layers: 1,
        },
    );
}

/// Restricts drawing to one camera's tile of the atlas.
fn set_tile(pass: &mut wgpu::RenderPass<'_>, tile: &Tile, cam: &PinholeCamera) {
    debug_assert_eq!((tile.width, tile.height), (cam.width, cam.height));
    pass.set_viewport(
        tile.x as f32,
        tile.y as f32,
        tile.width as f32,
        tile.height as f32,
        0.0,
        1.0,
    );
    pass.set_scissor_rect(tile.x, tile.y, tile.width, tile.height);
}

/// Bytes per readback row: 4 bytes per texel, padded to wgpu's copy alignment.
fn padded_row_bytes(width: u32) -> u64 {
    let a = wgpu::COPY_BYTES_PER_ROW_ALIGNMENT as u64;
    (width as u64 * 4).div_ceil(a) * a
}

/// One camera's place in an atlas.
#[derive(Clone, Debug, PartialEq)]
struct Tile {
    camera: usize,
    x: u32,
    y: u32,
    width: u32,
    height: u32,
}

/// One render target holding several cameras' views.
#[derive(Clone, Debug, PartialEq)]
struct Atlas {
    width: u32,
    height: u32,
    tiles: Vec<Tile>,
}

/// Packs the cameras into as few atlases as the size limits allow: a grid of
/// cells as large as the largest camera, the first atlas the largest.
fn plan_atlases(
    cameras: &[PinholeCamera],
    max_dim: u32,
    max_buffer: u64,
) -> Result<Vec<Atlas>, RenderError> {
    for (i, c) in cameras.iter().enumerate() {
        if c.width == 0 || c.height == 0 {
            return Err(RenderError::Invalid(format!(
                "camera {i} has an empty image size {}x{}",
                c.width, c.height
            )));
        }
        let finite = [c.fx, c.fy, c.cx, c.cy].iter().all(|v| v.is_finite())
            && c.pose.rotation.iter().all(|v| v.is_finite())
            && c.pose.translation.iter().all(|v| v.is_finite());
        if !finite || c.fx == 0.0 || c.fy == 0.0 {
            return Err(RenderError::Invalid(format!(
                "camera {i} has non-finite or zero intrinsics/pose"
            )));
        }
    }
    let Some(cell_w) = cameras.iter().map(|c| c.width).max() else {
        return Ok(Vec::new());
    };
    let cell_h = cameras.iter().map(|c| c.height).max().unwrap_or(1);
    if cell_w > max_dim || cell_h > max_dim {
        return Err(RenderError::Invalid(format!(
            "image size {cell_w}x{cell_h} exceeds the GPU's maximum texture size {max_dim}"
        )));
    }
    let cols_max = max_dim / cell_w;
    let mut rows_max = max_dim / cell_h;
    // The readback buffer must fit too.
    let row_bytes = padded_row_bytes(cols_max * cell_w);
    let rows_fit = (max_buffer / (row_bytes * cell_h as u64)).min(u32::MAX as u64) as u32;
    rows_max = rows_max.min(rows_fit);
    if rows_max == 0 {
        return Err(RenderError::Invalid(format!(
            "image size {cell_w}x{cell_h} exceeds the GPU's maximum buffer size {max_buffer}"
        )));
    }
    let per_atlas = (cols_max * rows_max) as usize;
    // Columns fixed by the first (fullest) atlas, so that every later atlas
    // fits inside the first one's render targets.
    let n0 = cameras.len().min(per_atlas) as u32;
    let cols = ((n0 as f64).sqrt().ceil() as u32).clamp(1, cols_max);
    let cols = if n0.div_ceil(cols) > rows_max {
        cols_max
    } else {
        cols
    };
    let mut atlases = Vec::new();
    for (chunk_i, chunk) in cameras.chunks(per_atlas).enumerate() {
        let n = chunk.len() as u32;
        let rows = n.div_ceil(cols);
        let tiles = chunk
            .iter()
            .enumerate()
            .map(|(k, c)| Tile {
                camera: chunk_i * per_atlas + k,
                x: (k as u32 % cols) * cell_w,
                y: (k as u32 / cols) * cell_h,
                width: c.width,
                height: c.height,
            })
            .collect();
        atlases.push(Atlas {
            width: cols * cell_w,
            height: rows * cell_h,
            tiles,
        });
    }
    Ok(atlases)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Pose;
    use nalgebra::{Matrix3, Vector3};

    fn cam(w: u32, h: u32) -> PinholeCamera {
        PinholeCamera {
            pose: Pose::new(Matrix3::identity(), Vector3::new(0.0, 0.0, 2.0)),
            fx: 100.0,
            fy: 100.0,
            cx: w as f64 / 2.0,
            cy: h as f64 / 2.0,
            width: w,
            height: h,
        }
    }

    #[test]
    fn atlas_plan_covers_every_camera_once_without_overlap() {
        let cams: Vec<_> = (0..324).map(|_| cam(224, 224)).collect();
        let plan = plan_atlases(&cams, 2048, 1 << 28).unwrap();
        // 9×9 cells of 224 fit into 2048: 81 per atlas, 4 atlases.
        assert_eq!(plan.len(), 4);
        let mut seen = vec![false; cams.len()];
        for a in &plan {
            assert!(a.width <= 2048 && a.height <= 2048);
            for (i, t) in a.tiles.iter().enumerate() {
                assert!(!seen[t.camera]);
                seen[t.camera] = true;
                assert!(t.x + t.width <= a.width && t.y + t.height <= a.height);
                for u in &a.tiles[i + 1..] {
                    let apart = t.x + t.width <= u.x
                        || u.x + u.width <= t.x
                        || t.y + t.height <= u.y
                        || u.y + u.height <= t.y;
                    assert!(apart, "{t:?} overlaps {u:?}");
                }
            }
        }
        assert!(seen.iter().all(|&s| s));
        for cams in [100usize, 82, 5] {
            let cs: Vec<_> = (0..cams).map(|_| cam(224, 224)).collect();
            let plan = plan_atlases(&cs, 2048, 1 << 28).unwrap();
            let (w0, h0) = (plan[0].width, plan[0].height);
            assert!(plan.iter().all(|a| a.width <= w0 && a.height <= h0));
        }
    }

    #[test]
    fn atlas_plan_respects_buffer_limit_and_rejects_oversize() {
        let cams: Vec<_> = (0..10).map(|_| cam(64, 64)).collect();
        // One 64-px row of 4096/64 cells = 16 KiB per pixel row; allow 2 cell rows.
        let limit = padded_row_bytes(4096) * 64 * 2;
        let plan = plan_atlases(&cams, 4096, limit).unwrap();
        assert!(plan
            .iter()
            .all(|a| padded_row_bytes(a.width) * a.height as u64 <= limit));
        assert!(plan_atlases(&[cam(5000, 10)], 4096, 1 << 30).is_err());
        assert!(plan_atlases(&[cam(0, 10)], 4096, 1 << 30).is_err());
        assert!(plan_atlases(&[], 4096, 1 << 30).unwrap().is_empty());
    }

    #[test]
    fn projection_maps_pixel_centres_to_ndc() {
        let c = cam(64, 48);
        let u = camera_uniform(&c, ([0.0; 3], 0.5), 1e-3, None).unwrap();
        // A camera-frame point projecting to pixel (u, v) must land on
        // NDC x = 2u/W - 1, y = 1 - 2v/H.
        let p = [0.13f64, -0.07, 2.1];
        let (pu, pv) = (c.fx * p[0] / p[2] + c.cx, c.fy * p[1] / p[2] + c.cy);
        let clip_x = u[12] as f64 * p[0] + u[13] as f64 * p[2];
        let clip_y = u[14] as f64 * p[1] + u[15] as f64 * p[2];
        assert!((clip_x / p[2] - (2.0 * pu / 64.0 - 1.0)).abs() < 1e-6);
        assert!((clip_y / p[2] - (1.0 - 2.0 * pv / 48.0)).abs() < 1e-6);
        // Near and far bracket the sphere (centre at z = 2, radius 0.5).
        assert!(u[16] < 1.5 && u[16] > 1.49 && u[17] > 2.5 && u[17] < 2.51);
        // Entirely behind the camera: nothing to draw.
        let mut behind = c;
        behind.pose.translation = Vector3::new(0.0, 0.0, -3.0);
        assert!(camera_uniform(&behind, ([0.0; 3], 0.5), 1e-3, None).is_none());
    }

    #[test]
    fn background_image_is_stretched_nearest() {
        let bg = Background::Image(RgbImage {
            width: 2,
            height: 1,
            data: vec![10, 10, 10, 200, 200, 200],
        });
        let out = composite(4, 2, None, &bg);
        assert_eq!(&out[0..3], &[10, 10, 10]);
        assert_eq!(&out[3..6], &[10, 10, 10]);
        assert_eq!(&out[6..9], &[200, 200, 200]);
        assert_eq!(&out[21..24], &[200, 200, 200]);
    }

    #[test]
    fn rgb_expansion_groups_by_material() {
        let mut m = Mesh::from_triangles(
            vec![[0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            vec![[0, 1, 2], [0, 2, 3], [0, 1, 3]],
        );
        m.materials = vec![
            crate::mesh::Material {
                diffuse: [1.0, 0.0, 0.0],
                ..Default::default()
            },
            crate::mesh::Material {
                diffuse: [0.0, 1.0, 0.0],
                ..Default::default()
            },
        ];
        m.material_ids = vec![1, 0, 1];
        let (v, r) = expand_rgb(&m);
        assert_eq!(v.len(), 9);
        assert_eq!(
            r.iter().map(|x| x.0.clone()).collect::<Vec<_>>(),
            [0..3, 3..9]
        );
        assert_eq!(v[0].color, [1.0, 0.0, 0.0]);
        assert_eq!(v[3].color, [0.0, 1.0, 0.0]);
        assert_eq!(v[0].normal, [1.0, 0.0, 0.0]);
    }
}
