//! ROS 2 bags in rosbag2's sqlite3 storage (`.db3`, the default up to ROS 2
//! Humble): a `topics` table (id, name, type, serialization format) and a
//! `messages` table (id, topic id, receive time in ns, CDR bytes).
//!
//! SQLite needs random access, so this reader opens a file, not a byte
//! stream; [`super::open`] names the format and says so when such a bag is
//! streamed. Messages come in row order, which is recording order; pages of
//! rows are fetched by id so memory stays bounded on any size of bag.

use std::collections::HashMap;
use std::path::Path;

use rusqlite::{Connection, OpenFlags};

use super::{
    LogError, LogFormat, LogReader, MAX_RECORD_BYTES, Message, MessageData, Result, StreamInfo,
    StreamKind, ros_msgs,
};

/// The file's first bytes.
pub const MAGIC: &[u8] = b"SQLite format 3\0";

/// Rows fetched per query.
const PAGE: i64 = 512;

/// One row of `messages`: id, topic id, time, payload (None when over the
/// size limit) and its length.
type Row = (i64, i64, i64, Option<Vec<u8>>, i64);

/// Reads a rosbag2 sqlite3 file.
pub struct Rosbag2SqliteReader {
    db: Connection,
    streams: Vec<StreamInfo>,
    /// Topic id → stream index.
    by_topic: HashMap<i64, usize>,
    page: std::collections::VecDeque<Row>,
    last_id: i64,
    done: bool,
    /// The file's size and the last message id, for progress.
    file_bytes: u64,
    max_id: i64,
    /// The page query: payloads only of the topics decoded, so a bag's
    /// camera or point-cloud messages are counted without being read.
    query: String,
}

fn malformed(location: impl Into<String>, message: impl std::fmt::Display) -> LogError {
    LogError::Malformed {
        format: LogFormat::Rosbag2Sqlite,
        location: location.into(),
        message: message.to_string(),
    }
}

impl Rosbag2SqliteReader {
    /// Opens `path` read-only and reads its topics.
    pub fn open(path: &Path) -> Result<Self> {
        let flags = OpenFlags::SQLITE_OPEN_READ_ONLY | OpenFlags::SQLITE_OPEN_NO_MUTEX;
        let db = Connection::open_with_flags(path, flags).map_err(|e| malformed("file", e))?;
        let mut streams = Vec::new();
        let mut by_topic = HashMap::new();
        let mut decoded = Vec::new();
        {
            let mut topics = db
                .prepare("SELECT id, name, type, serialization_format FROM topics ORDER BY id")
                .map_err(|e| malformed("topics table", e))?;
            let rows = topics
                .query_map([], |r| {
                    Ok((
                        r.get::<_, i64>(0)?,
                        r.get::<_, String>(1)?,
                        r.get::<_, String>(2)?,
                        r.get::<_, String>(3)?,
                    ))
                })
                .map_err(|e| malformed("topics table", e))?;
            for row in rows {
                let (id, topic, message_type, serialization) =
                    row.map_err(|e| malformed("topics table", e))?;
                let cdr = serialization == "cdr";
                let kind = if cdr {
                    ros_msgs::kind_of(&message_type)
                } else {
                    StreamKind::Other
                };
                if kind != StreamKind::Other {
                    decoded.push(id);
                }
                by_topic.insert(id, streams.len());
                streams.push(StreamInfo {
                    id: streams.len(),
                    topic,
                    message_type,
                    kind,
                });
            }
        }
        // Fails now, not at the first message, if the table is not there.
        let max_id: Option<i64> = db
            .query_row("SELECT max(id) FROM messages", [], |r| r.get(0))
            .map_err(|e| malformed("messages table", e))?;
        Ok(Self {
            db,
            streams,
            by_topic,
            page: Default::default(),
            last_id: i64::MIN,
            done: false,
            file_bytes: std::fs::metadata(path).map_or(0, |m| m.len()),
            max_id: max_id.unwrap_or(0),
            query: page_query(&decoded),
        })
    }

    fn fetch(&mut self) -> Result<()> {
        let mut q = self
            .db
            .prepare_cached(&self.query)
            .map_err(|e| malformed("messages table", e))?;
        let rows = q
            .query_map((self.last_id, MAX_RECORD_BYTES as i64, PAGE), |r| {
                Ok((r.get(0)?, r.get(1)?, r.get(2)?, r.get(3)?, r.get(4)?))
            })
            .map_err(|e| malformed(format!("message after id {}", self.last_id), e))?;
        for row in rows {
            self.page.push_back(
                row.map_err(|e| malformed(format!("message after id {}", self.last_id), e))?,
            );
        }
        self.done = self.page.len() < PAGE as usize;
        Ok(())
    }
}

