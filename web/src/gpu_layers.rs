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
//! The finished submaps come into that composition from a cache of them in
//! world space ([`crate::world_cache`] says where and when it is drawn), so
//! a dragged or zoomed view draws them as one quad too; the active ones
//! and the lines are drawn over it. Lines are WebGL's: one pixel wide.

use std::collections::{HashMap, HashSet};
use std::hash::{DefaultHasher, Hash, Hasher};

use eframe::egui_wgpu::{self, CallbackResources, CallbackTrait, RenderState, ScreenDescriptor};
use eframe::wgpu;
use egui::{Pos2, Rect};

use crate::map_view::{BACKGROUND, LayerContent, LayerPainter, cell_shade};
use crate::model::{Submap, submap_corners};
use crate::world_cache::{self, Camera, Fit, Window, WorldBox};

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
    /// Draws a submap's cells into the composed view or the cache.
    cells: wgpu::RenderPipeline,
    /// Draws the composed view into egui's frame.
    copy: wgpu::RenderPipeline,
    /// Draws the cache of finished submaps into the composed view.
    cached: wgpu::RenderPipeline,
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
    composed: Option<Target>,
    /// The finished submaps in world space (see [`crate::world_cache`]).
    cache: Option<Target>,
}

/// A texture drawn into and then sampled: the composed view (the submaps
/// over the background, the size of the view) or the cache.
struct Target {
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

/// A quad: the submap id and its four vertices (strip order).
type Quad = (u32, [[f32; 4]; 4]);

/// The layers to compose.
struct Content {
    uploads: Vec<Upload>,
    /// Every submap shown, cached or not: their textures stay.
    shown: HashSet<u32>,
    /// The cache to draw again: its size and its submaps' quads in it.
    rebuild: Option<([u32; 2], Vec<Quad>)>,
    /// The cache's quad in the view, if a cache is shown.
    cache_quad: Option<[[f32; 4]; 4]>,
    /// The submaps drawn over the cache (those not finished).
    quads: Vec<Quad>,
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
    /// What the GPU's cache holds: its submaps' key and its window.
    cache: Option<(u64, Window)>,
    /// The last content's view, to tell a still view from a moving one.
    last_view: Option<(Camera, Rect)>,
    /// The cache was kept for a moving view at texels off its pixels.
    unsettled: bool,
}

/// The cache's largest side, texels (at most 64 MiB of RGBA).
const CACHE_SIDE: u32 = 4096;
/// How far the cache reaches past the view on each side once the view
/// moves, as a fraction of the view's size: a drag goes that far before
/// the cache is drawn again.
const CACHE_MARGIN: f64 = 0.25;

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
        // The cache: premultiplied grey and coverage, over the background.
        let cached = pipeline(
            &pipeline_layout,
            ["vs", "fs_copy"],
            &quad_vertices,
            strip,
            premultiplied,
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
                cached,
                lines,
                layout,
                sampler,
                nearest,
                target_format: render_state.target_format,
                vertices: None,
                line_vertices: None,
                textures: HashMap::new(),
                composed: None,
                cache: None,
            });
        Self {
            uploaded: HashMap::new(),
            max_side: device.limits().max_texture_dimension_2d,
            cache: None,
            last_view: None,
            unsettled: false,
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
        ctx: &egui::Context,
        painter: &egui::Painter,
        rect: Rect,
        layers: Option<&LayerContent<'_>>,
    ) {
        let ppp = f64::from(ctx.pixels_per_point());
        let content = layers.map(|layers| self.content(rect, ppp, layers));
        painter.add(egui_wgpu::Callback::new_paint_callback(
            rect,
            Frame { rect, content },
        ));
    }

    fn forget(&mut self) {
        self.uploaded.clear();
        self.cache = None;
        self.last_view = None;
    }

    fn wants_content(&self) -> bool {
        self.unsettled
    }
}

