//! Headless wgpu renderer: offscreen, no window, any resolution.
//!
//! Perspective pinhole cameras (the dataset's OpenCV-convention extrinsics and intrinsics),
//! a depth buffer, per-pixel lighting, procedural floor and background patterns, alpha-blended
//! transparent surfaces drawn after the opaque ones (sorted back to front per camera), and 4x
//! multisampling where the adapter supports it.
//!
//! Many shots (scene + camera) are rendered in one submission and read back with one map. That
//! amortizes the submit and read-back latency that dominates small frames, especially on the
//! CPU adapter (Mesa llvmpipe through wgpu's GL backend) these machines have; real GPUs use
//! Vulkan. Two paths: [`Renderer::render`] tiles the shots into an atlas, one viewport each
//! (fastest; a fixed batch is reproducible, but rasterization snaps window coordinates and a
//! tile's offset changes their rounding, so a shot's pixels can depend on its tile), and
//! [`Renderer::render_independent`] draws one pass per shot at the origin, so that an image
//! depends on its shot alone (the closed-loop benchmarks, which batch shots of many worlds).

mod adapter;
mod camera;
pub mod mesh;
mod pipelines;
mod readback;
mod scene;

use std::collections::HashMap;
use std::sync::Arc;

use bytemuck::{Pod, Zeroable};
use glam::{Mat3, Mat4, Vec3};

pub use adapter::{AdapterDescription, adapter_rank};
pub use camera::{project, projection, world_from_camera};
pub use mesh::{Mesh, Vertex};
pub use scene::{Instance, Light, Material, Pattern, RenderScene, Shot, Surface};

use adapter::choose_adapter;
use pipelines::{COLOR_FORMAT, DEPTH_FORMAT, Pipelines, Surfaces, begin_pass, surfaces};

/// Errors of the renderer.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    /// No graphics adapter at all.
    #[error(
        "no graphics adapter found (wgpu: {0}). On a machine without a GPU install Mesa's \
         software rasterizer (Debian/Ubuntu: `apt-get install libegl1 libgl1-mesa-dri`), which \
         wgpu finds through its GL backend; on a GPU machine install the vendor's Vulkan driver. \
         WGPU_BACKEND=gl or =vulkan forces a backend."
    )]
    NoAdapter(String),
    /// The device could not be created.
    #[error("cannot open the graphics device {adapter}: {message}")]
    Device {
        /// Adapter name.
        adapter: String,
        /// What went wrong.
        message: String,
    },
    /// Rendering or read-back failed.
    #[error("rendering failed: {0}")]
    Render(String),
    /// Bad arguments.
    #[error("invalid render request: {0}")]
    Invalid(String),
}

#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct ShotUniform {
    view_proj: [[f32; 4]; 4],
    eye: [f32; 4],
    light_dir: [f32; 4],
    light_color: [f32; 4],
    ambient: [f32; 4],
    floor_a: [f32; 4],
    floor_b: [f32; 4],
    floor_params: [f32; 4],
    bg_a: [f32; 4],
    bg_b: [f32; 4],
    bg_params: [f32; 4],
}

#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct InstanceRaw {
    model: [[f32; 4]; 4],
    normal: [[f32; 4]; 3],
    color: [f32; 4],
}

const UNIFORM_STRIDE: u64 = 256;

/// One batch's shots ready to encode ([`Renderer::prepare_batch`]); its buffers live until
/// the batch is read back.
struct Batch {
    /// The shots' uniforms, bound through `bind_group`.
    _uniforms: wgpu::Buffer,
    /// Per shot, its draws.
    draws: Vec<Vec<Draw>>,
    /// Every shot's instances, one vertex buffer.
    instances: wgpu::Buffer,
    /// The shots' uniforms (dynamic offset per shot).
    bind_group: wgpu::BindGroup,
    /// The frame's commands.
    encoder: wgpu::CommandEncoder,
}

/// A draw: a contiguous run of instances of one mesh.
struct Draw {
    mesh: usize,
    first_instance: u32,
    instances: u32,
    transparent: bool,
}

struct GpuMeshes {
    keys: Vec<*const Mesh>,
    _keep_alive: Vec<Arc<Mesh>>,
    vertices: wgpu::Buffer,
    indices: wgpu::Buffer,
    /// (first index, index count, base vertex) per mesh.
    ranges: Vec<(u32, u32, i32)>,
}