/// Rows after `?1`, at most `?3` of them in id order, with the payloads of
/// the `decoded` topics up to `?2` bytes.
fn page_query(decoded: &[i64]) -> String {
    let ids: Vec<String> = decoded.iter().map(i64::to_string).collect();
    format!(
        "SELECT id, topic_id, timestamp, \
         CASE WHEN topic_id IN ({}) AND length(data) <= ?2 THEN data END, length(data) \
         FROM messages WHERE id > ?1 ORDER BY id LIMIT ?3",
        ids.join(",")
    )
}

impl LogReader for Rosbag2SqliteReader {
    fn format(&self) -> LogFormat {
        LogFormat::Rosbag2Sqlite
    }

    fn streams(&self) -> &[StreamInfo] {
        &self.streams
    }

    fn next_message(&mut self) -> Result<Option<Message>> {
        if self.page.is_empty() && !self.done {
            self.fetch()?;
        }
        let Some((id, topic_id, time_ns, data, len)) = self.page.pop_front() else {
            return Ok(None);
        };
        self.last_id = id;
        let location = || format!("message id {id}");
        let Some(&stream) = self.by_topic.get(&topic_id) else {
            return Err(malformed(
                location(),
                format!("topic id {topic_id} is not in the topics table"),
            ));
        };
        let info = &self.streams[stream];
        let (time_ns, data) = match data {
            _ if info.kind == StreamKind::Other => (
                time_ns,
                MessageData::Other(usize::try_from(len).unwrap_or(0)),
            ),
            Some(data) => {
                ros_msgs::decode_cdr(info.kind, &info.topic, &data, time_ns).map_err(|e| {
                    malformed(
                        location(),
                        format!("{} on {}: {e}", info.message_type, info.topic),
                    )
                })?
            }
            None => {
                return Err(malformed(
                    location(),
                    format!("{len} bytes, over the {MAX_RECORD_BYTES}-byte limit"),
                ));
            }
        };
        Ok(Some(Message {
            stream,
            time_ns,
            logged_time_ns: None,
            data,
        }))
    }

    /// The file's size in proportion to the rows read (ids grow with them).
    fn bytes_read(&self) -> u64 {
        if self.max_id <= 0 || self.last_id <= 0 {
            return 0;
        }
        let done = (self.last_id as f64 / self.max_id as f64).min(1.0);
        (done * self.file_bytes as f64) as u64
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::sensor::LaserScan;

    /// A bag with rosbag2's schema (as Humble writes it) at `path`.
    fn bag(path: &Path, rows: &[(i64, i64, Vec<u8>)]) {
        let db = Connection::open(path).unwrap();
        db.execute_batch(
            "CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT NOT NULL, type TEXT NOT NULL, \
               serialization_format TEXT NOT NULL, offered_qos_profiles TEXT NOT NULL);
             CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER NOT NULL, \
               timestamp INTEGER NOT NULL, data BLOB NOT NULL);
             INSERT INTO topics VALUES (1, '/scan', 'sensor_msgs/msg/LaserScan', 'cdr', '');
             INSERT INTO topics VALUES (2, '/chatter', 'std_msgs/msg/String', 'cdr', '');",
        )
        .unwrap();
        for (topic, t, data) in rows {
            db.execute(
                "INSERT INTO messages(topic_id, timestamp, data) VALUES (?1, ?2, ?3)",
                (topic, t, data),
            )
            .unwrap();
        }
    }

    fn scan(stamp_ns: i64, first: f32) -> Vec<u8> {
        let scan = LaserScan {
            angle_min: -1.0,
            angle_max: 1.0,
            angle_increment: 1.0,
            range_max: 10.0,
            ranges: vec![first, 2.0, 3.0],
            ..Default::default()
        };
        ros_msgs::encode_scan(stamp_ns, &scan)
    }

    fn read_all(path: &Path) -> Result<Vec<Message>> {
        crate::logs::read_all(Box::new(Rosbag2SqliteReader::open(path)?))
    }

