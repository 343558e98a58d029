//! The live-ingest framing: how a robot streams sensor messages to
//! `GET /api/sessions/{id}/ingest`, one WebSocket binary message per frame,
//! and a [`LogReader`] over a sequence of such frames.
//!
//! # Framing, version 1 (all integers little-endian)
//!
//! | bytes | channel frame | message frame |
//! |---|---|---|
//! | 0 | version, 1 | version, 1 |
//! | 1 | kind, 0 | kind, 1 |
//! | 2–3 | channel id (u16) | channel id (u16) |
//! | then | topic: u16 length + UTF-8; message type: u16 length + UTF-8 (ROS 2 name, e.g. `sensor_msgs/msg/LaserScan`) | time: i64 ns; then the message as ROS 2 CDR (with its 4-byte encapsulation header) |
//!
//! A channel frame must come before the first message on that channel. The
//! message time is the header stamp when the message has one (as for logs).
//!
//! ```
//! use mapwright_engine::logs::ingest;
//! let ch = ingest::channel_frame(3, "/scan", "sensor_msgs/msg/LaserScan");
//! assert_eq!(&ch[..4], &[1, 0, 3, 0]);
//! ```

use std::collections::HashMap;

use super::{LogError, LogFormat, LogReader, Message, Result, StreamInfo, ros_msgs};

/// The framing version.
pub const VERSION: u8 = 1;

/// Largest frame accepted, bytes.
pub const MAX_FRAME_BYTES: usize = 16 << 20;

/// A channel-announcement frame.
pub fn channel_frame(id: u16, topic: &str, message_type: &str) -> Vec<u8> {
    let mut out = vec![VERSION, 0];
    out.extend_from_slice(&id.to_le_bytes());
    for s in [topic, message_type] {
        let b = &s.as_bytes()[..s.len().min(u16::MAX as usize)];
        out.extend_from_slice(&(b.len() as u16).to_le_bytes());
        out.extend_from_slice(b);
    }
    out
}

/// A message frame carrying a CDR payload.
pub fn message_frame(channel: u16, time_ns: i64, cdr: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(12 + cdr.len());
    out.extend_from_slice(&[VERSION, 1]);
    out.extend_from_slice(&channel.to_le_bytes());
    out.extend_from_slice(&time_ns.to_le_bytes());
    out.extend_from_slice(cdr);
    out
}

/// Reads messages from a sequence of frames (e.g. WebSocket messages).
pub struct IngestReader<I> {
    frames: I,
    streams: Vec<StreamInfo>,
    channels: HashMap<u16, usize>,
    bytes: u64,
    frame_index: u64,
}

impl<I> IngestReader<I> {
    /// A reader over `frames`; the iterator's errors end the log with an error.
    pub fn new(frames: I) -> Self {
        Self {
            frames,
            streams: Vec::new(),
            channels: HashMap::new(),
            bytes: 0,
            frame_index: 0,
        }
    }

    fn err(&self, message: impl Into<String>) -> LogError {
        LogError::Malformed {
            format: LogFormat::Ingest,
            location: format!("frame {}", self.frame_index),
            message: message.into(),
        }
    }
}

fn take<'a>(b: &mut &'a [u8], n: usize) -> Option<&'a [u8]> {
    if b.len() < n {
        return None;
    }
    let (head, rest) = b.split_at(n);
    *b = rest;
    Some(head)
}

fn string(b: &mut &[u8]) -> Option<String> {
    let n = u16::from_le_bytes(take(b, 2)?.try_into().ok()?) as usize;
    Some(String::from_utf8_lossy(take(b, n)?).into_owned())
}

impl<I: Iterator<Item = std::io::Result<Vec<u8>>> + Send> LogReader for IngestReader<I> {
    fn format(&self) -> LogFormat {
        LogFormat::Ingest
    }

    fn streams(&self) -> &[StreamInfo] {
        &self.streams
    }

