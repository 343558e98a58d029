//! The SLAM pipeline end to end on real data: relation errors against the
//! ACES ground truth inside the bundled 300 s sample, a stretch of mit-csail
//! against its GMapping reference, the exported map, determinism, and bad
//! input.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::io::Read;

use mapwright_engine::eval::{ate_rpe, relation_errors, relations::read_relations, trajectory};
use mapwright_engine::logs;
use mapwright_engine::slam::{self, MotionModelKind, SlamConfig, SlamError, events};

fn sample() -> Vec<u8> {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../assets/sample/aces-first-300s.clf.gz"
    );
    std::fs::read(path).unwrap()
}

/// The first `seconds` of the sample log, as CARMEN text.
fn sample_excerpt(seconds: f64) -> Vec<u8> {
    let mut text = String::new();
    flate2::read::MultiGzDecoder::new(&sample()[..])
        .read_to_string(&mut text)
        .unwrap();
    let start = 70.18;
    let lines: Vec<&str> = text
        .lines()
        .take_while(|l| {
            let f: Vec<&str> = l.split_whitespace().collect();
            !(l.starts_with("FLASER") || l.starts_with("ODOM"))
                || f[f.len() - 3].parse::<f64>().unwrap() < start + seconds
        })
        .collect();
    (lines.join("\n") + "\n").into_bytes()
}

/// The lines of a gzipped CARMEN log whose `logger_timestamp` (seconds from
/// the log's start, the last field) is in `[from, to)`, as CARMEN text.
fn carmen_excerpt(rel: &str, from: f64, to: f64) -> Vec<u8> {
    let mut text = String::new();
    flate2::read::MultiGzDecoder::new(std::fs::File::open(common::data(rel)).unwrap())
        .read_to_string(&mut text)
        .unwrap();
    let lines: Vec<&str> = text
        .lines()
        .filter(|l| {
            let t = l
                .split_whitespace()
                .last()
                .and_then(|f| f.parse::<f64>().ok());
            l.starts_with("FLASER") && t.is_some_and(|t| (from..to).contains(&t))
        })
        .collect();
    (lines.join("\n") + "\n").into_bytes()
}

fn run(bytes: &[u8], config: &SlamConfig) -> Result<slam::RunResult, SlamError> {
    slam::run_log(logs::open(bytes).unwrap(), config, &mut events::ignore())
}

#[test]
fn aces_sample_meets_the_relation_bar_and_exports_a_map() {
    let result = run(&sample(), &SlamConfig::default()).unwrap();
    let text = std::fs::read_to_string(common::data("aces/aces.relations")).unwrap();
    let rels = read_relations(&text).unwrap();
    let e = relation_errors(&result.logged(&result.trajectory), &rels);
    println!("{e:?}, {} loop closures", result.loop_closures);
    // The relations inside the first 300 s (measured: 289 relations,
    // 0.036 m and 0.67° mean). Cartographer on all of aces: 0.0375 m, 0.373°.
    assert!(e.relations > 250, "{e:?}");
    assert!(e.trans_abs_mean_m < 0.06, "{e:?}");
    assert!(e.rot_abs_mean_deg < 1.0, "{e:?}");
    assert!(result.loop_closures > 10, "the corridor loop closes");

    // The two submaps still active when the log ended were finished and
    // searched like the others: the robot is back in the corridor of
    // submaps past, so old nodes close into the older of them.
    assert!(result.submaps.iter().all(|s| s.finished));
    let closures_into = |sid: usize| {
        let c = &result.graph.constraints;
        c.iter().filter(|c| c.huber.is_some() && c.a == sid).count()
    };
    let last = result.submaps.len() - 1;
    println!(
        "closures into the last two submaps: {}, {}",
        closures_into(last - 1),
        closures_into(last)
    );
    assert!(closures_into(last - 1) > 0);

    // Every matched scan has a pose; a node's is its graph pose.
    let scans = &result.scan_trajectory;
    assert_eq!(scans.len() as u64, result.scans - result.skipped_scans);
    assert!(scans.windows(2).all(|w| w[0].0 < w[1].0));
    for (t, p) in &result.trajectory {
        let i = scans.binary_search_by_key(t, |s| s.0).unwrap();
        assert_eq!(scans[i].1, *p, "node at {t}");
    }
    let e = relation_errors(&result.logged(scans), &rels);
    println!("per scan: {e:?}");
    assert!(e.trans_abs_mean_m < 0.06, "{e:?}");
    assert!(e.rot_abs_mean_deg < 1.0, "{e:?}");

    let map = result.map();
    let (occupied, free, _) = map.fractions();
    assert!(
        (0.002..0.05).contains(&occupied) && free > 0.02,
        "{occupied} {free}"
    );
    let pgm = map.to_pgm();
    let header = format!(
        "P5\n# mapwright map, resolution 0.05 m\n{} {}\n255\n",
        map.width, map.height
    );
    assert!(pgm.starts_with(header.as_bytes()));
    assert_eq!(pgm.len(), header.len() + map.width * map.height);
    let yaml = map.to_yaml("map.pgm");
    assert!(yaml.contains("resolution: 0.05") && yaml.contains("image: map.pgm"));
}

