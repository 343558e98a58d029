//! The app: the session list, the map of the selected session, the
//! timeline, the diagnostics plots and the downloads. Talks to the server
//! through a [`Backend`], so the UI runs natively in tests.

use std::collections::HashMap;

use egui::{Color32, Rect};

use crate::map_view::{Drawn, MapView};
use crate::model::{LiveMap, SessionRow, WallWindow, sibling};

mod diagnostics;
mod upload;

/// A panel's frame without its fill: the canvas's clear colour is the
/// panels' background. On a software rasteriser (WebGL2 on SwiftShader)
/// egui's shader costs ~50 ns a pixel, so a fill over the window is ~50 ms
/// a frame at 1280×800, and the map view draws its own background.
fn unfilled_panel(style: &egui::Style) -> egui::Frame {
    egui::Frame::side_top_panel(style).fill(Color32::TRANSPARENT)
}

/// What the server sent.
#[derive(Debug)]
pub enum Incoming {
    /// The session list.
    Sessions(Vec<SessionRow>),
    /// One session, in full.
    Session(Box<SessionRow>),
    /// A live-view frame of the selected session.
    Frame(Vec<u8>),
    /// A live-view frame of the session overlaid on the diagnostics.
    OverlayFrame(Vec<u8>),
    /// A request failed.
    Error(String),
}

/// An upload in progress or done.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct UploadStatus {
    /// File name.
    pub name: String,
    /// Bytes sent.
    pub sent: f64,
    /// Bytes in the file.
    pub total: f64,
    /// Why it failed.
    pub error: Option<String>,
    /// The session it created, once the upload is complete.
    pub id: Option<String>,
}

/// The app's link to the server and the page.
pub trait Backend {
    /// Asks for the session list.
    fn fetch_sessions(&mut self);
    /// Asks for one session in full (with what the list leaves out).
    fn fetch_session(&mut self, id: &str);
    /// Opens the live view of a session (closing any other).
    fn open_live(&mut self, id: &str);
    /// Opens the diagnostics feed of the session overlaid on the plots
    /// (closing any other; no map is sent); `None` closes it.
    fn open_overlay(&mut self, id: Option<&str>);
    /// The mode and config (TOML, empty for the defaults) of the sessions
    /// uploads create from now on, picked or dropped on the page.
    fn set_upload_options(&mut self, mode: &str, config: &str);
    /// Opens the file picker; the chosen log is uploaded into a new session.
    fn pick_and_upload(&mut self);
    /// Deletes a session.
    fn delete(&mut self, id: &str);
    /// Reruns a session from its stored log; in a new mode and config
    /// (TOML over the defaults) if given.
    fn rerun(&mut self, id: &str, options: Option<(&str, &str)>);
    /// What arrived since the last call.
    fn poll(&mut self) -> Vec<Incoming>;
    /// The last upload.
    fn upload(&self) -> Option<UploadStatus>;
    /// Mirrors the selection in the address bar (`?session=<id>`).
    fn set_location(&mut self, session: Option<&str>);
    /// Seconds on a monotonic clock.
    fn now_s(&self) -> f64;
    /// Repaint every frame (benchmarks), not only when something changed.
    fn continuous(&self) -> bool;
    /// Publishes the app state for the test hook.
    fn publish_state(&mut self, json: String);
}

/// Widget rectangles, for the test hook (egui points = CSS pixels).
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
struct Rects {
    sessions: [f32; 4],
    map: [f32; 4],
    upload: [f32; 4],
    /// The Config button, and its window's text box while it is open.
    config_button: [f32; 4],
    config_text: Option<[f32; 4]>,
    diagnostics_button: [f32; 4],
    diagnostics: Option<[f32; 4]>,
    timeline_slider: [f32; 4],
    /// The Download menu's button, when a session is selected.
    download: Option<[f32; 4]>,
    /// The selected session's "rerun ⚙" button.
    rerun_options: Option<[f32; 4]>,
}

fn rect4(r: Rect) -> [f32; 4] {
    [r.min.x, r.min.y, r.width(), r.height()]
}

