//! The map: submaps as textures placed at their optimised poses, the
//! trajectory, loop closures and the robot; pan, zoom and rotate; the
//! world point and the node under the pointer, and a click on a node
//! scrubs the timeline to it.

use std::collections::HashMap;

use egui::{Color32, Mesh, Pos2, Rect, Sense, Shape, Stroke, TextureHandle, TextureOptions, Vec2};

use crate::model::{LiveMap, Submap, submap_corners, to_world};
use crate::world_cache::Camera;

/// Which layers are drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Layers {
    /// Submap grids.
    pub submaps: bool,
    /// The trajectory line.
    pub trajectory: bool,
    /// A dot per node.
    pub nodes: bool,
    /// Loop-closure constraints.
    pub loop_closures: bool,
    /// The latest scan's points.
    pub scan: bool,
}

impl Default for Layers {
    fn default() -> Self {
        Self {
            submaps: true,
            trajectory: true,
            nodes: false,
            loop_closures: true,
            scan: true,
        }
    }
}

/// What one frame drew (for the test hook).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct Drawn {
    /// Submaps drawn.
    pub submaps: usize,
    /// Trajectory nodes drawn.
    pub nodes: usize,
    /// Points of the latest scan drawn.
    pub scan_points: usize,
}

/// How near the pointer must be to a node to pick it, screen points.
pub const PICK_RADIUS: f32 = 8.0;

/// What the pointer is over.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Hover {
    /// The world point under the pointer, metres.
    pub world: [f64; 2],
    /// The shown node nearest the pointer, within [`PICK_RADIUS`].
    pub node: Option<usize>,
}

/// Pan, zoom and rotation, and the submap textures.
pub struct MapView {
    /// World point at the centre of the view, metres.
    center: [f64; 2],
    /// Screen points per metre.
    scale: f64,
    /// View rotation, rad (counter-clockwise).
    rotation: f64,
    /// Fit the map to the view until the user moves it.
    pub auto_fit: bool,
    /// Keep the robot centred.
    pub follow: bool,
    /// Layers shown.
    pub layers: Layers,
    layer_painter: Box<dyn LayerPainter>,
    /// Show nodes up to this index only (the timeline), all if `None`.
    pub until_node: Option<usize>,
    /// What the layer painter was last given.
    painted: Option<PaintKey>,
    /// What the pointer was over in the last frame.
    pub hover: Option<Hover>,
    /// World to screen in the last frame.
    pub last_camera: Option<Camera>,
}

/// Everything the layer content depends on: equal keys, equal content.
#[derive(Debug, Clone, PartialEq)]
struct PaintKey {
    revision: u64,
    rect: Rect,
    center: [f64; 2],
    scale: f64,
    rotation: f64,
    layers: Layers,
    until_node: Option<usize>,
}

impl Default for MapView {
    fn default() -> Self {
        Self {
            center: [0.0, 0.0],
            scale: 20.0,
            rotation: 0.0,
            auto_fit: true,
            follow: false,
            layers: Layers::default(),
            layer_painter: Box::new(MeshLayers::default()),
            until_node: None,
            painted: None,
            hover: None,
            last_camera: None,
        }
    }
}

/// The colour behind the submaps, where nothing is known.
pub const BACKGROUND: Color32 = Color32::from_gray(128);

/// Cells stay crisp when zoomed in; zoomed out, neighbours blend so thin
/// walls do not vanish between sampled texels.
const TEXTURE: TextureOptions = TextureOptions {
    magnification: egui::TextureFilter::Nearest,
    minification: egui::TextureFilter::Linear,
    ..TextureOptions::NEAREST
};

/// The grey level a cell is drawn with (occupied dark), `None` where
/// nothing is known.
pub fn cell_shade(v: u8) -> Option<u8> {
    (v != 0).then(|| {
        let p = f32::from(v - 1) / 254.0;
        (255.0 * (1.0 - p)).round() as u8
    })
}