#[test]
fn two_runs_give_identical_trajectories_whatever_the_search_threads() {
    let bytes = sample_excerpt(120.0);
    let with_threads = |threads| {
        let mut config = SlamConfig::default();
        config.pose_graph.constraint_builder.threads = threads;
        run(&bytes, &config).unwrap()
    };
    let (a, b, serial) = (with_threads(3), with_threads(3), with_threads(1));
    assert!(a.trajectory.len() > 50);
    assert!(a.loop_closures > 0, "the searches ran");
    assert_eq!(a.trajectory_tum(), b.trajectory_tum());
    assert_eq!(a.loop_closures, serial.loop_closures);
    assert_eq!(a.trajectory_tum(), serial.trajectory_tum());
}

#[test]
fn the_last_progress_event_is_where_the_log_ended() {
    let bytes = sample_excerpt(30.0);
    let mut last = None;
    let mut sink = |e: &events::Event| {
        if let events::Event::Progress {
            bytes_read,
            log_time_s,
            scans,
            scan_latency_s,
        } = e
        {
            last = Some((*bytes_read, *log_time_s, *scans, *scan_latency_s));
        }
    };
    let result = slam::run_log(
        logs::open(&bytes[..]).unwrap(),
        &SlamConfig::default(),
        &mut sink,
    )
    .unwrap();
    let (bytes_read, log_time_s, scans, latency) = last.expect("progress was reported");
    assert_eq!(latency, result.scan_latency.map(|l| l.lag_s));
    assert_eq!(scans, result.scans);
    assert_eq!(log_time_s, result.log_duration_s);
    assert_eq!(bytes_read, bytes.len() as u64);
}

#[test]
fn a_log_without_scans_is_a_clear_error() {
    let log = "ODOM 0 0 0 0 0 0 1.0 h 0\nODOM 0.1 0 0 0 0 0 1.1 h 0\n";
    let err = run(log.as_bytes(), &SlamConfig::default()).unwrap_err();
    assert!(matches!(err, SlamError::NoScans(_)), "{err}");
    assert!(err.to_string().contains("no usable laser scans"));
}

#[test]
fn all_nan_scans_are_skipped_and_reported() {
    let nans = vec!["nan"; 180].join(" ");
    let log: String = (0..20)
        .map(|i| format!("FLASER 180 {nans} 0 0 0 0 0 0 {}.0 h 0\n", 10 + i))
        .collect();
    let err = run(log.as_bytes(), &SlamConfig::default()).unwrap_err();
    assert!(
        err.to_string().contains("20 scans read, 20 skipped"),
        "{err}"
    );
}

#[test]
fn time_going_backwards_and_huge_scans_do_not_break_the_run() {
    let mut text = String::from_utf8(sample_excerpt(60.0)).unwrap();
    // A scan from the past (dropped by the reorder window, counted) and a
    // 10 000-beam scan (processed).
    text.push_str(&format!(
        "FLASER 180 {} 0 0 0 0 0 0 75.0 h 0\n",
        vec!["2.0"; 180].join(" ")
    ));
    text.push_str(&format!(
        "FLASER 10000 {} 0 0 0 0 0 0 135.0 h 0\n",
        vec!["3.0"; 10000].join(" ")
    ));
    let mut warnings = Vec::new();
    let mut sink = |e: &slam::Event| {
        if let slam::Event::Warning { message } = e {
            warnings.push(message.clone());
        }
    };
    let r = slam::run_log(
        logs::open(text.as_bytes()).unwrap(),
        &SlamConfig::default(),
        &mut sink,
    )
    .unwrap();
    assert!(r.trajectory.len() > 10);
    assert!(
        warnings.iter().any(|w| w.contains("too late")),
        "{warnings:?}"
    );
}