struct Targets {
    /// Shots the readback buffer holds.
    capacity: u32,
    color: wgpu::TextureView,
    resolve: Option<(wgpu::Texture, wgpu::TextureView)>,
    color_texture: wgpu::Texture,
    depth: wgpu::TextureView,
    readback: wgpu::Buffer,
    padded_row: u32,
}

/// The atlas path's targets: one texture of `cols x rows` tiles.
struct Atlas {
    width: u32,
    height: u32,
    color: wgpu::TextureView,
    resolve: Option<(wgpu::Texture, wgpu::TextureView)>,
    color_texture: wgpu::Texture,
    depth: wgpu::TextureView,
    readback: wgpu::Buffer,
    padded_row: u32,
}

/// The renderer: a device, pipelines and reusable buffers for one image size.
pub struct Renderer {
    device: wgpu::Device,
    queue: wgpu::Queue,
    adapter: wgpu::AdapterInfo,
    width: u32,
    height: u32,
    samples: u32,
    max_batch: u32,
    max_atlas: u32,
    opaque: wgpu::RenderPipeline,
    /// Transparent surfaces: back faces first, then front faces, so that a single
    /// transparent mesh (the cup) blends its far side under its near side.
    transparent_back: wgpu::RenderPipeline,
    transparent_front: wgpu::RenderPipeline,
    bind_layout: wgpu::BindGroupLayout,
    meshes: Option<GpuMeshes>,
    targets: Option<Targets>,
    atlas: Option<Atlas>,
}

