//! `mapwright stream LOG --to URL`: replays a log to a server as a robot
//! would, in real time (or `--rate` times it), over the live-ingest
//! WebSocket, so a viewer watches the map grow while the "robot" drives.

use std::collections::HashMap;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context;
use futures_util::SinkExt;
use mapwright_engine::logs::ingest::{channel_frame, message_frame};
use mapwright_engine::logs::mcap_writer::ros2_records;
use mapwright_engine::logs::select::Selection;
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;

/// Arguments of `stream`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The log to replay (any supported format).
    pub log: PathBuf,
    /// The server, e.g. http://127.0.0.1:8080 (a new session is created).
    #[arg(long)]
    pub to: String,
    /// Replay speed: 1 is real time, 10 ten times faster, 0 as fast as possible.
    #[arg(long, default_value_t = 1.0)]
    pub rate: f64,
    /// Session name (default: the log's file name).
    #[arg(long)]
    pub name: Option<String>,
    /// Write token of the server; also read from MAPWRIGHT_TOKEN.
    #[arg(long, env = "MAPWRIGHT_TOKEN", hide_env_values = true)]
    pub token: Option<String>,
}

/// Runs `stream`.
pub fn run(args: Args) -> anyhow::Result<()> {
    anyhow::ensure!(
        args.rate.is_finite() && args.rate >= 0.0,
        "--rate must be a number ≥ 0"
    );
    let base = args.to.trim_end_matches('/').to_string();
    let name = args.name.clone().unwrap_or_else(|| {
        args.log
            .file_name()
            .map_or("stream".into(), |n| n.to_string_lossy().into_owned())
    });
    let id = create_session(&base, &name, args.token.as_deref())?;
    let ws_url = format!(
        "{}/api/sessions/{id}/ingest",
        base.replacen("http", "ws", 1)
    );
    println!("streaming {} into session {id}", args.log.display());
    println!("watch: {base}/?session={id}");
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    let sent = runtime.block_on(replay(&args, &ws_url))?;
    println!("sent {sent} messages; the session finishes on the server");
    Ok(())
}

fn create_session(base: &str, name: &str, token: Option<&str>) -> anyhow::Result<String> {
    let body = serde_json::json!({ "name": name }).to_string();
    let mut req =
        ureq::post(format!("{base}/api/sessions")).header("Content-Type", "application/json");
    if let Some(t) = token {
        req = req.header("Authorization", format!("Bearer {t}"));
    }
    let mut resp = req
        .send(body.as_bytes())
        .with_context(|| format!("cannot create a session on {base}"))?;
    let text = resp.body_mut().read_to_string()?;
    let v: serde_json::Value = serde_json::from_str(&text)?;
    v["id"]
        .as_str()
        .map(str::to_string)
        .with_context(|| format!("unexpected answer: {text}"))
}

async fn replay(args: &Args, ws_url: &str) -> anyhow::Result<u64> {
    let mut request = ws_url.into_client_request()?;
    if let Some(t) = &args.token {
        request
            .headers_mut()
            .insert("Authorization", format!("Bearer {t}").parse()?);
    }
    let (mut ws, _) = tokio_tungstenite::connect_async(request)
        .await
        .with_context(|| format!("cannot connect to {ws_url}"))?;
    let reader = super::open_log(&args.log)?;
    // Every stream: the session's run chooses (and says what it left out).
    let mut selection = Selection::every_stream(reader);
    let mut channels: HashMap<String, u16> = HashMap::new();
    let started = Instant::now();
    let mut first_ns = None;
    let mut sent = 0u64;
    while let Some(msg) = selection.next_message()? {
        let topic = selection.reader().streams()[msg.stream].topic.clone();
        let records = ros2_records(&topic, &msg);
        if records.is_empty() {
            continue;
        }
        // Pace by log time.
        let t0 = *first_ns.get_or_insert(msg.time_ns);
        if args.rate > 0.0 {
            let due = (msg.time_ns - t0).max(0) as f64 * 1e-9 / args.rate;
            let wait = due - started.elapsed().as_secs_f64();
            if wait > 0.0 {
                tokio::time::sleep(Duration::from_secs_f64(wait)).await;
            }
        }
        for r in records {
            let next = channels.len() as u16;
            let channel = match channels.get(&r.topic) {
                Some(&c) => c,
                None => {
                    channels.insert(r.topic.clone(), next);
                    ws.send(Message::Binary(
                        channel_frame(next, &r.topic, r.type_name).into(),
                    ))
                    .await?;
                    next
                }
            };
            ws.send(Message::Binary(
                message_frame(channel, msg.time_ns, &r.cdr).into(),
            ))
            .await
            .context("the server closed the stream")?;
            sent += 1;
        }
    }
    ws.close(None).await?;
    Ok(sent)
}