#[test]
fn a_second_laser_is_left_out_with_a_warning_unless_chosen() {
    let one = String::from_utf8(sample_excerpt(20.0)).unwrap();
    // Each scan again as a rear laser's, after the front one.
    let two: String = one
        .lines()
        .flat_map(|l| match l.strip_prefix("FLASER") {
            Some(rest) => vec![l.to_string(), format!("RLASER{rest}")],
            None => vec![l.to_string()],
        })
        .map(|l| l + "\n")
        .collect();
    let run_warned = |bytes: &[u8], config: &SlamConfig| {
        let mut warnings = Vec::new();
        let mut sink = |e: &slam::Event| {
            if let slam::Event::Warning { message } = e {
                warnings.push(message.clone());
            }
        };
        let r = slam::run_log(logs::open(bytes).unwrap(), config, &mut sink).unwrap();
        (r, warnings)
    };
    let (alone, none) = run_warned(one.as_bytes(), &SlamConfig::default());
    assert_eq!(none, Vec::<String>::new());
    let (first, warnings) = run_warned(two.as_bytes(), &SlamConfig::default());
    assert_eq!(
        warnings,
        [
            "the log has more than one scan stream: 'FLASER' is used, 'RLASER' is not \
          (set `scan_topic` under [input] in the config to choose)"
        ]
    );
    // The rear laser is not mapped at all: the run is the front one's alone.
    assert_eq!(first.trajectory, alone.trajectory);
    let mut rear = SlamConfig::default();
    rear.input.scan_topic = Some("RLASER".into());
    let (chosen, warnings) = run_warned(two.as_bytes(), &rear);
    assert_eq!(warnings, Vec::<String>::new());
    assert_eq!(chosen.trajectory.len(), alone.trajectory.len());
}

/// The sample's first `seconds`, every pose after `from` s (the robot's,
/// the odometry's) moved `jump` metres along x.
fn jumped_excerpt(seconds: f64, from: f64, jump: f64) -> Vec<u8> {
    let text = String::from_utf8(sample_excerpt(seconds)).unwrap();
    let lines: Vec<String> = text
        .lines()
        .map(|l| {
            let mut f: Vec<String> = l.split_whitespace().map(str::to_string).collect();
            let fields = match f.first().map(String::as_str) {
                Some("FLASER") => {
                    let n: usize = f[1].parse().unwrap();
                    vec![2 + n, 2 + n + 3]
                }
                Some("ODOM") => vec![1],
                _ => vec![],
            };
            if !fields.is_empty() && f[f.len() - 3].parse::<f64>().unwrap() >= 70.18 + from {
                for i in fields {
                    f[i] = (f[i].parse::<f64>().unwrap() + jump).to_string();
                }
            }
            f.join(" ")
        })
        .collect();
    (lines.join("\n") + "\n").into_bytes()
}

#[test]
fn a_pose_that_jumps_away_keeps_the_map_before_it() {
    // Before, a 1 km jump grew a submap's grid past i32 cells (a panic, or
    // an abort on the allocation); a farther one overflowed the matcher.
    let before = run(&sample_excerpt(40.0), &SlamConfig::default()).unwrap();
    let improved = SlamConfig::for_mode(slam::Mode::Improved);
    let before_improved = run(&sample_excerpt(40.0), &improved)
        .unwrap()
        .trajectory
        .len();
    for jump in [1e3, 1e9, 1e300] {
        let mut warnings = Vec::new();
        let mut sink = |e: &slam::Event| {
            if let slam::Event::Warning { message } = e {
                warnings.push(message.clone());
            }
        };
        let log = jumped_excerpt(80.0, 40.0, jump);
        let r = slam::run_log(
            logs::open(&log[..]).unwrap(),
            &SlamConfig::default(),
            &mut sink,
        )
        .unwrap();
        assert!(
            warnings.iter().any(|w| w.contains("the pose jumped")),
            "{jump}: {warnings:?}"
        );
        // Every scan after the jump is skipped: the nodes are those before.
        let times = |r: &slam::RunResult| r.trajectory.iter().map(|n| n.0).collect::<Vec<_>>();
        assert_eq!(times(&r), times(&before), "{jump}");
        assert!(r.skipped_scans > 100, "{jump}: {}", r.skipped_scans);
        let map = r.map();
        assert_eq!((map.width, map.height), {
            let m = before.map();
            (m.width, m.height)
        });
        // The AUKF may gate the jump away instead; either way the run ends,
        // with every node from before the jump.
        let nodes = run(&log, &improved).unwrap().trajectory.len();
        assert!(
            nodes >= before_improved,
            "{jump}: {nodes} < {before_improved}"
        );
    }
}

