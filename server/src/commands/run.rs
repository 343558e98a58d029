//! `mapwright run LOG`: SLAM over a log, writing the map, the trajectory and
//! a summary.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use mapwright_engine::eval::consistency::MapEntropy;
use mapwright_engine::eval::walls::{WallConfig, WallHeading, WallWindow};
use mapwright_engine::logs::LogReader;
use mapwright_engine::slam::latency::LatencyEstimate;
use mapwright_engine::slam::{
    self, Event, Mode, MotionModelKind, OdometryUsed, PointFilterKind, SlamConfig,
};

/// Arguments of `run`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The log (ROS 2 MCAP, ROS 1 bag or CARMEN; gzip accepted).
    pub log: PathBuf,
    /// Pipeline variant, `baseline` or `improved` (default: the config's,
    /// else baseline).
    #[arg(long)]
    pub mode: Option<Mode>,
    /// TOML file overriding configuration defaults.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Output directory (default: out/STEM, STEM the log's file name without
    /// extensions).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Scan topic (default: the first scan stream).
    #[arg(long)]
    pub scan_topic: Option<String>,
    /// IMU topic (default: the first IMU stream).
    #[arg(long)]
    pub imu_topic: Option<String>,
    /// Odometry topic (default: the first odometry stream).
    #[arg(long)]
    pub odom_topic: Option<String>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// What `summary.json` holds.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Summary {
    /// Pipeline variant.
    pub mode: Mode,
    /// The motion model that ran.
    pub motion_model: MotionModelKind,
    /// The point filter that fed the matcher.
    pub point_filter: PointFilterKind,
    /// Mean points per scan through each filter.
    pub points: PointsSummary,
    /// Scans read.
    pub scans: u64,
    /// Scans skipped.
    pub skipped_scans: u64,
    /// Trajectory nodes.
    pub nodes: usize,
    /// Submaps.
    pub submaps: usize,
    /// Loop-closure constraints.
    pub loop_closures: usize,
    /// Log duration, seconds.
    pub log_duration_s: f64,
    /// Wall-clock time, seconds.
    pub wall_s: f64,
    /// Log duration / wall time.
    pub realtime_factor: f64,
    /// Peak resident memory of the process, MiB: since this run started
    /// when it ran from the command line (`run`, `compare`, `bench`), so
    /// each of a bench's runs has its own; since the process started in
    /// the server.
    pub peak_rss_mib: f64,
    /// Map size in cells and its occupied / free / unknown fractions.
    pub map_cells: (usize, usize),
    /// Occupied, free and unknown fractions of the map.
    pub map_fractions: (f64, f64, f64),
    /// Final χ² of the pose graph.
    pub final_chi2: f64,
    /// What the UKF / AUKF motion model did, if one ran.
    pub fusion: Option<FusionSummary>,
    /// Where the wheel odometry came from.
    pub odometry: OdometryUsed,
    /// How late the scans were stamped, judged against the odometry (None
    /// without odometry or enough turning); with `local.estimate_scan_latency`
    /// the scans were matched at it once it had settled.
    pub scan_latency: Option<LatencyEstimate>,
    /// How crisp the map is: the mean map entropy of the log's scans at
    /// the run's scan poses (0.3 m, as `eval --log` and `compare` score
    /// it; lower is crisper). Computed after the run (not in `wall_s`)
    /// from a second read of the log; None when the log cannot be read
    /// again (standard input) or has nothing to score.
    pub map_entropy: Option<MapEntropy>,
    /// How straight the run's headings are by the building's walls (as
    /// `eval --log` scores it; lower is straighter), from the same second
    /// read; None where no straight wall is seen.
    pub wall_heading: Option<WallHeading>,
    /// The 20 s windows behind `wall_heading`'s spread, in time order:
    /// where the map's headings turn.
    pub wall_windows: Vec<WallWindow>,
}

/// Opens the log again, for the map entropy and wall heading after the run.
pub type Rescan<'a> = &'a dyn Fn() -> anyhow::Result<Box<dyn LogReader>>;

/// Mean points per matched scan through each filter.
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct PointsSummary {
    /// Returns after the range filter.
    pub returns: f64,
    /// After the fine voxel filter.
    pub voxel: f64,
    /// Used by the scan matcher.
    pub matched: f64,
}

/// Filter updates of a UKF / AUKF motion model over a run.
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct FusionSummary {
    /// Measurement updates.
    pub updates: u64,
    /// Updates the χ² gate fired on.
    pub gated: u64,
    /// Wheel slips detected (each taking its first readings back).
    pub slips: u64,
    /// Mean normalised innovation squared.
    pub mean_nis: f64,
}

