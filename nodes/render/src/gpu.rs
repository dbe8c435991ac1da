//! The wgpu backend: the same images as the CPU rasterizer, drawn by a GPU (or by Mesa's
//! lavapipe on CPU-only machines). Shader: `shaders/render_mesh.wgsl`.
//!
//! The mesh is uploaded as one vertex per triangle corner (position, area-weighted vertex
//! normal, triangle index), drawn without culling into an `Rgba32Float` target (unit normal +
//! depth value) and an `R32Uint` target (triangle index) with a `Depth32Float` less-than test
//! (ties keep the first triangle, as on the CPU), then read back.

use std::sync::OnceLock;

use econ_types::{Camera, DepthMap, FaceIndexMap, Mask, Mesh, NormalMap};

use crate::view::{ScreenMap, Viewpoint};
use crate::{Rendered, RenderError, SHADER_WGSL};

#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Corner {
    position_in_world: [f32; 3],
    normal_in_world: [f32; 3],
    face: u32,
}

#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct ViewUniform {
    right: [f32; 4],
    up: [f32; 4],
    toward: [f32; 4],
    depth_axis: [f32; 4],
    ndc: [f32; 4],
    depth_range: [f32; 4],
}

const NORMAL_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba32Float;
const FACE_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::R32Uint;
const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;

/// A device with the render pipeline built. Cheap to share; every render makes its own
/// resources, so one renderer may serve several threads.
pub struct GpuRenderer {
    device: wgpu::Device,
    queue: wgpu::Queue,
    pipeline: wgpu::RenderPipeline,
    bind_group_layout: wgpu::BindGroupLayout,
    adapter_name: String,
    max_texture_side: u32,
    max_buffer_bytes: u64,
}

fn gpu_error(e: impl std::fmt::Display) -> RenderError {
    RenderError::Gpu(e.to_string())
}

