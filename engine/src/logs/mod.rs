//! Streaming log readers: ROS 2 MCAP, ROS 1 bags and CARMEN logs behind one
//! interface.
//!
//! [`open`] detects the format from the first bytes (never the file name),
//! unwraps gzip, and returns a [`LogReader`] that yields [`Message`]s one at a
//! time as bytes arrive, so an upload can be processed while it is still
//! coming in. Readers yield messages in file order; [`select::Selection`]
//! picks the scan / IMU / odometry streams the pipeline uses and puts them in
//! time order.
//!
//! Bad input is an [`LogError`] naming the byte offset or line; no length
//! field read from a file is trusted to size an allocation before it has been
//! checked against a limit.

mod bag_dir;
mod carmen;
mod carmen_stamps;
mod error;
pub mod ingest;
mod mcap_reader;
pub mod mcap_writer;
mod ros1_bag;
pub mod ros_msgs;
mod rosbag2_sqlite;
pub mod select;
pub mod summary;
pub mod wire;

use std::io::{BufRead, BufReader, Read, Seek};
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

pub use carmen::parse_time_ns;
pub use error::{LogError, Result};

use crate::sensor::{Imu, LaserScan, NavSatFix, Odometry, Transform};

/// The largest single record (an MCAP record, a ROS 1 bag record or chunk,
/// a CARMEN line) a reader accepts. Real 2D logs have records of kilobytes;
/// anything near this is corrupt or hostile.
pub const MAX_RECORD_BYTES: usize = 256 << 20;

/// The formats Mapwright reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum LogFormat {
    /// ROS 2 bag in MCAP storage, CDR messages.
    Mcap,
    /// ROS 2 bag in rosbag2's sqlite3 storage (`.db3`), CDR messages.
    Rosbag2Sqlite,
    /// ROS 1 bag, format 2.0.
    Ros1Bag,
    /// CARMEN text log (`FLASER`, `ROBOTLASER1`, `ODOM`, `PARAM`).
    Carmen,
    /// Messages streamed live in the [`ingest`] framing.
    Ingest,
}

impl std::fmt::Display for LogFormat {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Mcap => "ROS 2 MCAP",
            Self::Rosbag2Sqlite => "ROS 2 bag (sqlite3)",
            Self::Ros1Bag => "ROS 1 bag",
            Self::Carmen => "CARMEN log",
            Self::Ingest => "live ingest stream",
        })
    }
}

/// What a stream carries, as far as the engine is concerned.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StreamKind {
    /// `sensor_msgs/LaserScan` or a CARMEN laser line.
    Scan,
    /// `sensor_msgs/Imu`.
    Imu,
    /// `nav_msgs/Odometry` or CARMEN `ODOM`.
    Odometry,
    /// `tf2_msgs/TFMessage` (`/tf`, `/tf_static`) or CARMEN laser offsets.
    Transforms,
    /// `sensor_msgs/NavSatFix`: a reference track, not a SLAM input.
    NavSatFix,
    /// Anything else: counted, not decoded.
    Other,
}

/// One stream (topic / connection / CARMEN message name) of a log.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct StreamInfo {
    /// Index of the stream in [`LogReader::streams`].
    pub id: usize,
    /// Topic, or the CARMEN message name.
    pub topic: String,
    /// Message type as the log names it (e.g. `sensor_msgs/msg/LaserScan`).
    pub message_type: String,
    /// What the engine makes of it.
    pub kind: StreamKind,
}

/// The payload of a message.
// Odometry's covariances make it the largest variant; boxing would cost an
// allocation per message for no gain, since messages are moved a few times.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
pub enum MessageData {
    /// A range scan.
    Scan(LaserScan),
    /// An IMU sample.
    Imu(Imu),
    /// An odometry sample.
    Odometry(Odometry),
    /// Transforms; `is_static` for `/tf_static` and log-level extrinsics.
    Transforms {
        /// True for `/tf_static` and extrinsics the log declares once.
        is_static: bool,
        /// The transforms.
        transforms: Vec<Transform>,
    },
    /// A GNSS fix.
    NavSatFix(NavSatFix),
    /// A message of a type the engine does not use; its size in bytes.
    Other(usize),
}