#[test]
fn the_aukf_motion_model_fuses_every_pose_and_predicts_with_the_odometry_without_an_imu() {
    let config = SlamConfig {
        motion_model: Some(slam::MotionModelKind::Aukf),
        ..SlamConfig::default()
    };
    let bytes = sample_excerpt(60.0);
    let (mut odometry, mut poses, mut scans) = (0, 0, 0);
    let mut sink = |e: &slam::Event| match e {
        slam::Event::FilterUpdate { update, .. } => {
            assert!(update.nis.is_finite() && update.p_diag.iter().all(|v| *v > 0.0));
            match update.sensor {
                "odometry" => odometry += 1,
                _ => poses += 1,
            }
        }
        slam::Event::Pose { .. } => scans += 1,
        _ => {}
    };
    let result = slam::run_log(logs::open(&bytes[..]).unwrap(), &config, &mut sink).unwrap();
    // Every matched scan but the first (which sets the frame) is fused.
    assert_eq!(poses, scans - 1);
    // A CARMEN log has no IMU: the odometry is the control input of the
    // prediction, never a measurement.
    assert_eq!(odometry, 0);
    assert!(result.trajectory.len() > 50);
}

#[test]
fn the_weighted_voxel_filter_matches_fewer_points_at_the_baselines_accuracy() {
    let bytes = sample();
    let rels =
        read_relations(&std::fs::read_to_string(common::data("aces/aces.relations")).unwrap())
            .unwrap();
    let mut config = SlamConfig::default();
    config.local.point_filter = Some(slam::PointFilterKind::WeightedVoxel);
    let wv = &config.local.weighted_voxel_filter;
    let (target, floor) = (wv.target_points, wv.min_points);
    let (mut weighted, mut matched, mut scans) = (0, 0usize, 0usize);
    let mut sink = |e: &slam::Event| {
        if let slam::Event::Pose { points, .. } = e {
            scans += 1;
            matched += points.matched;
            // Screening never exceeds the target, never drops below the
            // floor unless the scan has fewer voxels, and reports weights.
            assert!(points.matched <= target, "{points:?}");
            assert!(
                points.matched >= floor.min(points.weighted_voxels),
                "{points:?}"
            );
            let w = points.weights.expect("weighted filter reports weights");
            assert!(
                w.min > 0.0 && w.min <= 1.0 + 1e-9 && w.max >= 1.0 - 1e-9,
                "{w:?}"
            );
            weighted += 1;
        }
    };
    let result = slam::run_log(logs::open(&bytes[..]).unwrap(), &config, &mut sink).unwrap();
    assert_eq!(weighted, scans);
    let e = relation_errors(&result.logged(&result.trajectory), &rels);
    // The same bar as the baseline test above, with at most the target per scan.
    assert!(
        e.trans_abs_mean_m < 0.06 && e.rot_abs_mean_deg < 1.0,
        "{e:?}"
    );
    assert!((matched as f64 / scans as f64) <= target as f64);
}

#[test]
fn the_improved_mode_runs_the_aukf_and_the_weighted_voxel_filter() {
    let config = SlamConfig::for_mode(slam::Mode::Improved);
    assert_eq!(config.motion_model(), slam::MotionModelKind::Aukf);
    assert_eq!(config.point_filter(), slam::PointFilterKind::WeightedVoxel);
    let bytes = sample_excerpt(30.0);
    let (mut filter_updates, mut weighted) = (0, 0);
    let mut sink = |e: &slam::Event| match e {
        slam::Event::FilterUpdate { .. } => filter_updates += 1,
        slam::Event::Pose { points, .. } => weighted += usize::from(points.weights.is_some()),
        _ => {}
    };
    let result = slam::run_log(logs::open(&bytes[..]).unwrap(), &config, &mut sink).unwrap();
    assert!(result.trajectory.len() > 20 && filter_updates > 20 && weighted > 20);
    // An explicit switch overrides the mode: the ablation.
    let mut ablation = config.clone();
    ablation.motion_model = Some(slam::MotionModelKind::Extrapolator);
    assert_eq!(ablation.motion_model(), slam::MotionModelKind::Extrapolator);
    assert_eq!(
        ablation.point_filter(),
        slam::PointFilterKind::WeightedVoxel
    );
}