/// A second run whose diagnostics are plotted beside the selected one's.
struct Overlay {
    id: String,
    live: LiveMap,
}

/// The Mapwright web app.
pub struct App {
    backend: Box<dyn Backend>,
    sessions: Vec<SessionRow>,
    selected: Option<String>,
    live: LiveMap,
    view: MapView,
    upload: upload::UploadOptions,
    show_diagnostics: bool,
    last_poll_s: f64,
    last_frame_s: f64,
    frame_ms: f64,
    /// Time spent building the UI (the rest of a frame is tessellation and
    /// rendering), ms.
    ui_ms: f64,
    error: Option<String>,
    drawn: Drawn,
    rects: Rects,
    playing: bool,
    opened_upload: Option<String>,
    overlay: Option<Overlay>,
    /// The overlay follows [`sibling`] until the user picks one.
    overlay_auto: bool,
    /// The timeline's slider is in log seconds, not nodes.
    scrub_by_time: bool,
    /// Finished runs' wall-heading windows by session, fetched once each
    /// for the diagnostics (the polled list leaves them out); `None` while
    /// the fetch is under way.
    wall_windows: HashMap<String, Option<Vec<WallWindow>>>,
}

impl App {
    /// An app that opens `session` (from the URL) once it is listed.
    pub fn new(backend: Box<dyn Backend>, session: Option<String>) -> Self {
        let mut app = Self {
            backend,
            sessions: Vec::new(),
            selected: None,
            live: LiveMap::default(),
            view: MapView::default(),
            upload: upload::UploadOptions::default(),
            show_diagnostics: false,
            last_poll_s: f64::NEG_INFINITY,
            last_frame_s: 0.0,
            frame_ms: 0.0,
            ui_ms: 0.0,
            error: None,
            drawn: Drawn::default(),
            rects: Rects::default(),
            playing: false,
            opened_upload: None,
            overlay: None,
            overlay_auto: true,
            scrub_by_time: false,
            wall_windows: HashMap::new(),
        };
        if let Some(id) = session {
            app.select(id);
        }
        app
    }

    fn select(&mut self, id: String) {
        if self.selected.as_deref() == Some(id.as_str()) {
            return;
        }
        self.backend.open_live(&id);
        self.backend.set_location(Some(&id));
        self.live = LiveMap::default();
        self.view.reset();
        self.selected = Some(id);
        self.set_overlay(None);
        self.overlay_auto = true;
    }

    fn set_overlay(&mut self, id: Option<String>) {
        if self.overlay.as_ref().map(|o| &o.id) == id.as_ref() {
            return;
        }
        self.backend.open_overlay(id.as_deref());
        self.overlay = id.map(|id| Overlay {
            id,
            live: LiveMap::default(),
        });
    }

    /// With the diagnostics open, the same log's run in the other mode is
    /// overlaid, unless the user chose otherwise.
    fn follow_sibling(&mut self) {
        if !(self.show_diagnostics && self.overlay_auto) {
            return;
        }
        let Some(selected) = &self.selected else {
            return;
        };
        let id = sibling(&self.sessions, selected).map(|s| s.id.clone());
        if id.is_some() {
            self.set_overlay(id);
        }
    }

    fn receive(&mut self) {
        for msg in self.backend.poll() {
            match msg {
                Incoming::Sessions(rows) => {
                    // A session the list no longer has was deleted.
                    if let Some(id) = &self.selected
                        && !rows.iter().any(|r| &r.id == id)
                    {
                        self.selected = None;
                        self.live = LiveMap::default();
                        self.backend.set_location(None);
                    }
                    if let Some(o) = &self.overlay
                        && !rows.iter().any(|r| r.id == o.id)
                    {
                        self.set_overlay(None);
                    }
                    // A run rerun or deleted has other windows, or none; a
                    // fetch not answered by the next list (it failed) is
                    // asked for again.
                    self.wall_windows.retain(|id, w| {
                        w.is_some() && rows.iter().any(|r| &r.id == id && r.state == "finished")
                    });
                    self.sessions = rows;
                }
                Incoming::Session(row) => {
                    let SessionRow {
                        id, state, summary, ..
                    } = *row;
                    if state == "finished" {
                        let windows = summary.map(|s| s.wall_windows).unwrap_or_default();
                        self.wall_windows.insert(id, Some(windows));
                    }
                }
                Incoming::Frame(bytes) => self.live.apply_bytes(&bytes),
                Incoming::OverlayFrame(bytes) => {
                    if let Some(o) = &mut self.overlay {
                        o.live.apply_bytes(&bytes);
                    }
                }
                Incoming::Error(e) => self.error = Some(e),
            }
        }
    }

