//! The map's heavy layers — background, submaps, loop closures, trajectory —
//! drawn by a wgpu paint callback with shaders of their own (browser build
//! only).
//!
//! egui's shader handles every texture kind and filtering mode; on a
//! software rasteriser (WebGL2 on SwiftShader) a full-window fill with it
//! costs ~50 ms at 1280×800, and the submaps overlap, so the map cost a
//! multiple of that per frame. This shader samples one two-channel texture
//! (premultiplied grey, coverage) per quad and nothing else, and the
//! layers are composed into a texture of the view only when a submap, a
//! pose or the view changed: a still frame of a finished 7000-node session
//! is one textured quad, however many submaps and loop closures overlap.
//! Lines are WebGL's: one pixel wide.

use std::collections::{HashMap, HashSet};

use eframe::egui_wgpu::{self, CallbackResources, CallbackTrait, RenderState, ScreenDescriptor};
use eframe::wgpu;
use egui::{Pos2, Rect};

use crate::map_view::{BACKGROUND, LayerContent, LayerPainter, cell_shade};
use crate::model::Submap;

const SHADER: &str = r"
struct Out {
    @builtin(position) position: vec4<f32>,
    @location(0) uv: vec2<f32>,
};

@vertex
fn vs(@location(0) position: vec2<f32>, @location(1) uv: vec2<f32>) -> Out {
    var out: Out;
    out.position = vec4<f32>(position, 0.0, 1.0);
    out.uv = uv;
    return out;
}

@group(0) @binding(0) var cells: texture_2d<f32>;
@group(0) @binding(1) var cells_sampler: sampler;

@fragment
fn fs_cells(in: Out) -> @location(0) vec4<f32> {
    let c = textureSample(cells, cells_sampler, in.uv);
    return vec4<f32>(c.r, c.r, c.r, c.g);
}

@fragment
fn fs_copy(in: Out) -> @location(0) vec4<f32> {
    return textureSample(cells, cells_sampler, in.uv);
}

struct LineOut {
    @builtin(position) position: vec4<f32>,
    @location(0) color: vec4<f32>,
};

@vertex
fn vs_line(@location(0) position: vec2<f32>, @location(1) color: vec4<f32>) -> LineOut {
    var out: LineOut;
    out.position = vec4<f32>(position, 0.0, 1.0);
    out.color = color;
    return out;
}

@fragment
fn fs_line(in: LineOut) -> @location(0) vec4<f32> {
    return in.color;
}
";

/// Bytes per quad vertex: position (NDC) and uv, four f32.
const VERTEX_BYTES: u64 = 16;
/// Bytes per line vertex: position (NDC) and premultiplied RGBA, six f32.
const LINE_VERTEX_BYTES: u64 = 24;

/// The GPU side, kept in egui-wgpu's callback resources.
struct Resources {
    /// Draws a submap's cells into the composed view.
    cells: wgpu::RenderPipeline,
    /// Draws the composed view into egui's frame.
    copy: wgpu::RenderPipeline,
    /// Draws line segments into the composed view.
    lines: wgpu::RenderPipeline,
    layout: wgpu::BindGroupLayout,
    sampler: wgpu::Sampler,
    /// The composed view's: it is drawn texel for pixel, and SwiftShader
    /// takes a filtered path for a linear minification filter even so
    /// (a full 1280×800 copy: 10 ms against 2 ms).
    nearest: wgpu::Sampler,
    target_format: wgpu::TextureFormat,
    /// Quad vertices: the view's, then the submaps'.
    vertices: Option<(wgpu::Buffer, u64)>,
    /// Line vertices.
    line_vertices: Option<(wgpu::Buffer, u64)>,
    /// Per submap id: its texture's size and bind group.
    textures: HashMap<u32, ([u32; 2], wgpu::Texture, wgpu::BindGroup)>,
    composed: Option<Composed>,
}

/// The submaps composed over the background, the size of the view.
struct Composed {
    size: [u32; 2],
    texture: wgpu::Texture,
    group: wgpu::BindGroup,
}