/// One time-stamped message of a log.
#[derive(Debug, Clone, PartialEq)]
pub struct Message {
    /// Index into [`LogReader::streams`].
    pub stream: usize,
    /// Measurement time in nanoseconds: the message header's stamp where
    /// there is one (CARMEN: the `ipc_timestamp`), else the log time.
    pub time_ns: i64,
    /// The stamp as the log printed it, where the reader repaired a damaged
    /// one (`time_ns` is then the repair): the key that `.relations` files
    /// and corrected logs use for the message. `None`: it is `time_ns`.
    pub logged_time_ns: Option<i64>,
    /// The payload.
    pub data: MessageData,
}

impl Message {
    /// The stamp the log gives this message: [`Self::logged_time_ns`] or
    /// else [`Self::time_ns`].
    pub fn logged_ns(&self) -> i64 {
        self.logged_time_ns.unwrap_or(self.time_ns)
    }
}

/// A reader that yields a log's messages in file order as bytes arrive.
pub trait LogReader: Send {
    /// The detected format.
    fn format(&self) -> LogFormat;
    /// The streams seen so far (a stream appears before its first message).
    fn streams(&self) -> &[StreamInfo];
    /// The next message; `Ok(None)` at the clean end of the log.
    fn next_message(&mut self) -> Result<Option<Message>>;
    /// Bytes of (decompressed) input consumed so far, for progress.
    fn bytes_read(&self) -> u64;
}

/// Counts the bytes pulled through it; the count is shared so progress can be
/// read while the reader is borrowed.
#[derive(Debug)]
pub(crate) struct CountingReader<R> {
    inner: R,
    count: Arc<AtomicU64>,
}

impl<R> CountingReader<R> {
    pub(crate) fn new(inner: R) -> (Self, Arc<AtomicU64>) {
        let count = Arc::new(AtomicU64::new(0));
        (
            Self {
                inner,
                count: count.clone(),
            },
            count,
        )
    }
}

impl<R: Read> Read for CountingReader<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.count.fetch_add(n as u64, Ordering::Relaxed);
        Ok(n)
    }
}

const GZIP_MAGIC: &[u8] = &[0x1f, 0x8b];

/// Detects a format from a log's first bytes (after any gzip layer).
///
/// ```
/// use mapwright_engine::logs::{detect_format, LogFormat};
/// assert_eq!(detect_format(b"#ROSBAG V2.0\n"), Some(LogFormat::Ros1Bag));
/// assert_eq!(detect_format(b"\x89MCAP0\r\n"), Some(LogFormat::Mcap));
/// assert_eq!(detect_format(b"PARAM robot_use_laser on nohost 0\n"), Some(LogFormat::Carmen));
/// assert_eq!(detect_format(b"\x00\x01binary"), None);
/// ```
pub fn detect_format(head: &[u8]) -> Option<LogFormat> {
    if head.starts_with(mcap::MAGIC) {
        Some(LogFormat::Mcap)
    } else if head.starts_with(rosbag2_sqlite::MAGIC) {
        Some(LogFormat::Rosbag2Sqlite)
    } else if head.starts_with(ros1_bag::MAGIC) {
        Some(LogFormat::Ros1Bag)
    } else if carmen::looks_like_carmen(head) {
        Some(LogFormat::Carmen)
    } else {
        None
    }
}

/// How many leading bytes [`open`] inspects to detect the format.
const SNIFF_BYTES: usize = 4096;

/// Opens a log from any byte source, detecting its format (and a gzip layer)
/// from the content.
///
/// ```
/// use mapwright_engine::logs::{self, MessageData};
/// let log = b"ODOM 1.0 2.0 0.5 0 0 0 100.25 host 0.0\n";
/// let mut reader = logs::open(&log[..]).unwrap();
/// let msg = reader.next_message().unwrap().unwrap();
/// assert_eq!(msg.time_ns, 100_250_000_000);
/// assert!(matches!(msg.data, MessageData::Odometry(_)));
/// assert!(reader.next_message().unwrap().is_none());
/// ```
pub fn open<'a, R: Read + Send + 'a>(source: R) -> Result<Box<dyn LogReader + 'a>> {
    let (counted, count) = CountingReader::new(source);
    let mut buffered = BufReader::with_capacity(1 << 16, counted);
    let head = fill_head(&mut buffered)?;
    if head.starts_with(GZIP_MAGIC) {
        let gz = flate2::bufread::MultiGzDecoder::new(buffered);
        let mut inner = BufReader::with_capacity(1 << 16, gz);
        let head = fill_head(&mut inner)?;
        return open_detected(inner, &head, count);
    }
    open_detected(buffered, &head, count)
}

