//! ROS 1 bags (format 2.0), read front to back as a stream.
//!
//! A bag is a sequence of records `header_len, header, data_len, data`;
//! messages live in chunks (uncompressed, bz2 or lz4) together with the
//! connection records that name their topics and types. The index section at
//! the end repeats what the chunks said, so a streaming reader can ignore it
//! (no crate reads bags from a non-seekable stream, hence this small reader).

use std::collections::{HashMap, VecDeque};
use std::io::{BufRead, Read};

use super::wire::Ros1Reader;
use super::{LogError, LogFormat, LogReader, Message, Result, StreamInfo, StreamKind};
use super::{MAX_RECORD_BYTES, ros_msgs};

pub(crate) const MAGIC: &[u8] = b"#ROSBAG V2.0\n";

const OP_MSG_DATA: u8 = 0x02;
const OP_BAG_HEADER: u8 = 0x03;
const OP_CHUNK: u8 = 0x05;
const OP_CONNECTION: u8 = 0x07;

pub(crate) struct Ros1BagReader<R> {
    source: R,
    /// Offset in the (decompressed) bag file of the next unread byte.
    pos: u64,
    started: bool,
    done: bool,
    streams: Vec<StreamInfo>,
    /// Connection id → stream id.
    connections: HashMap<u32, usize>,
    pending: VecDeque<Message>,
    /// Where the bag header says the index starts (0: unindexed bag); a
    /// bag ending before it is truncated.
    index_pos: u64,
    count: std::sync::Arc<std::sync::atomic::AtomicU64>,
}

/// A record's header fields, `name=value` pairs.
struct Fields<'a>(Vec<(&'a [u8], &'a [u8])>);

impl<'a> Fields<'a> {
    fn parse(mut h: &'a [u8]) -> std::result::Result<Self, String> {
        let mut out = Vec::new();
        while !h.is_empty() {
            let len = read_u32(&mut h).ok_or("header field length cut short")? as usize;
            if len > h.len() {
                return Err(format!("header field of {len} bytes overruns the header"));
            }
            let (field, rest) = h.split_at(len);
            h = rest;
            let eq = field
                .iter()
                .position(|&b| b == b'=')
                .ok_or("header field without '='")?;
            out.push((&field[..eq], &field[eq + 1..]));
        }
        Ok(Self(out))
    }

    fn get(&self, name: &str) -> Option<&'a [u8]> {
        self.0
            .iter()
            .find(|(k, _)| *k == name.as_bytes())
            .map(|&(_, v)| v)
    }

    fn u32(&self, name: &str) -> std::result::Result<u32, String> {
        let v = self
            .get(name)
            .ok_or_else(|| format!("record has no '{name}' field"))?;
        let a: [u8; 4] = v
            .try_into()
            .map_err(|_| format!("'{name}' is not 4 bytes"))?;
        Ok(u32::from_le_bytes(a))
    }

    fn string(&self, name: &str) -> std::result::Result<String, String> {
        let v = self
            .get(name)
            .ok_or_else(|| format!("record has no '{name}' field"))?;
        Ok(String::from_utf8_lossy(v).into_owned())
    }

    fn op(&self) -> std::result::Result<u8, String> {
        match self.get("op") {
            Some([op]) => Ok(*op),
            _ => Err("record has no one-byte 'op' field".into()),
        }
    }
}

fn read_u32(b: &mut &[u8]) -> Option<u32> {
    if b.len() < 4 {
        return None;
    }
    let (head, rest) = b.split_at(4);
    *b = rest;
    Some(u32::from_le_bytes([head[0], head[1], head[2], head[3]]))
}

impl<R: BufRead + Send> Ros1BagReader<R> {
    pub(crate) fn new(source: R, count: std::sync::Arc<std::sync::atomic::AtomicU64>) -> Self {
        Self {
            source,
            pos: 0,
            started: false,
            done: false,
            streams: Vec::new(),
            connections: HashMap::new(),
            pending: VecDeque::new(),
            index_pos: 0,
            count,
        }
    }

    fn malformed(&self, at: u64, message: impl Into<String>) -> LogError {
        LogError::Malformed {
            format: LogFormat::Ros1Bag,
            location: format!("record at byte {at}"),
            message: message.into(),
        }
    }

