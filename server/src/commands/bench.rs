//! `mapwright bench`: the Freiburg datasets end to end, one table beside
//! Cartographer's published figures.

use std::path::PathBuf;

use anyhow::Context;
use mapwright_engine::eval::{self, relations, trajectory};

use super::run::{Summary, run_to_dir};

/// Arguments of `bench`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Where the shared data lives.
    #[arg(long, default_value = "../shared/data")]
    pub data: PathBuf,
    /// Where each run's results go.
    #[arg(long, default_value = "out/bench")]
    pub out: PathBuf,
    /// TOML file overriding configuration defaults (one config for all datasets).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Only these datasets (aces, intel, mit-csail).
    #[arg(long, value_delimiter = ',')]
    pub only: Vec<String>,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

struct Dataset {
    name: &'static str,
    log: &'static str,
    relations: Option<&'static str>,
    corrected: &'static str,
    /// Cartographer, Hess et al. 2016, Table II: abs. translational (m), abs. rotational (°).
    published: Option<(f64, f64)>,
}

const DATASETS: &[Dataset] = &[
    Dataset {
        name: "aces",
        log: "aces/aces.clf.gz",
        relations: Some("aces/aces.relations"),
        corrected: "radish-corrected/aces-corrected.log.gz",
        published: Some((0.0375, 0.373)),
    },
    Dataset {
        name: "intel",
        log: "intel/intel.clf.gz",
        relations: None,
        corrected: "radish-corrected/intel-corrected.log.gz",
        published: Some((0.0229, 0.453)),
    },
    Dataset {
        name: "mit-csail",
        log: "mit-csail/mit-csail.clf.gz",
        relations: None,
        corrected: "radish-corrected/csail-corrected.log.gz",
        published: Some((0.0319, 0.369)),
    },
];

/// One row of the table.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Row {
    /// Dataset name.
    pub dataset: String,
    /// Relation errors, where relations exist.
    pub relations: Option<eval::RelationErrors>,
    /// ATE / RPE against the radish-corrected (GMapping) log.
    pub reference: Option<trajectory::AteRpe>,
    /// The run's summary.
    pub run: Summary,
    /// Cartographer's published abs. translational / rotational error.
    pub published: Option<(f64, f64)>,
}

/// Runs the benchmark.
pub fn run(args: Args) -> anyhow::Result<()> {
    let config = match &args.config {
        Some(p) => mapwright_engine::slam::SlamConfig::from_toml(&std::fs::read_to_string(p)?)
            .map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?,
        None => mapwright_engine::slam::SlamConfig::default(),
    };
    let mut rows = Vec::new();
    for d in DATASETS
        .iter()
        .filter(|d| args.only.is_empty() || args.only.iter().any(|o| o == d.name))
    {
        let log = args.data.join(d.log);
        eprintln!("{}: mapping {} …", d.name, log.display());
        let (result, summary) = run_to_dir(&log, &config, &args.out.join(d.name), true)?;
        let relations = match d.relations {
            Some(rel) => {
                let text = std::fs::read_to_string(args.data.join(rel))
                    .with_context(|| format!("reading {rel}"))?;
                let rels = relations::read_relations(&text).map_err(anyhow::Error::msg)?;
                Some(eval::relation_errors(&result.trajectory, &rels))
            }
            None => None,
        };
        let mut corrected = super::open_log(&args.data.join(d.corrected))?;
        let mut original = super::open_log(&log)?;
        let reference =
            trajectory::reference_from_corrected(corrected.as_mut(), original.as_mut())?;
        let reference = eval::ate_rpe(&result.trajectory, &reference);
        rows.push(Row {
            dataset: d.name.into(),
            relations,
            reference,
            run: summary,
            published: d.published,
        });
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&rows)?);
    } else {
        print!("{}", table(&rows));
    }
    Ok(())
}

fn table(rows: &[Row]) -> String {
    use std::fmt::Write;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{:<10} {:<9} {:>5} {:>17} {:>15} {:>17} {:>8} {:>7} {:>8} {:>6} {:>5}",
        "dataset",
        "mode",
        "rels",
        "trans abs (m)",
        "rot abs (°)",
        "Cartographer",
        "ATE (m)",
        "wall s",
        "× real",
        "RSS",
        "LCs"
    );
    for r in rows {
        let (rels, t, ro) = match &r.relations {
            Some(e) => (
                e.relations.to_string(),
                format!("{:.4} ± {:.4}", e.trans_abs_mean_m, e.trans_abs_std_m),
                format!("{:.3} ± {:.3}", e.rot_abs_mean_deg, e.rot_abs_std_deg),
            ),
            None => ("-".into(), "-".into(), "-".into()),
        };
        let published = r
            .published
            .map_or("-".into(), |(t, ro)| format!("{t:.4} m {ro:.3}°"));
        let ate = r
            .reference
            .map_or("-".into(), |a| format!("{:.3}", a.ate_rmse_m));
        let _ = writeln!(
            out,
            "{:<10} {:<9} {:>5} {:>17} {:>15} {:>17} {:>8} {:>7.1} {:>7.1}× {:>4.0}Mi {:>5}",
            r.dataset,
            format!("{:?}", r.run.mode).to_lowercase(),
            rels,
            t,
            ro,
            published,
            ate,
            r.run.wall_s,
            r.run.realtime_factor,
            r.run.peak_rss_mib,
            r.run.loop_closures
        );
    }
    let _ = writeln!(
        out,
        "ATE: RMSE after SE(2) alignment against the radish-corrected (GMapping) logs, scans matched by content."
    );
    let _ = writeln!(
        out,
        "Cartographer: Hess et al. 2016, Table II (relation errors, per-dataset tuned); intel and mit-csail have no relations here."
    );
    out
}