/// A submap's cells as an image: unknown transparent, else grey by
/// probability.
fn image(s: &Submap) -> egui::ColorImage {
    let pixels = s
        .cells
        .iter()
        .map(|&v| cell_shade(v).map_or(Color32::TRANSPARENT, Color32::from_gray))
        .collect();
    egui::ColorImage::new([s.tile.width as usize, s.tile.height as usize], pixels)
}

impl MapView {
    /// Draws the submaps with `painter` instead of egui meshes (the web
    /// app's GPU layer).
    pub fn set_layer_painter(&mut self, painter: Box<dyn LayerPainter>) {
        self.layer_painter = painter;
    }

    /// Forgets the textures and the view (another session was opened).
    pub fn reset(&mut self) {
        let mut painter =
            std::mem::replace(&mut self.layer_painter, Box::new(MeshLayers::default()));
        painter.forget();
        *self = Self {
            layers: self.layers,
            layer_painter: painter,
            ..Self::default()
        };
    }

    /// World to screen for a view in `rect`.
    fn camera(&self, rect: Rect) -> Camera {
        Camera {
            center: self.center,
            scale: self.scale,
            rotation: self.rotation,
            origin: rect.center(),
        }
    }

    fn to_screen(&self, rect: Rect, p: [f64; 2]) -> Pos2 {
        self.camera(rect).to_screen(p)
    }

    fn fit(&mut self, map: &LiveMap, rect: Rect) {
        if let Some((lo, hi)) = map.bounds() {
            self.center = [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0];
            let span_x = (hi[0] - lo[0]).max(1.0);
            let span_y = (hi[1] - lo[1]).max(1.0);
            self.scale =
                (f64::from(rect.width()) / span_x).min(f64::from(rect.height()) / span_y) * 0.9;
        }
    }

    fn interact(&mut self, ui: &egui::Ui, response: &egui::Response) {
        if response.dragged() {
            let d = self
                .camera(response.rect)
                .world_delta(response.drag_delta());
            if ui.input(|i| i.modifiers.shift) {
                self.rotation += f64::from(response.drag_delta().x) * 0.01;
            } else {
                self.center = [self.center[0] - d[0], self.center[1] - d[1]];
            }
            self.auto_fit = false;
        }
        if response.hovered() {
            let (scroll, zoom, touch) =
                ui.input(|i| (i.smooth_scroll_delta.y, i.zoom_delta(), i.multi_touch()));
            let factor = f64::from(zoom) * (f64::from(scroll) * 0.002).exp();
            if (factor - 1.0).abs() > 1e-6 {
                self.scale = (self.scale * factor).clamp(0.05, 5000.0);
                self.auto_fit = false;
            }
            if let Some(t) = touch {
                self.rotation += f64::from(t.rotation_delta);
            }
        }
        if response.double_clicked() {
            self.auto_fit = true;
            self.rotation = 0.0;
        }
    }