    /// Reads exactly `n` bytes, growing the buffer as data arrives so a
    /// hostile length cannot force a large allocation up front.
    fn read_n(&mut self, n: usize, what: &str) -> Result<Vec<u8>> {
        let mut buf = Vec::new();
        let got = (&mut self.source)
            .take(n as u64)
            .read_to_end(&mut buf)
            .map_err(|e| LogError::Io {
                offset: self.pos,
                source: e,
            })?;
        self.pos += got as u64;
        if got < n {
            return Err(LogError::Truncated {
                format: LogFormat::Ros1Bag,
                offset: self.pos,
                message: format!("{what}: {got} of {n} bytes present"),
            });
        }
        Ok(buf)
    }

    /// Reads a length prefix; `None` at a clean end of file.
    fn read_len(&mut self, what: &str, allow_eof: bool) -> Result<Option<usize>> {
        let buf = self.source.fill_buf().map_err(|e| LogError::Io {
            offset: self.pos,
            source: e,
        })?;
        if buf.is_empty() && allow_eof {
            return Ok(None);
        }
        let b = self.read_n(4, what)?;
        let n = u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize;
        if n > MAX_RECORD_BYTES {
            return Err(self.malformed(
                self.pos - 4,
                format!("{what} is {n} bytes, over the {MAX_RECORD_BYTES}-byte limit"),
            ));
        }
        Ok(Some(n))
    }

    /// Reads the next top-level record, queueing any messages it holds.
    /// Returns false at the end of the bag.
    fn read_record(&mut self) -> Result<bool> {
        if !self.started {
            let magic = self.read_n(MAGIC.len(), "bag magic")?;
            if magic != MAGIC {
                return Err(self.malformed(0, "not a ROS 1 bag v2.0 (bad magic line)"));
            }
            self.started = true;
        }
        let at = self.pos;
        let Some(header_len) = self.read_len("record header length", true)? else {
            if self.pos < self.index_pos {
                return Err(LogError::Truncated {
                    format: LogFormat::Ros1Bag,
                    offset: self.pos,
                    message: format!("the bag header puts its index at byte {}", self.index_pos),
                });
            }
            return Ok(false);
        };
        let header = self.read_n(header_len, "record header")?;
        let data_len = self.read_len("record data length", false)?.unwrap_or(0);
        let data = self.read_n(data_len, "record data")?;
        let fields = Fields::parse(&header).map_err(|m| self.malformed(at, m))?;
        let op = fields.op().map_err(|m| self.malformed(at, m))?;
        match op {
            OP_CHUNK => {
                let chunk = self
                    .decompress(&fields, data)
                    .map_err(|m| self.malformed(at, m))?;
                self.read_chunk(&chunk)
                    .map_err(|m| self.malformed(at, format!("in the chunk: {m}")))?;
            }
            OP_CONNECTION => self
                .add_connection(&fields, &data)
                .map_err(|m| self.malformed(at, m))?,
            OP_MSG_DATA => {
                let msg = self
                    .decode_message(&fields, &data)
                    .map_err(|m| self.malformed(at, m))?;
                self.pending.extend(msg);
            }
            OP_BAG_HEADER => {
                let pos = fields
                    .get("index_pos")
                    .and_then(|v| <[u8; 8]>::try_from(v).ok());
                self.index_pos = pos.map_or(0, u64::from_le_bytes);
            }
            // Index data, chunk info: the index repeats the chunks.
            _ => {}
        }
        Ok(true)
    }

    fn decompress(
        &self,
        fields: &Fields<'_>,
        data: Vec<u8>,
    ) -> std::result::Result<Vec<u8>, String> {
        let compression = fields.string("compression")?;
        let size = fields.u32("size")? as usize;
        if size > MAX_RECORD_BYTES {
            return Err(format!(
                "chunk claims {size} uncompressed bytes, over the limit"
            ));
        }
        let mut out = Vec::new();
        let limit = size as u64 + 1;
        let result = match compression.as_str() {
            "none" => return Ok(data),
            "bz2" => bzip2::read::BzDecoder::new(&data[..])
                .take(limit)
                .read_to_end(&mut out),
            "lz4" => lz4::Decoder::new(&data[..]).and_then(|d| d.take(limit).read_to_end(&mut out)),
            other => return Err(format!("unsupported chunk compression '{other}'")),
        };
        result.map_err(|e| format!("{compression} chunk does not decompress: {e}"))?;
        if out.len() != size {
            return Err(format!(
                "{compression} chunk decompresses to {} bytes, header says {size}",
                out.len()
            ));
        }
        Ok(out)
    }