/// A submap's cells to (re)upload: id, width, height, two bytes per cell.
type Upload = (u32, [u32; 2], Vec<u8>);

/// One frame's layers.
struct Frame {
    /// The view, in points.
    rect: Rect,
    /// What to draw, `None` if it is what the composed view shows.
    content: Option<Content>,
}

/// The layers to compose.
struct Content {
    uploads: Vec<Upload>,
    /// Per quad: the submap id and its four vertices (strip order).
    quads: Vec<(u32, [[f32; 4]; 4])>,
    /// Line segments' vertices: position and premultiplied RGBA.
    lines: Vec<[f32; 6]>,
}

/// The composed view's quad: the whole viewport (a texture's row 0 is
/// its top).
const VIEW_QUAD: [[f32; 4]; 4] = [
    [-1.0, -1.0, 0.0, 1.0],
    [1.0, -1.0, 1.0, 1.0],
    [-1.0, 1.0, 0.0, 0.0],
    [1.0, 1.0, 1.0, 0.0],
];

/// The [`LayerPainter`] of the web app.
pub struct GpuLayers {
    /// Per submap id, the version the GPU holds.
    uploaded: HashMap<u32, u64>,
    max_side: u32,
}

impl GpuLayers {
    /// Creates the pipeline in `render_state`'s callback resources.
    pub fn new(render_state: &RenderState) -> Self {
        let device = &render_state.device;
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("submaps"),
            source: wgpu::ShaderSource::Wgsl(SHADER.into()),
        });
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("submap"),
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
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("submaps"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let no_bindings = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("lines"),
            bind_group_layouts: &[],
            immediate_size: 0,
        });
        let quad_attributes = wgpu::vertex_attr_array![0 => Float32x2, 1 => Float32x2];
        let line_attributes = wgpu::vertex_attr_array![0 => Float32x2, 1 => Float32x4];
        let quad_vertices = wgpu::VertexBufferLayout {
            array_stride: VERTEX_BYTES,
            step_mode: wgpu::VertexStepMode::Vertex,
            attributes: &quad_attributes,
        };
        let line_vertices = wgpu::VertexBufferLayout {
            array_stride: LINE_VERTEX_BYTES,
            step_mode: wgpu::VertexStepMode::Vertex,
            attributes: &line_attributes,
        };
        let pipeline = |layout: &wgpu::PipelineLayout,
                        [vertex, fragment]: [&str; 2],
                        buffer: &wgpu::VertexBufferLayout,
                        topology: wgpu::PrimitiveTopology,
                        blend: Option<wgpu::BlendState>| {
            device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                label: Some(fragment),
                layout: Some(layout),
                vertex: wgpu::VertexState {
                    module: &module,
                    entry_point: Some(vertex),
                    compilation_options: Default::default(),
                    buffers: &[Some(buffer.clone())],
                },
                primitive: wgpu::PrimitiveState {
                    topology,
                    ..Default::default()
                },
                depth_stencil: None,
                multisample: wgpu::MultisampleState::default(),
                fragment: Some(wgpu::FragmentState {
                    module: &module,
                    entry_point: Some(fragment),
                    compilation_options: Default::default(),
                    targets: &[Some(wgpu::ColorTargetState {
                        format: render_state.target_format,
                        blend,
                        write_mask: wgpu::ColorWrites::ALL,
                    })],
                }),
                multiview_mask: None,
                cache: None,
            })
        };
        let strip = wgpu::PrimitiveTopology::TriangleStrip;
        let premultiplied = Some(wgpu::BlendState::PREMULTIPLIED_ALPHA_BLENDING);
        let cells = pipeline(
            &pipeline_layout,
            ["vs", "fs_cells"],
            &quad_vertices,
            strip,
            premultiplied,
        );
        // The composed view is opaque and replaces what is under it.
        let copy = pipeline(
            &pipeline_layout,
            ["vs", "fs_copy"],
            &quad_vertices,
            strip,
            None,
        );
        let lines = pipeline(
            &no_bindings,
            ["vs_line", "fs_line"],
            &line_vertices,
            wgpu::PrimitiveTopology::LineList,
            premultiplied,
        );
        // Crisp cells zoomed in; zoomed out, neighbours blend so thin walls
        // do not vanish between sampled texels.
        let sampler = device.create_sampler(&wgpu::SamplerDescriptor {
            label: Some("submap"),
            mag_filter: wgpu::FilterMode::Nearest,
            min_filter: wgpu::FilterMode::Linear,
            ..Default::default()
        });
        let nearest = device.create_sampler(&wgpu::SamplerDescriptor {
            label: Some("composed view"),
            ..Default::default()
        });
        render_state
            .renderer
            .write()
            .callback_resources
            .insert(Resources {
                cells,
                copy,
                lines,
                layout,
                sampler,
                nearest,
                target_format: render_state.target_format,
                vertices: None,
                line_vertices: None,
                textures: HashMap::new(),
                composed: None,
            });
        Self {
            uploaded: HashMap::new(),
            max_side: device.limits().max_texture_dimension_2d,
        }
    }
}

