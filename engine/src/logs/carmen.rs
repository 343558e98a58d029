//! CARMEN text logs (the Freiburg / Radish benchmark format), one message per
//! line: `FLASER`, `RLASER`, `ROBOTLASER1`, `ODOM`, `PARAM`; other message
//! names are counted as streams of their own and not decoded.
//!
//! Time is the `ipc_timestamp` (third field from the end), parsed exactly
//! from its decimal text so it matches `.relations` files to the digit;
//! stamps that lost their leading zeros are repaired, the printed one kept
//! as the message's key ([`super::carmen_stamps`]).
//! Scans carry the odometry pose of their line in [`LaserScan::odom_pose`].
//! The front-laser offset (`PARAM robot_frontlaser_offset`, or the laser and
//! robot poses of `ROBOTLASER1`) becomes a static `base_link → laser`
//! transform on the derived `tf_static` stream.

use std::collections::HashMap;
use std::io::{BufRead, Read};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use super::carmen_stamps::{Stamp, StampRepair};
use super::{LogError, LogFormat, LogReader, Message, MessageData, Result, StreamInfo, StreamKind};
use crate::sensor::{LaserScan, Odometry, Pose2, Quaternion, Transform, Vector3};

/// Longest line accepted (a 10 000-beam scan is ~80 kB).
const MAX_LINE_BYTES: u64 = 4 << 20;

/// Range reported for FLASER lines when the log's PARAMs give none: the
/// SICK LMS no-return value seen in the Freiburg logs (81.91 m).
const DEFAULT_FLASER_RANGE_MAX: f32 = 81.91;

const KNOWN: &[&str] = &[
    "PARAM",
    "SYNC",
    "ODOM",
    "FLASER",
    "RLASER",
    "LASER3",
    "LASER4",
    "ROBOTLASER0",
    "ROBOTLASER1",
    "ROBOTLASER2",
    "RAWLASER1",
    "RAWLASER2",
    "RAWLASER3",
    "RAWLASER4",
    "TRUEPOS",
    "NEFF",
    "GPSNMEA",
    "NMEA-GGA",
    "NMEAGGA",
    "NMEARMC",
    "REMISSIONFLASER",
    "ODOM_ACK",
];

/// Whether a log's first bytes look like a CARMEN text log.
pub(crate) fn looks_like_carmen(head: &[u8]) -> bool {
    let text = match std::str::from_utf8(head) {
        Ok(t) => t,
        // The head may cut a multi-byte character; CARMEN logs are ASCII.
        Err(e) if e.valid_up_to() + 4 > head.len() => {
            std::str::from_utf8(&head[..e.valid_up_to()]).unwrap_or_default()
        }
        Err(_) => return false,
    };
    let mut saw_comment = false;
    for line in text.lines() {
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        if line.starts_with('#') {
            saw_comment = true;
            continue;
        }
        let first = line.split_ascii_whitespace().next().unwrap_or_default();
        return KNOWN.contains(&first);
    }
    saw_comment
}

pub(crate) struct CarmenReader<R> {
    source: R,
    line_no: u64,
    streams: Vec<StreamInfo>,
    by_name: HashMap<String, usize>,
    count: Arc<AtomicU64>,
    line: Vec<u8>,
    /// Laser parameters from PARAM lines.
    fov_deg: Option<f64>,
    resolution_deg: Option<f64>,
    range_max: Option<f32>,
    /// The last laser offset announced, so it is announced again only when it changes.
    laser_offset: Option<Pose2>,
    /// A `tf_static` announcement, passed on before the message that caused it.
    queued: Option<Message>,
    /// Time of the last timed message, for PARAM lines that carry none.
    last_time_ns: i64,
    /// What the time of the line just parsed is.
    stamp: Stamp,
    stamps: StampRepair,
    /// A parse error, returned once the messages before it are passed on.
    failed: Option<LogError>,
}

impl<R: BufRead + Send> CarmenReader<R> {
    pub(crate) fn new(source: R, count: Arc<AtomicU64>) -> Self {
        Self {
            source,
            line_no: 0,
            streams: Vec::new(),
            by_name: HashMap::new(),
            count,
            line: Vec::new(),
            fov_deg: None,
            resolution_deg: None,
            range_max: None,
            laser_offset: None,
            queued: None,
            last_time_ns: 0,
            stamp: Stamp::Other,
            stamps: StampRepair::default(),
            failed: None,
        }
    }