    /// Draws the map into the available space; returns what was drawn.
    pub fn show(&mut self, ui: &mut egui::Ui, map: &LiveMap) -> (Rect, Drawn) {
        let (rect, response) = ui.allocate_exact_size(ui.available_size(), Sense::click_and_drag());
        self.interact(ui, &response);
        if self.auto_fit {
            self.fit(map, rect);
        }
        self.hover = response.hover_pos().map(|q| {
            let camera = self.camera(rect);
            Hover {
                world: camera.to_world(q),
                node: nearest_node(&camera, self.shown_nodes(map), q),
            }
        });
        // A click on a node shows the map as it was when the robot was there.
        if response.clicked()
            && let Some(k) = self.hover.and_then(|h| h.node)
        {
            self.until_node = (k + 1 < map.nodes.len()).then_some(k + 1);
        }
        let nodes = self.shown_nodes(map);
        if self.follow
            && let Some((_, p)) = nodes.last()
        {
            self.center = [p.x, p.y];
        }
        let painter = ui.painter_at(rect);
        let key = PaintKey {
            revision: map.revision(),
            rect,
            center: self.center,
            scale: self.scale,
            rotation: self.rotation,
            layers: self.layers,
            until_node: self.until_node,
        };
        // A still view of an unchanged map: the painter redraws what it
        // has (thousands of points are not transformed again every frame).
        let content =
            (self.painted.as_ref() != Some(&key)).then(|| self.layer_content(rect, map, nodes));
        self.layer_painter
            .paint(ui.ctx(), &painter, rect, content.as_ref());
        self.painted = Some(key);
        if self.layer_painter.wants_content() {
            self.painted = None;
            ui.ctx().request_repaint();
        }
        if self.layers.nodes {
            for (_, p) in nodes {
                painter.circle_filled(
                    self.to_screen(rect, [p.x, p.y]),
                    1.5,
                    Color32::from_rgb(20, 60, 160),
                );
            }
        }
        let mut drawn = Drawn {
            submaps: if self.layers.submaps {
                map.submaps.len()
            } else {
                0
            },
            nodes: nodes.len(),
            scan_points: 0,
        };
        // The latest scan belongs to the live end, not to a scrubbed past.
        if self.layers.scan && self.until_node.is_none() {
            let color = Color32::from_rgb(0, 170, 90);
            for p in &map.scan {
                let c = self.to_screen(rect, *p);
                painter.rect_filled(Rect::from_center_size(c, Vec2::splat(2.0)), 0.0, color);
            }
            drawn.scan_points = map.scan.len();
        }
        let robot = match self.until_node {
            Some(_) => nodes.last().map(|(_, p)| *p),
            None => map.current.or(nodes.last().map(|(_, p)| *p)),
        };
        if let Some(p) = robot {
            let c = self.to_screen(rect, [p.x, p.y]);
            let tip = self.to_screen(rect, [p.x + 0.5 * p.theta.cos(), p.y + 0.5 * p.theta.sin()]);
            painter.circle_filled(c, 4.0, Color32::from_rgb(220, 40, 40));
            painter.line_segment([c, tip], Stroke::new(2.0, Color32::from_rgb(220, 40, 40)));
        }
        self.scale_bar(&painter, rect);
        if let Some(hover) = self.hover {
            self.readout(&painter, rect, map, hover);
        }
        self.last_camera = Some(self.camera(rect));
        (rect, drawn)
    }

