//! `mapwright compare LOG`: the paper's Table III/IV — baseline, improved
//! and the two single-improvement ablations on one log, in one process,
//! scored against relations or a reference trajectory, and, with no
//! reference needed, by how crisp each map is (mean map entropy) and how
//! straight its headings are by the building's walls.

use std::path::{Path, PathBuf};

use mapwright_engine::eval::consistency::MapEntropy;
use mapwright_engine::eval::walls::WallHeading;
use mapwright_engine::eval::{self, RelationErrors, relations::Relation, trajectory};
use mapwright_engine::slam::{Mode, MotionModelKind, PointFilterKind, SlamConfig};

use super::run::{Summary, run_to_dir};
use super::sweep::{self, Sweep};

/// Arguments of `compare`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The log (ROS 2 MCAP, ROS 1 bag or CARMEN; gzip accepted).
    pub log: PathBuf,
    /// Ground-truth relations (Kümmerle et al. format).
    #[arg(long)]
    pub relations: Option<PathBuf>,
    /// Reference trajectory: TUM, or a corrected CARMEN log of LOG.
    #[arg(long)]
    pub reference: Option<PathBuf>,
    /// TOML file overriding configuration defaults (shared by every variant).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Where each variant's results go (default: out/compare/STEM, STEM the
    /// log's file name without extensions).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Only these variants (baseline, aukf, weighted-voxel, improved).
    #[arg(long, value_delimiter = ',')]
    pub only: Vec<String>,
    /// Compare once per value of one config key, then print each
    /// variant's mean ± std over the values: `KEY=V1,V2,…`, KEY a dotted
    /// TOML path (e.g. `local.least_squares.translation_weight=2.8,3.0,3.2`);
    /// each value's runs go to OUT/KEY=VALUE.
    #[arg(long)]
    pub sweep: Option<Sweep>,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// A pipeline variant: a mode with its two switches set explicitly.
#[derive(Debug, Clone, Copy)]
pub struct Variant {
    /// Name in tables and output directories.
    pub name: &'static str,
    /// The mode label.
    pub mode: Mode,
    /// The motion model.
    pub motion_model: MotionModelKind,
    /// The point filter.
    pub point_filter: PointFilterKind,
}

/// Baseline, each improvement alone, and both (the improved mode).
pub const VARIANTS: [Variant; 4] = [
    Variant {
        name: "baseline",
        mode: Mode::Baseline,
        motion_model: MotionModelKind::Extrapolator,
        point_filter: PointFilterKind::AdaptiveVoxel,
    },
    Variant {
        name: "aukf",
        mode: Mode::Baseline,
        motion_model: MotionModelKind::Aukf,
        point_filter: PointFilterKind::AdaptiveVoxel,
    },
    Variant {
        name: "weighted-voxel",
        mode: Mode::Baseline,
        motion_model: MotionModelKind::Extrapolator,
        point_filter: PointFilterKind::WeightedVoxel,
    },
    Variant {
        name: "improved",
        mode: Mode::Improved,
        motion_model: MotionModelKind::Aukf,
        point_filter: PointFilterKind::WeightedVoxel,
    },
];

impl Variant {
    /// `base` with this variant's mode and switches.
    pub fn config(&self, base: &SlamConfig) -> SlamConfig {
        let mut c = base.clone();
        c.mode = self.mode;
        c.motion_model = Some(self.motion_model);
        c.local.point_filter = Some(self.point_filter);
        c
    }

    /// The variants named in `only` (all when empty); an unknown name is an error.
    pub fn select(only: &[String]) -> anyhow::Result<Vec<Variant>> {
        if let Some(bad) = only.iter().find(|o| !VARIANTS.iter().any(|v| v.name == *o)) {
            let names: Vec<&str> = VARIANTS.iter().map(|v| v.name).collect();
            anyhow::bail!("unknown variant '{bad}' (variants: {})", names.join(", "));
        }
        Ok(VARIANTS
            .into_iter()
            .filter(|v| only.is_empty() || only.iter().any(|o| o == v.name))
            .collect())
    }
}