    #[test]
    fn reads_every_row_in_order_across_pages() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("b.db3");
        let n = 3 * PAGE as usize + 5;
        let rows: Vec<_> = (0..n as i64)
            .map(|i| {
                if i % 10 == 3 {
                    // Not even CDR: a topic not decoded is not read.
                    (2, 7 + i, vec![0xff; 10])
                } else {
                    (
                        1,
                        1_000 + i,
                        scan(if i % 2 == 0 { 5_000 + i } else { 0 }, i as f32),
                    )
                }
            })
            .collect();
        bag(&path, &rows);
        let r = Rosbag2SqliteReader::open(&path).unwrap();
        assert_eq!(r.streams().len(), 2);
        assert_eq!(r.streams()[0].kind, StreamKind::Scan);
        assert_eq!(r.streams()[1].kind, StreamKind::Other);
        let mut r = Rosbag2SqliteReader::open(&path).unwrap();
        let mut msgs = Vec::new();
        let size = path.metadata().unwrap().len();
        while let Some(m) = r.next_message().unwrap() {
            msgs.push(m);
            let expected = msgs.len() as f64 / n as f64 * size as f64;
            assert!((r.bytes_read() as f64 - expected).abs() <= 1.0);
        }
        assert_eq!(r.bytes_read(), size);
        assert_eq!(msgs.len(), n);
        for (i, m) in msgs.iter().enumerate() {
            let i = i as i64;
            match &m.data {
                MessageData::Scan(s) => {
                    assert_eq!(s.ranges[0], i as f32);
                    // The header stamp, or the row's time when it has none.
                    assert_eq!(m.time_ns, if i % 2 == 0 { 5_000 + i } else { 1_000 + i });
                }
                MessageData::Other(n) => assert_eq!((m.stream, m.time_ns, *n), (1, 7 + i, 10)),
                d => panic!("{d:?}"),
            }
        }
    }

    #[test]
    fn bad_bags_are_clear_errors() {
        let dir = tempfile::tempdir().unwrap();
        let broken = dir.path().join("broken.db3");
        bag(
            &broken,
            &[
                (1, 1, scan(1, 1.0)),
                (1, 2, vec![0, 1, 0, 0, 9]),
                (9, 3, scan(3, 1.0)),
            ],
        );
        let e = read_all(&broken).unwrap_err().to_string();
        assert!(
            e.contains("message id 2") && e.contains("LaserScan on /scan"),
            "{e}"
        );
        let db = Connection::open(&broken).unwrap();
        db.execute("DELETE FROM messages WHERE id = 2", []).unwrap();
        let e = read_all(&broken).unwrap_err().to_string();
        assert!(
            e.contains("message id 3") && e.contains("topic id 9"),
            "{e}"
        );

        let empty = dir.path().join("empty.db3");
        Connection::open(&empty)
            .unwrap()
            .execute_batch("CREATE TABLE x(a)")
            .unwrap();
        let e = Rosbag2SqliteReader::open(&empty).err().unwrap().to_string();
        assert!(e.contains("topics table"), "{e}");

        let not_sqlite = dir.path().join("text.db3");
        std::fs::write(&not_sqlite, b"SQLite format 3\0 but not really").unwrap();
        assert!(Rosbag2SqliteReader::open(&not_sqlite).is_err());
    }

    /// A truncated upload or a damaged disk: every cut and every flipped byte
    /// reads to an end or to an error, never a panic, and a cut file yields
    /// only messages the whole one holds, in its order.
    #[test]
    fn damaged_files_read_to_an_end_or_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let whole = dir.path().join("whole.db3");
        let rows: Vec<_> = (0..1500)
            .map(|i| (1 + i % 2, i, scan(i, i as f32)))
            .collect();
        bag(&whole, &rows);
        let truth = read_all(&whole).unwrap();
        let bytes = std::fs::read(&whole).unwrap();
        assert!(
            bytes.len() > 30 * 4096,
            "{} bytes: too few pages",
            bytes.len()
        );

        let damaged = dir.path().join("damaged.db3");
        let (mut errors, mut reads) = (0, 0);
        for cut in (0..bytes.len()).step_by(1531) {
            std::fs::write(&damaged, &bytes[..cut]).unwrap();
            match Rosbag2SqliteReader::open(&damaged)
                .and_then(|r| crate::logs::read_all(Box::new(r)))
            {
                Ok(got) => {
                    // Rows come in id order: what a cut file gives is a
                    // subsequence of the whole file's messages.
                    let mut rest = truth.iter();
                    assert!(got.iter().all(|m| rest.any(|t| t == m)), "cut at {cut}");
                    reads += 1;
                }
                Err(_) => errors += 1,
            }
        }
        assert!(errors > 0, "no cut was noticed ({reads} read)");
        for at in (0..bytes.len()).step_by(997) {
            let mut flipped = bytes.clone();
            flipped[at] ^= 0x5a;
            std::fs::write(&damaged, &flipped).unwrap();
            let _ = Rosbag2SqliteReader::open(&damaged)
                .and_then(|r| crate::logs::read_all(Box::new(r)));
        }
    }
}