    fn err(&self, message: impl Into<String>) -> LogError {
        LogError::Malformed {
            format: LogFormat::Carmen,
            location: format!("line {}", self.line_no),
            message: message.into(),
        }
    }

    fn stream(&mut self, name: &str, kind: StreamKind) -> usize {
        if let Some(&id) = self.by_name.get(name) {
            return id;
        }
        let id = self.streams.len();
        let message_type = format!("carmen/{name}");
        self.streams.push(StreamInfo {
            id,
            topic: name.to_string(),
            message_type,
            kind,
        });
        self.by_name.insert(name.to_string(), id);
        id
    }

    /// Reads one line into `self.line`; false at end of input.
    fn read_line(&mut self) -> Result<bool> {
        self.line.clear();
        let offset = self.count.load(Ordering::Relaxed);
        let n = (&mut self.source)
            .take(MAX_LINE_BYTES)
            .read_until(b'\n', &mut self.line)
            .map_err(|e| LogError::Io { offset, source: e })?;
        if n == 0 {
            return Ok(false);
        }
        self.line_no += 1;
        if n as u64 == MAX_LINE_BYTES && self.line.last() != Some(&b'\n') {
            return Err(self.err(format!("line longer than {MAX_LINE_BYTES} bytes")));
        }
        Ok(true)
    }

    fn parse_line(&mut self) -> Result<Option<Message>> {
        let line = std::mem::take(&mut self.line);
        let result = self.parse_fields(&line);
        self.line = line;
        result
    }

    fn parse_fields(&mut self, line: &[u8]) -> Result<Option<Message>> {
        self.stamp = Stamp::Borrowed;
        let text = std::str::from_utf8(line).map_err(|_| self.err("not text (invalid UTF-8)"))?;
        let fields: Vec<&str> = text.split_ascii_whitespace().collect();
        let Some(&name) = fields.first() else {
            return Ok(None);
        };
        if name.starts_with('#') {
            return Ok(None);
        }
        if !name
            .bytes()
            .all(|b| b.is_ascii_uppercase() || b.is_ascii_digit() || b == b'_' || b == b'-')
        {
            return Err(self.err(format!("'{}' is not a CARMEN message name", truncate(name))));
        }
        if name == "PARAM" {
            return self.param(&fields, line.len());
        }
        if !matches!(name, "ODOM" | "FLASER" | "RLASER" | "ROBOTLASER1") {
            // Not decoded: counted with whatever time it carries (NEFF lines
            // of GMapping's corrected logs carry none).
            let own = fields
                .len()
                .checked_sub(3)
                .filter(|&i| i > 0)
                .and_then(|i| Some((parse_time_ns(fields[i])?, Stamp::of(fields[i]))));
            let time_ns = match own {
                Some((t, stamp)) => {
                    self.stamp = stamp;
                    t
                }
                None => self.last_time_ns,
            };
            let stream = self.stream(name, StreamKind::Other);
            return Ok(Some(Message {
                stream,
                time_ns,
                logged_time_ns: None,
                data: MessageData::Other(line.len()),
            }));
        }
        // Every message ends in `ipc_timestamp ipc_hostname logger_timestamp`.
        if fields.len() < 4 {
            return Err(self.err(format!("{name} has only {} fields", fields.len())));
        }
        let stamp = fields[fields.len() - 3];
        let time_ns =
            parse_time_ns(stamp).ok_or_else(|| self.err(format!("bad ipc_timestamp '{stamp}'")))?;
        self.stamp = Stamp::of(stamp);
        let body = &fields[1..fields.len() - 3];
        let (stream, data) = match name {
            "ODOM" => (self.stream(name, StreamKind::Odometry), self.odom(body)?),
            "FLASER" | "RLASER" => (
                self.stream(name, StreamKind::Scan),
                self.flaser(name, body)?,
            ),
            "ROBOTLASER1" => {
                let (scan, offset) = self.robotlaser(body)?;
                self.announce_offset(offset, time_ns);
                (self.stream(name, StreamKind::Scan), scan)
            }
            _ => (
                self.stream(name, StreamKind::Other),
                MessageData::Other(line.len()),
            ),
        };
        self.last_time_ns = time_ns;
        Ok(Some(Message {
            stream,
            time_ns,
            logged_time_ns: None,
            data,
        }))
    }