/// One variant's run and scores.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Row {
    /// Variant name.
    pub variant: String,
    /// Relation errors, if relations were given.
    pub relations: Option<RelationErrors>,
    /// ATE / RPE, if a reference was given.
    pub reference: Option<trajectory::AteRpe>,
    /// The mean map entropy of the log's scans at the run's poses
    /// ([`mapwright_engine::eval::consistency::EntropyConfig::default`]);
    /// lower is crisper.
    pub map_entropy: Option<MapEntropy>,
    /// How straight the run's headings are by the building's walls
    /// ([`mapwright_engine::eval::walls`]); lower is straighter.
    pub wall_heading: Option<WallHeading>,
    /// The run's summary.
    pub run: Summary,
}

/// What a trajectory is scored against.
#[derive(Default)]
pub struct Truth {
    /// Ground-truth relations.
    pub relations: Option<Vec<Relation>>,
    /// A reference trajectory.
    pub reference: Option<trajectory::Trajectory>,
}

/// Runs `variants` on `log` into `out/<variant>` and scores each.
pub fn run_variants(
    log: &Path,
    base: &SlamConfig,
    variants: &[Variant],
    truth: &Truth,
    out: &Path,
) -> anyhow::Result<Vec<Row>> {
    let mut rows = Vec::new();
    let mut trajectories = Vec::new();
    for v in variants {
        eprintln!("{}: mapping {} …", v.name, log.display());
        let (result, run) = run_to_dir(log, &v.config(base), &out.join(v.name), true, false)?;
        let scored = result.logged(&result.scan_trajectory);
        rows.push(Row {
            variant: v.name.into(),
            relations: truth
                .relations
                .as_ref()
                .map(|r| eval::relation_errors(&scored, r)),
            reference: truth
                .reference
                .as_ref()
                .and_then(|r| eval::ate_rpe(&scored, r)),
            map_entropy: None,
            wall_heading: None,
            run,
        });
        trajectories.push(scored);
    }
    // After the runs, so that the scans held here count in no run's peak RSS.
    // The scans the runs matched: the config's stream and range filter.
    let scans = super::run_scans(super::open_log(log)?, base)?;
    let segments = super::run_wall_segments(&scans);
    for (row, scored) in rows.iter_mut().zip(&trajectories) {
        row.map_entropy = super::run_entropy(&scans, scored);
        row.wall_heading = super::run_walls(&segments, scored).map(|(heading, _)| heading);
    }
    Ok(rows)
}

/// Runs `compare`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let base = super::load_config_file(args.config.as_deref())?;
    let variants = Variant::select(&args.only)?;
    let truth = Truth {
        relations: args
            .relations
            .as_deref()
            .map(super::load_relations)
            .transpose()?,
        reference: args
            .reference
            .as_deref()
            .map(|r| load_reference_for(r, &args.log))
            .transpose()?,
    };
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| super::default_out(Path::new("out/compare"), &args.log));
    if let Some(sweep) = &args.sweep {
        let report = sweep::run(&args.log, &base, sweep, &variants, &truth, &out, !args.json)?;
        if args.json {
            println!("{}", serde_json::to_string_pretty(&report)?);
        } else {
            print!("\n{}", sweep::table(sweep, &report.spreads));
            println!(
                "wrote {}/{{{}=<value>/…, sweep.json}}",
                out.display(),
                sweep.key
            );
        }
        return Ok(());
    }
    let rows = run_variants(&args.log, &base, &variants, &truth, &out)?;
    super::write_atomic(
        &out.join("compare.json"),
        &serde_json::to_vec_pretty(&rows)?,
    )?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&rows)?);
    } else {
        print!("{}", table(&rows));
        println!("wrote {}/{{<variant>/…, compare.json}}", out.display());
    }
    Ok(())
}

