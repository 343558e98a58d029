//! The readers on the real logs in `../shared/data`, against the counts their
//! SOURCE.md files give (counted there with independent tools), and
//! conversion round trips.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::collections::BTreeMap;
use std::io::Cursor;

use common::{open, read_all, scan_ranges};
use mapwright_engine::logs::{self, StreamKind, mcap_writer, summary::summarize};

fn counts(rel: &str) -> BTreeMap<String, u64> {
    let mut r = open(rel);
    let s = summarize(r.as_mut()).expect("summarizes");
    s.streams
        .iter()
        .map(|st| (st.topic.clone(), st.count))
        .collect()
}

#[test]
fn aces_counts_and_duration() {
    let mut r = open("aces/aces.clf.gz");
    let s = summarize(r.as_mut()).unwrap();
    let by: BTreeMap<_, _> = s.streams.iter().map(|st| (st.topic.as_str(), st)).collect();
    assert_eq!(by["FLASER"].count, 7374);
    assert_eq!(by["FLASER"].beams, Some((180, 180)));
    assert_eq!(by["ODOM"].count, 7375);
    assert!((s.duration_s - 1366.0).abs() < 1.0, "{}", s.duration_s);
    // SOURCE.md: FLASER ipc timestamps 70.2899 … 1435.81.
    assert!((by["FLASER"].start_s - 70.2899).abs() < 1e-3);
}

#[test]
fn intel_and_mit_csail_counts() {
    let intel = counts("intel/intel.clf.gz");
    assert_eq!((intel["FLASER"], intel["ODOM"]), (13631, 26915));
    let mut r = open("mit-csail/mit-csail.clf.gz");
    let s = summarize(r.as_mut()).unwrap();
    let flaser = s.streams.iter().find(|st| st.topic == "FLASER").unwrap();
    assert_eq!(
        (flaser.count, flaser.beams, flaser.with_odom_pose),
        (1988, Some((361, 361)), 1988)
    );
}

/// Odometry poses (ODOM lines and those FLASER lines carry) in the order
/// of the given stamp, and how often the robot would have moved faster than
/// 2 m/s between two of them (intel's robot does under 1 m/s).
fn impossible_steps(poses: &mut [(i64, f64, f64)]) -> usize {
    poses.sort_by_key(|p| p.0);
    poses
        .windows(2)
        .filter(|w| {
            let dt = (w[1].0 - w[0].0) as f64 * 1e-9;
            let d = (w[1].1 - w[0].1).hypot(w[1].2 - w[0].2);
            d > 0.05 && d > 2.0 * dt
        })
        .count()
}

/// Stamps repaired, and the odometry's impossible steps in the order of
/// the repaired and of the printed stamps.
fn stamp_repairs(rel: &str) -> (usize, usize, usize, usize) {
    let messages = read_all(open(rel).as_mut());
    let mut repaired = 0;
    let (mut by_time, mut by_print) = (Vec::new(), Vec::new());
    for m in &messages {
        let pose = match &m.data {
            logs::MessageData::Odometry(o) => (o.position.x, o.position.y),
            logs::MessageData::Scan(s) => match s.odom_pose {
                Some(p) => (p.x, p.y),
                None => continue,
            },
            _ => continue,
        };
        repaired += usize::from(m.logged_time_ns.is_some());
        by_time.push((m.time_ns, pose.0, pose.1));
        by_print.push((m.logged_ns(), pose.0, pose.1));
    }
    let (after, before) = (
        impossible_steps(&mut by_time),
        impossible_steps(&mut by_print),
    );
    println!(
        "{rel}: {repaired} of {} stamps repaired; impossible steps {before} → {after}",
        by_time.len()
    );
    (repaired, by_time.len(), before, after)
}

