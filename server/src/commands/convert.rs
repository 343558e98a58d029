//! `mapwright convert LOG OUT.mcap`: any supported log to a ROS 2 MCAP.

use std::io::BufWriter;
use std::path::PathBuf;

use anyhow::Context;
use mapwright_engine::logs::mcap_writer::convert;

/// Arguments of `convert`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The input log (any supported format); `-` for stdin.
    log: PathBuf,
    /// The MCAP file to write.
    out: PathBuf,
}

/// Runs `convert`. The output is written to a temporary file beside `out`
/// and renamed into place, so a failed conversion leaves no partial file.
pub fn run(args: Args) -> anyhow::Result<()> {
    let mut reader = super::open_log(&args.log)?;
    let dir = args
        .out
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(std::path::Path::new("."));
    let tmp = tempfile::NamedTempFile::new_in(dir)
        .with_context(|| format!("cannot create a file in {}", dir.display()))?;
    let stats = convert(reader.as_mut(), BufWriter::new(tmp.as_file()))
        .with_context(|| format!("converting {}", args.log.display()))?;
    tmp.persist(&args.out)
        .with_context(|| format!("cannot write {}", args.out.display()))?;
    for (topic, n) in &stats.written {
        println!("{topic}: {n} messages");
    }
    if stats.skipped > 0 {
        println!(
            "skipped {} messages of types with no ROS 2 equivalent",
            stats.skipped
        );
    }
    println!("wrote {}", args.out.display());
    Ok(())
}
