//! The REST API: sessions, streaming log upload, downloads.

use std::sync::Arc;

use axum::Json;
use axum::body::Body;
use axum::extract::{Path, State as AxumState};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::{IntoResponse, Response};
use futures_util::StreamExt;
use mapwright_engine::slam::SlamConfig;
use serde::Deserialize;
use serde_json::json;
use tokio::io::AsyncWriteExt;

use super::App;
use super::jobs::Source;
use super::store::{State, valid_id};

/// Where a streamed session's frames are stored (see [`super::frame_file`]).
pub const INGEST_FILE: &str = "ingest.frames";

/// An error answer: a status and a message, as JSON `{"error": ...}`.
#[derive(Debug)]
pub struct ApiError(StatusCode, String);

impl ApiError {
    pub(super) fn new(status: StatusCode, message: impl Into<String>) -> Self {
        Self(status, message.into())
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        (self.0, Json(json!({ "error": self.1 }))).into_response()
    }
}

impl From<anyhow::Error> for ApiError {
    fn from(e: anyhow::Error) -> Self {
        tracing::error!("{e:#}");
        Self(StatusCode::INTERNAL_SERVER_ERROR, format!("{e:#}"))
    }
}

type ApiResult<T> = Result<T, ApiError>;

/// Checks the bearer token for writes, and for reads on a private server.
fn authorize(app: &App, headers: &HeaderMap, write: bool) -> ApiResult<()> {
    let Some(token) = &app.token else {
        return Ok(());
    };
    if !write && !app.private {
        return Ok(());
    }
    let given = headers
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.strip_prefix("Bearer "));
    // Compare without an early exit, so timing does not leak the token.
    let ok = given.is_some_and(|g| {
        g.len() == token.len()
            && g.bytes()
                .zip(token.bytes())
                .fold(0u8, |acc, (a, b)| acc | (a ^ b))
                == 0
    });
    if ok {
        Ok(())
    } else {
        Err(ApiError::new(
            StatusCode::UNAUTHORIZED,
            "this needs 'Authorization: Bearer <token>'",
        ))
    }
}

/// Checks write access.
pub(super) fn authorize_write(app: &App, headers: &HeaderMap) -> ApiResult<()> {
    authorize(app, headers, true)
}

/// Checks read access (open unless the server is private).
pub(super) fn authorize_read(app: &App, headers: &HeaderMap) -> ApiResult<()> {
    authorize(app, headers, false)
}

pub(super) fn checked_id(id: &str) -> ApiResult<&str> {
    if valid_id(id) {
        Ok(id)
    } else {
        Err(ApiError::new(StatusCode::NOT_FOUND, "no such session"))
    }
}

/// The stored session, or 404.
pub(super) fn session_row(app: &App, id: &str) -> ApiResult<super::store::SessionRow> {
    app.store
        .get(id)?
        .ok_or_else(|| ApiError::new(StatusCode::NOT_FOUND, "no such session"))
}

/// A log (upload or stream) goes only into a new session: 409 otherwise.
pub(super) fn ensure_awaits_log(app: &App, row: &super::store::SessionRow) -> ApiResult<()> {
    if row.state != State::Created || app.jobs.is_running(&row.id) {
        return Err(ApiError::new(
            StatusCode::CONFLICT,
            format!(
                "the session is {}; a log goes into a new session (or rerun this one)",
                serde_json::to_value(row.state)
                    .ok()
                    .and_then(|v| v.as_str().map(str::to_string))
                    .unwrap_or_default()
            ),
        ));
    }
    Ok(())
}

/// What `POST /api/sessions` takes.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CreateSession {
    /// A name for people.
    pub name: String,
    /// `baseline` (default).
    #[serde(default)]
    pub mode: Option<String>,
    /// TOML overriding the configuration defaults.
    #[serde(default)]
    pub config: Option<String>,
}

