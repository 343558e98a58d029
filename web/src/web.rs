//! The browser side: the [`Backend`] over fetch and WebSocket, the page's
//! upload shim (`index.html`), and the exported entry points `start` and
//! `mapwright_state` (the test hook).

use std::cell::RefCell;
use std::sync::{Arc, Mutex};

use wasm_bindgen::JsCast;
use wasm_bindgen::prelude::*;

use crate::app::{App, Backend, Incoming, UploadStatus};
use crate::gpu_layers::GpuLayers;
use crate::model::{SessionList, SessionRow};

thread_local! {
    static STATE: RefCell<String> = const { RefCell::new(String::new()) };
}

/// The app state as JSON: sessions, selection, what the map drew, frame
/// time and widget rectangles.
#[wasm_bindgen]
pub fn mapwright_state() -> String {
    STATE.with(|s| s.borrow().clone())
}

fn window() -> Result<web_sys::Window, JsValue> {
    web_sys::window().ok_or_else(|| JsValue::from_str("no window"))
}

type Feed = (ewebsock::WsSender, ewebsock::WsReceiver);

struct WebBackend {
    ctx: egui::Context,
    inbox: Arc<Mutex<Vec<Incoming>>>,
    live: Option<Feed>,
    overlay: Option<Feed>,
    fetching: Arc<Mutex<bool>>,
}

impl WebBackend {
    fn push(inbox: &Arc<Mutex<Vec<Incoming>>>, msg: Incoming) {
        inbox.lock().unwrap_or_else(|p| p.into_inner()).push(msg);
    }

    fn no_upload_input(&self) {
        Self::push(
            &self.inbox,
            Incoming::Error("the page has no upload input".into()),
        );
    }

    /// Connects to a session's live view: all of it, or (an overlay) its
    /// diagnostics only.
    fn connect(&self, id: &str, diagnostics_only: bool) -> Option<Feed> {
        let location = window().ok()?.location();
        let scheme = match location.protocol().as_deref() {
            Ok("https:") => "wss",
            _ => "ws",
        };
        let host = location.host().unwrap_or_default();
        let query = if diagnostics_only {
            "?feed=diagnostics"
        } else {
            ""
        };
        let url = format!("{scheme}://{host}/api/sessions/{id}/live{query}");
        let ctx = self.ctx.clone();
        match ewebsock::connect_with_wakeup(url, ewebsock::Options::default(), move || {
            ctx.request_repaint()
        }) {
            Ok(pair) => Some(pair),
            Err(e) => {
                Self::push(&self.inbox, Incoming::Error(format!("live view: {e}")));
                None
            }
        }
    }

    /// The binary frames that arrived on `feed`, each wrapped by `wrap`.
    fn drain(feed: Option<&Feed>, wrap: fn(Vec<u8>) -> Incoming, out: &mut Vec<Incoming>) {
        let Some((_, rx)) = feed else {
            return;
        };
        while let Some(event) = rx.try_recv() {
            match event {
                ewebsock::WsEvent::Message(ewebsock::WsMessage::Binary(b)) => out.push(wrap(b)),
                ewebsock::WsEvent::Error(e) => out.push(Incoming::Error(format!("live view: {e}"))),
                _ => {}
            }
        }
    }

    /// GETs `url` and hands its JSON body, parsed, to `into` for the inbox
    /// (or an error naming `what`); `done` runs once the answer is in.
    fn get_json<T: serde::de::DeserializeOwned>(
        &self,
        url: String,
        what: &'static str,
        into: impl FnOnce(T) -> Incoming + Send + 'static,
        done: impl FnOnce() + Send + 'static,
    ) {
        let (inbox, ctx) = (self.inbox.clone(), self.ctx.clone());
        ehttp::fetch(ehttp::Request::get(url), move |r| {
            let msg = match r {
                Ok(r) if r.ok => match serde_json::from_slice::<T>(&r.bytes) {
                    Ok(value) => into(value),
                    Err(e) => Incoming::Error(format!("{what}: {e}")),
                },
                Ok(r) => Incoming::Error(format!("{what}: HTTP {}", r.status)),
                Err(e) => Incoming::Error(format!("{what}: {e}")),
            };
            Self::push(&inbox, msg);
            done();
            ctx.request_repaint();
        });
    }

    /// A request whose answer only matters through the next session list.
    fn send(&self, method: &str, url: String) {
        self.send_with(method, url, None);
    }

    /// The same with a JSON body.
    fn send_with(&self, method: &str, url: String, json: Option<String>) {
        let mut request = ehttp::Request {
            method: method.into(),
            ..ehttp::Request::get(url)
        };
        if let Some(body) = json {
            request.body = body.into_bytes();
            request.headers.insert("Content-Type", "application/json");
        }
        let inbox = self.inbox.clone();
        ehttp::fetch(request, move |r| match r {
            Ok(r) if r.ok => {}
            Ok(r) => Self::push(
                &inbox,
                Incoming::Error(format!("{}: {}", r.status, r.text().unwrap_or(""))),
            ),
            Err(e) => Self::push(&inbox, Incoming::Error(e)),
        });
    }
}

impl Backend for WebBackend {
    fn fetch_sessions(&mut self) {
        {
            let mut busy = self.fetching.lock().unwrap_or_else(|p| p.into_inner());
            if *busy {
                return;
            }
            *busy = true;
        }
        let busy = self.fetching.clone();
        self.get_json(
            "/api/sessions".into(),
            "session list",
            |list: SessionList| Incoming::Sessions(list.sessions),
            move || *busy.lock().unwrap_or_else(|p| p.into_inner()) = false,
        );
    }

