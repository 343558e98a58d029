//! `GET /api/sessions/{id}/live[?feed=diagnostics]`: the live view over a
//! WebSocket, in the binary frames of [`mapwright_protocol`]; the
//! diagnostics feed leaves out the map (see [`Feed`]).
//!
//! On connect a viewer gets a snapshot (the session, every submap, all node
//! poses, the loop closures, the latest scan, the diagnostics so far,
//! `SnapshotEnd`), then each item as the engine
//! produces it; submap tiles go as deltas against what this viewer was sent.
//! A viewer that falls more than the feed's backlog behind is sent a fresh
//! snapshot instead, so a slow viewer costs the server a bounded queue. When
//! a run ends the viewer gets the final snapshot and stays connected (a rerun
//! starts a new feed).

use std::collections::HashMap;
use std::sync::Arc;
use std::time::Duration;

use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::{Path, Query, State as AxumState};
use axum::http::{HeaderMap, StatusCode};
use axum::response::Response;
use mapwright_protocol::{Feed, Frame, SessionInfo, VERSION, encode};
use tokio::sync::broadcast::error::RecvError;

use super::App;
use super::api::{ApiError, authorize_read, checked_id};
use super::frame_file;
use super::live::{Item, TileData, encode_tile};

/// Largest message a viewer may send (it only sends pings and close).
const MAX_VIEWER_MESSAGE: usize = 64 * 1024;

/// The query of the upgrade request.
#[derive(Debug, serde::Deserialize)]
pub struct LiveQuery {
    /// `full` (the default) or `diagnostics`.
    #[serde(default)]
    feed: Feed,
}

/// The upgrade handler.
pub async fn live(
    ws: WebSocketUpgrade,
    AxumState(app): AxumState<Arc<App>>,
    Path(id): Path<String>,
    Query(LiveQuery { feed }): Query<LiveQuery>,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    authorize_read(&app, &headers)?;
    let id = checked_id(&id)?.to_string();
    if app.store.get(&id)?.is_none() {
        return Err(ApiError::new(StatusCode::NOT_FOUND, "no such session"));
    }
    Ok(ws
        .max_message_size(MAX_VIEWER_MESSAGE)
        .on_upgrade(move |socket| async move {
            if let Err(e) = serve_viewer(app, id, feed, socket).await {
                tracing::debug!("live viewer gone: {e}");
            }
        }))
}

fn session_frame(app: &App, id: &str) -> anyhow::Result<Vec<u8>> {
    let row = app
        .store
        .get(id)?
        .ok_or_else(|| anyhow::anyhow!("the session was deleted"))?;
    let state = serde_json::to_value(row.state)?
        .as_str()
        .unwrap_or_default()
        .to_string();
    Ok(encode(&Frame::Session(SessionInfo {
        id: row.id,
        name: row.name,
        mode: row.mode,
        state,
        error: row.error,
    })))
}

/// Per-viewer memory of the tiles sent, for deltas.
type SentTiles = HashMap<u32, Arc<TileData>>;

async fn send_item(
    socket: &mut WebSocket,
    item: &Item,
    feed: Feed,
    sent: &mut SentTiles,
) -> anyhow::Result<()> {
    let bytes = match item {
        Item::Frame(f) if feed.carries(f) => f.clone(),
        Item::Tile(t) if feed == Feed::Full => {
            let bytes = encode_tile(t, sent.get(&t.id));
            sent.insert(t.id, t.clone());
            bytes
        }
        _ => return Ok(()),
    };
    socket
        .send(Message::Binary(bytes.as_ref().clone().into()))
        .await?;
    Ok(())
}

async fn serve_viewer(
    app: Arc<App>,
    id: String,
    feed: Feed,
    mut socket: WebSocket,
) -> anyhow::Result<()> {
    loop {
        let mut sent = SentTiles::new();
        socket
            .send(Message::Binary(session_frame(&app, &id)?.into()))
            .await?;
        let Some((mut rx, snapshot)) = app.jobs.subscribe(&id) else {
            // Not running: the stored snapshot of the last run, if any; then
            // wait for the viewer to leave or a rerun to start.
            let path = app.store.snapshot_path(&id);
            if let Ok(bytes) = tokio::fs::read(&path).await {
                let frames = frame_file::frames(&bytes);
                // A run stored by an older server speaks another version:
                // its frames would only be rejected; its files still serve.
                match frames.first().and_then(|f| f.first()) {
                    Some(&v) if v != VERSION => tracing::warn!(
                        "session {id}: stored snapshot has protocol version {v}, not {VERSION}; rerun it to view its map"
                    ),
                    _ => {
                        for frame in frames.into_iter().filter(|f| feed.carries(f)) {
                            socket.send(Message::Binary(frame.into())).await?;
                        }
                    }
                }
            }
            socket
                .send(Message::Binary(encode(&Frame::SnapshotEnd).into()))
                .await?;
            loop {
                tokio::select! {
                    msg = socket.recv() => match msg {
                        None | Some(Err(_)) | Some(Ok(Message::Close(_))) => return Ok(()),
                        Some(Ok(_)) => {}
                    },
                    () = tokio::time::sleep(Duration::from_secs(1)) => {
                        if app.jobs.is_running(&id) {
                            break;
                        }
                    }
                }
            }
            continue;
        };
        for item in &snapshot {
            send_item(&mut socket, item, feed, &mut sent).await?;
        }
        socket
            .send(Message::Binary(encode(&Frame::SnapshotEnd).into()))
            .await?;
        loop {
            tokio::select! {
                item = rx.recv() => match item {
                    Ok(item) => send_item(&mut socket, &item, feed, &mut sent).await?,
                    // Fell behind: start over with a fresh snapshot.
                    Err(RecvError::Lagged(_)) => break,
                    // The run ended: the final state comes from its snapshot.
                    Err(RecvError::Closed) => {
                        wait_until_stopped(&app, &id).await;
                        break;
                    }
                },
                msg = socket.recv() => match msg {
                    None | Some(Err(_)) | Some(Ok(Message::Close(_))) => return Ok(()),
                    Some(Ok(_)) => {}
                },
            }
        }
    }
}

/// The feed closes a moment before the run's outcome is stored.
async fn wait_until_stopped(app: &App, id: &str) {
    for _ in 0..100 {
        if !app.jobs.is_running(id) {
            return;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}