    fn numbers(&self, what: &str, fields: &[&str]) -> Result<Vec<f64>> {
        fields
            .iter()
            .enumerate()
            .map(|(i, f)| {
                f.parse::<f64>().map_err(|_| {
                    self.err(format!(
                        "{what}: field {} is '{}', not a number",
                        i + 2,
                        truncate(f)
                    ))
                })
            })
            .collect()
    }

    fn odom(&self, body: &[&str]) -> Result<MessageData> {
        if body.len() != 6 {
            return Err(self.err(format!(
                "ODOM needs 6 values (x y theta tv rv accel), has {}",
                body.len()
            )));
        }
        let v = self.numbers("ODOM", body)?;
        Ok(MessageData::Odometry(Odometry {
            frame_id: "odom".into(),
            child_frame_id: "base_link".into(),
            position: Vector3 {
                x: v[0],
                y: v[1],
                z: 0.0,
            },
            orientation: Quaternion::from_yaw(v[2]),
            linear_velocity: Vector3 {
                x: v[3],
                y: 0.0,
                z: 0.0,
            },
            angular_velocity: Vector3 {
                x: 0.0,
                y: 0.0,
                z: v[4],
            },
            ..Default::default()
        }))
    }

    fn flaser(&self, name: &str, body: &[&str]) -> Result<MessageData> {
        let n = self.count_field(name, body.first().copied())?;
        if body.len() != n + 7 {
            return Err(self.err(format!(
                "{name} with {n} readings needs {} values, has {}",
                n + 7,
                body.len()
            )));
        }
        let v = self.numbers(name, &body[1..])?;
        let ranges: Vec<f32> = v[..n].iter().map(|&r| r as f32).collect();
        let odom = Pose2 {
            x: v[n + 3],
            y: v[n + 4],
            theta: v[n + 5],
        };
        // FLASER gives no field of view: 180° from −90° unless PARAMs say
        // otherwise; n+1 samples span it for odd counts (181, 361), n for even.
        let fov = self.fov_deg.map_or(std::f64::consts::PI, f64::to_radians);
        let increment = match self.resolution_deg {
            Some(r) => r.to_radians(),
            None if n > 1 && n % 2 == 1 => fov / (n - 1) as f64,
            None => fov / n.max(1) as f64,
        };
        let angle_min = -fov / 2.0
            + if name == "RLASER" {
                std::f64::consts::PI
            } else {
                0.0
            };
        Ok(MessageData::Scan(LaserScan {
            frame_id: if name == "RLASER" {
                "rear_laser"
            } else {
                "laser"
            }
            .into(),
            angle_min: angle_min as f32,
            angle_max: (angle_min + increment * (n.max(1) - 1) as f64) as f32,
            angle_increment: increment as f32,
            range_min: 0.0,
            range_max: self.range_max.unwrap_or(DEFAULT_FLASER_RANGE_MAX),
            ranges,
            odom_pose: Some(odom),
            ..Default::default()
        }))
    }