/// Two bytes per cell: premultiplied grey and coverage.
fn texels(s: &Submap) -> Vec<u8> {
    s.cells
        .iter()
        .flat_map(|&v| cell_shade(v).map_or([0, 0], |g| [g, 255]))
        .collect()
}

impl LayerPainter for GpuLayers {
    fn paint(
        &mut self,
        _ctx: &egui::Context,
        painter: &egui::Painter,
        rect: Rect,
        layers: Option<&LayerContent<'_>>,
    ) {
        let content = layers.map(|layers| self.content(rect, layers));
        painter.add(egui_wgpu::Callback::new_paint_callback(
            rect,
            Frame { rect, content },
        ));
    }

    fn forget(&mut self) {
        self.uploaded.clear();
    }
}

impl GpuLayers {
    /// The vertices of `layers` in `rect`, and the submaps to upload.
    fn content(&mut self, rect: Rect, layers: &LayerContent<'_>) -> Content {
        let mut content = Content {
            uploads: Vec::new(),
            quads: Vec::with_capacity(layers.submaps.len()),
            lines: Vec::new(),
        };
        // Points to the callback's viewport (= `rect`) in NDC.
        let ndc = |p: Pos2| {
            [
                2.0 * (p.x - rect.left()) / rect.width() - 1.0,
                1.0 - 2.0 * (p.y - rect.top()) / rect.height(),
            ]
        };
        for (s, corners) in &layers.submaps {
            let (id, size) = (s.tile.id, [s.tile.width, s.tile.height]);
            if size[0] == 0 || size[1] == 0 || size[0].max(size[1]) > self.max_side {
                continue;
            }
            if self.uploaded.get(&id) != Some(&s.version) {
                content.uploads.push((id, size, texels(s)));
                self.uploaded.insert(id, s.version);
            }
            // Strip order: bottom-left, bottom-right, top-left, top-right;
            // cell row 0 is the grid's bottom row and the texture's first.
            let vertex = |i: usize, uv: [f32; 2]| {
                let [x, y] = ndc(corners[i]);
                [x, y, uv[0], uv[1]]
            };
            content.quads.push((
                id,
                [
                    vertex(0, [0.0, 0.0]),
                    vertex(1, [1.0, 0.0]),
                    vertex(3, [0.0, 1.0]),
                    vertex(2, [1.0, 1.0]),
                ],
            ));
        }
        for l in &layers.lines {
            let [r, g, b, a] = l.stroke.color.to_normalized_gamma_f32();
            let vertex = |p: Pos2| {
                let [x, y] = ndc(p);
                [x, y, r, g, b, a]
            };
            if l.strip {
                for pair in l.points.windows(2) {
                    content.lines.extend([vertex(pair[0]), vertex(pair[1])]);
                }
            } else {
                content.lines.extend(l.points.iter().map(|&p| vertex(p)));
            }
        }
        content
    }
}

