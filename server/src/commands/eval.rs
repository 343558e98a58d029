//! `mapwright eval TRAJ`: relation errors against ground-truth relations,
//! ATE / RPE against a reference trajectory, and (`--log`) the map's
//! consistency and its headings against the building's walls, which need no
//! reference.

use std::path::PathBuf;

use anyhow::Context;
use mapwright_engine::eval;
use mapwright_engine::eval::consistency::{self, EntropyConfig, MapEntropy};
use mapwright_engine::eval::walls::{self, WallConfig, WallHeading, WallWindow};
use mapwright_engine::geometry::Rigid2;
use mapwright_engine::slam::SlamConfig;

/// Arguments of `eval`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The estimated trajectory (TUM).
    pub trajectory: PathBuf,
    /// Ground-truth relations (Kümmerle et al. format).
    #[arg(long, conflicts_with = "reference")]
    pub relations: Option<PathBuf>,
    /// Reference trajectory: TUM, or a corrected CARMEN log (then give
    /// --original, the raw log the trajectory was computed from).
    #[arg(long)]
    pub reference: Option<PathBuf>,
    /// For a CARMEN reference: the raw log, to match scans by content.
    #[arg(long, requires = "reference")]
    pub original: Option<PathBuf>,
    /// With --reference: write each matched pose's error to this file
    /// (TSV: time, error, aligned estimate x y θ, reference x y θ), to see where
    /// a run leaves the reference.
    #[arg(long, requires = "reference")]
    pub errors: Option<PathBuf>,
    /// The log the trajectory was computed from: also score how crisp the
    /// map its scans make at the trajectory's poses is (mean map entropy,
    /// lower is crisper); with --reference, only on the scans the reference
    /// has a pose for (a GMapping log may hold a fifth of them), at both
    /// trajectories' poses. The scans are read as the run read them: the
    /// scan stream and range filter of --config (the `config.toml` a run
    /// writes next to its results), else the defaults (the first scan
    /// stream). Also: how straight the trajectory's headings are by the
    /// building's walls (the spread of time windows' mean wall offsets from
    /// the map's main direction, modulo 90°), likewise for the reference.
    #[arg(long)]
    pub log: Option<PathBuf>,
    /// With --log: the run's configuration, for its scan stream and range
    /// filter.
    #[arg(long, requires = "log")]
    pub config: Option<PathBuf>,
    /// With --log: the scan topic (default: the config's, else the first
    /// scan stream).
    #[arg(long, requires = "log")]
    pub scan_topic: Option<String>,
    /// With --log: write the wall heading's time windows to this file
    /// (TSV: window start in s, then for the estimate and for the
    /// reference the wall length in the band in m and its mean offset in
    /// degrees), to see where a map's headings turn.
    #[arg(long, requires = "log")]
    pub walls: Option<PathBuf>,
    /// With --log: the neighbourhood radius of the map entropy, m. It sets
    /// the scale judged: misplaced scans farther apart than this look like
    /// two crisp walls.
    #[arg(long, default_value_t = EntropyConfig::default().radius, requires = "log")]
    pub entropy_radius: f64,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// A figure of the estimate's map and, given a reference, of the
/// reference's, over the scans both place.
#[derive(Debug, serde::Serialize)]
struct Scored<T> {
    scans: usize,
    estimate: Option<T>,
    reference: Option<T>,
}

/// What `--log` prints: the map entropy and the wall heading.
struct Consistency {
    /// Whether a reference was scored too.
    with_reference: bool,
    entropy: Scored<MapEntropy>,
    walls: Scored<WallHeading>,
}

/// A scan is placed by the reference only at a reference pose's own stamp,
/// to within TUM's microseconds: a sparse reference is not interpolated,
/// and a log written in bursts (intel) stamps different scans 0.1 ms apart.
const REFERENCE_STAMP_TOLERANCE_NS: i64 = 1_000;

/// What `--log` scores: the log, read as the run read it, and the entropy's
/// settings.
struct Scoring<'a> {
    log: &'a std::path::Path,
    run: SlamConfig,
    entropy: EntropyConfig,
    /// Where the wall windows go (`--walls`).
    walls_out: Option<&'a std::path::Path>,
}