/// `POST /api/sessions`.
pub async fn create(
    AxumState(app): AxumState<Arc<App>>,
    headers: HeaderMap,
    Json(req): Json<CreateSession>,
) -> ApiResult<(StatusCode, Json<serde_json::Value>)> {
    authorize(&app, &headers, true)?;
    let name = req.name.trim();
    if name.is_empty() || name.len() > 200 {
        return Err(ApiError::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            "name must be 1 to 200 characters",
        ));
    }
    let mut config = match &req.config {
        Some(text) => parse_config(text)?,
        None => SlamConfig::default(),
    };
    if let Some(mode) = &req.mode {
        set_mode(&mut config, mode)?;
    }
    let id = app
        .store
        .create(name, &mode_name(&config), &config.to_toml())?;
    Ok((StatusCode::CREATED, Json(json!({ "id": id }))))
}

/// A session config from the TOML a client sent (over the defaults).
fn parse_config(text: &str) -> ApiResult<SlamConfig> {
    if text.len() > 64 * 1024 {
        return Err(ApiError::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            "config is larger than 64 KiB",
        ));
    }
    SlamConfig::from_toml(text)
        .map_err(|e| ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, format!("config: {e}")))
}

/// Sets the mode a client named (`baseline`, `improved`).
fn set_mode(config: &mut SlamConfig, mode: &str) -> ApiResult<()> {
    config.mode = mode
        .parse()
        .map_err(|e: String| ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, e))?;
    Ok(())
}

/// The mode's name, as the session row stores it.
fn mode_name(config: &SlamConfig) -> String {
    serde_json::to_value(config.mode)
        .ok()
        .and_then(|v| v.as_str().map(str::to_string))
        .unwrap_or_default()
}

/// A session as the API shows it. `listed`: as a row of the list, which
/// clients poll every second, so without the summary's `wall_windows` (a few
/// KiB a run); `GET /api/sessions/{id}` has them.
fn session_json(app: &App, row: super::store::SessionRow, listed: bool) -> serde_json::Value {
    let progress = app.jobs.progress(&row.id);
    let mut v = serde_json::to_value(&row).unwrap_or_default();
    if listed && let Some(summary) = v.get_mut("summary").and_then(|s| s.as_object_mut()) {
        summary.remove("wall_windows");
    }
    if let Some(obj) = v.as_object_mut() {
        let progress = match (&progress, &row.summary, row.state) {
            (Some(p), _, _) => serde_json::to_value(p).unwrap_or_default(),
            (None, Some(s), State::Finished) => json!({
                "percent": 100.0,
                "log_time_s": s["log_duration_s"],
                "scans": s["scans"],
                "nodes": s["nodes"],
                "loop_closures": s["loop_closures"],
                "realtime_factor": s["realtime_factor"],
                "scan_latency_s": s["scan_latency"]["lag_s"],
                "map_entropy": s["map_entropy"]["mean_entropy"],
                "wall_heading_deg": s["wall_heading"]["spread_deg"],
            }),
            _ => serde_json::Value::Null,
        };
        obj.insert("progress".into(), progress);
        // A run stored by an older server: its files serve, its map cannot
        // be viewed until it is rerun (see viewer.rs).
        let stale = super::frame_file::first_byte(&app.store.snapshot_path(&row.id))
            .is_some_and(|v| v != mapwright_protocol::VERSION);
        obj.insert("stale_snapshot".into(), stale.into());
        let warnings = app.store.warnings(&row.id).unwrap_or_default();
        obj.insert("warnings".into(), warnings.into());
    }
    v
}

/// `GET /api/sessions`.
pub async fn list(
    AxumState(app): AxumState<Arc<App>>,
    headers: HeaderMap,
) -> ApiResult<Json<serde_json::Value>> {
    authorize(&app, &headers, false)?;
    let rows = app.store.list()?;
    let sessions: Vec<_> = rows
        .into_iter()
        .map(|r| session_json(&app, r, true))
        .collect();
    Ok(Json(json!({ "sessions": sessions })))
}

/// `GET /api/sessions/{id}`.
pub async fn get(
    AxumState(app): AxumState<Arc<App>>,
    Path(id): Path<String>,
    headers: HeaderMap,
) -> ApiResult<Json<serde_json::Value>> {
    authorize(&app, &headers, false)?;
    let row = session_row(&app, checked_id(&id)?)?;
    Ok(Json(session_json(&app, row, false)))
}