    fn fetch_session(&mut self, id: &str) {
        self.get_json(
            format!("/api/sessions/{id}"),
            "session",
            |row: SessionRow| Incoming::Session(Box::new(row)),
            || {},
        );
    }

    fn open_live(&mut self, id: &str) {
        self.live = None;
        self.live = self.connect(id, false);
    }

    fn open_overlay(&mut self, id: Option<&str>) {
        self.overlay = None;
        self.overlay = id.and_then(|id| self.connect(id, true));
    }

    fn set_upload_options(&mut self, mode: &str, config: &str) {
        let set = window().and_then(|w| {
            let f = js_sys::Reflect::get(&w, &"mapwright_set_upload".into())?;
            f.dyn_into::<js_sys::Function>()?
                .call2(&JsValue::NULL, &mode.into(), &config.into())
        });
        if set.is_err() {
            self.no_upload_input();
        }
    }

    fn pick_and_upload(&mut self) {
        let picked = window().and_then(|w| {
            let f = js_sys::Reflect::get(&w, &"mapwright_pick".into())?;
            f.dyn_into::<js_sys::Function>()?.call0(&JsValue::NULL)
        });
        if picked.is_err() {
            self.no_upload_input();
        }
    }

    fn delete(&mut self, id: &str) {
        self.send("DELETE", format!("/api/sessions/{id}"));
    }

    fn rerun(&mut self, id: &str, options: Option<(&str, &str)>) {
        // A blank config is the defaults, as for an upload.
        let body = options.map(|(mode, config)| {
            serde_json::json!({ "mode": mode, "config": config }).to_string()
        });
        self.send_with("POST", format!("/api/sessions/{id}/rerun"), body);
    }

    fn poll(&mut self) -> Vec<Incoming> {
        let mut out = std::mem::take(&mut *self.inbox.lock().unwrap_or_else(|p| p.into_inner()));
        Self::drain(self.live.as_ref(), Incoming::Frame, &mut out);
        Self::drain(self.overlay.as_ref(), Incoming::OverlayFrame, &mut out);
        out
    }

    fn upload(&self) -> Option<UploadStatus> {
        let w = window().ok()?;
        let u = js_sys::Reflect::get(&w, &"mapwright_upload".into()).ok()?;
        if u.is_null() || u.is_undefined() {
            return None;
        }
        let get = |k: &str| js_sys::Reflect::get(&u, &k.into()).ok();
        Some(UploadStatus {
            name: get("name").and_then(|v| v.as_string()).unwrap_or_default(),
            sent: get("sent").and_then(|v| v.as_f64()).unwrap_or(0.0),
            total: get("total").and_then(|v| v.as_f64()).unwrap_or(0.0),
            error: get("error").and_then(|v| v.as_string()),
            id: get("id").and_then(|v| v.as_string()),
        })
    }

    fn set_location(&mut self, session: Option<&str>) {
        let url = match session {
            Some(id) => format!("?session={id}"),
            None => "/".into(),
        };
        if let Ok(history) = window().and_then(|w| w.history()) {
            let _ = history.replace_state_with_url(&JsValue::NULL, "", Some(&url));
        }
    }

    fn now_s(&self) -> f64 {
        window()
            .ok()
            .and_then(|w| w.performance())
            .map_or(0.0, |p| p.now() * 1e-3)
    }

    fn continuous(&self) -> bool {
        window()
            .ok()
            .and_then(|w| js_sys::Reflect::get(&w, &"mapwright_continuous".into()).ok())
            .is_some_and(|v| v.is_truthy())
    }

    fn publish_state(&mut self, json: String) {
        STATE.with(|s| *s.borrow_mut() = json);
    }
}

/// `?session=<id>` of the page's address.
fn session_from_url() -> Option<String> {
    let search = window().ok()?.location().search().ok()?;
    search
        .trim_start_matches('?')
        .split('&')
        .find_map(|kv| kv.strip_prefix("session="))
        .filter(|id| id.len() == 16 && id.bytes().all(|b| b.is_ascii_hexdigit()))
        .map(str::to_owned)
}

struct WebApp(App);

impl eframe::App for WebApp {
    fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
        self.0.ui(ui);
    }

    fn clear_color(&self, visuals: &egui::Visuals) -> [f32; 4] {
        self.0.clear_color(visuals).to_normalized_gamma_f32()
    }
}

/// eframe's options: dithering off, since on a software rasteriser
/// (SwiftShader) every shaded fragment counts and the map has no gradients
/// to band.
fn web_options() -> eframe::WebOptions {
    eframe::WebOptions {
        dithering: false,
        ..Default::default()
    }
}

/// Starts the app on the canvas with id `canvas_id`.
#[wasm_bindgen]
pub fn start(canvas_id: &str) -> Result<(), JsValue> {
    let canvas = window()?
        .document()
        .and_then(|d| d.get_element_by_id(canvas_id))
        .ok_or_else(|| JsValue::from_str("no canvas"))?
        .dyn_into::<web_sys::HtmlCanvasElement>()?;
    wasm_bindgen_futures::spawn_local(async move {
        let started = eframe::WebRunner::new()
            .start(
                canvas,
                web_options(),
                Box::new(|cc| {
                    let backend = WebBackend {
                        ctx: cc.egui_ctx.clone(),
                        inbox: Arc::default(),
                        live: None,
                        overlay: None,
                        fetching: Arc::default(),
                    };
                    let mut app = App::new(Box::new(backend), session_from_url());
                    if let Some(render_state) = &cc.wgpu_render_state {
                        app.set_layer_painter(Box::new(GpuLayers::new(render_state)));
                    }
                    Ok(Box::new(WebApp(app)))
                }),
            )
            .await;
        if let Err(e) = started {
            web_sys::console::error_1(&e);
        }
    });
    Ok(())
}