impl GpuLayers {
    /// The vertices of `layers` in `rect` (`ppp` pixels per point), the
    /// submaps to upload, and the cache to draw again if it must be.
    fn content(&mut self, rect: Rect, ppp: f64, layers: &LayerContent<'_>) -> Content {
        let mut content = Content {
            uploads: Vec::new(),
            shown: HashSet::new(),
            rebuild: None,
            cache_quad: None,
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
        let mut drawable = Vec::with_capacity(layers.submaps.len());
        for (s, corners) in &layers.submaps {
            let (id, size) = (s.tile.id, [s.tile.width, s.tile.height]);
            if size[0] == 0 || size[1] == 0 || size[0].max(size[1]) > self.max_side {
                continue;
            }
            if self.uploaded.get(&id) != Some(&s.version) {
                content.uploads.push((id, size, texels(s)));
                self.uploaded.insert(id, s.version);
            }
            content.shown.insert(id);
            drawable.push((*s, corners));
        }
        // The finished submaps first in id order go to the cache; the
        // rest are drawn over it.
        let finished = drawable.iter().take_while(|(s, _)| s.tile.finished).count();
        let (cached, live) = drawable.split_at(finished);
        self.cache_content(rect, ppp, layers, cached, &mut content);
        if let Some((_, window)) = &self.cache
            && !cached.is_empty()
        {
            // Strip order; the cache's row 0 is its top (max y).
            let WorldBox { lo, hi } = window.world;
            let vertex = |p: [f64; 2], uv: [f32; 2]| {
                let [x, y] = ndc(layers.camera.to_screen(p));
                [x, y, uv[0], uv[1]]
            };
            content.cache_quad = Some([
                vertex(lo, [0.0, 1.0]),
                vertex([hi[0], lo[1]], [1.0, 1.0]),
                vertex([lo[0], hi[1]], [0.0, 0.0]),
                vertex(hi, [1.0, 0.0]),
            ]);
        }
        content.quads = live
            .iter()
            .map(|(s, corners)| (s.tile.id, strip((**corners).map(ndc))))
            .collect();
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

    /// Decides whether the cache of `cached` serves this view; if not,
    /// picks its new window and puts the quads to draw it in `content`.
    fn cache_content(
        &mut self,
        rect: Rect,
        ppp: f64,
        layers: &LayerContent<'_>,
        cached: &[(&Submap, &[Pos2; 4])],
        content: &mut Content,
    ) {
        let mut hasher = DefaultHasher::new();
        let mut bounds = WorldBox::EMPTY;
        for (s, _) in cached {
            let t = &s.tile;
            (t.id, s.version, t.pose.x.to_bits(), t.pose.y.to_bits()).hash(&mut hasher);
            t.pose.theta.to_bits().hash(&mut hasher);
            for c in submap_corners(t) {
                bounds.grow(c);
            }
        }
        let key = hasher.finish();
        let view = layers.camera.world_box(rect);
        let texel = 1.0 / (layers.camera.scale * ppp);
        let side = CACHE_SIDE.min(self.max_side);
        // While the view moves the cache may be a little off its pixels;
        // once still, it is drawn again at them.
        let still = self.last_view == Some((layers.camera, rect));
        self.last_view = Some((layers.camera, rect));
        let tolerance = if still {
            world_cache::STILL
        } else {
            world_cache::MOVING
        };
        let fit = |cache: &Option<(u64, Window)>, tolerance| {
            cache
                .as_ref()
                .filter(|(k, _)| *k == key)
                .map(|(_, w)| world_cache::fit(w, view, bounds, texel, side, tolerance))
        };
        let found = fit(&self.cache, tolerance);
        let exact = fit(&self.cache, world_cache::STILL);
        self.unsettled = found == Some(Fit::Serves) && exact != Some(Fit::Serves);
        if cached.is_empty() || found == Some(Fit::Serves) {
            return;
        }
        // A margin for a view that pans (left the cache at its texel), not
        // for one that zooms out of it.
        let margin = if exact == Some(Fit::Left) {
            CACHE_MARGIN
        } else {
            0.0
        };
        self.cache = world_cache::window(view, bounds, texel, margin, side).map(|w| (key, w));
        let Some((_, window)) = &self.cache else {
            return;
        };
        let WorldBox { lo, hi } = window.world;
        let to_ndc = |p: [f64; 2]| {
            [
                (2.0 * (p[0] - lo[0]) / (hi[0] - lo[0]) - 1.0) as f32,
                (2.0 * (p[1] - lo[1]) / (hi[1] - lo[1]) - 1.0) as f32,
            ]
        };
        let quads = cached
            .iter()
            .map(|(s, _)| (s.tile.id, strip(submap_corners(&s.tile).map(to_ndc))))
            .collect();
        content.rebuild = Some((window.size, quads));
    }
}

/// A submap's quad in strip order (bottom-left, bottom-right, top-left,
/// top-right) from its corners (bottom-left, bottom-right, top-right,
/// top-left) in NDC; cell row 0 is the grid's bottom row and the texture's
/// first.
fn strip(corners: [[f32; 2]; 4]) -> [[f32; 4]; 4] {
    let vertex = |i: usize, uv: [f32; 2]| {
        let [x, y] = corners[i];
        [x, y, uv[0], uv[1]]
    };
    [
        vertex(0, [0.0, 0.0]),
        vertex(1, [1.0, 0.0]),
        vertex(3, [0.0, 1.0]),
        vertex(2, [1.0, 1.0]),
    ]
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
        r.textures.retain(|id, _| content.shown.contains(id));
        for (id, size, data) in &content.uploads {
            r.upload(device, queue, *id, *size, data);
        }
        // The view's quad, the cache's (or a stand-in), the submaps over
        // it, the submaps into the cache: see `Resources::compose`.
        let rebuild = content.rebuild.iter().flat_map(|(_, quads)| quads);
        let vertices: Vec<u8> = [
            &VIEW_QUAD,
            content.cache_quad.as_ref().unwrap_or(&VIEW_QUAD),
        ]
        .into_iter()
        .chain(content.quads.iter().chain(rebuild).map(|(_, v)| v))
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
        vec![r.compose(device, size, content)]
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
    /// Draws the cache again if `content` says so, then the background,
    /// the cache, the other submaps and the lines into the composed view.
    /// Quad vertices: the view's, the cache's, `content.quads`', then the
    /// cached submaps'.
    fn compose(
        &mut self,
        device: &wgpu::Device,
        size: [u32; 2],
        content: &Content,
    ) -> wgpu::CommandBuffer {
        let format = self.target_format;
        ensure_target(
            device,
            &mut self.composed,
            size,
            format,
            &self.layout,
            &self.nearest,
        );
        if let Some((cache_size, _)) = &content.rebuild {
            ensure_target(
                device,
                &mut self.cache,
                *cache_size,
                format,
                &self.layout,
                &self.nearest,
            );
        }
        let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("compose submaps"),
        });
        let Some((buffer, _)) = &self.vertices else {
            return encoder.finish();
        };
        let first_cached = 8 + 4 * content.quads.len() as u32;
        if let (Some((_, quads)), Some(cache)) = (&content.rebuild, &self.cache) {
            let mut pass = begin_pass(&mut encoder, &cache.texture, wgpu::Color::TRANSPARENT);
            pass.set_pipeline(&self.cells);
            pass.set_vertex_buffer(0, buffer.slice(..));
            self.draw_quads(&mut pass, quads, first_cached);
        }
        let Some(composed) = &self.composed else {
            return encoder.finish();
        };
        let grey = f64::from(BACKGROUND.r()) / 255.0;
        let background = wgpu::Color {
            r: grey,
            g: grey,
            b: grey,
            a: 1.0,
        };
        let mut pass = begin_pass(&mut encoder, &composed.texture, background);
        pass.set_vertex_buffer(0, buffer.slice(..));
        if let (Some(_), Some(cache)) = (&content.cache_quad, &self.cache) {
            pass.set_pipeline(&self.cached);
            pass.set_bind_group(0, &cache.group, &[]);
            pass.draw(4..8, 0..1);
        }
        pass.set_pipeline(&self.cells);
        self.draw_quads(&mut pass, &content.quads, 8);
        let line_vertices = content.lines.len() as u32;
        if let Some((lines, _)) = &self.line_vertices
            && line_vertices > 0
        {
            pass.set_pipeline(&self.lines);
            pass.set_vertex_buffer(0, lines.slice(..));
            pass.draw(0..line_vertices, 0..1);
        }
        drop(pass);
        encoder.finish()
    }

