//! The live view end to end: a real `mapwright serve`, a real WebSocket
//! viewer decoding every frame with the protocol crate the web app uses.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::HashMap;
use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::process::{Child, Command, Stdio};

use futures_util::StreamExt;
use mapwright_engine::slam::{self, SlamConfig, events};
use mapwright_protocol::{Frame, ScanRecord, VERSION, decode, encode, tile_cells};
use tokio_tungstenite::WebSocketStream;
use tokio_tungstenite::tungstenite::Message;

/// A file by its path from this crate's directory.
fn read_file(relative: &str) -> Vec<u8> {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(relative);
    std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The bundled sample log.
fn sample() -> Vec<u8> {
    read_file("../assets/sample/aces-first-300s.clf.gz")
}

/// Nodes and submaps the engine itself makes of the bundled sample: what
/// every viewer's final graph must hold.
fn sample_graph_size() -> (usize, usize) {
    static SIZE: std::sync::OnceLock<(usize, usize)> = std::sync::OnceLock::new();
    *SIZE.get_or_init(|| {
        let bytes = sample();
        let log = mapwright_engine::logs::open(&bytes[..]).unwrap();
        let r = slam::run_log(log, &SlamConfig::default(), &mut events::ignore()).unwrap();
        (r.trajectory.len(), r.submaps.len())
    })
}

struct Server {
    child: Child,
    addr: String,
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn start(data: &std::path::Path) -> Server {
    let mut child = Command::new(env!("CARGO_BIN_EXE_mapwright"))
        .args(["serve", "--addr", "127.0.0.1:0", "--data"])
        .arg(data)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let addr = line
        .split("http://")
        .nth(1)
        .unwrap()
        .trim()
        .trim_end_matches('/')
        .to_string();
    Server { child, addr }
}

/// A minimal HTTP/1.1 request; returns status and body.
fn http(addr: &str, method: &str, path: &str, body: &[u8]) -> (u16, Vec<u8>) {
    let mut s = TcpStream::connect(addr).unwrap();
    write!(
        s,
        "{method} {path} HTTP/1.1\r\nHost: {addr}\r\nContent-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n",
        body.len()
    )
    .unwrap();
    s.write_all(body).unwrap();
    let mut out = Vec::new();
    s.read_to_end(&mut out).unwrap();
    let split = out.windows(4).position(|w| w == b"\r\n\r\n").unwrap();
    let head = String::from_utf8_lossy(&out[..split]).to_string();
    let status = head.split_whitespace().nth(1).unwrap().parse().unwrap();
    (status, out[split + 4..].to_vec())
}

/// Creates a session from a JSON body; returns its id.
/// A text file the server must have: its body.
fn download(addr: &str, path: &str) -> String {
    let (status, body) = http(addr, "GET", path, b"");
    assert_eq!(status, 200, "GET {path}");
    String::from_utf8(body).unwrap()
}

fn create(addr: &str, body: &[u8]) -> String {
    let (status, body) = http(addr, "POST", "/api/sessions", body);
    assert_eq!(status, 201);
    serde_json::from_slice::<serde_json::Value>(&body).unwrap()["id"]
        .as_str()
        .unwrap()
        .to_string()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_viewer_watches_a_run_and_gets_the_final_state() {
    let dir = tempfile::tempdir().unwrap();
    let server = start(dir.path());
    let id = create(&server.addr, br#"{"name": "live"}"#);

    // Connect before the log arrives; a second viewer takes the
    // diagnostics feed.
    let url = format!("ws://{}/api/sessions/{id}/live", server.addr);
    let (mut ws, _) = tokio_tungstenite::connect_async(&url).await.unwrap();
    let (diag_ws, _) = tokio_tungstenite::connect_async(format!("{url}?feed=diagnostics"))
        .await
        .unwrap();
    let diag_viewer = tokio::spawn(read_feed(diag_ws));

    let sample = sample();
    let addr = server.addr.clone();
    let log_path = format!("/api/sessions/{id}/log");
    let upload = std::thread::spawn(move || http(&addr, "PUT", &log_path, &sample));

    let mut frames = Vec::new();
    let mut states = Vec::new();
    // Until the session reports finished and its final snapshot is complete.
    let mut finished = false;
    while let Some(msg) = tokio::time::timeout(std::time::Duration::from_secs(120), ws.next())
        .await
        .expect("frames keep coming")
    {
        let Message::Binary(bytes) = msg.unwrap() else {
            continue;
        };
        let frame = decode(&bytes).expect("every frame decodes");
        match &frame {
            Frame::Session(s) => {
                finished = s.state == "finished";
                states.push(s.state.clone());
            }
            Frame::SnapshotEnd if finished => break,
            _ => {}
        }
        frames.push(frame);
    }
    assert_eq!(upload.join().unwrap().0, 202);
    assert_eq!(states.first().map(String::as_str), Some("created"));
    assert!(states.iter().any(|s| s == "running"), "{states:?}");

    // Split at the last Session frame: live part and final snapshot.
    let last_session = frames
        .iter()
        .rposition(|f| matches!(f, Frame::Session(_)))
        .unwrap();
    let (live, last) = frames.split_at(last_session);
    let poses = live
        .iter()
        .filter(|f| matches!(f, Frame::Pose { .. }))
        .count();
    let loops = live
        .iter()
        .filter(|f| matches!(f, Frame::LoopClosure { .. }))
        .count();
    assert!(poses > 1000, "{poses} poses seen live");
    assert!(loops > 10, "{loops} loop closures seen live");
    // The scan-latency estimate: the last progress frame's is the finished
    // run's, as summary.json and the session list give it.
    let streamed = frames
        .iter()
        .rev()
        .find_map(|f| match f {
            Frame::Progress { scan_latency_s, .. } => Some(*scan_latency_s),
            _ => None,
        })
        .flatten();
    let summary: serde_json::Value = serde_json::from_str(&download(
        &server.addr,
        &format!("/api/sessions/{id}/summary.json"),
    ))
    .unwrap();
    let lag = summary["scan_latency"]["lag_s"].as_f64();
    assert!(
        lag.is_some(),
        "the sample has odometry and turns: {summary}"
    );
    assert_eq!(streamed, lag);
    let (status, row) = http(&server.addr, "GET", &format!("/api/sessions/{id}"), b"");
    assert_eq!(status, 200);
    let row: serde_json::Value = serde_json::from_slice(&row).unwrap();
    assert_eq!(row["progress"]["scan_latency_s"].as_f64(), lag, "{row}");
    // The latest scan, throttled: some live, and the last one in the final
    // snapshot, its points within the range filter's 30 m.
    let scans = |frames: &[Frame]| -> Vec<usize> {
        frames
            .iter()
            .filter_map(|f| match f {
                Frame::Scan { points, .. } => {
                    assert!(
                        points
                            .iter()
                            .all(|&(x, y)| x.abs() <= 3001 && y.abs() <= 3001)
                    );
                    Some(points.len())
                }
                _ => None,
            })
            .collect()
    };
    let live_scans = scans(live).len();
    assert!(
        0 < live_scans && live_scans < poses,
        "{live_scans} scans live"
    );
    let last_scan = scans(last);
    assert!(last_scan.len() == 1 && last_scan[0] > 50, "{last_scan:?}");
    // The final snapshot sends them all again, batched.
    let batched: usize = last
        .iter()
        .map(|f| match f {
            Frame::LoopClosures(c) => c.len(),
            _ => 0,
        })
        .sum();
    assert!(batched >= loops, "{batched} in the snapshot, {loops} live");
    // ... and the diagnostics of every scan: one record per live pose, the
    // same figures (the sample is under the history's cap).
    let records = |frames: &[Frame]| -> Vec<ScanRecord> {
        frames
            .iter()
            .flat_map(|f| match f {
                Frame::History { scans, .. } => scans.clone(),
                _ => Vec::new(),
            })
            .collect()
    };
    let live_records: Vec<ScanRecord> = live
        .iter()
        .filter_map(|f| match f {
            Frame::Pose { scan, .. } => Some(*scan),
            _ => None,
        })
        .collect();
    // Every matched scan has its record (scans.tum has a line per matched
    // scan), in time order; every pose seen live is among them, as sent (a
    // viewer moved to a snapshot misses some live).
    let matched = download(&server.addr, &format!("/api/sessions/{id}/scans.tum"))
        .lines()
        .count();
    let complete = |got: &[ScanRecord]| {
        assert_eq!(got.len(), matched, "records for {matched} matched scans");
        assert!(got.windows(2).all(|w| w[0].time_ns < w[1].time_ns));
        // Each stamped by the run's wall clock, in order.
        assert!(got.windows(2).all(|w| w[0].wall_ms <= w[1].wall_ms));
        assert!(got.last().is_some_and(|r| r.wall_ms > 0));
        let by_time: HashMap<i64, &ScanRecord> = got.iter().map(|r| (r.time_ns, r)).collect();
        let missing = live_records
            .iter()
            .filter(|r| by_time.get(&r.time_ns) != Some(r))
            .count();
        assert_eq!(missing, 0, "of {} live poses", live_records.len());
    };
    complete(&records(last));
    // A viewer who comes after the run gets them from the stored snapshot.
    let (later, _) = watch(format!("ws://{}/api/sessions/{id}/live", server.addr)).await;
    complete(&records(&later));

    // The diagnostics feed: the same records, and no map, live or after.
    let (diag_live, _, diag_live_bytes) = diag_viewer.await.unwrap();
    let (diag_later, _, diag_later_bytes) = {
        let (ws, _) = tokio_tungstenite::connect_async(format!("{url}?feed=diagnostics"))
            .await
            .unwrap();
        read_feed(ws).await
    };
    let (_, _, full_later_bytes) = {
        let (ws, _) = tokio_tungstenite::connect_async(&url).await.unwrap();
        read_feed(ws).await
    };
    for frames in [&diag_live, &diag_later] {
        assert!(frames.iter().all(Frame::is_diagnostics));
        let last_session = frames
            .iter()
            .rposition(|f| matches!(f, Frame::Session(_)))
            .unwrap();
        complete(&records(&frames[last_session..]));
    }
    assert!(
        diag_live
            .iter()
            .filter(|f| matches!(f, Frame::Pose { .. }))
            .count()
            > 1000
    );
    assert!(
        diag_later_bytes * 5 < full_later_bytes,
        "diagnostics {diag_later_bytes} B, full {full_later_bytes} B (live diagnostics {diag_live_bytes} B)"
    );
    println!(
        "finished session: diagnostics feed {diag_later_bytes} B, full {full_later_bytes} B; live diagnostics {diag_live_bytes} B"
    );
    match tokio_tungstenite::connect_async(format!("{url}?feed=map")).await {
        Err(tokio_tungstenite::tungstenite::Error::Http(r)) => assert_eq!(r.status(), 400),
        other => panic!("an unknown feed was accepted: {:?}", other.map(|(_, r)| r)),
    }

    // Replaying the live tiles (deltas on their bases) gives, for every
    // finished submap, exactly the cells the final snapshot sends whole.
    let mut cells: HashMap<u32, Vec<u8>> = HashMap::new();
    let mut finished_live = HashMap::new();
    for f in live {
        if let Frame::Submap(t) = f {
            let c = tile_cells(t, cells.get(&t.id).map(Vec::as_slice)).unwrap();
            if t.finished {
                finished_live.insert(t.id, c.clone());
            }
            cells.insert(t.id, c);
        }
    }
    let final_tiles: Vec<_> = last
        .iter()
        .filter_map(|f| match f {
            Frame::Submap(t) => Some(t),
            _ => None,
        })
        .collect();
    assert_eq!(final_tiles.len(), 8, "the sample makes 8 submaps");
    assert!(finished_live.len() >= 6);
    for t in &final_tiles {
        if let Some(c) = finished_live.get(&t.id) {
            assert_eq!(&tile_cells(t, None).unwrap(), c, "submap {}", t.id);
        }
    }
    let Some(Frame::Graph { nodes, submaps, .. }) =
        last.iter().find(|f| matches!(f, Frame::Graph { .. }))
    else {
        panic!("no graph in the final snapshot");
    };
    assert_eq!((nodes.len(), submaps.len()), sample_graph_size());
    // The same node poses as the trajectory download.
    let rows: Vec<Vec<f64>> = download(&server.addr, &format!("/api/sessions/{id}/trajectory.tum"))
        .lines()
        .map(|l| l.split_whitespace().map(|v| v.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), nodes.len());
    for (row, (t, p)) in rows.iter().zip(nodes) {
        assert!((row[0] - *t as f64 * 1e-9).abs() < 1e-6);
        assert!((row[1] - p.x).abs() < 1e-5 && (row[2] - p.y).abs() < 1e-5);
    }
}

/// A snapshot stored by a server of another protocol version is not sent
/// (a viewer would reject every frame); one of this version is.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stored_snapshot_of_another_version_is_not_sent() {
    let dir = tempfile::tempdir().unwrap();
    let server = start(dir.path());
    let id = create(&server.addr, br#"{"name": "stored"}"#);
    let session_dir = dir.path().join("sessions").join(&id);
    std::fs::create_dir_all(&session_dir).unwrap();
    let closures = Frame::LoopClosures(vec![(1, 0, 0.7)]);
    let current = encode(&closures);
    let mut older = current.clone();
    older[0] = VERSION - 1;
    for (frame, sent) in [(older, false), (current, true)] {
        let mut file = (frame.len() as u32).to_le_bytes().to_vec();
        file.extend_from_slice(&frame);
        std::fs::write(session_dir.join("snapshot.bin"), file).unwrap();
        let url = format!("ws://{}/api/sessions/{id}/live", server.addr);
        let (mut ws, _) = tokio_tungstenite::connect_async(url).await.unwrap();
        let mut got = Vec::new();
        loop {
            let msg = tokio::time::timeout(std::time::Duration::from_secs(10), ws.next())
                .await
                .expect("the snapshot comes")
                .expect("the feed stays open")
                .unwrap();
            let Message::Binary(bytes) = msg else {
                continue;
            };
            match decode(&bytes).expect("every frame sent decodes") {
                Frame::SnapshotEnd => break,
                f => got.push(f),
            }
        }
        assert!(matches!(got.first(), Some(Frame::Session(_))), "{got:?}");
        assert_eq!(got.contains(&closures), sent, "{got:?}");
        // The session list says why the map cannot be viewed.
        let (_, row) = http(&server.addr, "GET", &format!("/api/sessions/{id}"), b"");
        let row: serde_json::Value = serde_json::from_slice(&row).unwrap();
        assert_eq!(row["stale_snapshot"].as_bool(), Some(!sent), "{row}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_ingest_frames_fail_the_session_with_a_clear_error() {
    use futures_util::SinkExt;
    let dir = tempfile::tempdir().unwrap();
    let server = start(dir.path());
    let id = create(&server.addr, br#"{"name": "bad robot"}"#);
    let url = format!("ws://{}/api/sessions/{id}/ingest", server.addr);
    let (mut ws, _) = tokio_tungstenite::connect_async(url).await.unwrap();
    ws.send(Message::Binary(vec![9u8, 0, 0, 0].into()))
        .await
        .unwrap();
    let _ = ws.close(None).await;
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(20);
    loop {
        let (_, body) = http(&server.addr, "GET", &format!("/api/sessions/{id}"), b"");
        let s: serde_json::Value = serde_json::from_slice(&body).unwrap();
        if s["state"] == "failed" {
            let e = s["error"].as_str().unwrap();
            assert!(e.contains("framing version 9"), "{e}");
            break;
        }
        assert!(std::time::Instant::now() < deadline, "{s}");
        tokio::time::sleep(std::time::Duration::from_millis(100)).await;
    }
    // The server is still up for everyone else.
    assert_eq!(http(&server.addr, "GET", "/api/sessions", b"").0, 200);
}

/// Connects a viewer and reads its frames until its session's final
/// snapshot; returns (frames, number of snapshots received).
async fn watch(url: String) -> (Vec<Frame>, usize) {
    let (ws, _) = tokio_tungstenite::connect_async(url).await.unwrap();
    let (frames, snapshots, _) = read_feed(ws).await;
    (frames, snapshots)
}

/// Reads a live feed until the session's final snapshot; returns (frames,
/// number of snapshots received, bytes received).
async fn read_feed<S>(mut ws: WebSocketStream<S>) -> (Vec<Frame>, usize, usize)
where
    S: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin,
{
    let mut frames = Vec::new();
    let (mut finished, mut snapshots, mut bytes_read) = (false, 0, 0);
    while let Some(msg) = tokio::time::timeout(std::time::Duration::from_secs(300), ws.next())
        .await
        .expect("frames keep coming")
    {
        let Message::Binary(bytes) = msg.unwrap() else {
            continue;
        };
        bytes_read += bytes.len();
        let frame = decode(&bytes).expect("every frame decodes");
        match &frame {
            Frame::Session(s) => finished = s.state == "finished",
            Frame::SnapshotEnd => {
                snapshots += 1;
                if finished {
                    break;
                }
            }
            _ => {}
        }
        frames.push(frame);
    }
    (frames, snapshots, bytes_read)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn four_sessions_and_twenty_viewers() {
    let dir = tempfile::tempdir().unwrap();
    let server = start(dir.path());
    let sample = sample();
    let mut viewers = Vec::new();
    let mut uploads = Vec::new();
    for k in 0..4 {
        let id = create(&server.addr, format!(r#"{{"name": "s{k}"}}"#).as_bytes());
        for _ in 0..5 {
            viewers.push(tokio::spawn(watch(format!(
                "ws://{}/api/sessions/{id}/live",
                server.addr
            ))));
        }
        let (addr, log, path) = (
            server.addr.clone(),
            sample.clone(),
            format!("/api/sessions/{id}/log"),
        );
        uploads.push(std::thread::spawn(move || {
            http(&addr, "PUT", &path, &log).0
        }));
    }
    for u in uploads {
        assert_eq!(u.join().unwrap(), 202);
    }
    let mut resnapshots = 0;
    for v in viewers {
        let (frames, snapshots) = v.await.unwrap();
        // At least the running and the final snapshot (and the `created`
        // one if it connected before its upload began); more only if it
        // fell behind.
        assert!(snapshots >= 2, "{snapshots}");
        resnapshots += snapshots;
        // Poses arrive in time order within each run of the feed.
        let mut last = i64::MIN;
        for f in &frames {
            match f {
                Frame::Pose { scan, .. } => {
                    assert!(scan.time_ns > last, "poses out of order");
                    last = scan.time_ns;
                }
                Frame::SnapshotEnd => last = i64::MIN,
                _ => {}
            }
        }
        let last_graph = frames.iter().rev().find_map(|f| match f {
            Frame::Graph { nodes, submaps, .. } => Some((nodes.len(), submaps.len())),
            _ => None,
        });
        assert_eq!(
            last_graph,
            Some(sample_graph_size()),
            "every viewer ends with the final graph"
        );
    }
    println!("20 viewers received {resnapshots} snapshots in all");
}

/// A viewer that stops reading is moved to a fresh snapshot: the server
/// drops what it could not send rather than queueing it, and the viewer
/// still ends with the final graph.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_slow_viewer_is_moved_to_a_snapshot_instead_of_queued() {
    let dir = tempfile::tempdir().unwrap();
    let server = start(dir.path());
    let id = create(&server.addr, br#"{"name": "slow"}"#);
    let url = format!("ws://{}/api/sessions/{id}/live", server.addr);

    // The slow viewer's socket holds little, so the server's sends block
    // as soon as it stops reading.
    let socket = tokio::net::TcpSocket::new_v4().unwrap();
    socket.set_recv_buffer_size(4096).unwrap();
    let stream = socket.connect(server.addr.parse().unwrap()).await.unwrap();
    let (slow, _) = tokio_tungstenite::client_async(url.clone(), stream)
        .await
        .unwrap();
    let fast = tokio::spawn(watch(url));

    // The whole of aces: its feed outgrows the kernel's socket buffers
    // (which hold all 3.7 MB of the bundled sample's).
    let log = read_file("../../shared/data/aces/aces.clf.gz");
    let addr = server.addr.clone();
    let path = format!("/api/sessions/{id}/log");
    let upload = std::thread::spawn(move || http(&addr, "PUT", &path, &log).0);
    assert_eq!(upload.join().unwrap(), 202);
    let (fast_frames, _) = fast.await.unwrap();

    // Only now does the slow viewer read, through a normal buffer: a 4 KiB
    // window is refilled one delayed ACK at a time (40–200 ms), so the
    // megabytes the server queued would take minutes.
    socket2::SockRef::from(slow.get_ref())
        .set_recv_buffer_size(1 << 20)
        .unwrap();
    let (frames, _, total) = read_feed(slow).await;
    let poses = |frames: &[Frame]| {
        frames
            .iter()
            .filter(|f| matches!(f, Frame::Pose { .. }))
            .count()
    };
    let (slow_poses, fast_poses) = (poses(&frames), poses(&fast_frames));
    println!("poses: slow viewer {slow_poses}, fast viewer {fast_poses}, {total} bytes");
    assert!(
        slow_poses < fast_poses / 2,
        "the slow viewer was queued {slow_poses} of {fast_poses} poses"
    );
    // Both end with the same final state: the graph and every submap.
    let final_state = |frames: &[Frame]| -> Vec<Frame> {
        let from = frames
            .iter()
            .rposition(|f| matches!(f, Frame::Session(_)))
            .unwrap();
        frames[from..]
            .iter()
            .filter(|f| matches!(f, Frame::Graph { .. } | Frame::Submap(_)))
            .cloned()
            .collect()
    };
    let (slow_final, fast_final) = (final_state(&frames), final_state(&fast_frames));
    assert!(slow_final.len() > 1);
    assert!(slow_final == fast_final, "the final snapshots differ");
}
