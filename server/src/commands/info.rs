//! `mapwright info LOG`: format, time span and per-stream figures.

use std::path::PathBuf;

use anyhow::Context;
use mapwright_engine::logs::summary::{LogSummary, summarize};

/// Arguments of `info`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The log: ROS 2 MCAP, ROS 1 bag or CARMEN, optionally gzipped; `-` for stdin.
    log: PathBuf,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
}

/// Runs `info`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let mut reader = super::open_log(&args.log)?;
    let summary =
        summarize(reader.as_mut()).with_context(|| format!("reading {}", args.log.display()))?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        print!("{}", table(&summary));
    }
    Ok(())
}

fn table(s: &LogSummary) -> String {
    use std::fmt::Write;
    let mut out = String::new();
    let _ = writeln!(out, "format:   {}", s.format);
    let _ = writeln!(out, "start:    {:.6} s", s.start_s);
    let _ = writeln!(out, "end:      {:.6} s", s.end_s);
    let _ = writeln!(out, "duration: {:.3} s", s.duration_s);
    let _ = writeln!(out, "messages: {}", s.messages);
    let _ = writeln!(out);
    let _ = writeln!(
        out,
        "{:<34} {:<28} {:>9} {:>10} {:>11}",
        "topic", "type", "count", "rate [Hz]", "beams"
    );
    for st in &s.streams {
        let beams = match st.beams {
            Some((lo, hi)) if lo == hi => lo.to_string(),
            Some((lo, hi)) => format!("{lo}-{hi}"),
            None => String::new(),
        };
        let _ = writeln!(
            out,
            "{:<34} {:<28} {:>9} {:>10.2} {:>11}",
            st.topic, st.message_type, st.count, st.mean_rate_hz, beams
        );
        if st.with_odom_pose > 0 {
            let _ = writeln!(
                out,
                "{:<34} ({} scans carry an odometry pose)",
                "", st.with_odom_pose
            );
        }
        for pair in &st.frames {
            let _ = writeln!(out, "{:<34} {pair}", "");
        }
    }
    out
}