pub(super) fn session_config(app: &App, id: &str) -> ApiResult<SlamConfig> {
    let text = app
        .store
        .config(id)?
        .ok_or_else(|| ApiError::new(StatusCode::NOT_FOUND, "no such session"))?;
    SlamConfig::from_toml(&text).map_err(|e| anyhow::anyhow!("stored config: {e}").into())
}

/// `PUT /api/sessions/{id}/log`: the body streams into the engine as it
/// arrives and into the session's `log` file.
pub async fn upload(
    AxumState(app): AxumState<Arc<App>>,
    Path(id): Path<String>,
    headers: HeaderMap,
    body: Body,
) -> ApiResult<(StatusCode, Json<serde_json::Value>)> {
    authorize(&app, &headers, true)?;
    let id = checked_id(&id)?.to_string();
    let row = session_row(&app, &id)?;
    ensure_awaits_log(&app, &row)?;
    let declared: Option<u64> = headers
        .get(header::CONTENT_LENGTH)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.parse().ok());
    if declared.is_some_and(|n| n > app.max_upload_bytes) {
        return Err(too_large(app.max_upload_bytes));
    }
    let config = session_config(&app, &id)?;
    let dir = app.store.dir(&id);
    let partial = dir.join("log.part");
    let mut file = tokio::fs::File::create(&partial)
        .await
        .map_err(|e| anyhow::anyhow!("cannot store the log: {e}"))?;
    let (tx, pipe) = super::jobs::Pipe::new();
    app.store.set_state(&id, State::Queued, None)?;
    app.jobs
        .start(&id, config, Source::Bytes(Box::new(pipe)), declared)?;
    let mut stream = body.into_data_stream();
    let mut total: u64 = 0;
    let mut engine_listening = true;
    while let Some(chunk) = stream.next().await {
        let chunk = match chunk {
            Ok(c) => c,
            Err(e) => {
                let _ = tx
                    .send(Err(std::io::Error::other(format!(
                        "upload broken off: {e}"
                    ))))
                    .await;
                return Err(ApiError::new(
                    StatusCode::BAD_REQUEST,
                    format!("upload broken off: {e}"),
                ));
            }
        };
        total += chunk.len() as u64;
        if total > app.max_upload_bytes {
            let _ = tx
                .send(Err(std::io::Error::other(
                    "the upload exceeded the size limit",
                )))
                .await;
            drop(file);
            let _ = tokio::fs::remove_file(&partial).await;
            return Err(too_large(app.max_upload_bytes));
        }
        // Flushed, so the chunk is in the file before the engine reads it:
        // tokio's `write_all` returns with the write still in flight, and a
        // run that reads the stored log (a `.db3`, the map entropy) must
        // find every byte the engine was given.
        file.write_all(&chunk)
            .await
            .map_err(|e| anyhow::anyhow!("cannot store the log: {e}"))?;
        file.flush()
            .await
            .map_err(|e| anyhow::anyhow!("cannot store the log: {e}"))?;
        // The engine stops listening when it fails on bad input; the upload
        // is still stored whole, so the error can be looked at and rerun.
        if engine_listening && tx.send(Ok(chunk)).await.is_err() {
            engine_listening = false;
        }
    }
    drop(tx);
    file.sync_all()
        .await
        .map_err(|e| anyhow::anyhow!("cannot store the log: {e}"))?;
    drop(file);
    tokio::fs::rename(&partial, dir.join("log"))
        .await
        .map_err(|e| anyhow::anyhow!("cannot store the log: {e}"))?;
    app.store.set_log_bytes(&id, total)?;
    Ok((
        StatusCode::ACCEPTED,
        Json(json!({ "id": id, "bytes": total })),
    ))
}

fn too_large(limit: u64) -> ApiError {
    ApiError::new(
        StatusCode::PAYLOAD_TOO_LARGE,
        format!("the log is larger than the server's limit of {limit} bytes"),
    )
}

/// What `POST /api/sessions/{id}/rerun` may take: each one given replaces
/// the session's own.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RerunOptions {
    /// `baseline` or `improved`; the session's mode if absent.
    #[serde(default)]
    pub mode: Option<String>,
    /// TOML over the defaults, replacing the session's; the session's if
    /// absent. Its own `mode` key yields to the mode above.
    #[serde(default)]
    pub config: Option<String>,
}