    /// The nodes the timeline shows.
    fn shown_nodes<'a>(&self, map: &'a LiveMap) -> &'a [(i64, mapwright_protocol::Pose)] {
        match self.until_node {
            Some(n) => &map.nodes[..n.min(map.nodes.len())],
            None => &map.nodes[..],
        }
    }

    /// The pointer's world point, and the node under it ringed, in the
    /// view's top-right corner.
    fn readout(&self, painter: &egui::Painter, rect: Rect, map: &LiveMap, hover: Hover) {
        let [x, y] = hover.world;
        let mut text = format!("x {x:.2} m, y {y:.2} m");
        if let Some(k) = hover.node
            && let Some((_, p)) = map.nodes.get(k)
        {
            let t = map.node_time_s(k).unwrap_or(0.0);
            // Counted from 1, as the timeline counts the nodes it shows.
            text.push_str(&format!(
                "\nnode {} of {} at t = {t:.1} s: ({:.2}, {:.2}) m, {:.1}°",
                k + 1,
                map.nodes.len(),
                p.x,
                p.y,
                p.theta.to_degrees()
            ));
            let c = self.to_screen(rect, [p.x, p.y]);
            painter.circle_stroke(c, 5.0, Stroke::new(2.0, Color32::from_rgb(230, 120, 0)));
        }
        let galley = painter.layout_no_wrap(text, egui::FontId::monospace(12.0), Color32::BLACK);
        let pos = rect.right_top() + Vec2::new(-8.0 - galley.size().x, 8.0);
        let back = Rect::from_min_size(pos, galley.size()).expand(4.0);
        painter.rect_filled(back, 3.0, Color32::from_white_alpha(210));
        painter.galley(pos, galley, Color32::BLACK);
    }

    /// The submaps' screen quads and the lines, for `nodes` of `map`.
    fn layer_content<'a>(
        &self,
        rect: Rect,
        map: &'a LiveMap,
        nodes: &[(i64, mapwright_protocol::Pose)],
    ) -> LayerContent<'a> {
        let submaps = if self.layers.submaps {
            map.submaps
                .values()
                .map(|s| (s, submap_corners(&s.tile).map(|c| self.to_screen(rect, c))))
                .collect()
        } else {
            Vec::new()
        };
        let points: Vec<Pos2> = nodes
            .iter()
            .map(|(_, p)| self.to_screen(rect, [p.x, p.y]))
            .collect();
        let mut lines = Vec::new();
        if self.layers.loop_closures {
            let mut segments = Vec::with_capacity(2 * map.loop_closures.len());
            for &(node, submap) in &map.loop_closures {
                let (Some(a), Some(s)) = (points.get(node as usize), map.submaps.get(&submap))
                else {
                    continue;
                };
                let l = s.tile.local_pose;
                segments.push(*a);
                segments.push(self.to_screen(rect, to_world(&s.tile, [l.x, l.y])));
            }
            lines.push(Lines {
                points: segments,
                strip: false,
                stroke: Stroke::new(1.0, Color32::from_rgb(230, 160, 0)),
            });
        }
        if self.layers.trajectory && points.len() > 1 {
            lines.push(Lines {
                points,
                strip: true,
                stroke: Stroke::new(1.5, Color32::from_rgb(30, 110, 230)),
            });
        }
        LayerContent {
            submaps,
            lines,
            camera: self.camera(rect),
        }
    }

    fn scale_bar(&self, painter: &egui::Painter, rect: Rect) {
        // The largest 1-2-5 length under 120 points.
        let max_m = 120.0 / self.scale;
        let magnitude = 10f64.powf(max_m.log10().floor());
        let length = [5.0, 2.0, 1.0]
            .iter()
            .map(|m| m * magnitude)
            .find(|&l| l <= max_m)
            .unwrap_or(magnitude);
        let px = (length * self.scale) as f32;
        let start = Pos2::new(rect.left() + 16.0, rect.bottom() - 16.0);
        let stroke = Stroke::new(2.0, Color32::BLACK);
        painter.line_segment([start, start + Vec2::new(px, 0.0)], stroke);
        let label = if length >= 1.0 {
            format!("{length} m")
        } else {
            format!("{} cm", length * 100.0)
        };
        painter.text(
            start + Vec2::new(px / 2.0, -4.0),
            egui::Align2::CENTER_BOTTOM,
            label,
            egui::FontId::proportional(12.0),
            Color32::BLACK,
        );
    }
}

/// The node of `nodes` nearest the screen point `q`, if within
/// [`PICK_RADIUS`]; of nodes at one spot, the latest.
fn nearest_node(
    camera: &Camera,
    nodes: &[(i64, mapwright_protocol::Pose)],
    q: Pos2,
) -> Option<usize> {
    let mut best: Option<(usize, f32)> = None;
    for (k, (_, p)) in nodes.iter().enumerate() {
        let d = camera.to_screen([p.x, p.y]).distance(q);
        if d <= PICK_RADIUS && best.is_none_or(|(_, b)| d <= b) {
            best = Some((k, d));
        }
    }
    best.map(|(k, _)| k)
}

/// Lines in screen points: a polyline (`strip`) or pairs of end points.
pub struct Lines {
    /// The points.
    pub points: Vec<Pos2>,
    /// A polyline through them, else one segment per pair.
    pub strip: bool,
    /// Colour and width (a GPU painter may draw 1-pixel lines).
    pub stroke: Stroke,
}

/// What a [`LayerPainter`] draws, bottom to top.
pub struct LayerContent<'a> {
    /// Each submap with the screen quad of its corners (the grid's
    /// bottom-left, bottom-right, top-right, top-left).
    pub submaps: Vec<(&'a Submap, [Pos2; 4])>,
    /// Loop closures, the trajectory.
    pub lines: Vec<Lines>,
    /// World to screen, for a painter that caches in world space.
    pub camera: Camera,
}