    /// `ROBOTLASER1 type start_angle fov resolution max_range accuracy
    /// remission_mode n r1..rn num_remissions [remissions] laser_x laser_y
    /// laser_theta robot_x robot_y robot_theta tv rv forward_safety
    /// side_safety turn_axis`.
    fn robotlaser(&self, body: &[&str]) -> Result<(MessageData, Pose2)> {
        const NAME: &str = "ROBOTLASER1";
        if body.len() < 8 {
            return Err(self.err(format!("{NAME} has only {} values", body.len())));
        }
        let head = self.numbers(NAME, &body[..7])?;
        let n = self.count_field(NAME, Some(body[7]))?;
        let after_ranges = 8 + n;
        let n_rem = self.count_field(NAME, body.get(after_ranges).copied())?;
        let expected = after_ranges + 1 + n_rem + 11;
        if body.len() != expected {
            return Err(self.err(format!(
                "{NAME} with {n} readings and {n_rem} remissions needs {expected} values, has {}",
                body.len()
            )));
        }
        let ranges = self.numbers(NAME, &body[8..after_ranges])?;
        let intensities = self.numbers(NAME, &body[after_ranges + 1..after_ranges + 1 + n_rem])?;
        let tail = self.numbers(NAME, &body[after_ranges + 1 + n_rem..])?;
        let laser = Pose2 {
            x: tail[0],
            y: tail[1],
            theta: tail[2],
        };
        let robot = Pose2 {
            x: tail[3],
            y: tail[4],
            theta: tail[5],
        };
        let (start, resolution) = (head[1], head[3]);
        let scan = LaserScan {
            frame_id: "laser".into(),
            angle_min: start as f32,
            angle_max: (start + resolution * (n.max(1) - 1) as f64) as f32,
            angle_increment: resolution as f32,
            range_min: 0.0,
            range_max: head[4] as f32,
            ranges: ranges.iter().map(|&r| r as f32).collect(),
            intensities: if n_rem == n {
                intensities.iter().map(|&r| r as f32).collect()
            } else {
                vec![]
            },
            odom_pose: Some(robot),
            ..Default::default()
        };
        Ok((MessageData::Scan(scan), relative(robot, laser)))
    }

    fn count_field(&self, name: &str, field: Option<&str>) -> Result<usize> {
        let f = field.ok_or_else(|| self.err(format!("{name} is missing its reading count")))?;
        f.parse::<usize>().map_err(|_| {
            self.err(format!(
                "{name}: reading count '{}' is not a count",
                truncate(f)
            ))
        })
    }

    /// `PARAM name value [ipc_timestamp] hostname logger_timestamp`: the
    /// Freiburg logs omit the ipc_timestamp; such a PARAM takes the time of
    /// the message before it.
    fn param(&mut self, fields: &[&str], size: usize) -> Result<Option<Message>> {
        let [_, name, value, ..] = fields else {
            return Err(self.err("PARAM needs a name and a value"));
        };
        let time_ns = match fields.len() {
            6.. => {
                self.stamp = Stamp::of(fields[3]);
                parse_time_ns(fields[3]).ok_or_else(|| {
                    self.err(format!("bad PARAM ipc_timestamp '{}'", truncate(fields[3])))
                })?
            }
            _ => self.last_time_ns,
        };
        let number = || value.parse::<f64>().ok().filter(|v| v.is_finite());
        match *name {
            "robot_frontlaser_offset" => {
                let x =
                    number().ok_or_else(|| self.err("robot_frontlaser_offset is not a number"))?;
                self.announce_offset(
                    Pose2 {
                        x,
                        y: 0.0,
                        theta: 0.0,
                    },
                    time_ns,
                );
            }
            "laser_front_laser_fov" => self.fov_deg = number(),
            "laser_front_laser_resolution" => self.resolution_deg = number(),
            "robot_front_laser_max" | "laser_front_laser_max_range" => {
                self.range_max = number().map(|v| v as f32)
            }
            _ => {}
        }
        let stream = self.stream("PARAM", StreamKind::Other);
        Ok(Some(Message {
            stream,
            time_ns,
            logged_time_ns: None,
            data: MessageData::Other(size),
        }))
    }

    /// Queues a `tf_static` message when the laser offset changes.
    fn announce_offset(&mut self, offset: Pose2, time_ns: i64) {
        let same = self.laser_offset.is_some_and(|o| {
            (o.x - offset.x).abs() < 1e-9
                && (o.y - offset.y).abs() < 1e-9
                && (o.theta - offset.theta).abs() < 1e-9
        });
        if same {
            return;
        }
        self.laser_offset = Some(offset);
        let stream = self.stream("tf_static", StreamKind::Transforms);
        let transform = Transform {
            time_ns,
            frame_id: "base_link".into(),
            child_frame_id: "laser".into(),
            translation: Vector3 {
                x: offset.x,
                y: offset.y,
                z: 0.0,
            },
            rotation: Quaternion::from_yaw(offset.theta),
        };
        self.queued = Some(Message {
            stream,
            time_ns,
            logged_time_ns: None,
            data: MessageData::Transforms {
                is_static: true,
                transforms: vec![transform],
            },
        });
    }
}