impl CallbackTrait for Frame {
    fn prepare(
        &self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        screen: &ScreenDescriptor,
        _encoder: &mut wgpu::CommandEncoder,
        resources: &mut CallbackResources,
    ) -> Vec<wgpu::CommandBuffer> {
        let (Some(r), Some(content)) = (resources.get_mut::<Resources>(), &self.content) else {
            return Vec::new();
        };
        // Textures of submaps no longer shown (another session) go.
        let shown: HashSet<u32> = content.quads.iter().map(|(id, _)| *id).collect();
        r.textures.retain(|id, _| shown.contains(id));
        for (id, size, data) in &content.uploads {
            r.upload(device, queue, *id, *size, data);
        }
        let vertices: Vec<u8> = std::iter::once(&VIEW_QUAD)
            .chain(content.quads.iter().map(|(_, v)| v))
            .flat_map(|v| v.iter().flatten().flat_map(|f| f.to_le_bytes()))
            .collect();
        // The view in pixels, as egui rounds a callback's viewport.
        let px = |a: f32, b: f32| {
            let ppp = screen.pixels_per_point;
            ((b * ppp).round() - (a * ppp).round()).max(1.0) as u32
        };
        let size = [
            px(self.rect.left(), self.rect.right()),
            px(self.rect.top(), self.rect.bottom()),
        ];
        let lines: Vec<u8> = content
            .lines
            .iter()
            .flatten()
            .flat_map(|f| f.to_le_bytes())
            .collect();
        // Content comes only when the map or the view changed (the map
        // view's paint key): compose.
        write_buffer(device, queue, &mut r.vertices, &vertices);
        write_buffer(device, queue, &mut r.line_vertices, &lines);
        vec![r.compose(device, size, &content.quads, content.lines.len() as u32)]
    }

    fn paint(
        &self,
        _info: egui::PaintCallbackInfo,
        pass: &mut wgpu::RenderPass<'static>,
        resources: &CallbackResources,
    ) {
        let Some(r) = resources.get::<Resources>() else {
            return;
        };
        let (Some((buffer, _)), Some(composed)) = (&r.vertices, &r.composed) else {
            return;
        };
        pass.set_pipeline(&r.copy);
        pass.set_vertex_buffer(0, buffer.slice(..));
        pass.set_bind_group(0, &composed.group, &[]);
        pass.draw(0..4, 0..1);
    }
}

impl Resources {
    /// Draws the background, the submaps and `line_vertices` line
    /// vertices into the composed view (quad vertices: the view's, then the
    /// submaps').
    fn compose(
        &mut self,
        device: &wgpu::Device,
        size: [u32; 2],
        quads: &[(u32, [[f32; 4]; 4])],
        line_vertices: u32,
    ) -> wgpu::CommandBuffer {
        if self.composed.as_ref().is_none_or(|c| c.size != size) {
            let texture = device.create_texture(&wgpu::TextureDescriptor {
                label: Some("composed submaps"),
                size: wgpu::Extent3d {
                    width: size[0],
                    height: size[1],
                    depth_or_array_layers: 1,
                },
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format: self.target_format,
                usage: wgpu::TextureUsages::RENDER_ATTACHMENT
                    | wgpu::TextureUsages::TEXTURE_BINDING,
                view_formats: &[],
            });
            let group = bind_group(device, &self.layout, &self.nearest, &texture);
            self.composed = Some(Composed {
                size,
                texture,
                group,
            });
        }
        let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("compose submaps"),
        });
        if let (Some(composed), Some((buffer, _))) = (&self.composed, &self.vertices) {
            let view = composed
                .texture
                .create_view(&wgpu::TextureViewDescriptor::default());
            let grey = f64::from(BACKGROUND.r()) / 255.0;
            let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("compose submaps"),
                color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                    view: &view,
                    depth_slice: None,
                    resolve_target: None,
                    ops: wgpu::Operations {
                        load: wgpu::LoadOp::Clear(wgpu::Color {
                            r: grey,
                            g: grey,
                            b: grey,
                            a: 1.0,
                        }),
                        store: wgpu::StoreOp::Store,
                    },
                })],
                depth_stencil_attachment: None,
                timestamp_writes: None,
                occlusion_query_set: None,
                multiview_mask: None,
            });
            pass.set_pipeline(&self.cells);
            pass.set_vertex_buffer(0, buffer.slice(..));
            for (i, (id, _)) in quads.iter().enumerate() {
                if let Some((_, _, group)) = self.textures.get(id) {
                    pass.set_bind_group(0, group, &[]);
                    let first = 4 * (i as u32 + 1);
                    pass.draw(first..first + 4, 0..1);
                }
            }
            if let Some((lines, _)) = &self.line_vertices
                && line_vertices > 0
            {
                pass.set_pipeline(&self.lines);
                pass.set_vertex_buffer(0, lines.slice(..));
                pass.draw(0..line_vertices, 0..1);
            }
        }
        encoder.finish()
    }

    fn upload(
        &mut self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        id: u32,
        size: [u32; 2],
        data: &[u8],
    ) {
        if self.textures.get(&id).is_none_or(|(s, _, _)| *s != size) {
            let (texture, group) = create_texture(device, &self.layout, &self.sampler, size);
            self.textures.insert(id, (size, texture, group));
        }
        if let Some((_, texture, _)) = self.textures.get(&id) {
            write_texture(queue, texture, size, data);
        }
    }
}