/// Loads the configuration: defaults, then the file, then the flags.
pub fn load_config(args: &Args) -> anyhow::Result<SlamConfig> {
    let mut config = super::load_config_file(args.config.as_deref())?;
    if let Some(mode) = args.mode {
        config.mode = mode;
    }
    for (slot, v) in [
        (&mut config.input.scan_topic, &args.scan_topic),
        (&mut config.input.imu_topic, &args.imu_topic),
        (&mut config.input.odom_topic, &args.odom_topic),
    ] {
        if v.is_some() {
            slot.clone_from(v);
        }
    }
    Ok(config)
}

/// Peak resident set size of this process, MiB (Linux; 0 elsewhere).
pub fn peak_rss_mib() -> f64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<f64>().ok())
        .map_or(0.0, |kb| kb / 1024.0)
}

/// Restarts the peak [`peak_rss_mib`] reports from the current resident
/// size (Linux ≥ 4.0: `5` written to `/proc/self/clear_refs`; a no-op
/// elsewhere). Memory the allocator kept from earlier runs still counts.
pub fn reset_peak_rss() {
    let _ = std::fs::write("/proc/self/clear_refs", "5");
}

/// Runs SLAM on `args.log` and writes the results to the output directory.
pub fn run(args: Args) -> anyhow::Result<()> {
    let config = load_config(&args)?;
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| super::default_out(Path::new("out"), &args.log));
    let (_, summary) = run_to_dir(&args.log, &config, &out, args.quiet, true)?;
    println!(
        "{} scans, {} nodes, {} submaps, {} loop closures; {:.1} s of log in {:.1} s ({:.1}× real time), peak RSS {:.0} MiB",
        summary.scans,
        summary.nodes,
        summary.submaps,
        summary.loop_closures,
        summary.log_duration_s,
        summary.wall_s,
        summary.realtime_factor,
        summary.peak_rss_mib
    );
    if let Some(e) = summary.map_entropy {
        println!(
            "map entropy {:.4} nats (lower is crisper; {} of {} points scored)",
            e.mean_entropy, e.scored, e.points
        );
    }
    if let Some(w) = summary.wall_heading {
        println!(
            "wall heading spread {:.3}° (lower is straighter; {} windows, {:.0}% of the walls within ±{}°)",
            w.spread_deg,
            w.windows,
            100.0 * w.aligned_share,
            WallConfig::default().band_deg
        );
    }
    println!("odometry: {}", summary.odometry);
    if let Some(l) = summary.scan_latency {
        let applied = if config.local.estimate_scan_latency {
            "matched at it once settled (local.estimate_scan_latency)".to_string()
        } else {
            format!(
                "matched at local.scan_latency_s, {:.2} s",
                config.local.scan_latency_s
            )
        };
        println!(
            "scan stamps lag the odometry by {:.2} s (residual {:.2}°, {:.2}° at 0 s, {} scan pairs); {applied}",
            l.lag_s, l.rms_deg, l.rms_at_zero_deg, l.pairs
        );
    }
    println!(
        "wrote {}/{{map.pgm,map.yaml,map.png,trajectory.tum,scans.tum,graph.g2o,summary.json,config.toml}}",
        out.display()
    );
    Ok(())
}

