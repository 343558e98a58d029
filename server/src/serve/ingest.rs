//! `GET /api/sessions/{id}/ingest`: a robot streams sensor messages over a
//! WebSocket, one binary message per frame of the framing documented in
//! `mapwright_engine::logs::ingest`. Frames go to the engine as they arrive
//! and to the session's `ingest.frames` file (so the run can be repeated);
//! closing the socket ends the log.

use std::sync::Arc;

use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::{Path, State as AxumState};
use axum::http::HeaderMap;
use axum::response::Response;
use mapwright_engine::logs::ingest::MAX_FRAME_BYTES;
use tokio::io::AsyncWriteExt;

use super::App;
use super::api::{
    ApiError, INGEST_FILE, authorize_write, checked_id, ensure_awaits_log, session_config,
    session_row,
};
use super::jobs::{Source, frame_channel};
use super::store::State;

/// The upgrade handler.
pub async fn ingest(
    ws: WebSocketUpgrade,
    AxumState(app): AxumState<Arc<App>>,
    Path(id): Path<String>,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    authorize_write(&app, &headers)?;
    let id = checked_id(&id)?.to_string();
    let row = session_row(&app, &id)?;
    ensure_awaits_log(&app, &row)?;
    let config = session_config(&app, &id)?;
    let (tx, frames) = frame_channel();
    app.store.set_state(&id, State::Queued, None)?;
    app.jobs
        .start(&id, config, Source::Frames(Box::new(frames)), None)?;
    Ok(ws
        .max_message_size(MAX_FRAME_BYTES)
        .on_upgrade(move |socket| async move {
            if let Err(e) = receive(app, id, socket, tx).await {
                tracing::warn!("ingest: {e:#}");
            }
        }))
}

async fn receive(
    app: Arc<App>,
    id: String,
    mut socket: WebSocket,
    tx: tokio::sync::mpsc::Sender<std::io::Result<Vec<u8>>>,
) -> anyhow::Result<()> {
    let path = app.store.dir(&id).join(INGEST_FILE);
    let mut file = tokio::fs::File::create(&path).await?;
    let mut total: u64 = 0;
    while let Some(msg) = socket.recv().await {
        let frame = match msg {
            Ok(Message::Binary(b)) => b.to_vec(),
            Ok(Message::Close(_)) => break,
            Ok(_) => continue,
            Err(e) => {
                // The robot went away: the log ends here, as far as it got.
                tracing::info!("session {id}: ingest connection lost: {e}");
                break;
            }
        };
        total += frame.len() as u64 + 4;
        if total > app.max_upload_bytes {
            let _ = tx
                .send(Err(std::io::Error::other(
                    "the stream exceeded the size limit",
                )))
                .await;
            let _ = socket
                .send(Message::Close(Some(axum::extract::ws::CloseFrame {
                    code: 1009,
                    reason: "over the size limit".into(),
                })))
                .await;
            return Ok(());
        }
        let mut record = Vec::with_capacity(frame.len() + 4);
        super::frame_file::append(&mut record, &frame);
        // Flushed before the engine gets the frame (see the upload's handler).
        file.write_all(&record).await?;
        file.flush().await?;
        if tx.send(Ok(frame)).await.is_err() {
            // The engine stopped on bad input; its error is the session's.
            let _ = socket.send(Message::Close(None)).await;
            break;
        }
    }
    file.sync_all().await?;
    app.store.set_log_bytes(&id, total)?;
    Ok(())
}
