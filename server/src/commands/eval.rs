//! `mapwright eval TRAJ`: relation errors against ground-truth relations, or
//! ATE / RPE against a reference trajectory.

use std::path::PathBuf;

use anyhow::Context;
use mapwright_engine::eval;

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
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// Runs `eval`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let text = std::fs::read_to_string(&args.trajectory)
        .with_context(|| format!("cannot read {}", args.trajectory.display()))?;
    let traj =
        eval::read_tum(&text).map_err(|e| anyhow::anyhow!("{}: {e}", args.trajectory.display()))?;
    if let Some(path) = &args.relations {
        let e = eval::relation_errors(&traj, &super::load_relations(path)?);
        if args.json {
            println!("{}", serde_json::to_string_pretty(&e)?);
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
        }
        return Ok(());
    }
    let Some(path) = &args.reference else {
        anyhow::bail!("give --relations FILE or --reference FILE");
    };
    let reference = super::load_reference(path, args.original.as_deref())?;
    let r = eval::ate_rpe(&traj, &reference)
        .context("fewer than two reference poses fall inside the trajectory")?;
    if let Some(out) = &args.errors {
        write_errors(out, &traj, &reference)?;
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&r)?);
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
