//! `compare --sweep KEY=V1,V2,…` (and `bench --sweep`, per dataset): the
//! comparison once per value of one config key, then each variant's
//! figures as mean ± sample std over the values. One run's figures scatter as much as the variants differ (a
//! small change of one weight can move a run between two kinds of map),
//! so means over a few nearby values compare the variants better than one
//! run each.

use std::path::Path;
use std::str::FromStr;

use mapwright_engine::eval::mean_std;
use mapwright_engine::slam::SlamConfig;

use super::compare::{self, Row, Truth, Variant};

/// One config key and the values it takes.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Sweep {
    /// Dotted TOML path, e.g. `local.least_squares.translation_weight`.
    pub key: String,
    /// The values as written (TOML: numbers, booleans, quoted strings).
    pub values: Vec<String>,
}

impl FromStr for Sweep {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        let (key, values) = s.split_once('=').ok_or(
            "expected KEY=V1,V2,… (e.g. local.least_squares.translation_weight=2.8,3.0,3.2)",
        )?;
        let values: Vec<String> = values.split(',').map(|v| v.trim().to_string()).collect();
        if key.trim().is_empty() || values.iter().any(String::is_empty) {
            return Err(format!("'{s}': a key and non-empty values are needed"));
        }
        Ok(Self {
            key: key.trim().to_string(),
            values,
        })
    }
}

impl Sweep {
    /// `base` with the key set to each value in turn; an error names the
    /// first value that is not valid there.
    pub fn configs(&self, base: &SlamConfig) -> anyhow::Result<Vec<SlamConfig>> {
        self.values
            .iter()
            .map(|v| {
                base.with_value(&self.key, v)
                    .map_err(|e| anyhow::anyhow!("--sweep {e}"))
            })
            .collect()
    }
}

/// A sweep's runs and each variant's spread over them (`sweep.json`).
#[derive(Debug, Clone, serde::Serialize)]
pub struct Report {
    /// What was swept.
    pub sweep: Sweep,
    /// One comparison per value, in the sweep's order.
    pub runs: Vec<ValueRuns>,
    /// Each variant's figures over the values.
    pub spreads: Vec<VariantSpread>,
}

/// One value's comparison.
#[derive(Debug, Clone, serde::Serialize)]
pub struct ValueRuns {
    /// The value as written.
    pub value: String,
    /// One row per variant.
    pub rows: Vec<Row>,
}

/// Runs `variants` on `log` once per value of the sweep's key over `base`,
/// each value into `out/KEY=VALUE` with its `compare.json` (and, with
/// `print`, its table on stdout), then writes `out/sweep.json`. Every
/// value is checked before the first run, so a typo costs nothing.
pub fn run(
    log: &Path,
    base: &SlamConfig,
    sweep: &Sweep,
    variants: &[Variant],
    truth: &Truth,
    out: &Path,
    print: bool,
) -> anyhow::Result<Report> {
    let configs = sweep.configs(base)?;
    let mut runs = Vec::new();
    for (value, config) in sweep.values.iter().zip(&configs) {
        eprintln!("{} = {value}", sweep.key);
        let dir = out.join(dir_name(&sweep.key, value));
        let rows = compare::run_variants(log, config, variants, truth, &dir)?;
        super::write_atomic(
            &dir.join("compare.json"),
            &serde_json::to_vec_pretty(&rows)?,
        )?;
        if print {
            println!("{} = {value}", sweep.key);
            print!("{}", compare::table(&rows));
        }
        runs.push(ValueRuns {
            value: value.clone(),
            rows,
        });
    }
    let report = Report {
        sweep: sweep.clone(),
        spreads: spreads(&runs),
        runs,
    };
    super::write_atomic(
        &out.join("sweep.json"),
        &serde_json::to_vec_pretty(&report)?,
    )?;
    Ok(report)
}

