//! One module per subcommand.

pub mod convert;
pub mod info;

use std::path::Path;

use anyhow::Context;
use mapwright_engine::logs::{self, LogReader};

/// Opens a log file (or standard input for `-`) with format detection.
pub fn open_log(path: &Path) -> anyhow::Result<Box<dyn LogReader>> {
    if path == Path::new("-") {
        return Ok(logs::open(std::io::stdin())?);
    }
    let file =
        std::fs::File::open(path).with_context(|| format!("cannot open {}", path.display()))?;
    logs::open(file).with_context(|| format!("cannot read {}", path.display()))
}