impl Renderer {
    /// Opens the adapter [`adapter_rank`] prefers (honouring `WGPU_BACKEND` /
    /// `WGPU_ADAPTER_NAME`) for `width`x`height` images with `samples`-times multisampling (1 or 4).
    pub fn new(width: u32, height: u32, samples: u32) -> Result<Self, RenderError> {
        if !(1..=4096).contains(&width) || !(1..=4096).contains(&height) {
            return Err(RenderError::Invalid(format!("image size {width}x{height}")));
        }
        if samples != 1 && samples != 4 {
            return Err(RenderError::Invalid(format!(
                "{samples}x multisampling (use 1 or 4)"
            )));
        }
        let instance =
            wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
        let adapter = choose_adapter(&instance)?;
        let info = adapter.get_info();
        let limits = wgpu::Limits::downlevel_defaults().using_resolution(adapter.limits());
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("phasebench"),
            required_features: wgpu::Features::empty(),
            required_limits: limits.clone(),
            experimental_features: wgpu::ExperimentalFeatures::disabled(),
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        }))
        .map_err(|e| RenderError::Device {
            adapter: info.name.clone(),
            message: e.to_string(),
        })?;
        let color_flags = adapter.get_texture_format_features(COLOR_FORMAT).flags;
        let depth_flags = adapter.get_texture_format_features(DEPTH_FORMAT).flags;
        if samples > 1
            && !(color_flags.sample_count_supported(samples)
                && depth_flags.sample_count_supported(samples))
        {
            return Err(RenderError::Invalid(format!(
                "the adapter {} does not support {samples}x multisampling; use 1",
                info.name
            )));
        }
        // At most 64 MiB of readback per submission.
        let image_bytes = u64::from(
            (width * 4).div_ceil(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT)
                * wgpu::COPY_BYTES_PER_ROW_ALIGNMENT,
        ) * u64::from(height);
        let max_batch =
            u32::try_from(((64u64 << 20) / image_bytes).clamp(1, 1024)).expect("<= 1024");

        let limits_max_atlas = limits.max_texture_dimension_2d.min(4096);
        let Pipelines {
            bind_layout,
            opaque,
            transparent_back,
            transparent_front,
        } = Pipelines::new(&device, samples);
        Ok(Self {
            device,
            queue,
            adapter: info,
            width,
            height,
            samples,
            max_batch,
            max_atlas: limits_max_atlas,
            opaque,
            transparent_back,
            transparent_front,
            bind_layout,
            meshes: None,
            targets: None,
            atlas: None,
        })
    }

    /// The adapter in use.
    pub fn adapter(&self) -> AdapterDescription {
        AdapterDescription {
            name: self.adapter.name.clone(),
            backend: format!("{:?}", self.adapter.backend),
            device_type: format!("{:?}", self.adapter.device_type),
            driver: format!("{} {}", self.adapter.driver, self.adapter.driver_info)
                .trim()
                .to_string(),
            samples: self.samples,
        }
    }

    /// Image size.
    pub fn size(&self) -> (u32, u32) {
        (self.width, self.height)
    }

    /// Shots of the atlas path per submission.
    pub(crate) fn shots_per_batch(&self) -> usize {
        ((self.max_atlas / self.width) * (self.max_atlas / self.height)).max(1) as usize
    }

    /// Renders every shot; returns one `[height, width, 3]` RGB image per shot, in order.
    ///
    /// The fast path: shots that share a sky are tiled into one atlas, one viewport each. The
    /// same batch always gives the same bytes (datagen renders an episode as one batch), but a
    /// shot's pixels can differ at the sub-pixel level with its tile. Shots of different skies
    /// go through [`Renderer::render_independent`].
    pub fn render(&mut self, shots: &[Shot<'_>]) -> Result<Vec<Vec<u8>>, RenderError> {
        if shots.windows(2).any(|w| w[0].scene.sky != w[1].scene.sky) {
            return self.render_independent(shots);
        }
        let mut images = Vec::with_capacity(shots.len());
        for batch in shots.chunks(self.shots_per_batch()) {
            images.extend(self.render_atlas_batch(batch)?);
        }
        Ok(images)
    }

    /// Renders every shot so that its image depends on nothing but the shot: one render pass
    /// each at the target's origin, cleared to its own sky, each copied into its slot of one
    /// readback buffer (still one submission and one map per batch). For closed-loop trials
    /// batched across worlds. About 1 ms per shot slower than [`Renderer::render`] on llvmpipe.
    pub fn render_independent(&mut self, shots: &[Shot<'_>]) -> Result<Vec<Vec<u8>>, RenderError> {
        let mut images = Vec::with_capacity(shots.len());
        for batch in shots.chunks(self.max_batch as usize) {
            images.extend(self.render_shot_batch(batch)?);
        }
        Ok(images)
    }

    fn upload_meshes(&mut self, shots: &[Shot<'_>]) -> HashMap<*const Mesh, usize> {
        let mut keys: Vec<*const Mesh> = Vec::new();
        let mut arcs = Vec::new();
        for shot in shots {
            for instance in &shot.scene.instances {
                let key = Arc::as_ptr(&instance.mesh);
                if !keys.contains(&key) {
                    keys.push(key);
                    arcs.push(instance.mesh.clone());
                }
            }
        }
        let reuse = self
            .meshes
            .as_ref()
            .is_some_and(|m| keys.iter().all(|k| m.keys.contains(k)));
        if !reuse {
            let mut vertices: Vec<Vertex> = Vec::new();
            let mut indices: Vec<u32> = Vec::new();
            let mut ranges = Vec::new();
            for mesh in &arcs {
                ranges.push((
                    u32::try_from(indices.len()).expect("index count"),
                    u32::try_from(mesh.indices.len()).expect("index count"),
                    i32::try_from(vertices.len()).expect("vertex count"),
                ));
                vertices.extend_from_slice(&mesh.vertices);
                indices.extend_from_slice(&mesh.indices);
            }
            use wgpu::util::DeviceExt as _;
            let vertices = self
                .device
                .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                    label: Some("vertices"),
                    contents: bytemuck::cast_slice(&vertices),
                    usage: wgpu::BufferUsages::VERTEX,
                });
            let indices = self
                .device
                .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                    label: Some("indices"),
                    contents: bytemuck::cast_slice(&indices),
                    usage: wgpu::BufferUsages::INDEX,
                });
            self.meshes = Some(GpuMeshes {
                keys,
                _keep_alive: arcs,
                vertices,
                indices,
                ranges,
            });
        }
        let meshes = self.meshes.as_ref().expect("uploaded");
        meshes
            .keys
            .iter()
            .enumerate()
            .map(|(i, &k)| (k, i))
            .collect()
    }

    fn ensure_targets(&mut self, shots: u32) {
        if self.targets.as_ref().is_some_and(|t| t.capacity >= shots) {
            return;
        }
        let (width, height) = (self.width, self.height);
        let Surfaces {
            color_texture,
            color,
            resolve,
            depth,
            padded_row,
        } = surfaces(&self.device, width, height, self.samples);
        let readback = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("readback"),
            size: u64::from(padded_row) * u64::from(height) * u64::from(shots),
            usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
            mapped_at_creation: false,
        });
        self.targets = Some(Targets {
            capacity: shots,
            color,
            resolve,
            color_texture,
            depth,
            readback,
            padded_row,
        });
    }

    fn ensure_atlas(&mut self, cols: u32, rows: u32) {
        let (width, height) = (cols * self.width, rows * self.height);
        if self
            .atlas
            .as_ref()
            .is_some_and(|t| t.width >= width && t.height >= height)
        {
            return;
        }
        let Surfaces {
            color_texture,
            color,
            resolve,
            depth,
            padded_row,
        } = surfaces(&self.device, width, height, self.samples);
        let readback = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("readback"),
            size: u64::from(padded_row) * u64::from(height),
            usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
            mapped_at_creation: false,
        });
        self.atlas = Some(Atlas {
            width,
            height,
            color,
            resolve,
            color_texture,
            depth,
            readback,
            padded_row,
        });
    }

    /// The atlas path's batch ([`Renderer::render`]): `shots` tiled into one atlas texture, one
    /// viewport each, cleared once to their (shared) sky; one submission and one readback.
    fn render_atlas_batch(&mut self, shots: &[Shot<'_>]) -> Result<Vec<Vec<u8>>, RenderError> {
        if shots.is_empty() {
            return Ok(Vec::new());
        }
        let n = u32::try_from(shots.len()).expect("batch fits the readback buffer");
        let per_row = (self.max_atlas / self.width).max(1);
        let cols = n.min(per_row);
        let rows = n.div_ceil(cols);
        let mut batch = self.prepare_batch(shots);
        self.ensure_atlas(cols, rows);
        self.encode_atlas_pass(
            &mut batch.encoder,
            &batch.draws,
            &batch.bind_group,
            &batch.instances,
            (cols, rows),
            shots[0].scene.sky,
        );
        self.read_back_atlas(batch.encoder, n, (cols, rows))
    }

    /// The per-shot path's batch ([`Renderer::render_independent`]): one render pass per shot
    /// at the target's origin, cleared to its own sky, each copied into its slot of one
    /// readback buffer; one submission and one readback.
    fn render_shot_batch(&mut self, shots: &[Shot<'_>]) -> Result<Vec<Vec<u8>>, RenderError> {
        if shots.is_empty() {
            return Ok(Vec::new());
        }
        let n = u32::try_from(shots.len()).expect("batch fits the readback buffer");
        let mut batch = self.prepare_batch(shots);
        self.ensure_targets(n);
        for (s, (shot, shot_draws)) in shots.iter().zip(&batch.draws).enumerate() {
            self.encode_shot_pass(
                &mut batch.encoder,
                shot_draws,
                &batch.bind_group,
                u32::try_from(s as u64 * UNIFORM_STRIDE).expect("offset"),
                &batch.instances,
                shot.scene.sky,
            );
            self.encode_copy(&mut batch.encoder, u32::try_from(s).expect("batch size"));
        }
        self.read_back(batch.encoder, n)
    }

    /// What both paths draw a batch from: the meshes uploaded, every shot's uniforms (one
    /// [`UNIFORM_STRIDE`] slot each), instances and draws, and the encoder to record into.
    #[expect(
        clippy::cast_possible_truncation,
        reason = "UNIFORM_STRIDE is 256 bytes"
    )]
    fn prepare_batch(&mut self, shots: &[Shot<'_>]) -> Batch {
        let mesh_index = self.upload_meshes(shots);
        let mut uniforms = vec![0u8; shots.len() * UNIFORM_STRIDE as usize];
        let mut instances: Vec<InstanceRaw> = Vec::new();
        let mut draws: Vec<Vec<Draw>> = Vec::new();
        for (s, shot) in shots.iter().enumerate() {
            let (uniform, camera_from_world) = self.shot_uniform(shot);
            let offset = s * UNIFORM_STRIDE as usize;
            uniforms[offset..offset + size_of::<ShotUniform>()]
                .copy_from_slice(bytemuck::bytes_of(&uniform));
            draws.push(shot_draws(
                shot.scene,
                camera_from_world,
                &mesh_index,
                &mut instances,
            ));
        }

        use wgpu::util::DeviceExt as _;
        let uniform_buffer = self
            .device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("shots"),
                contents: &uniforms,
                usage: wgpu::BufferUsages::UNIFORM,
            });
        let instance_buffer = self
            .device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("instances"),
                contents: if instances.is_empty() {
                    &[0u8; 16]
                } else {
                    bytemuck::cast_slice(&instances)
                },
                usage: wgpu::BufferUsages::VERTEX,
            });
        let bind_group = self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("shot"),
            layout: &self.bind_layout,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                    buffer: &uniform_buffer,
                    offset: 0,
                    size: wgpu::BufferSize::new(size_of::<ShotUniform>() as u64),
                }),
            }],
        });
        let encoder = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("frame"),
            });
        Batch {
            _uniforms: uniform_buffer,
            draws,
            instances: instance_buffer,
            bind_group,
            encoder,
        }
    }

    /// The uniforms of one shot, and its camera's `camera_from_world`.
    fn shot_uniform(&self, shot: &Shot<'_>) -> (ShotUniform, Mat4) {
        let world_from_camera = world_from_camera(shot.camera);
        let camera_from_world = world_from_camera.inverse();
        let view_proj =
            projection(&shot.camera.intrinsics, self.width, self.height) * camera_from_world;
        let eye = world_from_camera.col(3);
        let scene = shot.scene;
        let light = Vec3::from_array(scene.light.direction).normalize_or(Vec3::Z);
        let rgb = |c: [f32; 3], w: f32| [c[0], c[1], c[2], w];
        let uniform = ShotUniform {
            view_proj: view_proj.to_cols_array_2d(),
            eye: eye.to_array(),
            light_dir: rgb(light.to_array(), 0.0),
            light_color: rgb(scene.light.color.map(|c| c * scene.light.intensity), 0.0),
            ambient: rgb(scene.light.ambient, 0.0),
            floor_a: rgb(scene.floor.color_a, 1.0),
            floor_b: rgb(scene.floor.color_b, 1.0),
            floor_params: scene.floor.params(),
            bg_a: rgb(scene.background.color_a, 1.0),
            bg_b: rgb(scene.background.color_b, 1.0),
            bg_params: scene.background.params(),
        };
        (uniform, camera_from_world)
    }

    /// Records one shot's draws into `pass` (its viewport and bind group set): opaque draws
    /// first, transparent ones back faces then front faces.
    fn draw_shot(
        &self,
        pass: &mut wgpu::RenderPass<'_>,
        shot_draws: &[Draw],
        instance_buffer: &wgpu::Buffer,
    ) {
        let meshes = self.meshes.as_ref().expect("uploaded");
        let stride = size_of::<InstanceRaw>() as u64;
        let mut current = None;
        for draw in shot_draws {
            let start = u64::from(draw.first_instance) * stride;
            let end = start + u64::from(draw.instances) * stride;
            pass.set_vertex_buffer(1, instance_buffer.slice(start..end));
            let (first, count, base) = meshes.ranges[draw.mesh];
            let passes: &[(u8, &wgpu::RenderPipeline)] = if draw.transparent {
                &[(1, &self.transparent_back), (2, &self.transparent_front)]
            } else {
                &[(0, &self.opaque)]
            };
            for &(kind, pipeline) in passes {
                if current != Some(kind) {
                    pass.set_pipeline(pipeline);
                    current = Some(kind);
                }
                pass.draw_indexed(first..first + count, base, 0..draw.instances);
            }
        }
    }

    /// Records the render pass over the whole atlas: shot `s` in tile `s` (row-major,
    /// `tiles.0` columns), opaque draws first, transparent ones back faces then front faces.
    fn encode_atlas_pass(
        &self,
        encoder: &mut wgpu::CommandEncoder,
        draws: &[Vec<Draw>],
        bind_group: &wgpu::BindGroup,
        instance_buffer: &wgpu::Buffer,
        (cols, rows): (u32, u32),
        sky: [f32; 3],
    ) {
        let targets = self.atlas.as_ref().expect("ensured");
        let meshes = self.meshes.as_ref().expect("uploaded");
        let mut pass = begin_pass(
            encoder,
            "atlas",
            (
                &targets.color,
                targets.resolve.as_ref().map(|(_, v)| v),
                &targets.depth,
            ),
            sky,
        );
        pass.set_vertex_buffer(0, meshes.vertices.slice(..));
        pass.set_index_buffer(meshes.indices.slice(..), wgpu::IndexFormat::Uint32);
        for (s, shot_draws) in draws.iter().enumerate() {
            let s32 = u32::try_from(s).expect("batch size");
            let (x, y) = ((s32 % cols) * self.width, (s32 / cols) * self.height);
            #[expect(
                clippy::cast_precision_loss,
                reason = "atlas coordinates are far below 2^24"
            )]
            pass.set_viewport(
                x as f32,
                y as f32,
                self.width as f32,
                self.height as f32,
                0.0,
                1.0,
            );
            pass.set_scissor_rect(x, y, self.width, self.height);
            pass.set_bind_group(
                0,
                bind_group,
                &[u32::try_from(s as u64 * UNIFORM_STRIDE).expect("offset")],
            );
            self.draw_shot(&mut pass, shot_draws, instance_buffer);
        }
        // The GL backend resolves multisampling with a blit that honours the scissor state:
        // leave the scissor covering the whole atlas, or only the last tile is resolved.
        pass.set_scissor_rect(0, 0, cols * self.width, rows * self.height);
    }

    /// Records one shot's render pass: the whole target at the origin (so that an image never
    /// depends on where in the batch it was drawn), cleared to its sky, opaque draws first,
    /// transparent ones back faces then front faces.
    fn encode_shot_pass(
        &self,
        encoder: &mut wgpu::CommandEncoder,
        shot_draws: &[Draw],
        bind_group: &wgpu::BindGroup,
        uniform_offset: u32,
        instance_buffer: &wgpu::Buffer,
        sky: [f32; 3],
    ) {
        let targets = self.targets.as_ref().expect("ensured");
        let meshes = self.meshes.as_ref().expect("uploaded");
        let mut pass = begin_pass(
            encoder,
            "shot",
            (
                &targets.color,
                targets.resolve.as_ref().map(|(_, v)| v),
                &targets.depth,
            ),
            sky,
        );
        pass.set_vertex_buffer(0, meshes.vertices.slice(..));
        pass.set_index_buffer(meshes.indices.slice(..), wgpu::IndexFormat::Uint32);
        pass.set_bind_group(0, bind_group, &[uniform_offset]);
        self.draw_shot(&mut pass, shot_draws, instance_buffer);
    }
}