    /// The state the test hook returns, as JSON.
    pub fn state_json(&self) -> String {
        serde_json::json!({
            "sessions": self.sessions.iter().map(|s| serde_json::json!({
                "id": s.id, "name": s.name, "state": s.state, "mode": s.mode,
            })).collect::<Vec<_>>(),
            "selected": self.selected,
            "session_state": self.live.session.as_ref().map(|s| s.state.clone()),
            "nodes_drawn": self.drawn.nodes,
            "submaps_drawn": self.drawn.submaps,
            "scan_points_drawn": self.drawn.scan_points,
            "loop_closures": self.live.loop_closures.len(),
            "snapshot_done": self.live.snapshot_done,
            "final_graph": self.live.final_graph,
            "filter_points": self.live.filter.len(),
            "scans": self.live.scans.len(),
            "realtime_points": self.live.realtime_series(5.0).len(),
            "overlay": self.overlay.as_ref().map(|o| serde_json::json!({
                "id": o.id,
                "scans": o.live.scans.len(),
                "filter_points": o.live.filter.len(),
                "submaps": o.live.submaps.len(),
            })),
            "frame_ms": self.frame_ms,
            "ui_ms": self.ui_ms,
            "diagnostics_open": self.show_diagnostics,
            "upload": self.backend.upload(),
            "upload_options": self.upload.json(),
            "error": self.error,
            "timeline_cursor_s": self.timeline_cursor_s(),
            // The map's world point and node under the pointer, and its
            // world-to-screen transform (screen = origin + R(rotation) ·
            // (world − center) · scale, screen y down).
            "hover": self.view.hover,
            "camera": self.view.last_camera.map(|c| serde_json::json!({
                "center": c.center, "scale": c.scale, "rotation": c.rotation,
                "origin": [c.origin.x, c.origin.y],
            })),
            // Wall windows received, by session.
            "wall_windows": self.wall_windows.iter()
                .filter_map(|(id, w)| Some((id.clone(), w.as_ref()?.len())))
                .collect::<HashMap<_, _>>(),
            "rects": self.rects,
        })
        .to_string()
    }

    /// Draws the map's submaps with `painter` (the browser's GPU layer).
    pub fn set_layer_painter(&mut self, painter: Box<dyn crate::map_view::LayerPainter>) {
        self.view.set_layer_painter(painter);
    }

    /// The colour the canvas is cleared to: the panels' (which are not
    /// filled, see `unfilled_panel`).
    pub fn clear_color(&self, visuals: &egui::Visuals) -> Color32 {
        visuals.panel_fill
    }