/// Writes `bytes` to the start of the vertex buffer in `slot`, which grows
/// (to a power of two) when they do not fit.
fn write_buffer(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    slot: &mut Option<(wgpu::Buffer, u64)>,
    bytes: &[u8],
) {
    let needed = bytes.len() as u64;
    if needed == 0 {
        return;
    }
    if slot.as_ref().is_none_or(|(_, capacity)| *capacity < needed) {
        let capacity = needed.next_power_of_two();
        let buffer = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("map vertices"),
            size: capacity,
            usage: wgpu::BufferUsages::VERTEX | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        *slot = Some((buffer, capacity));
    }
    if let Some((buffer, _)) = slot {
        queue.write_buffer(buffer, 0, bytes);
    }
}

/// A two-channel texture of `width × height` texels and its bind group.
fn create_texture(
    device: &wgpu::Device,
    layout: &wgpu::BindGroupLayout,
    sampler: &wgpu::Sampler,
    [width, height]: [u32; 2],
) -> (wgpu::Texture, wgpu::BindGroup) {
    let texture = device.create_texture(&wgpu::TextureDescriptor {
        label: Some("submap"),
        size: wgpu::Extent3d {
            width,
            height,
            depth_or_array_layers: 1,
        },
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format: wgpu::TextureFormat::Rg8Unorm,
        usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
        view_formats: &[],
    });
    let group = bind_group(device, layout, sampler, &texture);
    (texture, group)
}

/// The bind group sampling `texture`.
fn bind_group(
    device: &wgpu::Device,
    layout: &wgpu::BindGroupLayout,
    sampler: &wgpu::Sampler,
    texture: &wgpu::Texture,
) -> wgpu::BindGroup {
    let view = texture.create_view(&wgpu::TextureViewDescriptor::default());
    device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("submap"),
        layout,
        entries: &[
            wgpu::BindGroupEntry {
                binding: 0,
                resource: wgpu::BindingResource::TextureView(&view),
            },
            wgpu::BindGroupEntry {
                binding: 1,
                resource: wgpu::BindingResource::Sampler(sampler),
            },
        ],
    })
}

/// Writes all of a texture of [`create_texture`], two bytes per texel.
fn write_texture(
    queue: &wgpu::Queue,
    texture: &wgpu::Texture,
    [width, height]: [u32; 2],
    data: &[u8],
) {
    queue.write_texture(
        wgpu::TexelCopyTextureInfo {
            texture,
            mip_level: 0,
            origin: wgpu::Origin3d::ZERO,
            aspect: wgpu::TextureAspect::All,
        },
        data,
        wgpu::TexelCopyBufferLayout {
            offset: 0,
            bytes_per_row: Some(2 * width),
            rows_per_image: Some(height),
        },
        wgpu::Extent3d {
            width,
            height,
            depth_or_array_layers: 1,
        },
    );
}