/// The per-instance vertex data of `inst`: model and normal matrices, colour, material code.
fn instance_raw(inst: &Instance) -> InstanceRaw {
    let normal = Mat3::from_mat4(inst.transform).inverse().transpose();
    let (color, material) = match inst.material {
        Material::Color(c) => (c, 0.0),
        Material::Floor => ([1.0; 4], 1.0),
        Material::Background => ([1.0; 4], 2.0),
    };
    let n = normal.to_cols_array_2d();
    InstanceRaw {
        model: inst.transform.to_cols_array_2d(),
        normal: [
            [n[0][0], n[0][1], n[0][2], material],
            [n[1][0], n[1][1], n[1][2], 0.0],
            [n[2][0], n[2][1], n[2][2], 0.0],
        ],
        color,
    }
}

/// The draws of one scene, appending its instances to `instances`: opaque instances grouped by
/// mesh (in order of first appearance), then transparent ones back to front from the camera,
/// runs of one mesh merged.
fn shot_draws(
    scene: &RenderScene,
    camera_from_world: Mat4,
    mesh_index: &HashMap<*const Mesh, usize>,
    instances: &mut Vec<InstanceRaw>,
) -> Vec<Draw> {
    let is_transparent =
        |inst: &Instance| matches!(inst.material, Material::Color(c) if c[3] < 0.999);
    let mut draws = Vec::new();
    let mut by_mesh: Vec<(usize, Vec<&Instance>)> = Vec::new();
    for inst in scene.instances.iter().filter(|i| !is_transparent(i)) {
        let m = mesh_index[&Arc::as_ptr(&inst.mesh)];
        match by_mesh.iter_mut().find(|(k, _)| *k == m) {
            Some((_, list)) => list.push(inst),
            None => by_mesh.push((m, vec![inst])),
        }
    }
    for (mesh, list) in by_mesh {
        let first = u32::try_from(instances.len()).expect("instance count");
        instances.extend(list.iter().map(|i| instance_raw(i)));
        draws.push(Draw {
            mesh,
            first_instance: first,
            instances: u32::try_from(list.len()).expect("instance count"),
            transparent: false,
        });
    }
    let mut transparent: Vec<(f32, &Instance)> = scene
        .instances
        .iter()
        .filter(|i| is_transparent(i))
        .map(|i| ((camera_from_world * i.transform.col(3)).z, i))
        .collect();
    transparent.sort_by(|a, b| b.0.total_cmp(&a.0));
    for (_, inst) in transparent {
        let mesh = mesh_index[&Arc::as_ptr(&inst.mesh)];
        let index = u32::try_from(instances.len()).expect("instance count");
        instances.push(instance_raw(inst));
        match draws.last_mut() {
            Some(d)
                if d.transparent && d.mesh == mesh && d.first_instance + d.instances == index =>
            {
                d.instances += 1;
            }
            _ => draws.push(Draw {
                mesh,
                first_instance: index,
                instances: 1,
                transparent: true,
            }),
        }
    }
    draws
}