    /// One frame of the UI.
    pub fn ui(&mut self, ui: &mut egui::Ui) {
        let now = self.backend.now_s();
        // Frame time: the interval between back-to-back frames (an idle
        // app waits up to a second between frames, which says nothing).
        let interval_ms = (now - self.last_frame_s) * 1e3;
        if interval_ms < 900.0 {
            self.frame_ms = if self.frame_ms == 0.0 {
                interval_ms
            } else {
                0.9 * self.frame_ms + 0.1 * interval_ms
            };
        }
        self.last_frame_s = now;
        if now - self.last_poll_s > 1.0 {
            self.backend.fetch_sessions();
            self.last_poll_s = now;
        }
        self.receive();
        self.follow_sibling();
        self.fetch_wall_windows();
        // A finished upload opens its session, once.
        if let Some(id) = self.backend.upload().and_then(|u| u.id)
            && self.opened_upload.as_deref() != Some(id.as_str())
        {
            self.opened_upload = Some(id.clone());
            self.select(id);
        }
        self.top_bar(ui);
        egui::Panel::left("sessions")
            .frame(unfilled_panel(ui.style()))
            .min_size(260.0)
            .show(ui, |ui| {
                self.rects.sessions = rect4(ui.max_rect());
                self.session_list(ui);
            });
        if self.selected.is_some() {
            egui::Panel::bottom("timeline")
                .frame(unfilled_panel(ui.style()))
                .show(ui, |ui| self.timeline(ui));
        }
        let central = egui::Frame::central_panel(ui.style()).fill(Color32::TRANSPARENT);
        egui::CentralPanel::default().frame(central).show(ui, |ui| {
            // Drawing a map that changes every frame costs a full compose
            // of the view each frame (hundreds of ms on a software
            // rasteriser), which starves the socket: the map shows once
            // the snapshot is in.
            let placeholder = if self.selected.is_none() {
                Some("Select a session, or upload a log (ROS 2 bag: .mcap or .db3; ROS 1 bag; CARMEN).".into())
            } else {
                (!self.live.snapshot_done).then(|| {
                    format!(
                        "Loading the map… {} submaps, {} nodes, {} loop closures",
                        self.live.submaps.len(),
                        self.live.nodes.len(),
                        self.live.loop_closures.len()
                    )
                })
            };
            if let Some(text) = placeholder {
                ui.centered_and_justified(|ui| ui.label(text));
                self.drawn = Drawn::default();
                return;
            }
            let (rect, drawn) = self.view.show(ui, &self.live);
            self.rects.map = rect4(rect);
            self.drawn = drawn;
        });
        self.rects.diagnostics = None;
        if self.show_diagnostics {
            let mut open = true;
            let r = egui::Window::new("Diagnostics")
                .open(&mut open)
                .default_size([520.0, 740.0])
                .show(ui.ctx(), |ui| {
                    egui::ScrollArea::vertical().show(ui, |ui| self.diagnostics(ui))
                });
            self.rects.diagnostics = r.map(|r| rect4(r.response.rect));
            self.show_diagnostics = open;
        }
        self.config_window(ui.ctx());
        self.hand_options_to_page();
        self.ui_ms = 0.9 * self.ui_ms + 0.1 * (self.backend.now_s() - now) * 1e3;
        let json = self.state_json();
        self.backend.publish_state(json);
        let running = self
            .sessions
            .iter()
            .any(|s| matches!(s.state.as_str(), "running" | "queued"));
        let uploading = self
            .backend
            .upload()
            .is_some_and(|u| u.id.is_none() && u.error.is_none());
        if self.backend.continuous() {
            ui.ctx().request_repaint();
        } else {
            let delay = if running || uploading || self.playing {
                0.1
            } else {
                1.0
            };
            ui.ctx()
                .request_repaint_after(std::time::Duration::from_secs_f64(delay));
        }
    }

    fn top_bar(&mut self, ui: &mut egui::Ui) {
        egui::Panel::top("top")
            .frame(unfilled_panel(ui.style()))
            .show(ui, |ui| {
                ui.horizontal(|ui| {
                    ui.heading("Mapwright");
                    ui.separator();
                    self.upload_controls(ui);
                    ui.separator();
                    let d = ui.toggle_value(&mut self.show_diagnostics, "Diagnostics");
                    self.rects.diagnostics_button = rect4(d.rect);
                    // Messages last, cut to the bar (whole on hover), so a
                    // long one pushes no control off the page.
                    self.upload_status(ui);
                    if let Some(e) = &self.error {
                        ui.add(
                            egui::Label::new(egui::RichText::new(e).color(Color32::RED)).truncate(),
                        );
                    }
                });
            });
    }