/// `a⁻¹ · b` for planar poses.
fn relative(a: Pose2, b: Pose2) -> Pose2 {
    let (s, c) = a.theta.sin_cos();
    let (dx, dy) = (b.x - a.x, b.y - a.y);
    let dtheta = (b.theta - a.theta + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI)
        - std::f64::consts::PI;
    Pose2 {
        x: c * dx + s * dy,
        y: -s * dx + c * dy,
        theta: dtheta,
    }
}

/// Parses a decimal seconds string (`976052857.337530`) into exact
/// nanoseconds; `None` unless it is a plain finite decimal in range.
///
/// ```
/// # use mapwright_engine::logs::parse_time_ns;
/// assert_eq!(parse_time_ns("976052857.337530"), Some(976_052_857_337_530_000));
/// assert_eq!(parse_time_ns("-0.5"), Some(-500_000_000));
/// assert_eq!(parse_time_ns("1e9"), Some(1_000_000_000_000_000_000));
/// assert_eq!(parse_time_ns("abc"), None);
/// ```
pub fn parse_time_ns(s: &str) -> Option<i64> {
    let (neg, digits) = match s.strip_prefix('-') {
        Some(rest) => (true, rest),
        None => (false, s),
    };
    let (int, frac) = digits.split_once('.').unwrap_or((digits, ""));
    let plain = !int.is_empty()
        && int.bytes().all(|b| b.is_ascii_digit())
        && frac.bytes().all(|b| b.is_ascii_digit());
    if !plain {
        // Exponent notation (seen in subsampled logs): fall back to f64.
        let v: f64 = s.parse().ok()?;
        return (v.is_finite() && v.abs() < 9.2e9).then(|| (v * 1e9).round() as i64);
    }
    let secs: i64 = int.parse().ok()?;
    let mut nanos: i64 = 0;
    for (i, b) in frac.bytes().take(9).enumerate() {
        nanos += i64::from(b - b'0') * 10i64.pow(8 - i as u32);
    }
    let total = secs.checked_mul(1_000_000_000)?.checked_add(nanos)?;
    Some(if neg { -total } else { total })
}

fn truncate(s: &str) -> String {
    s.chars().take(24).collect()
}

impl<R: BufRead + Send> LogReader for CarmenReader<R> {
    fn format(&self) -> LogFormat {
        LogFormat::Carmen
    }

    fn streams(&self) -> &[StreamInfo] {
        &self.streams
    }

    fn next_message(&mut self) -> Result<Option<Message>> {
        loop {
            if let Some(m) = self.stamps.pop() {
                return Ok(Some(m));
            }
            if let Some(e) = self.failed.take() {
                return Err(e);
            }
            let parsed = match self.read_line() {
                Ok(true) => self.parse_line(),
                Ok(false) => {
                    self.stamps.finish();
                    return Ok(self.stamps.pop());
                }
                Err(e) => Err(e),
            };
            match parsed {
                Ok(Some(msg)) => {
                    if let Some(tf) = self.queued.take() {
                        self.stamps.push(tf, Stamp::Borrowed);
                    }
                    self.stamps.push(msg, self.stamp);
                }
                Ok(None) => {}
                // What was held back before the bad line goes first.
                Err(e) if self.stamps.holds() => {
                    self.stamps.finish();
                    self.failed = Some(e);
                }
                Err(e) => return Err(e),
            }
        }
    }