    fn next_message(&mut self) -> Result<Option<Message>> {
        loop {
            let Some(frame) = self.frames.next() else {
                return Ok(None);
            };
            self.frame_index += 1;
            let frame = frame.map_err(|e| self.err(format!("stream broken off: {e}")))?;
            self.bytes += frame.len() as u64;
            if frame.len() > MAX_FRAME_BYTES {
                return Err(self.err(format!(
                    "{} bytes, over the {MAX_FRAME_BYTES}-byte limit",
                    frame.len()
                )));
            }
            let mut b = &frame[..];
            let head = take(&mut b, 4).ok_or_else(|| self.err("shorter than a frame header"))?;
            if head[0] != VERSION {
                return Err(self.err(format!("framing version {}, expected {VERSION}", head[0])));
            }
            let channel = u16::from_le_bytes([head[2], head[3]]);
            match head[1] {
                0 => {
                    let (Some(topic), Some(message_type)) = (string(&mut b), string(&mut b)) else {
                        return Err(self.err("truncated channel frame"));
                    };
                    // A repeated announcement (a bridge that restarts) is
                    // fine; a changed one would relabel the messages before
                    // it, and new streams without end would grow the reader.
                    if let Some(&known) = self.channels.get(&channel) {
                        let s = &self.streams[known];
                        if (&s.topic, &s.message_type) == (&topic, &message_type) {
                            continue;
                        }
                        return Err(self.err(format!(
                            "channel {channel} announced as {message_type} on {topic}, \
                             but it is {} on {}",
                            s.message_type, s.topic
                        )));
                    }
                    let id = self.streams.len();
                    self.streams.push(StreamInfo {
                        id,
                        kind: ros_msgs::kind_of(&message_type),
                        topic,
                        message_type,
                    });
                    self.channels.insert(channel, id);
                }
                1 => {
                    let Some(&stream) = self.channels.get(&channel) else {
                        return Err(self.err(format!("message on unannounced channel {channel}")));
                    };
                    let time =
                        take(&mut b, 8).ok_or_else(|| self.err("truncated message frame"))?;
                    let log_time = i64::from_le_bytes(time.try_into().unwrap_or([0; 8]));
                    let info = &self.streams[stream];
                    let (time_ns, data) = ros_msgs::decode_cdr(info.kind, &info.topic, b, log_time)
                        .map_err(|e| {
                            self.err(format!("{} on {}: {e}", info.message_type, info.topic))
                        })?;
                    return Ok(Some(Message {
                        stream,
                        time_ns,
                        logged_time_ns: None,
                        data,
                    }));
                }
                k => return Err(self.err(format!("unknown frame kind {k}"))),
            }
        }
    }

    fn bytes_read(&self) -> u64 {
        self.bytes
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::logs::MessageData;
    use crate::sensor::LaserScan;

    #[test]
    fn frames_round_trip_a_scan() {
        let scan = LaserScan {
            frame_id: "laser".into(),
            angle_min: -1.0,
            angle_max: 1.0,
            angle_increment: 0.5,
            range_max: 10.0,
            ranges: vec![1.0, 2.0, 3.0, 4.0, 5.0],
            ..Default::default()
        };
        let frames = vec![
            channel_frame(7, "/scan", ros_msgs::LASER_SCAN),
            message_frame(7, 42, &ros_msgs::encode_scan(1_000, &scan)),
        ];
        let mut r = IngestReader::new(frames.into_iter().map(Ok));
        let m = r.next_message().unwrap().unwrap();
        assert_eq!(m.time_ns, 1_000, "the header stamp wins");
        assert!(matches!(&m.data, MessageData::Scan(s) if s.ranges == scan.ranges));
        assert_eq!(r.streams()[0].topic, "/scan");
        assert!(r.next_message().unwrap().is_none());
    }

    #[test]
    fn a_channel_announced_again_the_same_way_is_one_stream() {
        let ch = channel_frame(7, "/scan", ros_msgs::LASER_SCAN);
        let mut r = IngestReader::new(vec![ch.clone(), ch.clone(), ch].into_iter().map(Ok));
        assert!(r.next_message().unwrap().is_none());
        assert_eq!(r.streams().len(), 1);
    }

    #[test]
    fn bad_frames_are_clear_errors() {
        let cases: Vec<(Vec<Vec<u8>>, &str)> = vec![
            (vec![vec![1, 1]], "shorter"),
            (vec![vec![2, 0, 0, 0]], "version 2"),
            (
                vec![message_frame(1, 0, &[0, 1, 0, 0])],
                "unannounced channel 1",
            ),
            (vec![vec![1, 0, 0, 0, 5, 0, b'a']], "truncated channel"),
            (
                vec![
                    channel_frame(0, "/s", ros_msgs::LASER_SCAN),
                    message_frame(0, 0, &[0, 1, 0, 0, 1]),
                ],
                "LaserScan",
            ),
            (vec![vec![1, 9, 0, 0]], "kind 9"),
            (
                vec![
                    channel_frame(4, "/scan", ros_msgs::LASER_SCAN),
                    channel_frame(4, "/odom", ros_msgs::ODOMETRY),
                ],
                "channel 4 announced as nav_msgs/msg/Odometry on /odom, but it is sensor_msgs/msg/LaserScan on /scan",
            ),
        ];
        for (frames, expected) in cases {
            let mut r = IngestReader::new(frames.into_iter().map(Ok));
            let e = loop {
                match r.next_message() {
                    Ok(Some(_)) => {}
                    Ok(None) => panic!("no error for {expected}"),
                    Err(e) => break e.to_string(),
                }
            };
            assert!(e.contains(expected), "{e}");
        }
    }
}
