//! The 3D view: the labelled mesh drawn with wgpu into the page's canvas (WebGPU, or WebGL2
//! where the browser has no WebGPU), shaders/mesh.wgsl. Walls are drawn first; in x-ray mode
//! they stay opaque while the parts are blended over them, so the shared walls show inside.

use super::session::Reconstruction;
use super::{ErrorKind, js_error};
use crate::mesh::{ClassKind, ClassTable};
use crate::view::camera::OrbitCamera;
use crate::view::render_mesh::{RenderMesh, VERTEX_BYTES};
use glam::Vec3;
use std::sync::{Arc, Mutex};
use wasm_bindgen::prelude::*;
use wgpu::util::DeviceExt;

const SHADER: &str = include_str!("../../shaders/mesh.wgsl");
/// Size of the class array in the shader.
const MAX_CLASSES: usize = 64;
const FRAME_BYTES: u64 = 64 + 3 * 16;
const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth24Plus;
const BACKGROUND: wgpu::Color = wgpu::Color {
    r: 0.012,
    g: 0.014,
    b: 0.018,
    a: 1.0,
};
/// Opacity of the parts in x-ray mode.
const XRAY_ALPHA: f32 = 0.28;

struct Targets {
    depth: wgpu::TextureView,
    msaa: Option<wgpu::TextureView>,
}

struct Shown {
    buffer: wgpu::Buffer,
    vertex_count: u32,
    wall_vertex_count: u32,
    bounds: (Vec3, Vec3),
    classes: ClassTable,
}

/// The wgpu renderer of a labelled mesh on the page's canvas (WebGPU, or WebGL2 where the
/// browser has no WebGPU): orbit camera, one colour per class, x-ray walls, a clip plane.
#[wasm_bindgen]
pub struct Viewer {
    surface: wgpu::Surface<'static>,
    device: wgpu::Device,
    queue: wgpu::Queue,
    config: wgpu::SurfaceConfiguration,
    api: &'static str,
    encode_srgb: bool,
    samples: u32,
    opaque: wgpu::RenderPipeline,
    blended: wgpu::RenderPipeline,
    frame_buffer: wgpu::Buffer,
    class_buffer: wgpu::Buffer,
    bind_group: wgpu::BindGroup,
    targets: Targets,
    shown: Option<Shown>,
    camera: Option<OrbitCamera>,
    visible: Vec<bool>,
    xray: bool,
    clip: Option<(usize, f32, bool)>,
    /// Set by the device-lost callback: once lost, nothing may touch the device again
    /// (wgpu's WebGPU backend panics on a lost device's buffers).
    lost: Arc<Mutex<Option<String>>>,
}

fn viewer_error(e: impl std::fmt::Display) -> JsValue {
    js_error(ErrorKind::Viewer, e)
}