    fn read_chunk(&mut self, mut chunk: &[u8]) -> std::result::Result<(), String> {
        while !chunk.is_empty() {
            let header_len = read_u32(&mut chunk).ok_or("record header length cut short")? as usize;
            if header_len > chunk.len() {
                return Err(format!(
                    "record header of {header_len} bytes overruns the chunk"
                ));
            }
            let (header, rest) = chunk.split_at(header_len);
            chunk = rest;
            let data_len = read_u32(&mut chunk).ok_or("record data length cut short")? as usize;
            if data_len > chunk.len() {
                return Err(format!(
                    "record data of {data_len} bytes overruns the chunk"
                ));
            }
            let (data, rest) = chunk.split_at(data_len);
            chunk = rest;
            let fields = Fields::parse(header)?;
            match fields.op()? {
                OP_CONNECTION => self.add_connection(&fields, data)?,
                OP_MSG_DATA => {
                    let msg = self.decode_message(&fields, data)?;
                    self.pending.extend(msg);
                }
                _ => {}
            }
        }
        Ok(())
    }

    fn add_connection(
        &mut self,
        fields: &Fields<'_>,
        data: &[u8],
    ) -> std::result::Result<(), String> {
        let conn = fields.u32("conn")?;
        if self.connections.contains_key(&conn) {
            return Ok(());
        }
        let topic = fields.string("topic")?;
        let conn_header = Fields::parse(data)?;
        let message_type = conn_header.string("type")?;
        let kind = ros_msgs::kind_of(&message_type);
        let id = self.streams.len();
        self.streams.push(StreamInfo {
            id,
            topic,
            message_type,
            kind,
        });
        self.connections.insert(conn, id);
        Ok(())
    }

    fn decode_message(
        &self,
        fields: &Fields<'_>,
        data: &[u8],
    ) -> std::result::Result<Option<Message>, String> {
        let conn = fields.u32("conn")?;
        let stream = *self
            .connections
            .get(&conn)
            .ok_or_else(|| format!("message on connection {conn}, which was never declared"))?;
        let time = fields.get("time").ok_or("message has no 'time' field")?;
        let time: [u8; 8] = time.try_into().map_err(|_| "'time' is not 8 bytes")?;
        let sec = u32::from_le_bytes([time[0], time[1], time[2], time[3]]);
        let nsec = u32::from_le_bytes([time[4], time[5], time[6], time[7]]);
        let record_time = i64::from(sec) * 1_000_000_000 + i64::from(nsec);
        let info = &self.streams[stream];
        let (stamp, payload) = ros_msgs::decode(
            info.kind,
            &info.topic,
            &mut Ros1Reader::new(data),
            data.len(),
        )
        .map_err(|e| {
            format!(
                "{} on {} does not decode: {e}",
                info.message_type, info.topic
            )
        })?;
        let time_ns = if stamp > 0 && info.kind != StreamKind::Other {
            stamp
        } else {
            record_time
        };
        Ok(Some(Message {
            stream,
            time_ns,
            logged_time_ns: None,
            data: payload,
        }))
    }
}

impl<R: BufRead + Send> LogReader for Ros1BagReader<R> {
    fn format(&self) -> LogFormat {
        LogFormat::Ros1Bag
    }

    fn streams(&self) -> &[StreamInfo] {
        &self.streams
    }

    fn next_message(&mut self) -> Result<Option<Message>> {
        loop {
            if let Some(m) = self.pending.pop_front() {
                return Ok(Some(m));
            }
            if self.done {
                return Ok(None);
            }
            match self.read_record() {
                Ok(true) => {}
                Ok(false) => self.done = true,
                Err(e) => {
                    self.done = true;
                    return Err(e);
                }
            }
        }
    }

    fn bytes_read(&self) -> u64 {
        self.count.load(std::sync::atomic::Ordering::Relaxed)
    }
}