fn consistency(
    scoring: &Scoring,
    estimate: &eval::Trajectory,
    reference: Option<&eval::Trajectory>,
) -> anyhow::Result<Consistency> {
    let Scoring {
        log,
        run,
        entropy,
        walls_out,
    } = scoring;
    let scans = super::run_scans(super::open_log(log)?, run)
        .with_context(|| format!("cannot read {}", log.display()))?;
    // The first reference pose at or after `t − tolerance`, if within it.
    let at_reference = |t: i64| -> Option<Rigid2> {
        let r = reference?;
        let i = r.partition_point(|p| p.0 < t - REFERENCE_STAMP_TOLERANCE_NS);
        r.get(i)
            .filter(|p| p.0 <= t + REFERENCE_STAMP_TOLERANCE_NS)
            .map(|p| p.1)
    };
    let at_estimate = |t: i64| eval::trajectory::pose_at(estimate, t);
    // With a reference, the scans both trajectories place.
    let scans: Vec<_> = scans
        .into_iter()
        .filter(|(t, _)| {
            at_estimate(*t).is_some() && (reference.is_none() || at_reference(*t).is_some())
        })
        .collect();
    let segments = super::run_wall_segments(&scans);
    // Each trajectory's figure and the windows behind it, in one pass.
    let (estimate_walls, estimate_windows) = super::run_walls(&segments, estimate).unzip();
    let (reference_walls, reference_windows) = reference
        .and_then(|_| {
            walls::wall_heading_with_windows(&segments, at_reference, &WallConfig::default())
        })
        .unzip();
    if let Some(out) = walls_out {
        write_wall_windows(
            out,
            &estimate_windows.unwrap_or_default(),
            &reference_windows.unwrap_or_default(),
        )?;
    }
    Ok(Consistency {
        with_reference: reference.is_some(),
        entropy: Scored {
            scans: scans.len(),
            estimate: consistency::entropy_at(&scans, at_estimate, entropy),
            reference: reference
                .and_then(|_| consistency::entropy_at(&scans, at_reference, entropy)),
        },
        walls: Scored {
            scans: scans.len(),
            estimate: estimate_walls,
            reference: reference_walls,
        },
    })
}

fn print_consistency(c: &Consistency) {
    let (e, w) = (&c.entropy, &c.walls);
    let show = |e: &Option<MapEntropy>| {
        e.map_or("– (nothing to score)".to_string(), |e| {
            format!(
                "{:.4} nats ({} of {} points scored)",
                e.mean_entropy, e.scored, e.points
            )
        })
    };
    println!(
        "map entropy over {} scans (lower is crisper): estimate {}",
        e.scans,
        show(&e.estimate)
    );
    if c.with_reference {
        println!(
            "  the reference's poses, same scans: {}",
            show(&e.reference)
        );
    }
    let show = |w: &Option<WallHeading>| {
        w.map_or("– (no straight wall)".to_string(), |w| {
            format!(
                "{:.3}° over {} windows of {:.0} s ({:.0}% of the straight walls within ±{}°)",
                w.spread_deg,
                w.windows,
                WallConfig::default().window_s,
                100.0 * w.aligned_share,
                WallConfig::default().band_deg
            )
        })
    };
    println!(
        "wall heading spread over {} scans (lower is straighter): estimate {}",
        w.scans,
        show(&w.estimate)
    );
    if c.with_reference {
        println!(
            "  the reference's poses, same scans: {}",
            show(&w.reference)
        );
    }
}

/// `value` with the consistency figures added as `map_entropy` and
/// `wall_heading`, for JSON.
fn with_consistency(
    value: impl serde::Serialize,
    c: Option<&Consistency>,
) -> anyhow::Result<serde_json::Value> {
    let mut v = serde_json::to_value(value)?;
    if let (Some(c), Some(map)) = (c, v.as_object_mut()) {
        map.insert("map_entropy".into(), serde_json::to_value(&c.entropy)?);
        map.insert("wall_heading".into(), serde_json::to_value(&c.walls)?);
    }
    Ok(v)
}