    fn session_list(&mut self, ui: &mut egui::Ui) {
        ui.heading("Sessions");
        let mut clicked = None;
        let (mut delete, mut rerun) = (None, None);
        let mut rerun_options_rect = None;
        egui::ScrollArea::vertical().show(ui, |ui| {
            for s in &self.sessions {
                let selected = self.selected.as_deref() == Some(s.id.as_str());
                ui.group(|ui| {
                    if ui
                        .selectable_label(selected, format!("{} ({})", s.name, s.mode))
                        .clicked()
                    {
                        clicked = Some(s.id.clone());
                    }
                    // The selected run's own feed is fresher than the list.
                    let live = (selected && s.state == "running")
                        .then(|| self.live.progress_row())
                        .flatten();
                    let p = live.or_else(|| s.progress.clone()).unwrap_or_default();
                    ui.label(format!(
                        "{} · {} nodes · {} loop closures · {:.1}× real time",
                        s.state, p.nodes, p.loop_closures, p.realtime_factor
                    ));
                    if s.state == "running" || s.state == "queued" {
                        let f = p.percent.unwrap_or(0.0) / 100.0;
                        ui.add(egui::ProgressBar::new(f as f32).show_percentage());
                    }
                    if let Some(lag) = p.scan_latency_s {
                        ui.label(format!("scan stamps lag the odometry by {lag:.2} s"))
                            .on_hover_text(
                                "measured from the matched and the odometry headings; \
                                 once it has settled the scans are matched at it, \
                                 unless local.estimate_scan_latency is off",
                            );
                    }
                    if let Some(mme) = p.map_entropy {
                        ui.label(format!("map entropy {mme:.3} nats"))
                            .on_hover_text(
                                "how crisp the map is: the mean entropy of the returns \
                                 within 0.3 m of each; lower is crisper. It needs no \
                                 ground truth: compare runs of one log by it",
                            );
                    }
                    if let Some(spread) = p.wall_heading_deg {
                        ui.label(format!("wall heading spread {spread:.3}°"))
                            .on_hover_text(
                                "how straight the headings are: how far 20 s windows' \
                                 straight walls turn, against the map's main wall \
                                 direction modulo 90°; lower is straighter. It needs no \
                                 ground truth where walls meet at right angles",
                            );
                    }
                    // Which odometry a run had matters most where it had
                    // none, or an unusual one: said for every finished run.
                    if let Some(o) = s.summary.as_ref().and_then(|x| x.odometry.as_ref()) {
                        ui.weak(o.label());
                    }
                    if s.stale_snapshot {
                        ui.colored_label(
                            Color32::DARK_RED,
                            "stored by an older Mapwright: rerun it to view the map",
                        );
                    }
                    if let Some(e) = &s.error {
                        ui.colored_label(Color32::RED, e);
                    }
                    if let Some(last) = s.warnings.last() {
                        // The newest says most (the engine repeats a warning
                        // with its count); the rest on hover.
                        ui.colored_label(Color32::from_rgb(180, 110, 0), format!("⚠ {last}"))
                            .on_hover_text(s.warnings.join("\n"));
                    }
                    ui.horizontal(|ui| {
                        if ui.small_button("rerun").clicked() {
                            rerun = Some((s.id.clone(), false));
                        }
                        let with_options = ui
                            .small_button("rerun ⚙")
                            .on_hover_text("rerun in the mode and config of the top bar");
                        if selected {
                            rerun_options_rect = Some(rect4(with_options.rect));
                        }
                        if with_options.clicked() {
                            rerun = Some((s.id.clone(), true));
                        }
                        if ui.small_button("delete").clicked() {
                            delete = Some(s.id.clone());
                        }
                    });
                });
            }
        });
        self.rects.rerun_options = rerun_options_rect;
        if let Some(id) = clicked {
            self.select(id);
        }
        if let Some((id, with_options)) = rerun {
            let options = with_options.then(|| self.upload.options());
            self.backend.rerun(&id, options);
        }
        if let Some(id) = delete {
            self.backend.delete(&id);
        }
    }

