//! The GPU side that does not change between batches: the shot bind group layout and the
//! render pipelines (opaque; transparent back faces, then front faces), the render targets'
//! textures, and the render pass every path begins.

use super::{InstanceRaw, ShotUniform, Vertex};

/// Color target format (read back as RGBA8).
pub(super) const COLOR_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8Unorm;
/// Depth format.
pub(super) const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;

/// The shot bind group layout and the three render pipelines: opaque, and transparent back
/// faces then front faces.
pub(super) struct Pipelines {
    pub(super) bind_layout: wgpu::BindGroupLayout,
    pub(super) opaque: wgpu::RenderPipeline,
    pub(super) transparent_back: wgpu::RenderPipeline,
    pub(super) transparent_front: wgpu::RenderPipeline,
}

impl Pipelines {
    pub(super) fn new(device: &wgpu::Device, samples: u32) -> Self {
        let shader = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("phasebench shader"),
            source: wgpu::ShaderSource::Wgsl(include_str!("shader.wgsl").into()),
        });
        let bind_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("shot"),
            entries: &[wgpu::BindGroupLayoutEntry {
                binding: 0,
                visibility: wgpu::ShaderStages::VERTEX_FRAGMENT,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Uniform,
                    has_dynamic_offset: true,
                    min_binding_size: wgpu::BufferSize::new(size_of::<ShotUniform>() as u64),
                },
                count: None,
            }],
        });
        let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("phasebench"),
            bind_group_layouts: &[Some(&bind_layout)],
            immediate_size: 0,
        });
        let vertex_attributes = wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3];
        let instance_attributes = wgpu::vertex_attr_array![
            2 => Float32x4, 3 => Float32x4, 4 => Float32x4, 5 => Float32x4,
            6 => Float32x4, 7 => Float32x4, 8 => Float32x4, 9 => Float32x4
        ];
        let buffers = [
            Some(wgpu::VertexBufferLayout {
                array_stride: size_of::<Vertex>() as u64,
                step_mode: wgpu::VertexStepMode::Vertex,
                attributes: &vertex_attributes,
            }),
            Some(wgpu::VertexBufferLayout {
                array_stride: size_of::<InstanceRaw>() as u64,
                step_mode: wgpu::VertexStepMode::Instance,
                attributes: &instance_attributes,
            }),
        ];
        let pipeline = |transparent: bool, cull_mode: Option<wgpu::Face>| {
            device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                label: Some(if transparent { "transparent" } else { "opaque" }),
                layout: Some(&layout),
                vertex: wgpu::VertexState {
                    module: &shader,
                    entry_point: Some("vs_main"),
                    compilation_options: wgpu::PipelineCompilationOptions::default(),
                    buffers: &buffers,
                },
                primitive: wgpu::PrimitiveState {
                    topology: wgpu::PrimitiveTopology::TriangleList,
                    cull_mode,
                    ..wgpu::PrimitiveState::default()
                },
                depth_stencil: Some(wgpu::DepthStencilState {
                    format: DEPTH_FORMAT,
                    depth_write_enabled: Some(!transparent),
                    depth_compare: Some(wgpu::CompareFunction::Less),
                    stencil: wgpu::StencilState::default(),
                    bias: wgpu::DepthBiasState::default(),
                }),
                multisample: wgpu::MultisampleState {
                    count: samples,
                    ..wgpu::MultisampleState::default()
                },
                fragment: Some(wgpu::FragmentState {
                    module: &shader,
                    entry_point: Some("fs_main"),
                    compilation_options: wgpu::PipelineCompilationOptions::default(),
                    targets: &[Some(wgpu::ColorTargetState {
                        format: COLOR_FORMAT,
                        blend: transparent.then_some(wgpu::BlendState::ALPHA_BLENDING),
                        write_mask: wgpu::ColorWrites::ALL,
                    })],
                }),
                multiview_mask: None,
                cache: None,
            })
        };
        let opaque = pipeline(false, None);
        let transparent_back = pipeline(true, Some(wgpu::Face::Front));
        let transparent_front = pipeline(true, Some(wgpu::Face::Back));
        Self {
            bind_layout,
            opaque,
            transparent_back,
            transparent_front,
        }
    }
}

/// The color (multisampled), resolve and depth textures of one render target of
/// `width x height`, and its readback row pitch.
pub(super) struct Surfaces {
    pub(super) color_texture: wgpu::Texture,
    pub(super) color: wgpu::TextureView,
    pub(super) resolve: Option<(wgpu::Texture, wgpu::TextureView)>,
    pub(super) depth: wgpu::TextureView,
    pub(super) padded_row: u32,
}

pub(super) fn surfaces(device: &wgpu::Device, width: u32, height: u32, samples: u32) -> Surfaces {
    let texture = |label, format, samples, usage| {
        device.create_texture(&wgpu::TextureDescriptor {
            label: Some(label),
            size: wgpu::Extent3d {
                width,
                height,
                depth_or_array_layers: 1,
            },
            mip_level_count: 1,
            sample_count: samples,
            dimension: wgpu::TextureDimension::D2,
            format,
            usage,
            view_formats: &[],
        })
    };
    let attach = wgpu::TextureUsages::RENDER_ATTACHMENT;
    let copy = wgpu::TextureUsages::COPY_SRC;
    let color_texture = texture(
        "color",
        COLOR_FORMAT,
        samples,
        attach
            | if samples == 1 {
                copy
            } else {
                wgpu::TextureUsages::empty()
            },
    );
    let resolve = (samples > 1).then(|| {
        let t = texture("resolve", COLOR_FORMAT, 1, attach | copy);
        let v = t.create_view(&wgpu::TextureViewDescriptor::default());
        (t, v)
    });
    let depth = texture("depth", DEPTH_FORMAT, samples, attach);
    let padded_row = (width * 4).div_ceil(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT)
        * wgpu::COPY_BYTES_PER_ROW_ALIGNMENT;
    Surfaces {
        color: color_texture.create_view(&wgpu::TextureViewDescriptor::default()),
        color_texture,
        resolve,
        depth: depth.create_view(&wgpu::TextureViewDescriptor::default()),
        padded_row,
    }
}

/// Begins a render pass on (color, resolve, depth) cleared to `sky` and the far plane.
pub(super) fn begin_pass<'e>(
    encoder: &'e mut wgpu::CommandEncoder,
    label: &str,
    (color, resolve, depth): (
        &wgpu::TextureView,
        Option<&wgpu::TextureView>,
        &wgpu::TextureView,
    ),
    sky: [f32; 3],
) -> wgpu::RenderPass<'e> {
    encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
        label: Some(label),
        color_attachments: &[Some(wgpu::RenderPassColorAttachment {
            view: color,
            depth_slice: None,
            resolve_target: resolve,
            ops: wgpu::Operations {
                load: wgpu::LoadOp::Clear(wgpu::Color {
                    r: f64::from(sky[0]),
                    g: f64::from(sky[1]),
                    b: f64::from(sky[2]),
                    a: 1.0,
                }),
                store: wgpu::StoreOp::Store,
            },
        })],
        depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
            view: depth,
            depth_ops: Some(wgpu::Operations {
                load: wgpu::LoadOp::Clear(1.0),
                store: wgpu::StoreOp::Discard,
            }),
            stencil_ops: None,
        }),
        timestamp_writes: None,
        occlusion_query_set: None,
        multiview_mask: None,
    })
}