    /// Draws `quads`, whose vertices start at `first`, each with its
    /// submap's texture.
    fn draw_quads(&self, pass: &mut wgpu::RenderPass<'_>, quads: &[Quad], first: u32) {
        for (i, (id, _)) in quads.iter().enumerate() {
            if let Some((_, _, group)) = self.textures.get(id) {
                pass.set_bind_group(0, group, &[]);
                let start = first + 4 * i as u32;
                pass.draw(start..start + 4, 0..1);
            }
        }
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

/// Makes `slot` a texture of `size` to draw into and sample (`sampler`),
/// unless it is one.
fn ensure_target(
    device: &wgpu::Device,
    slot: &mut Option<Target>,
    size: [u32; 2],
    format: wgpu::TextureFormat,
    layout: &wgpu::BindGroupLayout,
    sampler: &wgpu::Sampler,
) {
    if slot.as_ref().is_some_and(|t| t.size == size) {
        return;
    }
    let texture = device.create_texture(&wgpu::TextureDescriptor {
        label: Some("map layers"),
        size: wgpu::Extent3d {
            width: size[0],
            height: size[1],
            depth_or_array_layers: 1,
        },
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format,
        usage: wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::TEXTURE_BINDING,
        view_formats: &[],
    });
    let group = bind_group(device, layout, sampler, &texture);
    *slot = Some(Target {
        size,
        texture,
        group,
    });
}

/// A render pass into `texture`, cleared to `clear`.
fn begin_pass<'a>(
    encoder: &'a mut wgpu::CommandEncoder,
    texture: &wgpu::Texture,
    clear: wgpu::Color,
) -> wgpu::RenderPass<'a> {
    let view = texture.create_view(&wgpu::TextureViewDescriptor::default());
    encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
        label: Some("map layers"),
        color_attachments: &[Some(wgpu::RenderPassColorAttachment {
            view: &view,
            depth_slice: None,
            resolve_target: None,
            ops: wgpu::Operations {
                load: wgpu::LoadOp::Clear(clear),
                store: wgpu::StoreOp::Store,
            },
        })],
        depth_stencil_attachment: None,
        timestamp_writes: None,
        occlusion_query_set: None,
        multiview_mask: None,
    })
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