impl GpuRenderer {
    /// Opens the first adapter of the Vulkan or GL backends. `Err(NoAdapter)` when there is none.
    pub fn new() -> Result<GpuRenderer, RenderError> {
        let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
        desc.backends = wgpu::Backends::VULKAN | wgpu::Backends::GL;
        let instance = wgpu::Instance::new(desc);
        let adapter = pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions::default()))
            .map_err(|_| RenderError::NoAdapter)?;
        let info = adapter.get_info();
        let limits = adapter.limits();
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("econ-render"),
            required_limits: limits.clone(),
            ..Default::default()
        }))
        .map_err(gpu_error)?;
        let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("render_mesh.wgsl"),
            source: wgpu::ShaderSource::Wgsl(SHADER_WGSL.into()),
        });
        let bind_group_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("view"),
            entries: &[wgpu::BindGroupLayoutEntry {
                binding: 0,
                visibility: wgpu::ShaderStages::VERTEX,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Uniform,
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            }],
        });
        let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("render_mesh"),
            bind_group_layouts: &[Some(&bind_group_layout)],
            immediate_size: 0,
        });
        let attributes = wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3, 2 => Uint32];
        let pipeline = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("render_mesh"),
            layout: Some(&layout),
            vertex: wgpu::VertexState {
                module: &module,
                entry_point: Some("vs_main"),
                compilation_options: Default::default(),
                buffers: &[Some(wgpu::VertexBufferLayout {
                    array_stride: std::mem::size_of::<Corner>() as u64,
                    step_mode: wgpu::VertexStepMode::Vertex,
                    attributes: &attributes,
                })],
            },
            primitive: wgpu::PrimitiveState {
                topology: wgpu::PrimitiveTopology::TriangleList,
                cull_mode: None,
                ..Default::default()
            },
            depth_stencil: Some(wgpu::DepthStencilState {
                format: DEPTH_FORMAT,
                depth_write_enabled: Some(true),
                depth_compare: Some(wgpu::CompareFunction::Less),
                stencil: Default::default(),
                bias: Default::default(),
            }),
            multisample: Default::default(),
            fragment: Some(wgpu::FragmentState {
                module: &module,
                entry_point: Some("fs_main"),
                compilation_options: Default::default(),
                targets: &[
                    Some(wgpu::ColorTargetState { format: NORMAL_FORMAT, blend: None, write_mask: wgpu::ColorWrites::ALL }),
                    Some(wgpu::ColorTargetState { format: FACE_FORMAT, blend: None, write_mask: wgpu::ColorWrites::ALL }),
                ],
            }),
            multiview_mask: None,
            cache: None,
        });
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(gpu_error(e));
        }
        Ok(GpuRenderer {
            device,
            queue,
            pipeline,
            bind_group_layout,
            adapter_name: format!("{} ({:?}, {:?})", info.name, info.backend, info.device_type),
            max_texture_side: limits.max_texture_dimension_2d,
            max_buffer_bytes: limits.max_buffer_size,
        })
    }

    /// The process-wide renderer, opened on first use; the error repeats on every call when
    /// no adapter could be opened.
    pub fn shared() -> Result<&'static GpuRenderer, RenderError> {
        static SHARED: OnceLock<Result<GpuRenderer, String>> = OnceLock::new();
        match SHARED.get_or_init(|| GpuRenderer::new().map_err(|e| e.to_string())) {
            Ok(r) => Ok(r),
            Err(e) if e == &RenderError::NoAdapter.to_string() => Err(RenderError::NoAdapter),
            Err(e) => Err(RenderError::Gpu(e.clone())),
        }
    }

    /// Adapter name, backend and device type, e.g. `llvmpipe (LLVM 15.0.6, 256 bits) (Vulkan, Cpu)`.
    pub fn adapter_name(&self) -> &str {
        &self.adapter_name
    }

    /// Renders one view; same conventions and outputs as [`crate::try_render_view_cpu`].
    pub fn render(&self, mesh: &Mesh, camera: &Camera, viewpoint: Viewpoint) -> Result<Rendered, RenderError> {
        let normals = crate::area_weighted_vertex_normals(mesh);
        self.render_with_normals(mesh, camera, viewpoint, &normals)
    }

    /// [`GpuRenderer::render`] with precomputed unit vertex normals (one per position).
    pub fn render_with_normals(
        &self,
        mesh: &Mesh,
        camera: &Camera,
        viewpoint: Viewpoint,
        vertex_normals: &[[f64; 3]],
    ) -> Result<Rendered, RenderError> {
        crate::check_vertex_normals(mesh, vertex_normals)?;
        let map = ScreenMap::new(camera, viewpoint)?;
        let (width, height) = (map.width, map.height);
        let depth_kind = crate::view::depth_kind(camera);
        let normal_row_bytes = aligned_row_bytes(width, 16);
        let face_row_bytes = aligned_row_bytes(width, 4);
        if width.max(height) > self.max_texture_side || normal_row_bytes * height as u64 > self.max_buffer_bytes {
            return Err(RenderError::Gpu(format!(
                "{width}×{height} exceeds the adapter's limits ({} px per side, {} buffer bytes)",
                self.max_texture_side, self.max_buffer_bytes
            )));
        }

        // The triangles the CPU rasterizer would draw, one vertex per corner.
        let screen = crate::cpu::project_vertices(mesh, &map);
        let mut corners = Vec::with_capacity(mesh.triangles.len() * 3);
        let (mut closeness_min, mut closeness_max) = (f64::INFINITY, f64::NEG_INFINITY);
        for (face_idx, tri) in mesh.triangles.iter().enumerate() {
            if tri.iter().any(|&v| v as usize >= mesh.positions.len()) {
                continue;
            }
            let usable = tri.iter().all(|&v| {
                let s = &screen[v as usize];
                s.in_front && s.sx.is_finite() && s.sy.is_finite() && s.closeness.is_finite()
            });
            if !usable {
                continue;
            }
            for &v in tri {
                let s = &screen[v as usize];
                let measure = if map.perspective { s.depth } else { s.closeness };
                closeness_min = closeness_min.min(measure);
                closeness_max = closeness_max.max(measure);
                let n = vertex_normals[v as usize];
                corners.push(Corner {
                    position_in_world: mesh.positions[v as usize],
                    normal_in_world: n.map(|x| x as f32),
                    face: face_idx as u32,
                });
            }
        }
        if corners.is_empty() {
            return Ok(Rendered::empty(width, height, depth_kind));
        }
        let uniform = view_uniform(&map, closeness_min, closeness_max);

        let scope = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let device = &self.device;
        let vertex_buffer = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("corners"),
            size: std::mem::size_of_val(corners.as_slice()) as u64,
            usage: wgpu::BufferUsages::VERTEX | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        self.queue.write_buffer(&vertex_buffer, 0, bytemuck::cast_slice(&corners));
        let uniform_buffer = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("view"),
            size: std::mem::size_of::<ViewUniform>() as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        self.queue.write_buffer(&uniform_buffer, 0, bytemuck::bytes_of(&uniform));
        let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("view"),
            layout: &self.bind_group_layout,
            entries: &[wgpu::BindGroupEntry { binding: 0, resource: uniform_buffer.as_entire_binding() }],
        });
        let size = wgpu::Extent3d { width, height, depth_or_array_layers: 1 };
        let target = |label: &str, format: wgpu::TextureFormat, extra: wgpu::TextureUsages| {
            device.create_texture(&wgpu::TextureDescriptor {
                label: Some(label),
                size,
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format,
                usage: wgpu::TextureUsages::RENDER_ATTACHMENT | extra,
                view_formats: &[],
            })
        };
        let normal_texture = target("normal_and_depth", NORMAL_FORMAT, wgpu::TextureUsages::COPY_SRC);
        let face_texture = target("face", FACE_FORMAT, wgpu::TextureUsages::COPY_SRC);
        let depth_texture = target("depth_buffer", DEPTH_FORMAT, wgpu::TextureUsages::empty());
        let normal_view = normal_texture.create_view(&Default::default());
        let face_view = face_texture.create_view(&Default::default());
        let depth_view = depth_texture.create_view(&Default::default());
        let readback = |label: &str, bytes: u64| {
            device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: bytes,
                usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
                mapped_at_creation: false,
            })
        };
        let normal_readback = readback("normal readback", normal_row_bytes * height as u64);
        let face_readback = readback("face readback", face_row_bytes * height as u64);

        let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("render_mesh") });
        {
            let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("render_mesh"),
                color_attachments: &[
                    Some(wgpu::RenderPassColorAttachment {
                        view: &normal_view,
                        depth_slice: None,
                        resolve_target: None,
                        ops: wgpu::Operations { load: wgpu::LoadOp::Clear(wgpu::Color::TRANSPARENT), store: wgpu::StoreOp::Store },
                    }),
                    Some(wgpu::RenderPassColorAttachment {
                        view: &face_view,
                        depth_slice: None,
                        resolve_target: None,
                        ops: wgpu::Operations {
                            load: wgpu::LoadOp::Clear(wgpu::Color { r: u32::MAX as f64, g: 0.0, b: 0.0, a: 0.0 }),
                            store: wgpu::StoreOp::Store,
                        },
                    }),
                ],
                depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                    view: &depth_view,
                    depth_ops: Some(wgpu::Operations { load: wgpu::LoadOp::Clear(1.0), store: wgpu::StoreOp::Discard }),
                    stencil_ops: None,
                }),
                timestamp_writes: None,
                occlusion_query_set: None,
                multiview_mask: None,
            });
            pass.set_pipeline(&self.pipeline);
            pass.set_bind_group(0, &bind_group, &[]);
            pass.set_vertex_buffer(0, vertex_buffer.slice(..));
            pass.draw(0..corners.len() as u32, 0..1);
        }
        for (texture, buffer, row_bytes) in
            [(&normal_texture, &normal_readback, normal_row_bytes), (&face_texture, &face_readback, face_row_bytes)]
        {
            encoder.copy_texture_to_buffer(
                wgpu::TexelCopyTextureInfo { texture, mip_level: 0, origin: wgpu::Origin3d::ZERO, aspect: wgpu::TextureAspect::All },
                wgpu::TexelCopyBufferInfo {
                    buffer,
                    layout: wgpu::TexelCopyBufferLayout { offset: 0, bytes_per_row: Some(row_bytes as u32), rows_per_image: Some(height) },
                },
                size,
            );
        }
        self.queue.submit([encoder.finish()]);
        for buffer in [&normal_readback, &face_readback] {
            buffer.slice(..).map_async(wgpu::MapMode::Read, |_| {});
        }
        self.device.poll(wgpu::PollType::wait_indefinitely()).map_err(gpu_error)?;
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(gpu_error(e));
        }

        let n_pixels = width as usize * height as usize;
        let mut normal_in_world = vec![[0.0f32; 3]; n_pixels];
        let mut mask = vec![false; n_pixels];
        let mut depth = vec![f32::NAN; n_pixels];
        let mut face = vec![FaceIndexMap::BACKGROUND; n_pixels];
        {
            let normal_bytes = normal_readback.slice(..).get_mapped_range().map_err(gpu_error)?;
            let face_bytes = face_readback.slice(..).get_mapped_range().map_err(gpu_error)?;
            for row in 0..height as usize {
                // Mapped memory need not be aligned for f32/u32: decode bytes.
                let face_row = &face_bytes[row * face_row_bytes as usize..][..width as usize * 4];
                let normal_row = &normal_bytes[row * normal_row_bytes as usize..][..width as usize * 16];
                let f32_at = |o: usize| f32::from_ne_bytes([normal_row[o], normal_row[o + 1], normal_row[o + 2], normal_row[o + 3]]);
                for col in 0..width as usize {
                    let i = row * width as usize + col;
                    let f = u32::from_ne_bytes([face_row[col * 4], face_row[col * 4 + 1], face_row[col * 4 + 2], face_row[col * 4 + 3]]);
                    if f == FaceIndexMap::BACKGROUND {
                        continue;
                    }
                    face[i] = f;
                    normal_in_world[i] = [f32_at(col * 16), f32_at(col * 16 + 4), f32_at(col * 16 + 8)];
                    depth[i] = f32_at(col * 16 + 12);
                    mask[i] = true;
                }
            }
        }
        normal_readback.unmap();
        face_readback.unmap();
        Ok(Rendered {
            normal: NormalMap { width, height, normal_in_world, mask: mask.clone() },
            depth: DepthMap { width, height, kind: depth_kind, depth },
            mask: Mask { width, height, data: mask },
            face: FaceIndexMap { width, height, face },
        })
    }
}

