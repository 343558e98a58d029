//! Session runs: one engine thread per running session, fed from an upload
//! as it arrives (through [`Pipe`]) or from the stored log (rerun), with its
//! live progress kept for the REST API.

use std::collections::HashMap;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::Instant;

use axum::body::Bytes;
use mapwright_engine::logs::{self, LogFormat, LogReader, ingest::IngestReader};
use mapwright_engine::slam::{Event, SlamConfig};
use serde::Serialize;
use tokio::sync::{broadcast, mpsc};

/// Items a viewer may fall behind by before it is sent a fresh snapshot.
const VIEWER_BACKLOG: usize = 512;

use super::live::{Item, LiveMap, SNAPSHOT_EVERY, snapshot_bytes};
use super::store::{State, Store};
use crate::commands::run::map_log;
use mapwright_protocol::Frame;

/// Progress of a running session.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Progress {
    /// Bytes of log (as stored, possibly compressed) the engine has consumed.
    pub bytes_read: u64,
    /// Bytes of log expected (the upload's length, or the stored log's).
    pub bytes_total: Option<u64>,
    /// Percent of the log consumed, when the total is known.
    pub percent: Option<f64>,
    /// Log time reached, s.
    pub log_time_s: f64,
    /// Scans processed.
    pub scans: u64,
    /// Trajectory nodes.
    pub nodes: u64,
    /// Loop closures found.
    pub loop_closures: u64,
    /// Log time / wall time so far.
    pub realtime_factor: f64,
    /// How late the scans are stamped, s, as estimated so far.
    pub scan_latency_s: Option<f64>,
}

/// A running session.
#[derive(Debug)]
struct Job {
    progress: Mutex<Progress>,
    live: Mutex<LiveMap>,
    /// Live-view items for the session's viewers.
    viewers: broadcast::Sender<Item>,
    cancel: Arc<AtomicBool>,
    consumed: Arc<AtomicU64>,
}

/// The running sessions.
#[derive(Debug)]
pub struct Jobs {
    store: Arc<Store>,
    running: Mutex<HashMap<String, Arc<Job>>>,
    /// Free engine slots of the worker pool.
    slots: Mutex<usize>,
    slot_freed: Condvar,
}

/// A held worker slot, given back on drop.
struct Slot<'a>(&'a Jobs);

impl Drop for Slot<'_> {
    fn drop(&mut self) {
        *self.0.slots.lock().unwrap_or_else(|p| p.into_inner()) += 1;
        self.0.slot_freed.notify_one();
    }
}

/// The read end of an upload: chunks arrive from the HTTP handler through a
/// bounded channel, so a slow engine slows the upload instead of growing
/// memory.
pub struct Pipe {
    rx: mpsc::Receiver<std::io::Result<Bytes>>,
    chunk: Bytes,
}

impl Pipe {
    /// A pipe and its sending end.
    pub fn new() -> (mpsc::Sender<std::io::Result<Bytes>>, Self) {
        let (tx, rx) = mpsc::channel(32);
        (
            tx,
            Self {
                rx,
                chunk: Bytes::new(),
            },
        )
    }
}

impl Read for Pipe {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        while self.chunk.is_empty() {
            match self.rx.blocking_recv() {
                Some(Ok(b)) => self.chunk = b,
                Some(Err(e)) => return Err(e),
                None => return Ok(0),
            }
        }
        let n = buf.len().min(self.chunk.len());
        buf[..n].copy_from_slice(&self.chunk.split_to(n));
        Ok(n)
    }
}

/// What a session's run reads.
pub enum Source {
    /// A log file's bytes, as uploaded or stored (format detected).
    Bytes(Box<dyn Read + Send>),
    /// Frames of the live-ingest framing (a robot streaming).
    Frames(Box<dyn Iterator<Item = std::io::Result<Vec<u8>>> + Send>),
}

impl Source {
    /// The log a session stored in `dir`, with its size: the upload, else
    /// what a robot streamed (as far as it got). `partial` also takes an
    /// upload its handler has not yet renamed into place (the engine reads
    /// each chunk only after it is written, so once the engine is done the
    /// file holds all it read).
    pub fn stored(dir: &Path, partial: bool) -> Option<(Self, Option<u64>)> {
        if let Some((file, _)) = stored_log(dir, partial) {
            let size = file.metadata().map(|m| m.len()).ok();
            return Some((Self::Bytes(Box::new(file)), size));
        }
        let bytes = std::fs::read(dir.join(super::api::INGEST_FILE)).ok()?;
        let size = bytes.len() as u64;
        let frames = super::frame_file::frames(&bytes).into_iter().map(Ok);
        Some((Self::Frames(Box::new(frames)), Some(size)))
    }