/// Starts the renderer on `canvas`: WebGPU when allowed and available, else WebGL2.
#[wasm_bindgen]
pub async fn create_viewer(
    canvas: web_sys::HtmlCanvasElement,
    allow_webgpu: bool,
) -> Result<Viewer, JsValue> {
    let (width, height) = (canvas.width().max(1), canvas.height().max(1));
    let backends = if allow_webgpu {
        wgpu::Backends::BROWSER_WEBGPU | wgpu::Backends::GL
    } else {
        wgpu::Backends::GL
    };
    let instance = wgpu::util::new_instance_with_webgpu_detection(wgpu::InstanceDescriptor {
        backends,
        ..wgpu::InstanceDescriptor::new_without_display_handle()
    })
    .await;
    let surface = instance
        .create_surface(wgpu::SurfaceTarget::Canvas(canvas))
        .map_err(|e| viewer_error(format!("cannot draw into the canvas: {e}")))?;
    let adapter = instance
        .request_adapter(&wgpu::RequestAdapterOptions {
            power_preference: wgpu::PowerPreference::HighPerformance,
            compatible_surface: Some(&surface),
            ..Default::default()
        })
        .await
        .map_err(|e| {
            viewer_error(format!(
                "this browser offers neither WebGPU nor WebGL2 for the 3D view ({e})"
            ))
        })?;
    let api = match adapter.get_info().backend {
        wgpu::Backend::BrowserWebGpu => "WebGPU",
        _ => "WebGL2",
    };
    let (device, queue) = adapter
        .request_device(&wgpu::DeviceDescriptor {
            label: Some("printmesh viewer"),
            required_limits: adapter.limits(),
            ..Default::default()
        })
        .await
        .map_err(|e| viewer_error(format!("cannot open the {api} device: {e}")))?;
    let lost = Arc::new(Mutex::new(None));
    let flag = lost.clone();
    device.set_device_lost_callback(move |reason, message| {
        if let Ok(mut l) = flag.lock() {
            *l = Some(format!("{reason:?}: {message}"));
        }
    });
    let mut config = surface
        .get_default_config(&adapter, width, height)
        .ok_or_else(|| viewer_error("the canvas cannot be used with this adapter"))?;
    // Prefer a plain (non-sRGB) canvas format and encode in the shader: WebGPU canvases only
    // offer those, and WebGL2's sRGB default then looks the same.
    let caps = surface.get_capabilities(&adapter);
    if let Some(&f) = caps.formats.iter().find(|f| !f.is_srgb()) {
        config.format = f;
    }
    config.alpha_mode = wgpu::CompositeAlphaMode::Opaque;
    if !caps.alpha_modes.contains(&config.alpha_mode) {
        config.alpha_mode = caps.alpha_modes[0];
    }
    surface.configure(&device, &config);
    let samples = if adapter
        .get_texture_format_features(config.format)
        .flags
        .sample_count_supported(4)
    {
        4
    } else {
        1
    };

    let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some("mesh.wgsl"),
        source: wgpu::ShaderSource::Wgsl(SHADER.into()),
    });
    let frame_buffer = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("frame"),
        size: FRAME_BYTES,
        usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let class_buffer = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("classes"),
        size: (MAX_CLASSES * 16) as u64,
        usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let uniform = |binding| wgpu::BindGroupLayoutEntry {
        binding,
        visibility: wgpu::ShaderStages::VERTEX_FRAGMENT,
        ty: wgpu::BindingType::Buffer {
            ty: wgpu::BufferBindingType::Uniform,
            has_dynamic_offset: false,
            min_binding_size: None,
        },
        count: None,
    };
    let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some("mesh"),
        entries: &[uniform(0), uniform(1)],
    });
    let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("mesh"),
        layout: &layout,
        entries: &[
            wgpu::BindGroupEntry {
                binding: 0,
                resource: frame_buffer.as_entire_binding(),
            },
            wgpu::BindGroupEntry {
                binding: 1,
                resource: class_buffer.as_entire_binding(),
            },
        ],
    });
    let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
        label: Some("mesh"),
        bind_group_layouts: &[Some(&layout)],
        immediate_size: 0,
    });
    let pipeline = |blend: bool| {
        let attributes = wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3, 2 => Uint32];
        device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some(if blend { "parts (x-ray)" } else { "opaque" }),
            layout: Some(&pipeline_layout),
            vertex: wgpu::VertexState {
                module: &module,
                entry_point: Some("vs_main"),
                compilation_options: Default::default(),
                buffers: &[Some(wgpu::VertexBufferLayout {
                    array_stride: VERTEX_BYTES as u64,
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
                depth_write_enabled: Some(!blend),
                depth_compare: Some(wgpu::CompareFunction::LessEqual),
                stencil: Default::default(),
                bias: Default::default(),
            }),
            multisample: wgpu::MultisampleState {
                count: samples,
                ..Default::default()
            },
            fragment: Some(wgpu::FragmentState {
                module: &module,
                entry_point: Some("fs_main"),
                compilation_options: Default::default(),
                targets: &[Some(wgpu::ColorTargetState {
                    format: config.format,
                    blend: blend.then_some(wgpu::BlendState::ALPHA_BLENDING),
                    write_mask: wgpu::ColorWrites::ALL,
                })],
            }),
            multiview_mask: None,
            cache: None,
        })
    };
    let (opaque, blended) = (pipeline(false), pipeline(true));
    let targets = make_targets(&device, &config, samples);
    Ok(Viewer {
        encode_srgb: !config.format.is_srgb(),
        surface,
        device,
        queue,
        config,
        api,
        samples,
        opaque,
        blended,
        frame_buffer,
        class_buffer,
        bind_group,
        targets,
        shown: None,
        camera: None,
        visible: Vec::new(),
        xray: false,
        clip: None,
        lost,
    })
}