fn aligned_row_bytes(width: u32, bytes_per_pixel: u64) -> u64 {
    let align = wgpu::COPY_BYTES_PER_ROW_ALIGNMENT as u64;
    (width as u64 * bytes_per_pixel).div_ceil(align) * align
}

/// The shader's view of a [`ScreenMap`]; `measure_min/max` bound the closeness
/// (orthographic) or camera z (perspective) of the drawn vertices.
fn view_uniform(map: &ScreenMap, measure_min: f64, measure_max: f64) -> ViewUniform {
    let v4 = |v: [f64; 3]| [v[0] as f32, v[1] as f32, v[2] as f32, 0.0];
    let (w, h) = (map.width as f64, map.height as f64);
    let ndc = [2.0 * map.ax / w, 2.0 * map.bx / w - 1.0, -2.0 * map.ay / h, 1.0 - 2.0 * map.by / h].map(|x| x as f32);
    let depth_range = if map.perspective {
        let near = measure_min * 0.5;
        let far = measure_max * 2.0;
        [1.0 / near, 1.0 / (1.0 / near - 1.0 / far), 1.0, 0.0]
    } else {
        // Widen the slab so no drawn vertex lands on the clip planes.
        let span = (measure_max - measure_min).max(1e-6);
        let (lo, hi) = (measure_min - 0.01 * span - 1e-6, measure_max + 0.01 * span + 1e-6);
        [hi, 1.0 / (hi - lo), 0.0, 0.0]
    }
    .map(|x| x as f32);
    ViewUniform {
        right: v4(map.right),
        up: v4(map.up),
        toward: v4(map.toward),
        depth_axis: v4(map.depth_axis),
        ndc,
        depth_range,
    }
}