/// Draws the view's heavy layers: the background ([`BACKGROUND`]), the
/// submaps as textured quads and the lines. A submap's
/// [`Submap::version`] says when its cells changed; a painter keeps its
/// textures in step with it.
pub trait LayerPainter {
    /// Fills `rect` and draws `layers` in it; `None`: what the last call
    /// drew, unchanged (same view, same map).
    fn paint(
        &mut self,
        ctx: &egui::Context,
        painter: &egui::Painter,
        rect: Rect,
        layers: Option<&LayerContent<'_>>,
    );

    /// Forgets every texture (another session was opened).
    fn forget(&mut self);

    /// Wants content next frame though nothing changes (to draw a cache
    /// again at the view's resolution once a zoom has stopped).
    fn wants_content(&self) -> bool {
        false
    }
}

/// The portable painter: egui textures and meshes.
#[derive(Default)]
pub struct MeshLayers {
    textures: HashMap<u32, (u64, TextureHandle)>,
    /// The last frame's shapes.
    shapes: Vec<Shape>,
}

impl MeshLayers {
    fn texture(&mut self, ctx: &egui::Context, s: &Submap) -> egui::TextureId {
        let id = s.tile.id;
        match self.textures.get_mut(&id) {
            Some((version, handle)) if *version == s.version => handle.id(),
            Some((version, handle)) => {
                handle.set(image(s), TEXTURE);
                *version = s.version;
                handle.id()
            }
            None => {
                let handle = ctx.load_texture(format!("submap-{id}"), image(s), TEXTURE);
                let tid = handle.id();
                self.textures.insert(id, (s.version, handle));
                tid
            }
        }
    }

    fn shapes(&mut self, ctx: &egui::Context, rect: Rect, layers: &LayerContent<'_>) {
        self.shapes.clear();
        self.shapes.push(Shape::rect_filled(rect, 0.0, BACKGROUND));
        // Cell row 0 is the grid's bottom row and the image's first.
        let uvs = [
            Pos2::new(0.0, 0.0),
            Pos2::new(1.0, 0.0),
            Pos2::new(1.0, 1.0),
            Pos2::new(0.0, 1.0),
        ];
        for (s, corners) in &layers.submaps {
            let mut mesh = Mesh::with_texture(self.texture(ctx, s));
            for (p, uv) in corners.iter().zip(uvs) {
                mesh.vertices.push(egui::epaint::Vertex {
                    pos: *p,
                    uv,
                    color: Color32::WHITE,
                });
            }
            mesh.add_triangle(0, 1, 2);
            mesh.add_triangle(0, 2, 3);
            self.shapes.push(Shape::mesh(mesh));
        }
        for l in &layers.lines {
            if l.strip {
                self.shapes.push(Shape::line(l.points.clone(), l.stroke));
            } else {
                self.shapes.extend(
                    l.points
                        .chunks_exact(2)
                        .map(|pair| Shape::line_segment([pair[0], pair[1]], l.stroke)),
                );
            }
        }
    }
}

impl LayerPainter for MeshLayers {
    fn paint(
        &mut self,
        ctx: &egui::Context,
        painter: &egui::Painter,
        rect: Rect,
        layers: Option<&LayerContent<'_>>,
    ) {
        if let Some(layers) = layers {
            self.shapes(ctx, rect, layers);
        }
        painter.extend(self.shapes.iter().cloned());
    }

    fn forget(&mut self) {
        self.textures.clear();
        self.shapes.clear();
    }
}

#[cfg(test)]
mod tests {
    use std::cell::RefCell;
    use std::rc::Rc;

    use mapwright_protocol::{Frame, Pose, ScanRecord};

    use super::*;

    /// Records, per paint, whether it was given content and how many line
    /// points; wants content again while it has painted `wants_for` times
    /// or fewer.
    struct Recorder(Rc<RefCell<Vec<Option<usize>>>>, usize);