/// The directory of one value's runs: `KEY=VALUE`, with anything but
/// letters, digits and `._+-` (a quoted string's quotes, a path's slashes)
/// as `_`.
pub fn dir_name(key: &str, value: &str) -> String {
    format!("{key}={value}")
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || "._+-=".contains(c) {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// A figure's mean and sample standard deviation over the runs.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Spread {
    /// Mean.
    pub mean: f64,
    /// Sample standard deviation (0 for one run).
    pub std: f64,
}

impl Spread {
    /// Over every run, or None where any run lacks the figure.
    fn of(values: impl IntoIterator<Item = Option<f64>>) -> Option<Self> {
        let values: Option<Vec<f64>> = values.into_iter().collect();
        let (mean, std) = mean_std(&values.filter(|v| !v.is_empty())?);
        Some(Self { mean, std })
    }
}

/// One variant's figures over the sweep's runs.
#[derive(Debug, Clone, serde::Serialize)]
pub struct VariantSpread {
    /// Variant name.
    pub variant: String,
    /// Mean absolute relation error, translation, m.
    pub trans_abs_mean_m: Option<Spread>,
    /// Mean absolute relation error, rotation, degrees.
    pub rot_abs_mean_deg: Option<Spread>,
    /// ATE against the reference, m.
    pub ate_rmse_m: Option<Spread>,
    /// Mean map entropy, nats (lower is crisper).
    pub map_entropy: Option<Spread>,
    /// Wall-heading spread, degrees (lower is straighter).
    pub wall_spread_deg: Option<Spread>,
    /// Points matched per scan.
    pub points_matched: Option<Spread>,
    /// Real-time factor.
    pub realtime_factor: Option<Spread>,
}

/// Each variant's spread over `runs` (the same variants in the same
/// order in each).
fn spreads(runs: &[ValueRuns]) -> Vec<VariantSpread> {
    let Some(first) = runs.first() else {
        return Vec::new();
    };
    first
        .rows
        .iter()
        .enumerate()
        .map(|(i, row)| {
            let over = |f: fn(&Row) -> Option<f64>| Spread::of(runs.iter().map(|r| f(&r.rows[i])));
            VariantSpread {
                variant: row.variant.clone(),
                trans_abs_mean_m: over(|r| r.relations.map(|e| e.trans_abs_mean_m)),
                rot_abs_mean_deg: over(|r| r.relations.map(|e| e.rot_abs_mean_deg)),
                ate_rmse_m: over(|r| r.reference.map(|a| a.ate_rmse_m)),
                map_entropy: over(|r| r.map_entropy.map(|e| e.mean_entropy)),
                wall_spread_deg: over(|r| r.wall_heading.map(|w| w.spread_deg)),
                points_matched: over(|r| Some(r.run.points.matched)),
                realtime_factor: over(|r| Some(r.run.realtime_factor)),
            }
        })
        .collect()
}

/// The spreads as a table: mean ± std, and the means' change from the
/// first row.
pub fn table(sweep: &Sweep, spreads: &[VariantSpread]) -> String {
    use std::fmt::Write;
    let cell = |s: Option<Spread>, decimals: usize| {
        s.map_or("-".into(), |s| {
            format!("{:.decimals$} ±{:.decimals$}", s.mean, s.std)
        })
    };
    let change = |s: Option<Spread>, base: Option<Spread>| {
        compare::change(s.map(|s| s.mean), base.map(|b| b.mean))
    };
    let mut out = format!(
        "mean ± std over {} = {} ({} runs each)\n",
        sweep.key,
        sweep.values.join(", "),
        sweep.values.len()
    );
    let _ = writeln!(
        out,
        "{:<15} {:>17} {:>7} {:>15} {:>7} {:>17} {:>7} {:>15} {:>15} {:>13} {:>7}",
        "variant",
        "trans (m)",
        "Δ",
        "rot (°)",
        "Δ",
        "ATE (m)",
        "Δ",
        "MME",
        "walls (°)",
        "points",
        "Δ"
    );
    let first = spreads.first();
    for s in spreads {
        let _ = writeln!(
            out,
            "{:<15} {:>17} {:>7} {:>15} {:>7} {:>17} {:>7} {:>15} {:>15} {:>13} {:>7}",
            s.variant,
            cell(s.trans_abs_mean_m, 4),
            change(s.trans_abs_mean_m, first.and_then(|f| f.trans_abs_mean_m)),
            cell(s.rot_abs_mean_deg, 3),
            change(s.rot_abs_mean_deg, first.and_then(|f| f.rot_abs_mean_deg)),
            cell(s.ate_rmse_m, 4),
            change(s.ate_rmse_m, first.and_then(|f| f.ate_rmse_m)),
            cell(s.map_entropy, 3),
            cell(s.wall_spread_deg, 3),
            cell(s.points_matched, 1),
            change(s.points_matched, first.and_then(|f| f.points_matched)),
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_a_key_and_its_values() {
        let s: Sweep = "local.least_squares.translation_weight=2.8, 3.0,3.2"
            .parse()
            .unwrap();
        assert_eq!(s.key, "local.least_squares.translation_weight");
        assert_eq!(s.values, ["2.8", "3.0", "3.2"]);
        for bad in ["translation_weight", "=1,2", "k=", "k=1,,2"] {
            assert!(bad.parse::<Sweep>().is_err(), "{bad}");
        }
    }

    #[test]
    fn a_value_names_a_directory() {
        assert_eq!(dir_name("local.x", "2.8"), "local.x=2.8");
        assert_eq!(dir_name("motion_model", "\"ukf\""), "motion_model=_ukf_");
        assert_eq!(dir_name("a", "\"../b\""), "a=_.._b_");
    }

    #[test]
    fn a_spread_needs_the_figure_in_every_run() {
        let s = Spread::of([Some(1.0), Some(2.0), Some(3.0)]).unwrap();
        assert_eq!((s.mean, s.std), (2.0, 1.0));
        assert_eq!(Spread::of([Some(1.0), None]), None);
        assert_eq!(Spread::of([]), None);
    }
}