/// Opens a log file, or a ROS 2 bag directory (its storage files read in
/// turn as one log). A rosbag2 sqlite3 file is read through SQLite; every
/// other format goes through [`open`].
pub fn open_path(path: &Path) -> Result<Box<dyn LogReader>> {
    if path.is_dir() {
        let files = bag_dir::storage_files(path)?;
        return Ok(Box::new(bag_dir::ChainReader::new(files, open_file)?));
    }
    open_file(path)
}

fn open_file(path: &Path) -> Result<Box<dyn LogReader>> {
    let io = |source| LogError::Io { offset: 0, source };
    let mut file = std::fs::File::open(path).map_err(io)?;
    let mut head = Vec::with_capacity(rosbag2_sqlite::MAGIC.len());
    (&mut file)
        .take(rosbag2_sqlite::MAGIC.len() as u64)
        .read_to_end(&mut head)
        .map_err(io)?;
    if head == rosbag2_sqlite::MAGIC {
        return Ok(Box::new(rosbag2_sqlite::Rosbag2SqliteReader::open(path)?));
    }
    file.rewind().map_err(io)?;
    open(file)
}

/// The bytes [`open_path`] will read from `path`, for progress: the file's
/// size, or the bag directory's storage files' sizes; 0 if unknown.
pub fn size_on_disk(path: &Path) -> u64 {
    let size = |p: &Path| std::fs::metadata(p).map_or(0, |m| m.len());
    if path.is_dir() {
        bag_dir::storage_files(path).map_or(0, |files| files.iter().map(|f| size(f)).sum())
    } else {
        size(path)
    }
}

fn open_detected<'a, R: BufRead + Send + 'a>(
    source: R,
    head: &[u8],
    count: Arc<AtomicU64>,
) -> Result<Box<dyn LogReader + 'a>> {
    match detect_format(head) {
        Some(LogFormat::Mcap) => Ok(Box::new(mcap_reader::McapReader::new(source, count))),
        Some(LogFormat::Ros1Bag) => Ok(Box::new(ros1_bag::Ros1BagReader::new(source, count))),
        Some(LogFormat::Carmen) => Ok(Box::new(carmen::CarmenReader::new(source, count))),
        Some(LogFormat::Rosbag2Sqlite) => Err(LogError::NeedsFile(LogFormat::Rosbag2Sqlite)),
        // Ingest frames come over a WebSocket, never as a byte stream.
        None | Some(LogFormat::Ingest) if head.is_empty() => Err(LogError::Empty),
        None | Some(LogFormat::Ingest) => Err(LogError::UnknownFormat {
            head: head.iter().take(16).copied().collect(),
        }),
    }
}

/// Every message of a reader, for tests.
#[cfg(test)]
pub(crate) fn read_all(mut r: Box<dyn LogReader + '_>) -> Result<Vec<Message>> {
    let mut out = Vec::new();
    while let Some(m) = r.next_message()? {
        out.push(m);
    }
    Ok(out)
}

/// Peeks at up to [`SNIFF_BYTES`] without consuming them.
fn fill_head<R: BufRead>(r: &mut R) -> Result<Vec<u8>> {
    // `fill_buf` may return a short slice from a slow source (an upload
    // arriving in pieces); one short read is enough for every magic we test,
    // except a CARMEN log starting with a long comment, which the text check
    // handles on whatever it gets.
    let buf = r.fill_buf().map_err(|e| LogError::Io {
        offset: 0,
        source: e,
    })?;
    Ok(buf[..buf.len().min(SNIFF_BYTES)].to_vec())
}