#[test]
fn mit_csail_through_a_frozen_odometry_u_turn_follows_the_reference() {
    // 300–360 s of mit-csail: at 337 s the robot turns 180° in place while
    // its odometry reports one pose for 1 s, then 85° in one step. Counting
    // the catch-up on top of what the scan matcher followed sent the map
    // down another corridor: ATE 8.8 m over the whole log, 8.0 m over this
    // stretch. Measured now: 0.14 m baseline, 0.31 m improved (0.26 m
    // before the fuser applied every odometry reading, which took the
    // whole log's aukf ATE from 0.333 to 0.314 m); the bound is for the
    // failure, metres, not for GMapping's reference to the centimetre.
    let bytes = carmen_excerpt("mit-csail/mit-csail.clf.gz", 300.0, 360.0);
    for mode in [slam::Mode::Baseline, slam::Mode::Improved] {
        let config = SlamConfig {
            mode,
            ..SlamConfig::default()
        };
        let result = run(&bytes, &config).unwrap();
        let reference = trajectory::reference_from_corrected(
            common::open("radish-corrected/csail-corrected.log.gz").as_mut(),
            logs::open(&bytes[..]).unwrap().as_mut(),
        )
        .unwrap();
        let e = ate_rpe(&result.logged(&result.trajectory), &reference).unwrap();
        println!("{mode:?}: {e:?}");
        assert!(e.matched > 50, "{e:?}");
        assert!(e.ate_rmse_m < 0.5, "{mode:?}: {e:?}");
    }
}

/// A reader that stamps every scan `shift_ns` later than the log does and
/// drops the odometry the scans carry, so that only the ODOM stream (at
/// its own stamps) drives the motion model.
struct LateScans<'a> {
    inner: Box<dyn logs::LogReader + 'a>,
    shift_ns: i64,
}

impl logs::LogReader for LateScans<'_> {
    fn format(&self) -> logs::LogFormat {
        self.inner.format()
    }
    fn streams(&self) -> &[logs::StreamInfo] {
        self.inner.streams()
    }
    fn next_message(&mut self) -> logs::Result<Option<logs::Message>> {
        let mut msg = self.inner.next_message()?;
        if let Some(logs::Message {
            time_ns,
            data: logs::MessageData::Scan(scan),
            ..
        }) = msg.as_mut()
        {
            *time_ns += self.shift_ns;
            scan.odom_pose = None;
        }
        Ok(msg)
    }
    fn bytes_read(&self) -> u64 {
        self.inner.bytes_read()
    }
}

#[test]
fn the_scan_latency_estimate_follows_a_delay_put_into_the_stamps() {
    let bytes = sample();
    let estimate = |shift_ns, motion_model| {
        let reader = LateScans {
            inner: logs::open(&bytes[..]).unwrap(),
            shift_ns,
        };
        let config = SlamConfig {
            motion_model: Some(motion_model),
            ..Default::default()
        };
        let result = slam::run_log(Box::new(reader), &config, &mut events::ignore()).unwrap();
        result
            .scan_latency
            .expect("the sample has odometry and turns")
    };
    let as_logged = estimate(0, MotionModelKind::Extrapolator);
    let delayed = estimate(100_000_000, MotionModelKind::Extrapolator);
    eprintln!("as logged: {as_logged:?}\n0.1 s later: {delayed:?}");
    assert!(
        (delayed.lag_s - as_logged.lag_s - 0.1).abs() <= 0.02,
        "as logged {as_logged:?}, 0.1 s later {delayed:?}"
    );
    assert!(delayed.rms_deg < delayed.rms_at_zero_deg);
    // The estimate is the odometry's, not the motion model's: a UKF's own
    // motion follows the matched poses and would show no lag.
    let with_aukf = estimate(100_000_000, MotionModelKind::Aukf);
    assert!(
        (with_aukf.lag_s - delayed.lag_s).abs() <= 0.02,
        "aukf {with_aukf:?}, extrapolator {delayed:?}"
    );
}