    /// The same source, counting what is consumed into `consumed` and
    /// failing once `cancel` is set.
    fn metered(self, cancel: Arc<AtomicBool>, consumed: Arc<AtomicU64>) -> Self {
        match self {
            Self::Bytes(inner) => Self::Bytes(Box::new(Metered {
                inner,
                cancel,
                consumed,
            })),
            Self::Frames(frames) => Self::Frames(Box::new(frames.map(move |f| {
                if cancel.load(Ordering::Relaxed) {
                    return Err(std::io::Error::other("the session was cancelled"));
                }
                if let Ok(f) = &f {
                    consumed.fetch_add(f.len() as u64, Ordering::Relaxed);
                }
                f
            }))),
        }
    }

    /// A reader over the source (format detected for bytes). A rosbag2
    /// sqlite3 log, which SQLite reads from a file, is taken to its end (an
    /// upload stores each chunk before the engine reads it) and then read
    /// from the session's stored copy in `dir`, metered as [`Metered`] meters
    /// bytes.
    fn reader(
        self,
        dir: &Path,
        cancel: &Arc<AtomicBool>,
        consumed: &Arc<AtomicU64>,
    ) -> anyhow::Result<Box<dyn LogReader>> {
        Ok(match self {
            Self::Bytes(mut inner) => {
                let mut head = Vec::new();
                (&mut inner).take(16).read_to_end(&mut head)?;
                if logs::detect_format(&head) != Some(LogFormat::Rosbag2Sqlite) {
                    return Ok(logs::open(std::io::Cursor::new(head).chain(inner))?);
                }
                std::io::copy(&mut inner, &mut std::io::sink())?;
                let (_, path) = stored_log(dir, true)
                    .ok_or_else(|| anyhow::anyhow!("the session has no stored log"))?;
                consumed.store(0, Ordering::Relaxed);
                Box::new(MeteredReader {
                    inner: logs::open_path(&path)?,
                    cancel: cancel.clone(),
                    consumed: consumed.clone(),
                })
            }
            Self::Frames(frames) => Box::new(IngestReader::new(frames)),
        })
    }
}

/// Runs `f`, a panic inside it (an engine bug, or a library's on damaged
/// input) an error: the session fails with it and leaves the running set,
/// instead of staying `running` with a dead thread.
fn run_caught<T>(f: impl FnOnce() -> anyhow::Result<T>) -> anyhow::Result<T> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)).unwrap_or_else(|payload| {
        let message = payload
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| payload.downcast_ref::<String>().cloned())
            .unwrap_or_default();
        Err(anyhow::anyhow!(
            "the engine failed (a bug; please report it): {message}"
        ))
    })
}

/// The log file a session stored in `dir` and its path; `partial` also
/// takes an upload its handler has not yet renamed into place.
fn stored_log(dir: &Path, partial: bool) -> Option<(std::fs::File, PathBuf)> {
    let names: &[&str] = if partial {
        // The rename may fall between two attempts.
        &["log", "log.part", "log"]
    } else {
        &["log"]
    };
    names.iter().find_map(|name| {
        let path = dir.join(name);
        std::fs::File::open(&path).ok().map(|file| (file, path))
    })
}

/// [`Metered`] for a log read from a file rather than a byte source: what
/// it has read is its own count, and it fails once the session is
/// cancelled.
struct MeteredReader {
    inner: Box<dyn LogReader>,
    cancel: Arc<AtomicBool>,
    consumed: Arc<AtomicU64>,
}

impl LogReader for MeteredReader {
    fn format(&self) -> LogFormat {
        self.inner.format()
    }
    fn streams(&self) -> &[logs::StreamInfo] {
        self.inner.streams()
    }
    fn next_message(&mut self) -> logs::Result<Option<logs::Message>> {
        if self.cancel.load(Ordering::Relaxed) {
            return Err(logs::LogError::Io {
                offset: self.inner.bytes_read(),
                source: std::io::Error::other("the session was cancelled"),
            });
        }
        let next = self.inner.next_message();
        self.consumed
            .store(self.inner.bytes_read(), Ordering::Relaxed);
        next
    }
    fn bytes_read(&self) -> u64 {
        self.inner.bytes_read()
    }
}

/// Frames arriving over a channel, for [`Source::Frames`].
pub fn frame_channel() -> (
    mpsc::Sender<std::io::Result<Vec<u8>>>,
    impl Iterator<Item = std::io::Result<Vec<u8>>> + Send,
) {
    let (tx, mut rx) = mpsc::channel(256);
    (tx, std::iter::from_fn(move || rx.blocking_recv()))
}

/// Counts the raw (possibly compressed) bytes the engine consumed, for
/// progress against the upload size, and fails reads once the session is
/// cancelled (deleted while running).
struct Metered<R> {
    inner: R,
    cancel: Arc<AtomicBool>,
    consumed: Arc<AtomicU64>,
}

