//! `mapwright fuse LOG`: IMU + wheel odometry fusion only, no laser — the
//! filters on real data, optionally scored against the log's GNSS track.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Context;
use mapwright_engine::eval::{self, Trajectory, gps};
use mapwright_engine::fusion::fuser::FilterKind;
use mapwright_engine::fusion::replay::{self, Replay};
use mapwright_engine::fusion::ukf::UpdateDiagnostics;
use mapwright_engine::slam::SlamConfig;

/// Arguments of `fuse`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The log (needs odometry; IMU used when present).
    pub log: PathBuf,
    /// Estimator: odom (plain fusion), ukf or aukf.
    #[arg(long, default_value = "aukf")]
    pub filter: FilterKind,
    /// Write the estimated trajectory here (TUM, one pose per odometry message).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Write every filter update (innovation, NIS, gate, diag Q, R, P) as CSV.
    #[arg(long)]
    pub diagnostics: Option<PathBuf>,
    /// Run raw odometry, odom, ukf and aukf and print their errors against
    /// the log's GNSS fixes (local metric frame, SE(2)-aligned).
    #[arg(long)]
    pub gps_reference: bool,
    /// Configuration TOML (its `[fusion]` and `[input]` tables are used).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// IMU topic (default: the first IMU stream).
    #[arg(long)]
    pub imu_topic: Option<String>,
    /// Odometry topic (default: the first odometry stream).
    #[arg(long)]
    pub odom_topic: Option<String>,
    /// Print JSON (with --gps-reference).
    #[arg(long)]
    pub json: bool,
}

/// Runs `fuse`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let mut config = super::load_config_file(args.config.as_deref())?;
    if args.imu_topic.is_some() {
        config.input.imu_topic.clone_from(&args.imu_topic);
    }
    if args.odom_topic.is_some() {
        config.input.odom_topic.clone_from(&args.odom_topic);
    }
    if args.gps_reference {
        return gps_table(&args, &config);
    }
    let mut csv = String::new();
    let result = run_one(
        &args.log,
        args.filter,
        &config,
        args.diagnostics.as_ref().map(|_| &mut csv),
    )?;
    warn_passed_over(&result);
    anyhow::ensure!(
        !result.trajectory.is_empty(),
        "{}: no wheel odometry in the log, nothing to fuse",
        args.log.display()
    );
    if let Some(path) = &args.out {
        super::write_atomic(path, eval::write_tum(&result.trajectory).as_bytes())?;
    }
    if let Some(path) = &args.diagnostics {
        super::write_atomic(path, csv.as_bytes())?;
    }
    let (t, last) = result.trajectory[result.trajectory.len() - 1];
    println!(
        "{}: {} poses over {:.1} s, {} IMU messages; final pose x {:.3} m, y {:.3} m, θ {:.2}°",
        args.filter.name(),
        result.trajectory.len(),
        (t - result.trajectory[0].0) as f64 * 1e-9,
        result.imu_messages,
        last.translation.x,
        last.translation.y,
        last.rotation.angle().to_degrees()
    );
    if let Some(lag) = result.odometry_lag_s.filter(|_| result.imu_messages > 0) {
        println!("the wheels' yaw rate fits the gyro's best {lag:.2} s late");
    }
    if result.gyro_spikes > 0 {
        println!("{} gyro spikes replaced", result.gyro_spikes);
    }
    Ok(())
}

fn run_one(
    log: &Path,
    kind: FilterKind,
    config: &SlamConfig,
    mut csv: Option<&mut String>,
) -> anyhow::Result<Replay> {
    if let Some(out) = csv.as_deref_mut() {
        out.push_str(&csv_header());
    }
    let reader = super::open_log(log)?;
    replay::replay(
        reader,
        config.input.clone(),
        kind,
        &config.fusion,
        |t, d| {
            if let Some(out) = csv.as_deref_mut() {
                csv_row(out, t, d);
            }
        },
    )
    .with_context(|| format!("cannot read {}", log.display()))
}

/// The streams a replay left out for another of their kind, on stderr.
fn warn_passed_over(replay: &Replay) {
    for passed in &replay.passed_over {
        eprintln!("warning: {passed}");
    }
}

fn csv_header() -> String {
    let mut h = String::from("time_s,sensor,nu0,nu1,nu2,nis,nis_bound,gated,rewound");
    for p in ["q", "r", "p"] {
        for i in 0..if p == "r" { 3 } else { 6 } {
            let _ = write!(h, ",{p}{i}");
        }
    }
    h.push('\n');
    h
}

fn csv_row(out: &mut String, t: i64, d: &UpdateDiagnostics) {
    let cell = |v: Option<&f64>| v.map_or(String::new(), |x| format!("{x:e}"));
    let _ = write!(out, "{:.9},{}", t as f64 * 1e-9, d.sensor);
    for i in 0..3 {
        let _ = write!(out, ",{}", cell(d.innovation.get(i)));
    }
    let _ = write!(
        out,
        ",{:e},{},{},{}",
        d.nis,
        cell(d.nis_bound.as_ref()),
        u8::from(d.gated),
        d.rewound
    );
    for v in &d.q_diag {
        let _ = write!(out, ",{v:e}");
    }
    for i in 0..3 {
        let _ = write!(out, ",{}", cell(d.r_diag.get(i)));
    }
    for v in &d.p_diag {
        let _ = write!(out, ",{v:e}");
    }
    out.push('\n');
}

fn gps_table(args: &Args, config: &SlamConfig) -> anyhow::Result<()> {
    let mut rows: Vec<(&str, Trajectory)> = Vec::new();
    let mut reference = Trajectory::new();
    let mut lag = None;
    let mut spikes = 0;
    for kind in FilterKind::ALL {
        let r = run_one(&args.log, kind, config, None)?;
        if rows.is_empty() {
            warn_passed_over(&r);
            reference = gps::local_track(&r.fixes);
            rows.push(("wheel odometry", r.raw_odometry));
        }
        if r.imu_messages > 0 {
            lag = lag.or(r.odometry_lag_s);
        }
        spikes += r.gyro_spikes;
        rows.push((kind.name(), r.trajectory));
    }
    anyhow::ensure!(
        reference.len() >= 2,
        "{}: fewer than two GNSS fixes, no reference",
        args.log.display()
    );
    let mut json = serde_json::Map::new();
    if !args.json {
        println!(
            "errors against {} GNSS fixes (local metric frame, SE(2)-aligned)",
            reference.len()
        );
        println!(
            "{:<15} {:>10} {:>10} {:>10} {:>14}",
            "estimate", "ATE [m]", "mean [m]", "max [m]", "final err [m]"
        );
    }
    for (name, traj) in &rows {
        let e = eval::ate_rpe(traj, &reference)
            .with_context(|| format!("{name}: no estimate overlaps the GNSS track"))?;
        if args.json {
            json.insert(name.replace(' ', "_"), serde_json::to_value(e)?);
        } else {
            println!(
                "{:<15} {:>10.3} {:>10.3} {:>10.3} {:>14.3}",
                name, e.ate_rmse_m, e.ate_mean_m, e.ate_max_m, e.final_error_m
            );
        }
    }
    if args.json {
        json.insert("aukf_odometry_lag_s".into(), serde_json::to_value(lag)?);
        json.insert("aukf_gyro_spikes".into(), spikes.into());
        println!("{}", serde_json::to_string_pretty(&json)?);
    } else {
        if let Some(lag) = lag {
            println!("aukf: the wheels' yaw rate fits the gyro's best {lag:.2} s late");
        }
        println!("aukf: {spikes} gyro spikes replaced");
    }
    Ok(())
}