#[test]
fn damaged_carmen_stamps_are_repaired_and_keep_their_printed_key() {
    // intel: a tenth of the stamps have under 100 000 µs (none is printed
    // with its leading zero), and most of those printed out of order.
    let (repaired, stamps, before, after) = stamp_repairs("intel/intel.clf.gz");
    assert!(
        repaired * 100 > stamps * 7 && repaired * 10 < stamps,
        "{repaired}"
    );
    // The odometry itself says the repaired order is the true one.
    assert!(after * 20 < before, "{before} → {after}");
    // aces' and mit-csail's stamps keep their zeros: nothing changes, though
    // aces' ODOM and FLASER lines, stamped to the millisecond, are out of
    // order among themselves by up to 0.1 s.
    for log in ["aces/aces.clf.gz", "mit-csail/mit-csail.clf.gz"] {
        let (repaired, _, before, after) = stamp_repairs(log);
        assert_eq!((repaired, before), (0, after), "{log}");
    }
}

#[test]
fn ros1_and_ros2_demo_hold_the_same_scans() {
    let bag = read_all(open("ros1-ccny-laser-scan-matcher-demo/demo.bag").as_mut());
    let mcap = read_all(open("ros2-mcap-ccny-demo/demo.mcap").as_mut());
    let (a, b) = (scan_ranges(&bag), scan_ranges(&mcap));
    assert_eq!(a.len(), 360);
    assert_eq!(a[0].len(), 681);
    assert_eq!(a, b, "identical ranges, bit for bit");
    let ta: Vec<i64> = bag.iter().map(|m| m.time_ns).collect();
    let tb: Vec<i64> = mcap.iter().map(|m| m.time_ns).collect();
    assert_eq!(ta, tb);
    // The same as a bag directory, whose metadata.yaml names the file
    // demo_ros2.mcap (its name as rosbags wrote it), not demo.mcap.
    let dir = read_all(
        logs::open_path(&common::data("ros2-mcap-ccny-demo"))
            .expect("opens")
            .as_mut(),
    );
    assert_eq!(scan_ranges(&dir), b);
    let td: Vec<i64> = dir.iter().map(|m| m.time_ns).collect();
    assert_eq!(td, tb);
}

#[test]
fn husky_imu_and_odometry() {
    let mut r = open("ros1-robot-localization-husky/test1.bag");
    let s = summarize(r.as_mut()).unwrap();
    let by: BTreeMap<_, _> = s.streams.iter().map(|st| (st.topic.as_str(), st)).collect();
    assert_eq!(
        (by["/imu/data"].count, by["/imu/data"].kind),
        (11865, StreamKind::Imu)
    );
    let odom = by["/husky_velocity_controller/odom"];
    assert_eq!((odom.count, odom.kind), (3952, StreamKind::Odometry));
    assert_eq!(
        (by["/fix"].count, by["/fix"].kind),
        (989, StreamKind::NavSatFix)
    );
}

/// Converting to MCAP in memory and reading it back keeps every scan's
/// ranges and every scan and IMU time.
fn round_trip(rel: &str) {
    let mut orig_reader = open(rel);
    let orig = read_all(orig_reader.as_mut());
    let mut buf = Cursor::new(Vec::new());
    mcap_writer::convert(open(rel).as_mut(), &mut buf).expect("converts");
    let mut back_reader = logs::open(Cursor::new(buf.into_inner())).unwrap();
    assert_eq!(back_reader.format(), logs::LogFormat::Mcap);
    let back = read_all(back_reader.as_mut());
    assert_eq!(scan_ranges(&orig), scan_ranges(&back), "{rel}");
    let times = |msgs: &[logs::Message], r: &dyn logs::LogReader, k: StreamKind| {
        msgs.iter()
            .filter(|m| r.streams()[m.stream].kind == k)
            .map(|m| m.time_ns)
            .collect::<Vec<_>>()
    };
    for k in [StreamKind::Scan, StreamKind::Imu] {
        let (a, b) = (
            times(&orig, orig_reader.as_ref(), k),
            times(&back, back_reader.as_ref(), k),
        );
        assert_eq!(a, b, "{rel} {k:?}");
    }
}

#[test]
fn conversions_round_trip() {
    for rel in [
        "ros1-ccny-laser-scan-matcher-demo/demo.bag",
        "ros2-mcap-ccny-demo/demo.mcap",
        "ros1-robot-localization-husky/test1.bag",
        "mit-csail/mit-csail.clf.gz",
    ] {
        round_trip(rel);
    }
}