impl<R: Read> Read for Metered<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        if self.cancel.load(Ordering::Relaxed) {
            return Err(std::io::Error::other("the session was cancelled"));
        }
        let n = self.inner.read(buf)?;
        self.consumed.fetch_add(n as u64, Ordering::Relaxed);
        Ok(n)
    }
}

impl Jobs {
    /// No sessions running; at most `workers` run the engine at once, the
    /// rest wait as `queued`.
    pub fn new(store: Arc<Store>, workers: usize) -> Self {
        Self {
            store,
            running: Mutex::new(HashMap::new()),
            slots: Mutex::new(workers.max(1)),
            slot_freed: Condvar::new(),
        }
    }

    /// Waits for a worker slot; `None` if the session is cancelled first.
    fn acquire(&self, cancel: &AtomicBool) -> Option<Slot<'_>> {
        let mut free = self.slots.lock().unwrap_or_else(|p| p.into_inner());
        loop {
            if cancel.load(Ordering::Relaxed) {
                return None;
            }
            if *free > 0 {
                *free -= 1;
                return Some(Slot(self));
            }
            free = self
                .slot_freed
                .wait_timeout(free, std::time::Duration::from_millis(200))
                .unwrap_or_else(|p| p.into_inner())
                .0;
        }
    }

    fn running(&self) -> std::sync::MutexGuard<'_, HashMap<String, Arc<Job>>> {
        self.running.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// The progress of a running session.
    pub fn progress(&self, id: &str) -> Option<Progress> {
        let job = self.running().get(id).cloned()?;
        let p = job.progress.lock().unwrap_or_else(|p| p.into_inner());
        Some(p.clone())
    }

    /// A result file of a running session, rendered from its latest state:
    /// `map.pgm`, `map.yaml`, `map.png` or `trajectory.tum`.
    pub fn live_file(&self, id: &str, name: &str) -> Option<Vec<u8>> {
        let job = self.running().get(id).cloned()?;
        let live = job.live.lock().unwrap_or_else(|p| p.into_inner());
        match name {
            "trajectory.tum" => Some(live.trajectory_tum().into_bytes()),
            "map.pgm" => live.map().map(|m| m.to_pgm()),
            "map.yaml" => live.map().map(|m| m.to_yaml("map.pgm").into_bytes()),
            "map.png" => live.map().map(|m| m.to_png()),
            _ => None,
        }
    }

    /// A running session's viewer feed and its current snapshot, taken so
    /// that no item falls between the two.
    pub fn subscribe(&self, id: &str) -> Option<(broadcast::Receiver<Item>, Vec<Item>)> {
        let job = self.running().get(id).cloned()?;
        let live = job.live.lock().unwrap_or_else(|p| p.into_inner());
        // Items are sent with the live lock held, so subscribing under it
        // puts the snapshot exactly before the first item received.
        let rx = job.viewers.subscribe();
        Some((rx, live.snapshot()))
    }

    /// A running session's submap tiles, encoded whole.
    pub fn snapshot_tiles(&self, id: &str) -> Option<Vec<Vec<u8>>> {
        let job = self.running().get(id).cloned()?;
        let live = job.live.lock().unwrap_or_else(|p| p.into_inner());
        Some(
            live.snapshot()
                .iter()
                .filter_map(|item| match item {
                    Item::Tile(t) => Some(super::live::encode_tile(t, None).as_ref().clone()),
                    Item::Frame(_) => None,
                })
                .collect(),
        )
    }

    /// Whether a session is running.
    pub fn is_running(&self, id: &str) -> bool {
        self.running().contains_key(id)
    }

    /// Asks a running session to stop.
    pub fn cancel(&self, id: &str) {
        if let Some(job) = self.running().get(id) {
            job.cancel.store(true, Ordering::Relaxed);
        }
    }

    /// Starts the engine on `reader` in a thread of its own. Results go to
    /// the session directory; the outcome to the store.
    pub fn start(
        self: &Arc<Self>,
        id: &str,
        config: SlamConfig,
        source: Source,
        bytes_total: Option<u64>,
    ) -> anyhow::Result<()> {
        let job = Arc::new(Job {
            progress: Mutex::new(Progress {
                bytes_total,
                ..Progress::default()
            }),
            live: Mutex::new(LiveMap::default()),
            viewers: broadcast::channel(VIEWER_BACKLOG).0,
            cancel: Arc::new(AtomicBool::new(false)),
            consumed: Arc::new(AtomicU64::new(0)),
        });
        {
            let mut running = self.running();
            anyhow::ensure!(!running.contains_key(id), "the session is already running");
            running.insert(id.to_string(), job.clone());
        }
        self.store.set_state(id, State::Queued, None)?;
        let jobs = self.clone();
        let session = id.to_string();
        let spawned = std::thread::Builder::new()
            .name(format!("session-{id}"))
            .spawn(move || {
                let id = session;
                let slot = jobs.acquire(&job.cancel);
                let outcome = match &slot {
                    Some(_) => jobs
                        .store
                        .set_state(&id, State::Running, None)
                        .and_then(|()| run_caught(|| jobs.run(&id, &config, source, &job))),
                    None => Err(anyhow::anyhow!("cancelled while queued")),
                };
                drop(slot);
                let stored = match outcome {
                    Ok(summary) => jobs
                        .store
                        .set_summary(&id, &summary)
                        .and_then(|()| jobs.store.set_state(&id, State::Finished, None)),
                    Err(e) if job.cancel.load(Ordering::Relaxed) => {
                        tracing::info!("session {id} cancelled: {e:#}");
                        Ok(())
                    }
                    Err(e) => jobs
                        .store
                        .set_state(&id, State::Failed, Some(&format!("{e:#}"))),
                };
                if let Err(e) = stored {
                    tracing::error!("session {id}: cannot record the outcome: {e:#}");
                }
                // After the outcome is stored, so a viewer that sees the
                // session stop reads its final state.
                jobs.running().remove(&id);
            });
        if let Err(e) = spawned {
            self.running().remove(id);
            anyhow::bail!("cannot start the session thread: {e}");
        }
        Ok(())
    }

    fn run(
        &self,
        id: &str,
        config: &SlamConfig,
        source: Source,
        job: &Job,
    ) -> anyhow::Result<serde_json::Value> {
        let started = Instant::now();
        let dir = self.store.dir(id);
        let reader = source
            .metered(job.cancel.clone(), job.consumed.clone())
            .reader(&dir, &job.cancel, &job.consumed)?;
        let store = &self.store;
        let sink = |e: &Event| {
            {
                // Sent under the lock: see `subscribe`.
                let mut live = job.live.lock().unwrap_or_else(|p| p.into_inner());
                if job.viewers.receiver_count() == 0 {
                    // Nobody watching: keep the state, skip encoding items.
                    live.apply(e);
                } else {
                    for item in live.apply_live(e) {
                        // A viewer leaving meanwhile is not an error.
                        let _ = job.viewers.send(item);
                    }
                }
            }
            let mut p = job.progress.lock().unwrap_or_else(|p| p.into_inner());
            match e {
                Event::Progress {
                    log_time_s,
                    scans,
                    scan_latency_s,
                    ..
                } => {
                    let consumed = job.consumed.load(Ordering::Relaxed);
                    p.bytes_read = consumed;
                    p.log_time_s = *log_time_s;
                    p.scans = *scans;
                    p.percent = p
                        .bytes_total
                        .filter(|&t| t > 0)
                        .map(|t| (100.0 * consumed as f64 / t as f64).min(100.0));
                    p.realtime_factor = log_time_s / started.elapsed().as_secs_f64().max(1e-9);
                    p.scan_latency_s = *scan_latency_s;
                    let _ = job.viewers.send(Item::frame(&Frame::Progress {
                        percent: p.percent,
                        log_time_s: p.log_time_s,
                        scans: p.scans,
                        realtime_factor: p.realtime_factor,
                        scan_latency_s: p.scan_latency_s,
                    }));
                }
                Event::Pose { node: Some(n), .. } => p.nodes = *n as u64 + 1,
                Event::LoopClosure { .. } => p.loop_closures += 1,
                Event::Warning { message } => {
                    let _ = store.add_event(id, "warning", message);
                }
                _ => {}
            }
        };
        // The map entropy reads the stored log again once the run is done.
        let unmetered = (Arc::default(), Arc::default());
        let reopen = || {
            Source::stored(&dir, true)
                .ok_or_else(|| anyhow::anyhow!("the session has no stored log"))?
                .0
                .reader(&dir, &unmetered.0, &unmetered.1)
        };
        let (result, summary) = map_log(
            reader,
            config,
            &dir,
            Some(SNAPSHOT_EVERY),
            Some(&reopen),
            sink,
        )?;
        // What a viewer of the finished session is sent.
        let snapshot = {
            let mut live = job.live.lock().unwrap_or_else(|p| p.into_inner());
            live.finish(&result);
            snapshot_bytes(&live.snapshot())
        };
        crate::commands::write_atomic(&store.snapshot_path(id), &snapshot)?;
        Ok(serde_json::to_value(summary)?)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn a_panic_in_a_run_is_its_error() {
        let e = run_caught(|| -> anyhow::Result<()> { panic!("index out of bounds") }).unwrap_err();
        assert!(e.to_string().contains("index out of bounds"), "{e}");
        assert_eq!(run_caught(|| Ok(3)).unwrap(), 3);
    }
}
