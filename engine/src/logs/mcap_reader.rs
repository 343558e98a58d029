//! ROS 2 bags in MCAP storage, read as a stream with the `mcap` crate's
//! sans-io linear reader. CDR messages are decoded; `ros1`-encoded MCAP
//! (as some converters write) is decoded with the ROS 1 wire format.

use std::collections::HashMap;
use std::io::Read;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use mcap::records::op;
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};

use super::wire::{CdrReader, Ros1Reader, WireError};
use super::{LogError, LogFormat, LogReader, Message, Result, StreamInfo, StreamKind, ros_msgs};

/// Reads an MCAP with the `mcap` crate's sans-io `LinearReader` (framing,
/// chunk decompression, CRCs) and parses the three records it needs —
/// Schema, Channel, Message — itself, bounds-checked: the crate's
/// `parse_record` sizes allocations from unchecked string lengths (a fuzzed
/// Schema claiming a 4 GB name aborted the process:
/// tests/fixtures/fuzz-mcap-oom-schema-name.mcap).
pub(crate) struct McapReader<R: Read> {
    source: R,
    reader: LinearReader,
    done: bool,
    past_data_end: bool,
    /// Schema id → schema name.
    schemas: HashMap<u16, String>,
    streams: Vec<StreamInfo>,
    by_channel: HashMap<u16, (usize, Encoding)>,
    count: Arc<AtomicU64>,
    index: u64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Encoding {
    Cdr,
    Ros1,
    Unknown,
}

/// Little-endian fields of a record, every length checked.
struct Fields<'a>(&'a [u8]);

impl<'a> Fields<'a> {
    fn take(&mut self, n: usize) -> std::result::Result<&'a [u8], String> {
        if n > self.0.len() {
            return Err(format!(
                "field of {n} bytes overruns the record ({} left)",
                self.0.len()
            ));
        }
        let (head, rest) = self.0.split_at(n);
        self.0 = rest;
        Ok(head)
    }
    fn u16(&mut self) -> std::result::Result<u16, String> {
        let b = self.take(2)?;
        Ok(u16::from_le_bytes([b[0], b[1]]))
    }
    fn u32(&mut self) -> std::result::Result<u32, String> {
        let b = self.take(4)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }
    fn u64(&mut self) -> std::result::Result<u64, String> {
        let b = self.take(8)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(b);
        Ok(u64::from_le_bytes(a))
    }
    fn string(&mut self) -> std::result::Result<String, String> {
        let n = self.u32()? as usize;
        Ok(String::from_utf8_lossy(self.take(n)?).into_owned())
    }
}

impl<R: Read> McapReader<R> {
    pub(crate) fn new(source: R, count: Arc<AtomicU64>) -> Self {
        // The record-length limit applies to chunks (compressed and
        // decompressed sizes) only with prevalidation; without it a chunk
        // header claiming exabytes makes the reader allocate them (found by
        // fuzzing: tests/fixtures/fuzz-mcap-oom-huge-chunk.mcap).
        let options = LinearReaderOptions::default()
            .with_record_length_limit(super::MAX_RECORD_BYTES)
            .with_prevalidate_chunk_crcs(true);
        Self {
            source,
            reader: LinearReader::new_with_options(options),
            done: false,
            past_data_end: false,
            schemas: HashMap::new(),
            streams: Vec::new(),
            by_channel: HashMap::new(),
            count,
            index: 0,
        }
    }

    fn offset(&self) -> u64 {
        self.count.load(Ordering::Relaxed)
    }

    fn add_channel(&mut self, data: &[u8]) -> std::result::Result<(), String> {
        let mut f = Fields(data);
        let id = f.u16()?;
        let schema_id = f.u16()?;
        let topic = f.string()?;
        let message_encoding = f.string()?;
        if self.by_channel.contains_key(&id) {
            return Ok(()); // the summary repeats channels
        }
        let message_type = self.schemas.get(&schema_id).cloned().unwrap_or_default();
        let encoding = match message_encoding.as_str() {
            "cdr" => Encoding::Cdr,
            "ros1" => Encoding::Ros1,
            _ => Encoding::Unknown,
        };
        let kind = match encoding {
            Encoding::Unknown => StreamKind::Other,
            _ => ros_msgs::kind_of(&message_type),
        };
        let stream = self.streams.len();
        self.streams.push(StreamInfo {
            id: stream,
            topic,
            message_type,
            kind,
        });
        self.by_channel.insert(id, (stream, encoding));
        Ok(())
    }

