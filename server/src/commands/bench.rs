//! `mapwright bench`: the Freiburg datasets end to end, one table beside
//! Cartographer's published figures.

use std::path::PathBuf;

use anyhow::Context;
use mapwright_engine::slam::SlamConfig;

use super::compare;
use super::sweep::{self, Sweep};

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
    /// Only these variants (baseline, aukf, weighted-voxel, improved; default all).
    #[arg(long, value_delimiter = ',')]
    pub variants: Vec<String>,
    /// Run each dataset once per value of one config key and print each
    /// variant's mean ± std over the values (as `compare --sweep`):
    /// `KEY=V1,V2,…`, KEY a dotted TOML path.
    #[arg(long)]
    pub sweep: Option<Sweep>,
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

/// One dataset: every variant's run and Cartographer's published figures.
#[derive(Debug, Clone, serde::Serialize)]
pub struct DatasetRows {
    /// Dataset name.
    pub dataset: String,
    /// Cartographer's published abs. translational / rotational error.
    pub published: Option<(f64, f64)>,
    /// One row per variant; ATE / RPE against the radish-corrected
    /// (GMapping) log.
    pub rows: Vec<compare::Row>,
}

/// One dataset swept over one key: every value's runs and the spreads.
#[derive(Debug, Clone, serde::Serialize)]
pub struct DatasetSweep {
    /// Dataset name.
    pub dataset: String,
    /// Cartographer's published abs. translational / rotational error.
    pub published: Option<(f64, f64)>,
    /// The sweep, as `compare --sweep` reports it.
    #[serde(flatten)]
    pub report: sweep::Report,
}

/// Runs the benchmark.
pub fn run(args: Args) -> anyhow::Result<()> {
    let config = super::load_config_file(args.config.as_deref())?;
    let variants = compare::Variant::select(&args.variants)?;
    if let Some(s) = &args.sweep {
        return run_sweep(&args, s, &config, &variants);
    }
    let mut all = Vec::new();
    for d in selected(&args) {
        let (log, truth) = load(&args, d)?;
        let rows = compare::run_variants(&log, &config, &variants, &truth, &args.out.join(d.name))?;
        all.push(DatasetRows {
            dataset: d.name.into(),
            published: d.published,
            rows,
        });
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&all)?);
    } else {
        print!("{}", table(&all));
    }
    Ok(())
}

/// `bench --sweep`: each dataset's sweep, then each one's spreads table.
fn run_sweep(
    args: &Args,
    s: &Sweep,
    config: &SlamConfig,
    variants: &[compare::Variant],
) -> anyhow::Result<()> {
    // Before any dataset is read, so a typo costs nothing.
    s.configs(config)?;
    let mut swept = Vec::new();
    for d in selected(args) {
        let (log, truth) = load(args, d)?;
        let report = sweep::run(
            &log,
            config,
            s,
            variants,
            &truth,
            &args.out.join(d.name),
            false,
        )?;
        swept.push(DatasetSweep {
            dataset: d.name.into(),
            published: d.published,
            report,
        });
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&swept)?);
        return Ok(());
    }
    for d in &swept {
        println!(
            "\n{} (Cartographer, published: {})",
            d.dataset,
            published(d.published)
        );
        print!("{}", sweep::table(s, &d.report.spreads));
    }
    println!(
        "every run's figures: {}/<dataset>/sweep.json",
        args.out.display()
    );
    Ok(())
}

/// The datasets `--only` names (all without it).
fn selected(args: &Args) -> impl Iterator<Item = &'static Dataset> + '_ {
    DATASETS
        .iter()
        .filter(|d| args.only.is_empty() || args.only.iter().any(|o| o == d.name))
}

/// A dataset's log path and what it is scored against: its relations,
/// where it has them, and its radish-corrected (GMapping) log.
fn load(args: &Args, d: &Dataset) -> anyhow::Result<(PathBuf, compare::Truth)> {
    let log = args.data.join(d.log);
    let truth = compare::Truth {
        relations: d
            .relations
            .map(|r| super::load_relations(&args.data.join(r)))
            .transpose()?,
        reference: Some(
            super::load_reference(&args.data.join(d.corrected), Some(&log))
                .with_context(|| format!("reading {}", d.corrected))?,
        ),
    };
    Ok((log, truth))
}

/// Cartographer's published figures as the tables head them.
fn published(figures: Option<(f64, f64)>) -> String {
    figures.map_or("-".into(), |(t, r)| format!("{t:.4} m, {r:.3}°"))
}

fn table(datasets: &[DatasetRows]) -> String {
    use std::fmt::Write;
    let mut out = String::new();
    for d in datasets {
        let _ = writeln!(
            out,
            "\n{} (Cartographer, published: {})",
            d.dataset,
            published(d.published)
        );
        out.push_str(&compare::table(&d.rows));
    }
    let _ = writeln!(
        out,
        "\nATE: RMSE after SE(2) alignment against the radish-corrected (GMapping) logs, scans matched by content."
    );
    let _ = writeln!(
        out,
        "Cartographer: Hess et al. 2016, Table II (relation errors, per-dataset tuned); intel and mit-csail have no relations here."
    );
    out
}
