//! What `mapwright info` reports: per-stream counts, rates and time span,
//! and the frames a transforms stream links.

use std::collections::BTreeSet;

use super::{LogFormat, LogReader, MessageData, Result, StreamKind};

/// The most frame pairs listed per transforms stream (a hostile log could
/// name millions).
const MAX_FRAME_PAIRS: usize = 32;

/// One stream's figures.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct StreamSummary {
    /// Topic (or CARMEN message name).
    pub topic: String,
    /// Message type as the log names it.
    pub message_type: String,
    /// What the engine makes of it.
    pub kind: StreamKind,
    /// Messages read.
    pub count: u64,
    /// First message time, seconds.
    pub start_s: f64,
    /// Last message time, seconds.
    pub end_s: f64,
    /// Mean rate, Hz: (count − 1) / (end − start), 0 when undefined.
    pub mean_rate_hz: f64,
    /// Fewest and most beams per scan (scan streams only).
    pub beams: Option<(usize, usize)>,
    /// Scans that carry an odometry pose (CARMEN).
    pub with_odom_pose: u64,
    /// For a transforms stream, the `parent → child` frames it links,
    /// sorted (the first 32 seen): where odometry on `/tf`
    /// and a sensor's mounting come from.
    pub frames: Vec<String>,
}

/// A whole log's figures.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct LogSummary {
    /// The detected format.
    pub format: LogFormat,
    /// Messages read, all streams.
    pub messages: u64,
    /// Earliest message time, seconds.
    pub start_s: f64,
    /// Latest message time, seconds.
    pub end_s: f64,
    /// `end_s − start_s`.
    pub duration_s: f64,
    /// Per stream, in order of first appearance.
    pub streams: Vec<StreamSummary>,
}

/// Reads a log to its end and summarises it.
pub fn summarize(reader: &mut dyn LogReader) -> Result<LogSummary> {
    struct Acc {
        count: u64,
        first: i64,
        last: i64,
        min_t: i64,
        max_t: i64,
        beams: Option<(usize, usize)>,
        with_odom: u64,
        frames: BTreeSet<String>,
    }
    let mut acc: Vec<Acc> = Vec::new();
    let mut messages = 0u64;
    while let Some(msg) = reader.next_message()? {
        messages += 1;
        while acc.len() <= msg.stream {
            acc.push(Acc {
                count: 0,
                first: 0,
                last: 0,
                min_t: i64::MAX,
                max_t: i64::MIN,
                beams: None,
                with_odom: 0,
                frames: BTreeSet::new(),
            });
        }
        let a = &mut acc[msg.stream];
        if a.count == 0 {
            a.first = msg.time_ns;
        }
        a.count += 1;
        a.last = msg.time_ns;
        a.min_t = a.min_t.min(msg.time_ns);
        a.max_t = a.max_t.max(msg.time_ns);
        if let MessageData::Scan(scan) = &msg.data {
            let n = scan.ranges.len();
            a.beams = Some(a.beams.map_or((n, n), |(lo, hi)| (lo.min(n), hi.max(n))));
            a.with_odom += u64::from(scan.odom_pose.is_some());
        }
        if let MessageData::Transforms { transforms, .. } = &msg.data {
            for t in transforms {
                if a.frames.len() >= MAX_FRAME_PAIRS {
                    break;
                }
                a.frames
                    .insert(format!("{} → {}", t.frame_id, t.child_frame_id));
            }
        }
    }
    let secs = |ns: i64| ns as f64 * 1e-9;
    let streams: Vec<StreamSummary> = reader
        .streams()
        .iter()
        .zip(&acc)
        .map(|(info, a)| {
            let span = secs(a.max_t) - secs(a.min_t);
            StreamSummary {
                topic: info.topic.clone(),
                message_type: info.message_type.clone(),
                kind: info.kind,
                count: a.count,
                start_s: secs(a.min_t),
                end_s: secs(a.max_t),
                mean_rate_hz: if a.count > 1 && span > 0.0 {
                    (a.count - 1) as f64 / span
                } else {
                    0.0
                },
                beams: a.beams,
                with_odom_pose: a.with_odom,
                frames: a.frames.iter().cloned().collect(),
            }
        })
        .collect();
    // The log's span is that of its sensor streams: CARMEN PARAM lines and
    // announced extrinsics carry no time of their own.
    let sensors: Vec<&StreamSummary> = streams
        .iter()
        .filter(|s| {
            matches!(
                s.kind,
                StreamKind::Scan | StreamKind::Imu | StreamKind::Odometry
            )
        })
        .collect();
    let timed: Vec<&StreamSummary> = if sensors.is_empty() {
        streams.iter().filter(|s| s.count > 0).collect()
    } else {
        sensors
    };
    let start_s = timed
        .iter()
        .map(|s| s.start_s)
        .fold(f64::INFINITY, f64::min);
    let end_s = timed
        .iter()
        .map(|s| s.end_s)
        .fold(f64::NEG_INFINITY, f64::max);
    let (start_s, end_s) = if timed.is_empty() {
        (0.0, 0.0)
    } else {
        (start_s, end_s)
    };
    Ok(LogSummary {
        format: reader.format(),
        messages,
        start_s,
        end_s,
        duration_s: end_s - start_s,
        streams,
    })
}
