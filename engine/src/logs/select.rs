//! Stream selection and time ordering: what the SLAM pipeline reads.
//!
//! A log may hold several scan, IMU or odometry streams; by default the first
//! stream of each kind is used (or the one named by `--scan-topic`,
//! `--imu-topic`, `--odom-topic`), and each one left out that way is
//! reported once ([`PassedOver`]), so a second laser is never dropped
//! unsaid. Transforms always pass. Messages are put in
//! time order within a window; anything older than what was already emitted
//! is dropped and counted, never a panic.

use std::cmp::Reverse;
use std::collections::{BinaryHeap, HashMap, HashSet};
use std::fmt;

use super::{LogError, LogReader, Message, Result, StreamInfo, StreamKind};

/// Which streams to use, how far to reorder, and where odometry may come
/// from besides an odometry topic.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SelectOptions {
    /// Scan topic to use; default the first scan stream.
    pub scan_topic: Option<String>,
    /// IMU topic to use; default the first IMU stream.
    pub imu_topic: Option<String>,
    /// Odometry topic to use; default the first odometry stream.
    pub odom_topic: Option<String>,
    /// GNSS fix topic to use; default the first `NavSatFix` stream.
    pub gps_topic: Option<String>,
    /// Messages are reordered by time within this window, seconds.
    pub reorder_window_s: f64,
    /// Where the log has no odometry topic, take the wheel odometry from
    /// `/tf`: the transforms from `odom_frame` to `base_frame`.
    pub tf_odometry: bool,
    /// The odometry frame of `/tf` odometry.
    pub odom_frame: String,
    /// The robot's frame under `odom_frame`; default the first child of it
    /// seen. Sensor mountings are composed up to it.
    pub base_frame: Option<String>,
}

impl Default for SelectOptions {
    fn default() -> Self {
        Self {
            scan_topic: None,
            imu_topic: None,
            odom_topic: None,
            gps_topic: None,
            reorder_window_s: 0.5,
            tf_odometry: true,
            odom_frame: "odom".into(),
            base_frame: None,
        }
    }
}

/// What selection did, for warnings and summaries.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize)]
pub struct SelectStats {
    /// Messages passed on.
    pub emitted: u64,
    /// Messages of streams not selected (other topics, unknown types).
    pub skipped: u64,
    /// Messages that arrived out of time order but within the window.
    pub reordered: u64,
    /// Messages older than the window allows, dropped.
    pub dropped_late: u64,
}

/// A stream left out because another of its kind came first and none
/// was named; its `Display` is the warning to give.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PassedOver {
    /// The kind both streams are.
    pub kind: StreamKind,
    /// The stream left out.
    pub topic: String,
    /// The stream used.
    pub chosen: String,
}

impl fmt::Display for PassedOver {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let (what, key) = match self.kind {
            StreamKind::Scan => ("scan", "scan_topic"),
            StreamKind::Imu => ("IMU", "imu_topic"),
            StreamKind::Odometry => ("odometry", "odom_topic"),
            StreamKind::NavSatFix => ("GNSS", "gps_topic"),
            StreamKind::Transforms | StreamKind::Other => ("other", "?"),
        };
        write!(
            f,
            "the log has more than one {what} stream: '{}' is used, '{}' is not \
             (set `{key}` under [input] in the config to choose)",
            self.chosen, self.topic,
        )
    }
}

#[derive(Debug)]
struct Pending {
    time_ns: i64,
    seq: u64,
    msg: Message,
}

impl PartialEq for Pending {
    fn eq(&self, other: &Self) -> bool {
        (self.time_ns, self.seq) == (other.time_ns, other.seq)
    }
}
impl Eq for Pending {}
impl PartialOrd for Pending {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Pending {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        (self.time_ns, self.seq).cmp(&(other.time_ns, other.seq))
    }
}

/// The selected, time-ordered messages of a log.
pub struct Selection<'a> {
    reader: Box<dyn LogReader + 'a>,
    options: SelectOptions,
    chosen: HashMap<StreamKind, usize>,
    heap: BinaryHeap<Reverse<Pending>>,
    newest_ns: i64,
    last_emitted_ns: i64,
    seq: u64,
    at_end: bool,
    stats: SelectStats,
    /// Streams left out for another of their kind, not yet taken.
    passed_over: Vec<PassedOver>,
    /// Streams reported in `passed_over` so far.
    reported: HashSet<usize>,
    /// Pass every stream of a known kind ([`Selection::every_stream`]).
    every_stream: bool,
}