    fn timeline(&mut self, ui: &mut egui::Ui) {
        let n = self.live.nodes.len();
        // Wrapped: at 1280 px the bar overflowed and hid the Download menu.
        ui.horizontal_wrapped(|ui| {
            let label = if self.playing { "⏸" } else { "▶" };
            if ui.button(label).clicked() {
                self.playing = !self.playing;
                if self.playing && self.view.until_node.is_none_or(|k| k >= n) {
                    self.view.until_node = Some(0);
                }
            }
            let mut k = self.view.until_node.unwrap_or(n).min(n);
            let duration = self.live.node_time_s(n.saturating_sub(1)).unwrap_or(0.0);
            // Scrub by node, or by log time (nodes come unevenly: a robot
            // that stands adds none).
            ui.selectable_value(&mut self.scrub_by_time, false, "node");
            ui.selectable_value(&mut self.scrub_by_time, true, "time");
            let slider = if self.scrub_by_time {
                let mut secs = match k {
                    0 => 0.0,
                    k => self.live.node_time_s(k - 1).unwrap_or(duration),
                };
                let slider = ui.add(
                    egui::Slider::new(&mut secs, 0.0..=duration.max(1.0))
                        .suffix(" s")
                        .fixed_decimals(1)
                        .clamping(egui::SliderClamping::Always),
                );
                k = if secs >= duration {
                    n
                } else {
                    self.live.nodes_until_s(secs)
                };
                slider
            } else {
                ui.add(
                    egui::Slider::new(&mut k, 0..=n.max(1)).clamping(egui::SliderClamping::Always),
                )
            };
            self.rects.timeline_slider = rect4(slider.rect);
            if slider.changed() {
                self.view.until_node = (k < n).then_some(k);
                self.playing = false;
            }
            if self.playing {
                let next = self.view.until_node.unwrap_or(0) + (n / 300).max(1);
                self.view.until_node = (next < n).then_some(next);
                self.playing = next < n;
            }
            let shown = self.view.until_node.unwrap_or(n).min(n);
            let t = self
                .live
                .node_time_s(shown.saturating_sub(1))
                .unwrap_or(0.0);
            ui.label(format!("node {shown} of {n}, t = {t:.1} s"));
            ui.separator();
            let layers = &mut self.view.layers;
            ui.checkbox(&mut layers.submaps, "submaps");
            ui.checkbox(&mut layers.trajectory, "trajectory");
            ui.checkbox(&mut layers.nodes, "nodes");
            ui.checkbox(&mut layers.loop_closures, "loop closures");
            ui.checkbox(&mut layers.scan, "scan");
            ui.checkbox(&mut self.view.follow, "follow robot");
            if ui.button("fit").clicked() {
                self.view.auto_fit = true;
            }
            ui.separator();
            self.rects.download = None;
            if let Some(id) = &self.selected {
                // A menu: the bar has no room for a link per file.
                let menu = ui.menu_button("Download", |ui| {
                    for (label, file) in [
                        ("map PGM", "map.pgm"),
                        ("map YAML", "map.yaml"),
                        ("map PNG", "map.png"),
                        ("trajectory TUM (nodes)", "trajectory.tum"),
                        ("trajectory TUM (every scan)", "scans.tum"),
                        ("pose graph g2o", "graph.g2o"),
                        ("config TOML", "config.toml"),
                    ] {
                        ui.hyperlink_to(label, format!("/api/sessions/{id}/{file}"));
                    }
                });
                self.rects.download = Some(rect4(menu.response.rect));
            }
        });
    }

    /// The log time the timeline is scrubbed back to, on the diagnostics
    /// plots' axis; `None` at the end of the run.
    fn timeline_cursor_s(&self) -> Option<f64> {
        let k = self.view.until_node?;
        let &(t, _) = self.live.nodes.get(k.checked_sub(1)?)?;
        self.live.plot_time_s(t)
    }
}

#[cfg(test)]
mod tests {
    use std::cell::RefCell;
    use std::rc::Rc;

    use super::{App, Backend, Incoming, UploadStatus};
    use crate::model::{SessionRow, Summary, WallWindow};

    /// Records the sessions asked for; hands out what a test queued.
    #[derive(Default)]
    struct Fake {
        asked: Rc<RefCell<Vec<String>>>,
        inbox: Rc<RefCell<Vec<Incoming>>>,
        /// Upload options handed to the page, in turn.
        upload_options: Rc<RefCell<Vec<(String, String)>>>,
    }