    fn bytes_read(&self) -> u64 {
        self.count.load(Ordering::Relaxed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::logs;
    use std::f64::consts::FRAC_PI_2;

    fn read_all(log: &str) -> Result<Vec<Message>> {
        logs::read_all(logs::open(log.as_bytes())?)
    }

    #[test]
    fn a_damaged_stamp_is_repaired_and_a_bad_line_comes_after_what_was_held() {
        // 858.404130 lost its leading zero (858.040413), which the next
        // stamp shows; 858.120000 could have too, and is held until the
        // next line, which is bad: it must not take the held one along.
        let odom = |t: &str| format!("ODOM 0 0 0 0 0 0 {t} host 0\n");
        let log = ["857.995012", "858.404130", "858.101002", "858.120000"]
            .map(odom)
            .concat()
            + "ODOM x\n";
        let mut r = logs::open(log.as_bytes()).unwrap();
        let mut stamps = Vec::new();
        let error = loop {
            match r.next_message() {
                Ok(Some(m)) => stamps.push((m.time_ns, m.logged_time_ns)),
                Ok(None) => panic!("the bad line was not reported"),
                Err(e) => break e,
            }
        };
        assert_eq!(
            stamps,
            [
                (857_995_012_000, None),
                (858_040_413_000, Some(858_404_130_000)),
                (858_101_002_000, None),
                (858_120_000_000, None),
            ]
        );
        assert!(error.to_string().contains("line 5"), "{error}");
    }

    #[test]
    fn flaser_beam_angles_follow_the_convention() {
        let log = format!(
            "PARAM robot_frontlaser_offset 0.1 nohost 0\nFLASER 181 {} 1 2 0.5 1 2 0.5 12.5 host 0\n",
            vec!["1.0"; 181].join(" ")
        );
        let msgs = read_all(&log).unwrap();
        assert!(
            matches!(&msgs[0].data, MessageData::Transforms { is_static: true, transforms } if transforms[0].translation.x == 0.1)
        );
        let MessageData::Scan(scan) = &msgs[2].data else {
            panic!("{msgs:?}")
        };
        assert_eq!(scan.ranges.len(), 181);
        assert!((scan.angle_min as f64 + FRAC_PI_2).abs() < 1e-6);
        assert!((scan.angle_max as f64 - FRAC_PI_2).abs() < 1e-5);
        assert_eq!(
            scan.odom_pose,
            Some(Pose2 {
                x: 1.0,
                y: 2.0,
                theta: 0.5
            })
        );
        assert_eq!(msgs[2].time_ns, 12_500_000_000);
    }

    #[test]
    fn robotlaser_gives_ranges_remissions_and_offset() {
        let log = "ROBOTLASER1 0 -1.5 3.0 1.0 30 0.01 0 4 1 2 3 4 4 9 9 9 9 \
                   0.22 0 0 0 0 0 0.1 0 1 1 1 7.25 host 0\n";
        let msgs = read_all(log).unwrap();
        let MessageData::Transforms { transforms, .. } = &msgs[0].data else {
            panic!()
        };
        assert!((transforms[0].translation.x - 0.22).abs() < 1e-12);
        let MessageData::Scan(scan) = &msgs[1].data else {
            panic!()
        };
        assert_eq!(scan.ranges, vec![1.0, 2.0, 3.0, 4.0]);
        assert_eq!(scan.intensities.len(), 4);
        assert_eq!(scan.range_max, 30.0);
    }

    #[test]
    fn bad_lines_name_their_line() {
        for (log, needle) in [
            ("ODOM 1 2 3 host 0\n", "line 1"),
            (
                "PARAM a b 0 h 0\nFLASER 1000000000 1 2 3 host 0\n",
                "line 2: FLASER with 1000000000",
            ),
            ("ODOM 1 2 x 0 0 0 5 host 0\n", "not a number"),
            ("ODOM 1 2 3 0 0 0 5.x host 0\n", "bad ipc_timestamp"),
            ("PARAM\n", "PARAM needs a name"),
        ] {
            let err = read_all(log).unwrap_err().to_string();
            assert!(err.contains(needle), "{err}");
        }
    }

    #[test]
    fn undecoded_lines_need_no_timestamp() {
        let msgs = read_all("ODOM 0 0 0 0 0 0 5.5 h 0\nNEFF 23.5\n").unwrap();
        assert_eq!(msgs[1].time_ns, 5_500_000_000);
        assert!(matches!(msgs[1].data, MessageData::Other(_)));
    }

    #[test]
    fn detection() {
        assert!(looks_like_carmen(b"# comment only\n"));
        assert!(looks_like_carmen(b"# c\nFLASER 1 2"));
        assert!(!looks_like_carmen(b"hello world\n"));
        assert!(!looks_like_carmen(&[0xff, 0xfe, 0x00]));
    }
}