impl<'a> Selection<'a> {
    /// Wraps a reader.
    pub fn new(reader: Box<dyn LogReader + 'a>, options: SelectOptions) -> Self {
        Self {
            reader,
            options,
            chosen: HashMap::new(),
            heap: BinaryHeap::new(),
            newest_ns: i64::MIN,
            last_emitted_ns: i64::MIN,
            seq: 0,
            at_end: false,
            stats: SelectStats::default(),
            passed_over: Vec::new(),
            reported: HashSet::new(),
            every_stream: false,
        }
    }

    /// Every stream of a known kind, in time order, none left out: for
    /// forwarding a log (`mapwright stream`), where the receiving run
    /// chooses.
    pub fn every_stream(reader: Box<dyn LogReader + 'a>) -> Self {
        Self {
            every_stream: true,
            ..Self::new(reader, SelectOptions::default())
        }
    }

    /// The streams left out for another of their kind since the last call,
    /// each reported once per run.
    pub fn take_passed_over(&mut self) -> Vec<PassedOver> {
        std::mem::take(&mut self.passed_over)
    }

    /// The underlying reader (format, streams, bytes read).
    pub fn reader(&self) -> &dyn LogReader {
        self.reader.as_ref()
    }

    /// What selection did so far.
    pub fn stats(&self) -> &SelectStats {
        &self.stats
    }

    /// The stream chosen for a kind, once one has been seen.
    pub fn chosen(&self, kind: StreamKind) -> Option<&StreamInfo> {
        self.chosen.get(&kind).map(|&id| &self.reader.streams()[id])
    }

    fn wanted(&mut self, stream: usize) -> bool {
        let info = &self.reader.streams()[stream];
        if self.every_stream {
            return info.kind != StreamKind::Other;
        }
        let requested = match info.kind {
            StreamKind::Transforms => return true,
            StreamKind::Other => return false,
            StreamKind::Scan => &self.options.scan_topic,
            StreamKind::Imu => &self.options.imu_topic,
            StreamKind::Odometry => &self.options.odom_topic,
            StreamKind::NavSatFix => &self.options.gps_topic,
        };
        match requested {
            Some(topic) => {
                let hit = &info.topic == topic;
                if hit {
                    self.chosen.insert(info.kind, stream);
                }
                hit
            }
            None => {
                let chosen = *self.chosen.entry(info.kind).or_insert(stream);
                if chosen != stream && self.reported.insert(stream) {
                    self.passed_over.push(PassedOver {
                        kind: info.kind,
                        topic: info.topic.clone(),
                        chosen: self.reader.streams()[chosen].topic.clone(),
                    });
                }
                chosen == stream
            }
        }
    }

    fn window_ns(&self) -> i64 {
        (self.options.reorder_window_s.clamp(0.0, 3600.0) * 1e9) as i64
    }

    /// The next selected message in time order; `Ok(None)` at the end.
    pub fn next_message(&mut self) -> Result<Option<Message>> {
        loop {
            if let Some(Reverse(top)) = self.heap.peek() {
                let ripe =
                    self.at_end || top.time_ns <= self.newest_ns.saturating_sub(self.window_ns());
                if ripe {
                    let Some(Reverse(p)) = self.heap.pop() else {
                        unreachable!()
                    };
                    self.last_emitted_ns = p.time_ns;
                    self.stats.emitted += 1;
                    return Ok(Some(p.msg));
                }
            }
            if self.at_end {
                self.check_requested()?;
                return Ok(None);
            }
            match self.reader.next_message()? {
                None => self.at_end = true,
                Some(msg) => {
                    if !self.wanted(msg.stream) {
                        self.stats.skipped += 1;
                        continue;
                    }
                    if msg.time_ns < self.last_emitted_ns {
                        self.stats.dropped_late += 1;
                        continue;
                    }
                    if msg.time_ns < self.newest_ns {
                        self.stats.reordered += 1;
                    }
                    self.newest_ns = self.newest_ns.max(msg.time_ns);
                    self.seq += 1;
                    self.heap.push(Reverse(Pending {
                        time_ns: msg.time_ns,
                        seq: self.seq,
                        msg,
                    }));
                }
            }
        }
    }

