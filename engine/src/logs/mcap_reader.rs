//! ROS 2 bags in MCAP storage, read as a stream with the `mcap` crate's
//! linear message reader. CDR messages are decoded; `ros1`-encoded MCAP
//! (as some converters write) is decoded with the ROS 1 wire format.

use std::collections::HashMap;
use std::io::Read;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use mcap::sans_io::LinearReaderOptions;

use super::wire::{CdrReader, Ros1Reader, WireError};
use super::{LogError, LogFormat, LogReader, Message, Result, StreamInfo, StreamKind, ros_msgs};

pub(crate) struct McapReader<R: Read> {
    messages: mcap::io::MessageReader<R>,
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
            messages: mcap::io::MessageReader::new_with_options(source, options),
            streams: Vec::new(),
            by_channel: HashMap::new(),
            count,
            index: 0,
        }
    }

    fn offset(&self) -> u64 {
        self.count.load(Ordering::Relaxed)
    }

    fn stream_for(&mut self, channel: &mcap::Channel<'_>) -> (usize, Encoding) {
        if let Some(&s) = self.by_channel.get(&channel.id) {
            return s;
        }
        let message_type = channel
            .schema
            .as_ref()
            .map(|s| s.name.clone())
            .unwrap_or_default();
        let encoding = match channel.message_encoding.as_str() {
            "cdr" => Encoding::Cdr,
            "ros1" => Encoding::Ros1,
            _ => Encoding::Unknown,
        };
        let kind = match encoding {
            Encoding::Unknown => StreamKind::Other,
            _ => ros_msgs::kind_of(&message_type),
        };
        let id = self.streams.len();
        self.streams.push(StreamInfo {
            id,
            topic: channel.topic.clone(),
            message_type,
            kind,
        });
        self.by_channel.insert(channel.id, (id, encoding));
        (id, encoding)
    }

    fn malformed(&self, message: String) -> LogError {
        LogError::Malformed {
            format: LogFormat::Mcap,
            location: format!("message {} (near byte {})", self.index, self.offset()),
            message,
        }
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
        let msg = match self.messages.next() {
            None => return Ok(None),
            Some(Ok(m)) => m,
            Some(Err(mcap::McapError::UnexpectedEof)) => {
                return Err(LogError::Truncated {
                    format: LogFormat::Mcap,
                    offset: self.offset(),
                    message: "the file ends in the middle of a record".into(),
                });
            }
            Some(Err(mcap::McapError::Io(e))) => {
                return Err(LogError::Io {
                    offset: self.offset(),
                    source: e,
                });
            }
            Some(Err(e)) => return Err(self.malformed(e.to_string())),
        };
        self.index += 1;
        let (stream, encoding) = self.stream_for(&msg.channel);
        let info = &self.streams[stream];
        let data = &msg.data[..];
        let decoded: std::result::Result<_, WireError> = match encoding {
            Encoding::Cdr => CdrReader::new(data)
                .and_then(|mut w| ros_msgs::decode(info.kind, &info.topic, &mut w, data.len())),
            Encoding::Ros1 => ros_msgs::decode(
                info.kind,
                &info.topic,
                &mut Ros1Reader::new(data),
                data.len(),
            ),
            Encoding::Unknown => Ok((0, super::MessageData::Other(data.len()))),
        };
        let (stamp, payload) = decoded.map_err(|e| {
            self.malformed(format!(
                "{} on {} does not decode: {e}",
                self.streams[stream].message_type, self.streams[stream].topic
            ))
        })?;
        let log_time = i64::try_from(msg.log_time).unwrap_or(i64::MAX);
        let time_ns = if stamp > 0 { stamp } else { log_time };
        Ok(Some(Message {
            stream,
            time_ns,
            data: payload,
        }))
    }

    fn bytes_read(&self) -> u64 {
        self.offset()
    }
}
