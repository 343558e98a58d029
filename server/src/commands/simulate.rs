//! `mapwright simulate`: the paper's fusion experiment (§IV.A, Table I) —
//! plain fusion, `ukf` and `aukf` on simulated IMU and wheel odometry, scored
//! against ground truth over many seeds.

use std::path::PathBuf;
use std::time::Instant;

use mapwright_engine::eval;
use mapwright_engine::fusion::fuser::FilterKind;
use mapwright_engine::fusion::ukf::{Ukf, UkfConfig};
use mapwright_engine::parallel;
use mapwright_engine::sim::{self, RunErrors, Scenario};
use serde_json::json;

/// Arguments of `simulate`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Noise scenario: gaussian, heavy-tailed, slip or bias; all four if not given.
    #[arg(long)]
    pub scenario: Option<Scenario>,
    /// Number of seeds (runs) per scenario. One run's error is mostly its
    /// heading's random walk, so a mean over 20 seeds moves by 15 % from
    /// one set of seeds to the next; 200 take about 4 s per scenario on 2
    /// cores.
    #[arg(long, default_value_t = 200)]
    pub seeds: u64,
    /// Configuration TOML (its `[fusion]` table is used); defaults if not given.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Print JSON (one object per scenario).
    #[arg(long)]
    pub json: bool,
}

/// A column of the table: its JSON name and how to read it.
type Metric = (&'static str, fn(&RunErrors) -> f64);

const METRICS: [Metric; 5] = [
    ("x_max_m", |e| e.x_max_m),
    ("x_mean_m", |e| e.x_mean_m),
    ("y_max_m", |e| e.y_max_m),
    ("y_mean_m", |e| e.y_mean_m),
    ("pos_rmse_m", |e| e.pos_rmse_m),
];

/// Runs `simulate`.
pub fn run(args: Args) -> anyhow::Result<()> {
    anyhow::ensure!(
        (2..=10_000).contains(&args.seeds),
        "--seeds must be in 2..=10000"
    );
    let config = super::load_config_file(args.config.as_deref())?.fusion;
    let scenarios = args.scenario.map_or(Scenario::ALL.to_vec(), |s| vec![s]);
    let mut out = Vec::new();
    for scenario in scenarios {
        let runs = run_seeds(scenario, args.seeds, &config);
        if args.json {
            let mut filters = serde_json::Map::new();
            for (i, kind) in FilterKind::ALL.iter().enumerate() {
                let mut m = serde_json::Map::new();
                for (name, get) in METRICS {
                    let values: Vec<f64> = runs.iter().map(|r| get(&r[i])).collect();
                    m.insert(name.into(), json!(eval::mean_std(&values).0));
                }
                filters.insert(kind.name().into(), m.into());
            }
            out.push(json!({"scenario": scenario.name(), "seeds": args.seeds, "filters": filters}));
        } else {
            print_table(scenario, args.seeds, &runs);
        }
    }
    if args.json {
        let value = if out.len() == 1 {
            out.remove(0)
        } else {
            out.into()
        };
        println!("{}", serde_json::to_string_pretty(&value)?);
    } else {
        println!("aukf predict + update: {:.2} µs", step_cost_us(&config));
    }
    Ok(())
}

/// Runs the seeds on all cores; results in seed order.
fn run_seeds(scenario: Scenario, seeds: u64, config: &UkfConfig) -> Vec<[RunErrors; 3]> {
    let seeds: Vec<u64> = (0..seeds).collect();
    parallel::map_in_order(&seeds, 0, |&seed| sim::run(scenario, seed, config))
}

fn print_table(scenario: Scenario, seeds: u64, runs: &[[RunErrors; 3]]) {
    println!(
        "scenario {}: {seeds} seeds, errors against ground truth, mean ± std over seeds",
        scenario.name()
    );
    println!(
        "{:<6} {:>15} {:>15} {:>15} {:>15} {:>15}",
        "filter", "x max [m]", "x mean [m]", "y max [m]", "y mean [m]", "pos RMSE [m]"
    );
    for (i, kind) in FilterKind::ALL.iter().enumerate() {
        print!("{:<6}", kind.name());
        for (_, get) in METRICS {
            let values: Vec<f64> = runs.iter().map(|r| get(&r[i])).collect();
            let (m, s) = eval::mean_std(&values);
            print!(" {:>15}", format!("{m:.3} ± {s:.3}"));
        }
        println!();
    }
    println!();
}

/// Wall time of one predict (10 ms) + odometry update of the adaptive filter.
fn step_cost_us(config: &UkfConfig) -> f64 {
    let mut f = Ukf::adaptive(config.clone());
    let n = 20_000;
    let start = Instant::now();
    for i in 0..n {
        f.predict(0.01, Some(0.1));
        let v = 1.0 + 0.01 * f64::from(i % 7);
        std::hint::black_box(f.update_odometry(v, 0.1));
    }
    start.elapsed().as_secs_f64() * 1e6 / f64::from(n)
}