/// `POST /api/sessions/{id}/rerun`: runs the stored log again, in a new
/// mode or config if the body (JSON, optional) names one.
pub async fn rerun(
    AxumState(app): AxumState<Arc<App>>,
    Path(id): Path<String>,
    headers: HeaderMap,
    body: axum::body::Bytes,
) -> ApiResult<(StatusCode, Json<serde_json::Value>)> {
    authorize(&app, &headers, true)?;
    let id = checked_id(&id)?.to_string();
    let options: RerunOptions = if body.iter().all(u8::is_ascii_whitespace) {
        RerunOptions::default()
    } else {
        serde_json::from_slice(&body).map_err(|e| {
            ApiError::new(
                StatusCode::UNPROCESSABLE_ENTITY,
                format!("rerun options: {e}"),
            )
        })?
    };
    let row = session_row(&app, &id)?;
    if app.jobs.is_running(&id) || row.state == State::Created {
        return Err(ApiError::new(
            StatusCode::CONFLICT,
            "the session is running or has no log",
        ));
    }
    let dir = app.store.dir(&id);
    let stored = session_config(&app, &id)?;
    let mut config = match &options.config {
        Some(text) => parse_config(text)?,
        None => stored.clone(),
    };
    config.mode = stored.mode;
    if let Some(mode) = &options.mode {
        set_mode(&mut config, mode)?;
    }
    let Some((source, size)) = Source::stored(&dir, false) else {
        return Err(ApiError::new(
            StatusCode::CONFLICT,
            "the session has no stored log",
        ));
    };
    if config != stored {
        app.store
            .set_options(&id, &mode_name(&config), &config.to_toml())?;
    }
    app.store.set_state(&id, State::Queued, None)?;
    app.jobs.start(&id, config, source, size)?;
    Ok((StatusCode::ACCEPTED, Json(json!({ "id": id }))))
}

/// `DELETE /api/sessions/{id}`.
pub async fn delete(
    AxumState(app): AxumState<Arc<App>>,
    Path(id): Path<String>,
    headers: HeaderMap,
) -> ApiResult<StatusCode> {
    authorize(&app, &headers, true)?;
    let id = checked_id(&id)?;
    app.jobs.cancel(id);
    // Give a cancelled run a moment to let go of its files.
    for _ in 0..50 {
        if !app.jobs.is_running(id) {
            break;
        }
        tokio::time::sleep(std::time::Duration::from_millis(100)).await;
    }
    if app.store.delete(id)? {
        Ok(StatusCode::NO_CONTENT)
    } else {
        Err(ApiError::new(StatusCode::NOT_FOUND, "no such session"))
    }
}

/// The result files a session offers, with their content types.
const FILES: [(&str, &str); 8] = [
    ("map.pgm", "image/x-portable-graymap"),
    ("map.yaml", "application/yaml"),
    ("map.png", "image/png"),
    ("trajectory.tum", "text/plain; charset=utf-8"),
    ("scans.tum", "text/plain; charset=utf-8"),
    ("graph.g2o", "text/plain; charset=utf-8"),
    ("summary.json", "application/json"),
    ("config.toml", "application/toml"),
];

/// `GET /api/sessions/{id}/{file}` for the result files.
pub async fn download(
    AxumState(app): AxumState<Arc<App>>,
    Path((id, file)): Path<(String, String)>,
    headers: HeaderMap,
) -> ApiResult<Response> {
    authorize(&app, &headers, false)?;
    let id = checked_id(&id)?;
    // Only the fixed names: nothing from the request reaches the path.
    let Some(&(name, content_type)) = FILES.iter().find(|(n, _)| *n == file) else {
        return Err(ApiError::new(StatusCode::NOT_FOUND, "no such file"));
    };
    let path = app.store.dir(id).join(name);
    let bytes = match tokio::fs::read(&path).await {
        Ok(bytes) => bytes,
        // A running session: its latest state (rendering a map takes a
        // moment, so off the async threads).
        Err(_) if app.jobs.is_running(id) => {
            let (jobs, id, name) = (app.jobs.clone(), id.to_string(), name);
            tokio::task::spawn_blocking(move || jobs.live_file(&id, name))
                .await
                .map_err(|e| anyhow::anyhow!("rendering failed: {e}"))?
                .ok_or_else(|| {
                    ApiError::new(
                        StatusCode::NOT_FOUND,
                        "the session has no map yet, or this file is written at the end",
                    )
                })?
        }
        Err(_) => {
            let message = match app.store.get(id)? {
                None => "no such session",
                Some(_) => "the session has no results",
            };
            return Err(ApiError::new(StatusCode::NOT_FOUND, message));
        }
    };
    Ok((
        [
            (header::CONTENT_TYPE, content_type.to_string()),
            (
                header::CONTENT_DISPOSITION,
                format!("attachment; filename=\"{id}-{name}\""),
            ),
        ],
        bytes,
    )
        .into_response())
}