fn make_targets(
    device: &wgpu::Device,
    config: &wgpu::SurfaceConfiguration,
    samples: u32,
) -> Targets {
    let texture = |format, label| {
        device
            .create_texture(&wgpu::TextureDescriptor {
                label: Some(label),
                size: wgpu::Extent3d {
                    width: config.width,
                    height: config.height,
                    depth_or_array_layers: 1,
                },
                mip_level_count: 1,
                sample_count: samples,
                dimension: wgpu::TextureDimension::D2,
                format,
                usage: wgpu::TextureUsages::RENDER_ATTACHMENT,
                view_formats: &[],
            })
            .create_view(&Default::default())
    };
    Targets {
        depth: texture(DEPTH_FORMAT, "depth"),
        msaa: (samples > 1).then(|| texture(config.format, "msaa colour")),
    }
}

#[wasm_bindgen]
impl Viewer {
    /// "WebGPU" or "WebGL2".
    pub fn graphics_api(&self) -> String {
        self.api.to_string()
    }

    /// Shows one stage of a reconstruction (the camera is placed on the first mesh only).
    pub fn show(&mut self, reconstruction: &Reconstruction, stage: usize) -> Result<(), JsValue> {
        self.check_device()?;
        let mesh = reconstruction.stage_mesh(stage)?;
        if mesh.classes.len() > MAX_CLASSES {
            return Err(viewer_error(format!(
                "{} classes: the viewer shows at most {MAX_CLASSES}",
                mesh.classes.len()
            )));
        }
        let r = RenderMesh::new(mesh);
        let buffer = self
            .device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("mesh"),
                contents: &r.bytes,
                usage: wgpu::BufferUsages::VERTEX,
            });
        let same_classes = self
            .shown
            .as_ref()
            .is_some_and(|s| s.classes == mesh.classes);
        if !same_classes {
            self.visible = vec![true; mesh.classes.len()];
            self.camera = None;
        }
        self.shown = Some(Shown {
            buffer,
            vertex_count: r.vertex_count,
            wall_vertex_count: r.wall_vertex_count,
            bounds: r.bounds,
            classes: mesh.classes.clone(),
        });
        if self.camera.is_none() {
            self.reset_view();
        }
        Ok(())
    }

    /// Shows or hides one class (a part or a wall).
    pub fn set_class_visible(&mut self, class_id: usize, visible: bool) {
        if let Some(v) = self.visible.get_mut(class_id) {
            *v = visible;
        }
    }

    /// See-through parts, so the shared walls inside show.
    pub fn set_xray(&mut self, on: bool) {
        self.xray = on;
    }

    /// A clip plane across the mesh's box along `axis` at `fraction` (0..1); `flip` keeps the
    /// other side.
    pub fn set_clip(&mut self, enabled: bool, axis: usize, fraction: f32, flip: bool) {
        self.clip = (enabled && axis < 3).then_some((axis, fraction.clamp(0.0, 1.0), flip));
    }

    /// Turns the camera by a drag of (dx, dy) pixels.
    pub fn orbit(&mut self, dx: f32, dy: f32) {
        let h = self.config.height as f32;
        if let Some(c) = &mut self.camera {
            c.orbit(dx, dy, h);
        }
    }

    /// Moves the camera sideways by a drag of (dx, dy) pixels.
    pub fn pan(&mut self, dx: f32, dy: f32) {
        let h = self.config.height as f32;
        if let Some(c) = &mut self.camera {
            c.pan(dx, dy, h);
        }
    }

    /// Scales the viewing distance by `factor` (< 1 comes closer).
    pub fn zoom(&mut self, factor: f32) {
        if let Some(c) = &mut self.camera {
            c.zoom(factor);
        }
    }

    /// Frames the shown mesh again.
    pub fn reset_view(&mut self) {
        if let Some(s) = &self.shown {
            self.camera = Some(OrbitCamera::framing(s.bounds.0, s.bounds.1, self.aspect()));
        }
    }

    /// The canvas's size in device pixels.
    pub fn resize(&mut self, width: u32, height: u32) {
        if self.check_device().is_err() {
            return;
        }
        let limit = self.device.limits().max_texture_dimension_2d;
        let (w, h) = (width.clamp(1, limit), height.clamp(1, limit));
        if (w, h) == (self.config.width, self.config.height) {
            return;
        }
        self.config.width = w;
        self.config.height = h;
        self.surface.configure(&self.device, &self.config);
        self.targets = make_targets(&self.device, &self.config, self.samples);
        let aspect = self.aspect();
        if let Some(c) = &mut self.camera {
            c.aspect = aspect;
        }
    }

    /// Draws one frame.
    pub fn render(&mut self) {
        if self.check_device().is_err() {
            return;
        }
        let frame = match self.surface.get_current_texture() {
            wgpu::CurrentSurfaceTexture::Success(f)
            | wgpu::CurrentSurfaceTexture::Suboptimal(f) => f,
            wgpu::CurrentSurfaceTexture::Outdated | wgpu::CurrentSurfaceTexture::Lost => {
                self.surface.configure(&self.device, &self.config);
                return;
            }
            _ => return,
        };
        self.write_uniforms();
        let view = frame.texture.create_view(&Default::default());
        let mut encoder = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("frame"),
            });
        {
            let (target, resolve) = match &self.targets.msaa {
                Some(msaa) => (msaa, Some(&view)),
                None => (&view, None),
            };
            let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("mesh"),
                color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                    view: target,
                    depth_slice: None,
                    resolve_target: resolve,
                    ops: wgpu::Operations {
                        load: wgpu::LoadOp::Clear(BACKGROUND),
                        store: wgpu::StoreOp::Store,
                    },
                })],
                depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                    view: &self.targets.depth,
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
            if let Some(s) = &self.shown {
                pass.set_bind_group(0, &self.bind_group, &[]);
                pass.set_vertex_buffer(0, s.buffer.slice(..));
                if self.xray {
                    pass.set_pipeline(&self.opaque);
                    pass.draw(0..s.wall_vertex_count, 0..1);
                    pass.set_pipeline(&self.blended);
                    pass.draw(s.wall_vertex_count..s.vertex_count, 0..1);
                } else {
                    pass.set_pipeline(&self.opaque);
                    pass.draw(0..s.vertex_count, 0..1);
                }
            }
        }
        self.queue.submit([encoder.finish()]);
        self.queue.present(frame);
    }
}