    fn decode(&mut self, data: &[u8]) -> Result<Message> {
        let mut f = Fields(data);
        let header = (|| -> std::result::Result<(u16, u64), String> {
            let channel = f.u16()?;
            let _sequence = f.u32()?;
            let log_time = f.u64()?;
            let _publish_time = f.u64()?;
            Ok((channel, log_time))
        })();
        let (channel, log_time) = header.map_err(|m| self.malformed(m))?;
        let payload = f.0;
        let Some(&(stream, encoding)) = self.by_channel.get(&channel) else {
            return Err(self.malformed(format!(
                "message on channel {channel}, which was never declared"
            )));
        };
        let info = &self.streams[stream];
        let decoded: std::result::Result<_, WireError> = match encoding {
            Encoding::Cdr => CdrReader::new(payload)
                .and_then(|mut w| ros_msgs::decode(info.kind, &info.topic, &mut w, payload.len())),
            Encoding::Ros1 => ros_msgs::decode(
                info.kind,
                &info.topic,
                &mut Ros1Reader::new(payload),
                payload.len(),
            ),
            Encoding::Unknown => Ok((0, super::MessageData::Other(payload.len()))),
        };
        let (stamp, payload) = decoded.map_err(|e| {
            self.malformed(format!(
                "{} on {} does not decode: {e}",
                self.streams[stream].message_type, self.streams[stream].topic
            ))
        })?;
        let log_time = i64::try_from(log_time).unwrap_or(i64::MAX);
        let time_ns = if stamp > 0 { stamp } else { log_time };
        Ok(Message {
            stream,
            time_ns,
            logged_time_ns: None,
            data: payload,
        })
    }

    fn malformed(&self, message: String) -> LogError {
        LogError::Malformed {
            format: LogFormat::Mcap,
            location: format!("message {} (near byte {})", self.index, self.offset()),
            message,
        }
    }

    fn next_inner(&mut self) -> Result<Option<Message>> {
        while let Some(event) = self.reader.next_event() {
            let event = match event {
                Ok(e) => e,
                Err(mcap::McapError::UnexpectedEof) => {
                    return Err(LogError::Truncated {
                        format: LogFormat::Mcap,
                        offset: self.offset(),
                        message: "the file ends in the middle of a record".into(),
                    });
                }
                Err(mcap::McapError::Io(e)) => {
                    return Err(LogError::Io {
                        offset: self.offset(),
                        source: e,
                    });
                }
                Err(e) => return Err(self.malformed(e.to_string())),
            };
            match event {
                LinearReadEvent::ReadRequest(need) => {
                    let offset = self.offset();
                    let n = loop {
                        match self.source.read(self.reader.insert(need)) {
                            Ok(n) => break n,
                            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                            Err(e) => return Err(LogError::Io { offset, source: e }),
                        }
                    };
                    self.reader.notify_read(n);
                }
                LinearReadEvent::Record { opcode, data } => {
                    if self.past_data_end {
                        continue; // the summary repeats schemas and channels
                    }
                    match opcode {
                        op::SCHEMA => {
                            let mut f = Fields(data);
                            let parsed = (|| -> std::result::Result<(u16, String), String> {
                                let id = f.u16()?;
                                let name = f.string()?;
                                Ok((id, name))
                            })();
                            let (id, name) = parsed
                                .map_err(|m| self.malformed(format!("schema record: {m}")))?;
                            self.schemas.entry(id).or_insert(name);
                        }
                        op::CHANNEL => {
                            let data = data.to_vec();
                            self.add_channel(&data)
                                .map_err(|m| self.malformed(format!("channel record: {m}")))?;
                        }
                        op::MESSAGE => {
                            self.index += 1;
                            let data = data.to_vec();
                            return self.decode(&data).map(Some);
                        }
                        // (A data-end record inside a chunk is invalid; it ends reading too.)
                        op::DATA_END => self.past_data_end = true,
                        _ => {}
                    }
                }
            }
        }
        Ok(None)
    }
}

impl<R: Read + Send> LogReader for McapReader<R> {
    fn format(&self) -> LogFormat {
        LogFormat::Mcap
    }

    fn streams(&self) -> &[StreamInfo] {
        &self.streams
    }

    fn next_message(&mut self) -> Result<Option<Message>> {
        if self.done {
            return Ok(None);
        }
        // The `mcap` crate (0.26) can panic on a damaged chunk: its
        // uncompressed-chunk bookkeeping underflows when the records inside
        // outrun the chunk's stated size (found by fuzz/run.sh). A damaged
        // file is an error, whoever notices.
        let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| self.next_inner()))
            .unwrap_or_else(|_| {
                Err(self.malformed("a damaged record the mcap library could not read past".into()))
            });
        if !matches!(r, Ok(Some(_))) {
            self.done = true;
        }
        r
    }

    fn bytes_read(&self) -> u64 {
        self.offset()
    }
}
