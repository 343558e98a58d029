//! `mapwright`: inspect, convert and map robot logs from the command line.

mod allocator;
mod commands;
mod serve;
mod sigpipe;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// Mapwright — 2D LiDAR mapping for ROS 2 MCAP, ROS 1 bags and CARMEN logs.
#[derive(Debug, Parser)]
#[command(name = "mapwright", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Print a log's format, time span and streams.
    Info(commands::info::Args),
    /// Convert any supported log to a ROS 2 MCAP (CDR, zstd chunks).
    Convert(commands::convert::Args),
    /// Run SLAM on a log: map (PGM + YAML, PNG), trajectory (TUM), summary.
    Run(commands::run::Args),
    /// Evaluate a trajectory against relations or a reference trajectory.
    Eval(commands::eval::Args),
    /// Baseline, improved and the two ablations on one log, one table.
    Compare(commands::compare::Args),
    /// Run aces, intel and mit-csail and print one table beside Cartographer's figures.
    Bench(commands::bench::Args),
    /// Fuse IMU and wheel odometry only (no laser) with plain fusion, UKF or AUKF.
    Fuse(commands::fuse::Args),
    /// Serve the web app and the REST API: sessions, uploads, downloads.
    Serve(serve::Args),
    /// Replay a log to a server in real time, as a robot would.
    Stream(commands::stream::Args),
    /// The fusion experiment: plain fusion, UKF and AUKF on simulated IMU and odometry.
    Simulate(commands::simulate::Args),
}

fn main() -> ExitCode {
    allocator::hold_mmap_threshold();
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_env("MAPWRIGHT_LOG")
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    if !matches!(cli.command, Command::Serve(_)) {
        sigpipe::end_quietly_on_a_closed_pipe();
    }
    let result = match cli.command {
        Command::Info(args) => commands::info::run(args),
        Command::Convert(args) => commands::convert::run(args),
        Command::Run(args) => commands::run::run(args),
        Command::Eval(args) => commands::eval::run(args),
        Command::Compare(args) => commands::compare::run(args),
        Command::Bench(args) => commands::bench::run(args),
        Command::Fuse(args) => commands::fuse::run(args),
        Command::Serve(args) => serve::run(args),
        Command::Stream(args) => commands::stream::run(args),
        Command::Simulate(args) => commands::simulate::run(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