    impl LayerPainter for Recorder {
        fn paint(
            &mut self,
            _: &egui::Context,
            _: &egui::Painter,
            _: Rect,
            layers: Option<&LayerContent<'_>>,
        ) {
            let points = layers.map(|l| l.lines.iter().map(|l| l.points.len()).sum());
            self.0.borrow_mut().push(points);
        }

        fn forget(&mut self) {}

        fn wants_content(&self) -> bool {
            self.0.borrow().len() <= self.1
        }
    }

    fn node(n: u32, x: f64) -> Frame {
        Frame::Pose {
            pose: Pose {
                x,
                y: 0.0,
                theta: 0.0,
            },
            node: Some(n),
            scan: ScanRecord {
                time_ns: i64::from(n),
                wall_ms: 0,
                score: 0.5,
                points: 1,
                points_in: 1,
                points_voxel: 1,
            },
        }
    }

    /// One frame of the view, headless.
    fn run_frame(ctx: &egui::Context, view: &mut MapView, map: &LiveMap) -> egui::FullOutput {
        run_events(ctx, view, map, Vec::new())
    }

    /// One frame of the view given these input events.
    fn run_events(
        ctx: &egui::Context,
        view: &mut MapView,
        map: &LiveMap,
        events: Vec<egui::Event>,
    ) -> egui::FullOutput {
        let input = egui::RawInput {
            events,
            ..Default::default()
        };
        let mut out = ctx.run_ui(input, |ui| {
            view.show(ui, map);
        });
        // The font atlas, which no renderer takes here.
        out.textures_delta.clear();
        out
    }

    #[test]
    fn the_painter_is_given_content_only_when_the_map_or_the_view_changed() {
        let calls = Rc::new(RefCell::new(Vec::new()));
        let mut view = MapView::default();
        view.set_layer_painter(Box::new(Recorder(calls.clone(), 0)));
        let mut map = LiveMap::default();
        map.apply(node(0, 0.0));
        map.apply(node(1, 1.0));
        let ctx = egui::Context::default();
        run_frame(&ctx, &mut view, &map);
        run_frame(&ctx, &mut view, &map);
        // Filter and progress frames do not change the map.
        map.apply(Frame::Progress {
            percent: None,
            log_time_s: 1.0,
            scans: 2,
            realtime_factor: 1.0,
            scan_latency_s: None,
        });
        run_frame(&ctx, &mut view, &map);
        map.apply(node(2, 2.0));
        run_frame(&ctx, &mut view, &map);
        view.layers.trajectory = false;
        run_frame(&ctx, &mut view, &map);
        assert_eq!(*calls.borrow(), [Some(2), None, None, Some(3), Some(0)]);
    }

    #[test]
    fn a_painter_that_wants_content_gets_it_next_frame_and_a_repaint() {
        let calls = Rc::new(RefCell::new(Vec::new()));
        let mut view = MapView::default();
        view.set_layer_painter(Box::new(Recorder(calls.clone(), 2)));
        let mut map = LiveMap::default();
        map.apply(node(0, 0.0));
        let ctx = egui::Context::default();
        let mut repaints = Vec::new();
        for _ in 0..4 {
            let out = run_frame(&ctx, &mut view, &map);
            repaints.push(
                out.viewport_output
                    .values()
                    .any(|v| v.repaint_delay.is_zero()),
            );
        }
        let given: Vec<bool> = calls.borrow().iter().map(Option::is_some).collect();
        assert_eq!(given, [true, true, true, false]);
        // egui answers a request with two passes; then it stops.
        assert_eq!(repaints[1..], [true, true, false]);
    }

    fn button(pos: Pos2, pressed: bool) -> egui::Event {
        egui::Event::PointerButton {
            pos,
            button: egui::PointerButton::Primary,
            pressed,
            modifiers: egui::Modifiers::NONE,
        }
    }