/// Runs `eval`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let text = std::fs::read_to_string(&args.trajectory)
        .with_context(|| format!("cannot read {}", args.trajectory.display()))?;
    let traj =
        eval::read_tum(&text).map_err(|e| anyhow::anyhow!("{}: {e}", args.trajectory.display()))?;
    anyhow::ensure!(
        args.entropy_radius.is_finite() && (0.01..=5.0).contains(&args.entropy_radius),
        "--entropy-radius must be in 0.01..=5 m, got {}",
        args.entropy_radius
    );
    let scoring = match &args.log {
        Some(log) => {
            let mut run = super::load_config_file(args.config.as_deref())?;
            if args.scan_topic.is_some() {
                run.input.scan_topic.clone_from(&args.scan_topic);
            }
            let entropy = EntropyConfig {
                radius: args.entropy_radius,
                ..EntropyConfig::default()
            };
            Some(Scoring {
                log,
                run,
                entropy,
                walls_out: args.walls.as_deref(),
            })
        }
        None => None,
    };
    if let Some(path) = &args.relations {
        let e = eval::relation_errors(&traj, &super::load_relations(path)?);
        let c = scoring
            .as_ref()
            .map(|s| consistency(s, &traj, None))
            .transpose()?;
        if args.json {
            println!(
                "{}",
                serde_json::to_string_pretty(&with_consistency(e, c.as_ref())?)?
            );
        } else {
            println!(
                "relations: {} ({} outside the trajectory)",
                e.relations, e.skipped
            );
            println!(
                "abs. translational error: {:.4} ± {:.4} m",
                e.trans_abs_mean_m, e.trans_abs_std_m
            );
            println!(
                "sq. translational error:  {:.4} ± {:.4} m²",
                e.trans_sq_mean_m2, e.trans_sq_std_m2
            );
            println!(
                "abs. rotational error:    {:.3} ± {:.3} °",
                e.rot_abs_mean_deg, e.rot_abs_std_deg
            );
            println!(
                "sq. rotational error:     {:.3} ± {:.3} °²",
                e.rot_sq_mean_deg2, e.rot_sq_std_deg2
            );
            if let Some(c) = &c {
                print_consistency(c);
            }
        }
        return Ok(());
    }
    let Some(path) = &args.reference else {
        let Some(scoring) = &scoring else {
            anyhow::bail!("give --relations FILE, --reference FILE or --log LOG");
        };
        let c = consistency(scoring, &traj, None)?;
        if args.json {
            println!(
                "{}",
                serde_json::to_string_pretty(&with_consistency(serde_json::json!({}), Some(&c))?)?
            );
        } else {
            print_consistency(&c);
        }
        return Ok(());
    };
    let reference = super::load_reference(path, args.original.as_deref())?;
    let r = eval::ate_rpe(&traj, &reference)
        .context("fewer than two reference poses fall inside the trajectory")?;
    if let Some(out) = &args.errors {
        write_errors(out, &traj, &reference)?;
    }
    let c = scoring
        .as_ref()
        .map(|s| consistency(s, &traj, Some(&reference)))
        .transpose()?;
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&with_consistency(r, c.as_ref())?)?
        );
    } else {
        println!("reference poses matched: {}", r.matched);
        println!(
            "ATE: RMSE {:.4} m, mean {:.4} m, max {:.4} m",
            r.ate_rmse_m, r.ate_mean_m, r.ate_max_m
        );
        println!(
            "RPE: translation RMSE {:.4} m, rotation RMSE {:.3} °",
            r.rpe_trans_rmse_m, r.rpe_rot_rmse_deg
        );
        println!(
            "worst step between consecutive poses: {:.4} m off the reference's",
            r.max_step_error_m
        );
        if let Some(c) = &c {
            print_consistency(c);
        }
    }
    Ok(())
}

fn write_errors(
    out: &std::path::Path,
    estimate: &eval::Trajectory,
    reference: &eval::Trajectory,
) -> anyhow::Result<()> {
    use std::fmt::Write;
    let aligned = eval::trajectory::aligned_poses(estimate, reference).unwrap_or_default();
    let mut text = String::from("# t error_m x y theta ref_x ref_y ref_theta\n");
    for p in &aligned {
        let (e, r) = (p.estimate.translation, p.reference.translation);
        let _ = writeln!(
            text,
            "{:.6} {:.4} {:.4} {:.4} {:.5} {:.4} {:.4} {:.5}",
            p.time_ns as f64 * 1e-9,
            p.error_m(),
            e.x,
            e.y,
            p.estimate.rotation.angle(),
            r.x,
            r.y,
            p.reference.rotation.angle()
        );
    }
    std::fs::write(out, text).with_context(|| format!("cannot write {}", out.display()))
}

/// The estimate's wall windows beside the reference's (a window one of
/// them lacks has no wall and a `nan` offset; both start at the first
/// scan both place).
fn write_wall_windows(
    out: &std::path::Path,
    estimate: &[WallWindow],
    reference: &[WallWindow],
) -> anyhow::Result<()> {
    use std::collections::BTreeMap;
    use std::fmt::Write;
    // Keyed by the window's start stamp: both count from the same scan.
    let mut rows: BTreeMap<i64, (Option<&WallWindow>, Option<&WallWindow>)> = BTreeMap::new();
    for w in estimate {
        rows.entry(w.start_ns).or_default().0 = Some(w);
    }
    for w in reference {
        rows.entry(w.start_ns).or_default().1 = Some(w);
    }
    let mut text = String::from("# start_s wall_m offset_deg ref_wall_m ref_offset_deg\n");
    let cells = |w: &Option<&WallWindow>| {
        w.map_or("0.00 nan".to_string(), |w| {
            format!("{:.2} {:.4}", w.wall_m, w.offset_deg)
        })
    };
    for (e, r) in rows.values() {
        let Some(start_s) = e.or(*r).map(|w| w.start_s) else {
            continue;
        };
        let _ = writeln!(text, "{start_s:.1} {} {}", cells(e), cells(r));
    }
    std::fs::write(out, text).with_context(|| format!("cannot write {}", out.display()))
}
