//! Live-view fan-out benchmark: N WebSocket viewers on one running session.
//! Prints, over every live frame, how much later each viewer received it
//! than the first viewer did (p50 / p99 / max), and the frames per viewer.
//! Driven by `scripts/bench_viewers.sh`, which adds the server's CPU time.
//!
//! Usage: `viewers WS_URL N`
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::time::{Duration, Instant};

use futures_util::StreamExt;
use mapwright_protocol::{Frame, decode};
use tokio_tungstenite::tungstenite::Message;

/// Arrival times of the live frames after the first snapshot, until the
/// session's final state.
async fn viewer(url: String, start: Instant) -> Vec<Duration> {
    let (mut ws, _) = tokio_tungstenite::connect_async(url).await.unwrap();
    let mut times = Vec::new();
    // Live once the snapshot of the running session is complete.
    let (mut running, mut live) = (false, false);
    while let Some(Ok(msg)) = ws.next().await {
        let Message::Binary(bytes) = msg else {
            continue;
        };
        let Ok(frame) = decode(&bytes) else { continue };
        match frame {
            Frame::Session(s) if s.state == "finished" || s.state == "failed" => break,
            Frame::Session(s) => running = s.state == "running",
            Frame::SnapshotEnd => live = running,
            _ if live => times.push(start.elapsed()),
            _ => {}
        }
    }
    times
}

#[tokio::main]
async fn main() {
    let mut args = std::env::args().skip(1);
    let url = args.next().expect("usage: viewers WS_URL N");
    let n: usize = args.next().and_then(|v| v.parse().ok()).unwrap_or(100);
    let start = Instant::now();
    let handles: Vec<_> = (0..n)
        .map(|_| tokio::spawn(viewer(url.clone(), start)))
        .collect();
    let mut feeds = Vec::new();
    for h in handles {
        feeds.push(h.await.unwrap());
    }
    // Viewers joined at slightly different moments: align the feeds on
    // their ends, where all have the same frames.
    let len = feeds.iter().map(Vec::len).min().unwrap_or(0);
    let mut spread = Vec::new();
    for i in 0..len {
        let at: Vec<Duration> = feeds.iter().map(|f| f[f.len() - len + i]).collect();
        let first = *at.iter().min().unwrap();
        spread.extend(at.iter().map(|t| (*t - first).as_secs_f64() * 1e3));
    }
    spread.sort_by(f64::total_cmp);
    let q = |p: f64| {
        spread
            .get(((spread.len() as f64 - 1.0) * p) as usize)
            .copied()
            .unwrap_or(0.0)
    };
    println!(
        "{n} viewers, {len} common live frames each: delay behind the first viewer p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms",
        q(0.5),
        q(0.99),
        q(1.0)
    );
}