    #[test]
    fn the_pointer_reads_the_world_point_and_a_click_on_a_node_scrubs_to_it() {
        let mut view = MapView::default();
        let mut map = LiveMap::default();
        for k in 0..10 {
            map.apply(node(k, f64::from(k)));
        }
        let ctx = egui::Context::default();
        run_frame(&ctx, &mut view, &map);
        // A turned view, so screen and world axes differ.
        view.rotation = 0.7;
        view.auto_fit = false;
        run_frame(&ctx, &mut view, &map);
        let camera = view.last_camera.expect("a frame was drawn");
        let on_4 = camera.to_screen([4.0, 0.0]);
        // Half the pick radius off node 4, away from its neighbours.
        let near_4 = on_4 + Vec2::new(0.0, PICK_RADIUS / 2.0);
        run_events(
            &ctx,
            &mut view,
            &map,
            vec![egui::Event::PointerMoved(near_4)],
        );
        let hover = view.hover.expect("the pointer is over the map");
        assert_eq!(hover.node, Some(4));
        let expected = camera.to_world(near_4);
        assert!((hover.world[0] - expected[0]).abs() < 1e-9);
        assert!((hover.world[1] - expected[1]).abs() < 1e-9);
        // The readout's world point is the node's, off by the pointer's
        // offset in metres.
        let off_m = f64::from(PICK_RADIUS / 2.0) / view.scale;
        let d = (hover.world[0] - 4.0).hypot(hover.world[1]);
        assert!((d - off_m).abs() < 1e-3, "{d} m off, expected {off_m}");
        assert_eq!(view.until_node, None);
        run_events(&ctx, &mut view, &map, vec![button(near_4, true)]);
        run_events(&ctx, &mut view, &map, vec![button(near_4, false)]);
        assert_eq!(view.until_node, Some(5));
        // Scrubbed back, the later nodes are not shown, so not picked.
        let on_7 = camera.to_screen([7.0, 0.0]);
        run_events(&ctx, &mut view, &map, vec![egui::Event::PointerMoved(on_7)]);
        assert_eq!(view.hover.and_then(|h| h.node), None);
        // The last node is the live end: clicking it shows every node.
        view.until_node = None;
        let on_9 = camera.to_screen([9.0, 0.0]);
        run_events(&ctx, &mut view, &map, vec![egui::Event::PointerMoved(on_9)]);
        run_events(&ctx, &mut view, &map, vec![button(on_9, true)]);
        run_events(&ctx, &mut view, &map, vec![button(on_9, false)]);
        assert_eq!(view.hover.and_then(|h| h.node), Some(9));
        assert_eq!(view.until_node, None);
        // Away from the trajectory there is no node, only the point.
        let away = camera.to_screen([4.5, 3.0]);
        run_events(&ctx, &mut view, &map, vec![egui::Event::PointerMoved(away)]);
        let hover = view.hover.expect("the pointer is over the map");
        assert_eq!(hover.node, None);
        assert!((hover.world[0] - 4.5).abs() < 0.05 && (hover.world[1] - 3.0).abs() < 0.05);
    }

    #[test]
    fn of_nodes_at_one_spot_the_latest_is_picked() {
        let camera = Camera {
            center: [0.0, 0.0],
            scale: 10.0,
            rotation: 0.0,
            origin: Pos2::new(100.0, 100.0),
        };
        let pose = |x: f64| mapwright_protocol::Pose {
            x,
            y: 0.0,
            theta: 0.0,
        };
        let nodes = [
            (0, pose(0.0)),
            (1, pose(2.0)),
            (2, pose(0.0)),
            (3, pose(5.0)),
        ];
        assert_eq!(
            nearest_node(&camera, &nodes, Pos2::new(101.0, 100.0)),
            Some(2)
        );
        // 2 m is 20 points at this scale: node 1 is nearest.
        assert_eq!(
            nearest_node(&camera, &nodes, Pos2::new(112.0, 100.0)),
            Some(1)
        );
        // Between nodes 1 and 3, over the pick radius from both.
        assert_eq!(nearest_node(&camera, &nodes, Pos2::new(135.0, 100.0)), None);
        assert_eq!(nearest_node(&camera, &[], Pos2::new(100.0, 100.0)), None);
    }
}