/// Runs SLAM on a log file and writes every result file into `out`, with a
/// progress bar on the terminal unless `quiet`.
pub fn run_to_dir(
    log: &Path,
    config: &SlamConfig,
    out: &Path,
    quiet: bool,
    map_entropy: bool,
) -> anyhow::Result<(slam::RunResult, Summary)> {
    reset_peak_rss();
    let reader = super::open_log(log)?;
    let total = mapwright_engine::logs::size_on_disk(log);
    let bar = if quiet {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new(total)
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:40} {percent:>3}% {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let sink = |e: &Event| match e {
        Event::Progress {
            bytes_read,
            log_time_s,
            scans,
            ..
        } => {
            bar.set_position(*bytes_read);
            bar.set_message(format!("{scans} scans, {log_time_s:.0} s of log"));
        }
        // (`println` prints nothing when the bar is hidden, off a terminal.)
        Event::Warning { message } => bar.suspend(|| eprintln!("warning: {message}")),
        _ => {}
    };
    let reopen = || super::open_log(log);
    let rescan: Option<Rescan> = (map_entropy && log != Path::new("-")).then_some(&reopen);
    let result = map_log(reader, config, out, None, rescan, sink)
        .with_context(|| format!("mapping {}", log.display()));
    bar.finish_and_clear();
    result
}

/// Runs SLAM on a log and writes every result file into `out` (each
/// atomically); `on_event` sees every engine event, with submap snapshots
/// every `snapshot_every` insertions if given. Shared by `run` and the
/// server's sessions.
pub fn map_log(
    reader: Box<dyn LogReader + '_>,
    config: &SlamConfig,
    out: &Path,
    snapshot_every: Option<usize>,
    rescan: Option<Rescan>,
    mut on_event: impl FnMut(&Event),
) -> anyhow::Result<(slam::RunResult, Summary)> {
    let started = Instant::now();
    let mut fusion = FusionSummary::default();
    let (mut points, mut matched_scans) = (PointsSummary::default(), 0u64);
    let mut sink = |e: &Event| {
        match e {
            Event::FilterUpdate { update, .. } => {
                fusion.updates += 1;
                fusion.gated += u64::from(update.gated);
                fusion.slips += u64::from(update.rewound > 0);
                fusion.mean_nis += update.nis;
            }
            Event::Pose { points: p, .. } => {
                matched_scans += 1;
                points.returns += p.returns as f64;
                points.voxel += p.voxel as f64;
                points.matched += p.matched as f64;
            }
            _ => {}
        }
        on_event(e);
    };
    let result = slam::run_log_with_snapshots(reader, config, snapshot_every, &mut sink)?;
    let wall_s = started.elapsed().as_secs_f64();
    let map = result.map();
    let n = matched_scans.max(1) as f64;
    let mut summary = Summary {
        mode: config.mode,
        motion_model: config.motion_model(),
        point_filter: config.point_filter(),
        points: PointsSummary {
            returns: points.returns / n,
            voxel: points.voxel / n,
            matched: points.matched / n,
        },
        scans: result.scans,
        skipped_scans: result.skipped_scans,
        nodes: result.trajectory.len(),
        submaps: result.submaps.len(),
        loop_closures: result.loop_closures,
        log_duration_s: result.log_duration_s,
        wall_s,
        realtime_factor: result.log_duration_s / wall_s.max(1e-9),
        peak_rss_mib: peak_rss_mib(),
        map_cells: (map.width, map.height),
        map_fractions: map.fractions(),
        final_chi2: result.final_chi2,
        fusion: (fusion.updates > 0).then(|| FusionSummary {
            mean_nis: fusion.mean_nis / fusion.updates as f64,
            ..fusion
        }),
        odometry: result.odometry.clone(),
        scan_latency: result.scan_latency,
        map_entropy: None,
        wall_heading: None,
        wall_windows: Vec::new(),
    };
    if let Some(rescan) = rescan {
        let scored = result.logged(&result.scan_trajectory);
        match rescan().and_then(|reader| Ok(super::run_scans(reader, config)?)) {
            Ok(scans) => {
                summary.map_entropy = super::run_entropy(&scans, &scored);
                let segments = super::run_wall_segments(&scans);
                if let Some((heading, windows)) = super::run_walls(&segments, &scored) {
                    summary.wall_heading = Some(heading);
                    summary.wall_windows = windows;
                }
            }
            Err(e) => on_event(&Event::Warning {
                message: format!(
                    "no map entropy or wall heading: cannot read the log again: {e:#}"
                ),
            }),
        }
    }
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let files: [(&str, Vec<u8>); 8] = [
        ("map.pgm", map.to_pgm()),
        ("map.yaml", map.to_yaml("map.pgm").into_bytes()),
        ("map.png", map.to_png()),
        ("trajectory.tum", result.trajectory_tum().into_bytes()),
        ("scans.tum", result.scan_trajectory_tum().into_bytes()),
        ("graph.g2o", result.graph.to_text().into_bytes()),
        ("summary.json", serde_json::to_vec_pretty(&summary)?),
        ("config.toml", config.to_toml().into_bytes()),
    ];
    for (name, bytes) in files {
        super::write_atomic(&out.join(name), &bytes)?;
    }
    Ok((result, summary))
}

#[cfg(all(test, target_os = "linux"))]
mod tests {
    use super::*;

    #[test]
    fn the_peak_restarts_from_the_current_size() {
        // 64 MiB touched page by page, then returned (an allocation this
        // large is its own mapping, which `free` unmaps).
        let mut block = vec![0u8; 64 << 20];
        for i in (0..block.len()).step_by(4096) {
            block[i] = 1;
        }
        let with_block = peak_rss_mib();
        drop(std::hint::black_box(block));
        // (Within 1 MiB: the kernel counts RSS per thread in batches.)
        let kept = peak_rss_mib();
        assert!(
            kept >= with_block - 1.0,
            "the peak outlives the block: {kept:.0} MiB, {with_block:.0} MiB with it"
        );
        reset_peak_rss();
        let after = peak_rss_mib();
        assert!(
            after < with_block - 32.0,
            "peak {after:.0} MiB after the reset, {with_block:.0} MiB with the block"
        );
    }
}