    /// At the end: a requested topic that never appeared is an error.
    fn check_requested(&self) -> Result<()> {
        let streams = self.reader.streams();
        for (kind, topic) in [
            (StreamKind::Scan, &self.options.scan_topic),
            (StreamKind::Imu, &self.options.imu_topic),
            (StreamKind::Odometry, &self.options.odom_topic),
            (StreamKind::NavSatFix, &self.options.gps_topic),
        ] {
            if let Some(topic) = topic {
                if !self.chosen.contains_key(&kind) {
                    let names: Vec<&str> = streams.iter().map(|s| s.topic.as_str()).collect();
                    return Err(LogError::Malformed {
                        format: self.reader.format(),
                        location: "streams".into(),
                        message: format!(
                            "no {kind:?} stream on topic '{topic}' (the log has: {})",
                            names.join(", ")
                        ),
                    });
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::logs::{self, MessageData};

    fn odom_line(t: f64) -> String {
        format!("ODOM 0 0 0 0 0 0 {t} host 0\n")
    }

    #[test]
    fn reorders_within_the_window_and_drops_older() {
        let times = [1.0, 1.2, 1.1, 3.0, 0.5, 3.1];
        let log: String = times.iter().map(|&t| odom_line(t)).collect();
        let mut sel = Selection::new(
            logs::open(log.as_bytes()).unwrap(),
            SelectOptions::default(),
        );
        let mut out = Vec::new();
        while let Some(m) = sel.next_message().unwrap() {
            out.push(m.time_ns);
        }
        assert_eq!(
            out,
            vec![
                1_000_000_000,
                1_100_000_000,
                1_200_000_000,
                3_000_000_000,
                3_100_000_000
            ]
        );
        assert_eq!(sel.stats().dropped_late, 1);
        assert_eq!(sel.stats().reordered, 1);
    }

    #[test]
    fn first_stream_of_a_kind_wins_unless_named() {
        let log =
            "ODOM 0 0 0 0 0 0 1 h 0\nFLASER 1 1 0 0 0 0 0 0 2 h 0\nRLASER 1 1 0 0 0 0 0 0 3 h 0\n";
        let mut sel = Selection::new(
            logs::open(log.as_bytes()).unwrap(),
            SelectOptions::default(),
        );
        let mut scans = 0;
        while let Some(m) = sel.next_message().unwrap() {
            scans += matches!(m.data, MessageData::Scan(_)) as u32;
        }
        assert_eq!((scans, sel.stats().skipped), (1, 1));
        assert_eq!(sel.chosen(StreamKind::Scan).unwrap().topic, "FLASER");
        let passed = sel.take_passed_over();
        assert_eq!(
            passed,
            [PassedOver {
                kind: StreamKind::Scan,
                topic: "RLASER".into(),
                chosen: "FLASER".into(),
            }]
        );
        let warning = passed[0].to_string();
        assert!(
            warning.contains("'FLASER' is used, 'RLASER' is not")
                && warning.contains("`scan_topic` under [input]"),
            "{warning}"
        );
        assert!(sel.take_passed_over().is_empty(), "taken once");

        let opts = SelectOptions {
            scan_topic: Some("RLASER".into()),
            ..Default::default()
        };
        let mut sel = Selection::new(logs::open(log.as_bytes()).unwrap(), opts);
        while sel.next_message().unwrap().is_some() {}
        assert_eq!(sel.chosen(StreamKind::Scan).unwrap().topic, "RLASER");
        // A named stream leaves the others out as asked: nothing to report.
        assert!(sel.take_passed_over().is_empty());

        let opts = SelectOptions {
            scan_topic: Some("/nope".into()),
            ..Default::default()
        };
        let mut sel = Selection::new(logs::open(log.as_bytes()).unwrap(), opts);
        let err = loop {
            match sel.next_message() {
                Ok(Some(_)) => continue,
                Ok(None) => panic!("expected an error"),
                Err(e) => break e.to_string(),
            }
        };
        assert!(err.contains("/nope") && err.contains("FLASER"), "{err}");
    }

    #[test]
    fn a_stream_left_out_is_reported_once_however_many_messages_it_has() {
        let line = |kind: &str, t: f64| format!("{kind} 1 1 0 0 0 0 0 0 {t} h 0\n");
        let log: String = (0..20)
            .flat_map(|i| {
                let t = f64::from(i) * 0.1;
                [line("FLASER", t), line("RLASER", t + 0.05)]
            })
            .collect();
        let mut sel = Selection::new(
            logs::open(log.as_bytes()).unwrap(),
            SelectOptions::default(),
        );
        let mut passed = Vec::new();
        while sel.next_message().unwrap().is_some() {
            passed.extend(sel.take_passed_over());
        }
        passed.extend(sel.take_passed_over());
        assert_eq!(sel.stats().skipped, 20);
        assert_eq!(passed.len(), 1, "{passed:?}");
        assert_eq!(passed[0].topic, "RLASER");
        // Forwarded, both lasers go, and nothing is reported.
        let mut sel = Selection::every_stream(logs::open(log.as_bytes()).unwrap());
        let mut scans = 0;
        while let Some(m) = sel.next_message().unwrap() {
            scans += matches!(m.data, MessageData::Scan(_)) as u32;
        }
        assert_eq!((scans, sel.stats().skipped), (40, 0));
        assert!(sel.take_passed_over().is_empty());
    }
}