    impl Backend for Fake {
        fn fetch_sessions(&mut self) {}
        fn fetch_session(&mut self, id: &str) {
            self.asked.borrow_mut().push(id.to_string());
        }
        fn open_live(&mut self, _: &str) {}
        fn open_overlay(&mut self, _: Option<&str>) {}
        fn set_upload_options(&mut self, mode: &str, config: &str) {
            self.upload_options
                .borrow_mut()
                .push((mode.into(), config.into()));
        }
        fn pick_and_upload(&mut self) {}
        fn delete(&mut self, _: &str) {}
        fn rerun(&mut self, _: &str, _: Option<(&str, &str)>) {}
        fn poll(&mut self) -> Vec<Incoming> {
            std::mem::take(&mut *self.inbox.borrow_mut())
        }
        fn upload(&self) -> Option<UploadStatus> {
            None
        }
        fn set_location(&mut self, _: Option<&str>) {}
        fn now_s(&self) -> f64 {
            0.0
        }
        fn continuous(&self) -> bool {
            false
        }
        fn publish_state(&mut self, _: String) {}
    }

    #[test]
    fn a_finished_runs_wall_windows_are_fetched_once_retried_and_forgotten_on_a_rerun() {
        let fake = Fake::default();
        let (asked, inbox) = (fake.asked.clone(), fake.inbox.clone());
        let mut app = App::new(Box::new(fake), Some("a".into()));
        let row = |state: &str| SessionRow {
            id: "a".into(),
            state: state.into(),
            ..Default::default()
        };
        let step = |app: &mut App, msg: Incoming| {
            inbox.borrow_mut().push(msg);
            app.receive();
            app.fetch_wall_windows();
        };
        // Closed diagnostics ask for nothing; a running session has none.
        step(&mut app, Incoming::Sessions(vec![row("finished")]));
        app.show_diagnostics = true;
        step(&mut app, Incoming::Sessions(vec![row("running")]));
        assert!(asked.borrow().is_empty());
        // Finished: asked for once, however many frames pass.
        step(&mut app, Incoming::Sessions(vec![row("finished")]));
        app.fetch_wall_windows();
        assert_eq!(*asked.borrow(), ["a"]);
        // Unanswered by the next list (the fetch failed): asked again.
        step(&mut app, Incoming::Sessions(vec![row("finished")]));
        assert_eq!(*asked.borrow(), ["a", "a"]);
        let window = WallWindow {
            start_ns: 5,
            offset_deg: 0.25,
        };
        let full = SessionRow {
            summary: Some(Summary {
                wall_windows: vec![window],
                ..Default::default()
            }),
            ..row("finished")
        };
        step(&mut app, Incoming::Session(Box::new(full)));
        assert_eq!(app.wall_windows["a"], Some(vec![window]));
        step(&mut app, Incoming::Sessions(vec![row("finished")]));
        assert_eq!(asked.borrow().len(), 2, "answered: not asked again");
        // Rerun: the old windows go; finished again, asked for again.
        step(&mut app, Incoming::Sessions(vec![row("running")]));
        assert!(app.wall_windows.is_empty());
        step(&mut app, Incoming::Sessions(vec![row("finished")]));
        assert_eq!(*asked.borrow(), ["a", "a", "a"]);
    }

    #[test]
    fn upload_options_reach_the_page_when_they_change_not_only_on_a_pick() {
        let fake = Fake::default();
        let handed = fake.upload_options.clone();
        let mut app = App::new(Box::new(fake), None);
        let ctx = egui::Context::default();
        let frame = |app: &mut App| {
            let mut out = ctx.run_ui(egui::RawInput::default(), |ui| app.ui(ui));
            // The font atlas, which no renderer takes here.
            out.textures_delta.clear();
        };
        frame(&mut app);
        frame(&mut app);
        // A file dropped before any pick gets these.
        assert_eq!(*handed.borrow(), [("baseline".into(), String::new())]);
        app.upload.mode = "improved".into();
        app.upload.config = "[input]\nscan_topic = \"RLASER\"\n".into();
        frame(&mut app);
        frame(&mut app);
        assert_eq!(handed.borrow().len(), 2, "{:?}", handed.borrow());
        assert_eq!(
            handed.borrow()[1],
            (
                "improved".into(),
                "[input]\nscan_topic = \"RLASER\"\n".into()
            )
        );
    }
}