/// A session's submap tiles: from the running engine, or from the stored
/// snapshot of its last run.
async fn tiles(app: &App, id: &str) -> ApiResult<Vec<(mapwright_protocol::Tile, Vec<u8>)>> {
    use mapwright_protocol::{Frame, decode, tile_cells};
    let bytes: Vec<Vec<u8>> = match app.jobs.snapshot_tiles(id) {
        Some(frames) => frames,
        None => match tokio::fs::read(app.store.snapshot_path(id)).await {
            Ok(b) => super::frame_file::frames(&b),
            Err(_) => {
                return Err(ApiError::new(
                    StatusCode::NOT_FOUND,
                    "the session has no submaps yet",
                ));
            }
        },
    };
    let mut out = Vec::new();
    for b in bytes {
        if let Ok(Frame::Submap(t)) = decode(&b) {
            let cells = tile_cells(&t, None).map_err(|e| anyhow::anyhow!("stored tile: {e}"))?;
            out.push((t, cells));
        }
    }
    Ok(out)
}

/// `GET /api/sessions/{id}/submaps`: id, poses, geometry of every submap.
pub async fn submaps(
    AxumState(app): AxumState<Arc<App>>,
    Path(id): Path<String>,
    headers: HeaderMap,
) -> ApiResult<Json<serde_json::Value>> {
    authorize(&app, &headers, false)?;
    let id = checked_id(&id)?;
    let list: Vec<_> = tiles(&app, id)
        .await?
        .into_iter()
        .map(|(t, _)| {
            json!({
                "id": t.id, "pose": t.pose, "local_pose": t.local_pose,
                "resolution": t.resolution, "origin": t.origin,
                "width": t.width, "height": t.height, "finished": t.finished,
                "png": format!("/api/sessions/{id}/submaps/{}.png", t.id),
            })
        })
        .collect();
    Ok(Json(json!({ "submaps": list })))
}

/// `GET /api/sessions/{id}/submaps/{n}.png`: one submap as a grey image
/// (white free, black occupied, mid-grey unknown; north up).
pub async fn submap_png(
    AxumState(app): AxumState<Arc<App>>,
    Path((id, file)): Path<(String, String)>,
    headers: HeaderMap,
) -> ApiResult<Response> {
    authorize(&app, &headers, false)?;
    let id = checked_id(&id)?;
    let n: u32 = file
        .strip_suffix(".png")
        .and_then(|n| n.parse().ok())
        .ok_or_else(|| ApiError::new(StatusCode::NOT_FOUND, "no such submap"))?;
    let (tile, cells) = tiles(&app, id)
        .await?
        .into_iter()
        .find(|(t, _)| t.id == n)
        .ok_or_else(|| ApiError::new(StatusCode::NOT_FOUND, "no such submap"))?;
    let (w, h) = (tile.width as usize, tile.height as usize);
    let mut grey = Vec::with_capacity(w * h);
    // Rows are stored bottom first; images go top first.
    for row in cells.chunks(w.max(1)).rev() {
        grey.extend(row.iter().map(|&c| match c {
            0 => 128u8,
            v => 255 - (u16::from(v - 1) * 255 / 254) as u8,
        }));
    }
    let png_bytes = mapwright_engine::grid::export::encode_gray_png(tile.width, tile.height, &grey);
    Ok(([(header::CONTENT_TYPE, "image/png")], png_bytes).into_response())
}