/// A TUM reference, or else a corrected CARMEN log of `log`.
fn load_reference_for(reference: &Path, log: &Path) -> anyhow::Result<trajectory::Trajectory> {
    super::load_reference(reference, None).or_else(|tum_error| {
        super::load_reference(reference, Some(log)).map_err(|log_error| {
            anyhow::anyhow!(
                "{} is neither a TUM trajectory ({tum_error}) nor a corrected log of the input ({log_error})",
                reference.display()
            )
        })
    })
}

/// `value`'s change from `base`, percent ("-" without both, or for a base
/// of 0).
pub fn change(value: Option<f64>, base: Option<f64>) -> String {
    match (value, base) {
        (Some(v), Some(b)) if b > 0.0 => format!("{:+.1}%", 100.0 * (v - b) / b),
        _ => "-".into(),
    }
}

fn fmt(v: Option<f64>, decimals: usize) -> String {
    v.map_or("-".into(), |v| format!("{v:.decimals$}"))
}

/// The table: absolute and RMS errors, their change from the first row,
/// points matched per scan, wall time, real-time factor and peak RSS.
pub fn table(rows: &[Row]) -> String {
    use std::fmt::Write;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{:<15} {:>9} {:>8} {:>9} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>7} {:>7} {:>8}",
        "variant",
        "trans (m)",
        "Δ",
        "RMS (m)",
        "rot (°)",
        "Δ",
        "RMS (°)",
        "ATE (m)",
        "Δ",
        "step (m)",
        "MME",
        "walls (°)",
        "points",
        "Δ",
        "wall s",
        "× real",
        "peak MiB"
    );
    let first = rows.first();
    let trans = |r: &Row| r.relations.as_ref().map(|e| e.trans_abs_mean_m);
    let rot = |r: &Row| r.relations.as_ref().map(|e| e.rot_abs_mean_deg);
    let ate = |r: &Row| r.reference.map(|a| a.ate_rmse_m);
    let points = |r: &Row| Some(r.run.points.matched);
    for r in rows {
        let base = |f: &dyn Fn(&Row) -> Option<f64>| first.and_then(f);
        let _ = writeln!(
            out,
            "{:<15} {:>9} {:>8} {:>9} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8.1} {:>8} {:>7.1} {:>6.1}× {:>8.0}",
            r.variant,
            fmt(trans(r), 4),
            change(trans(r), base(&trans)),
            fmt(r.relations.as_ref().map(|e| e.trans_sq_mean_m2.sqrt()), 4),
            fmt(rot(r), 3),
            change(rot(r), base(&rot)),
            fmt(r.relations.as_ref().map(|e| e.rot_sq_mean_deg2.sqrt()), 3),
            fmt(ate(r), 4),
            change(ate(r), base(&ate)),
            fmt(r.reference.map(|a| a.max_step_error_m), 3),
            fmt(r.map_entropy.map(|e| e.mean_entropy), 3),
            fmt(r.wall_heading.map(|w| w.spread_deg), 3),
            r.run.points.matched,
            change(points(r), base(&points)),
            r.run.wall_s,
            r.run.realtime_factor,
            r.run.peak_rss_mib,
        );
    }
    let _ = writeln!(
        out,
        "Scored on every scan's pose (scans.tum), not only the graph's nodes. trans / rot: mean absolute relation error; RMS: root mean square; Δ: change from the first row; step: the worst step between consecutive poses, off the reference's; MME: mean map entropy of the log's scans at the run's poses, nats within 0.3 m, lower is crisper (no reference needed); walls: the spread of 20 s windows' mean wall offsets from the map's main direction modulo 90°, lower is straighter (no reference needed; judges headings only, where walls meet at right angles); points: matched per scan; peak MiB: the process's peak RSS during that run (the variants run in one process; memory its allocator kept from earlier runs counts too)."
    );
    out
}