impl Viewer {
    /// A `ViewerError` once the device is lost: the page can then start a new viewer.
    fn check_device(&self) -> Result<(), JsValue> {
        match self.lost.lock().ok().and_then(|l| l.clone()) {
            Some(why) => Err(viewer_error(format!(
                "the {} device of the 3D view was lost ({why})",
                self.api
            ))),
            None => Ok(()),
        }
    }

    fn aspect(&self) -> f32 {
        self.config.width as f32 / self.config.height.max(1) as f32
    }

    fn write_uniforms(&self) {
        let (Some(s), Some(camera)) = (&self.shown, &self.camera) else {
            return;
        };
        let mut frame: Vec<f32> = camera.view_projection().to_cols_array().to_vec();
        frame.extend(camera.eye().extend(1.0).to_array());
        let clip = match self.clip {
            Some((axis, t, flip)) => {
                let (lo, hi) = s.bounds;
                let at = lo[axis] + (hi[axis] - lo[axis]) * t;
                let mut n = Vec3::ZERO;
                n[axis] = if flip { -1.0 } else { 1.0 };
                [n.x, n.y, n.z, -n[axis] * at]
            }
            None => [0.0; 4],
        };
        frame.extend(clip);
        let alpha = if self.xray { XRAY_ALPHA } else { 1.0 };
        frame.extend([alpha, f32::from(u8::from(self.encode_srgb)), 1.0, 0.0]);
        self.queue
            .write_buffer(&self.frame_buffer, 0, &f32_bytes(&frame));
        let mut classes = vec![0f32; MAX_CLASSES * 4];
        for (id, c) in s.classes.classes.iter().enumerate() {
            let flag = match (self.visible.get(id).copied().unwrap_or(true), c.kind) {
                (false, _) => 0.0,
                (true, ClassKind::Part) => 1.0,
                (true, ClassKind::Wall { .. }) => 2.0,
            };
            classes[id * 4..id * 4 + 4].copy_from_slice(&[
                c.colour[0],
                c.colour[1],
                c.colour[2],
                flag,
            ]);
        }
        self.queue
            .write_buffer(&self.class_buffer, 0, &f32_bytes(&classes));
    }
}

fn f32_bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}
