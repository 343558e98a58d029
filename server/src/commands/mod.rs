//! One module per subcommand.

pub mod bench;
pub mod compare;
pub mod convert;
pub mod eval;
pub mod fuse;
pub mod info;
pub mod run;
pub mod simulate;
pub mod stream;
pub mod sweep;

use std::path::Path;

use anyhow::Context;
use mapwright_engine::eval::Trajectory;
use mapwright_engine::eval::consistency::{self, EntropyConfig, MapEntropy, StampedPoints};
use mapwright_engine::eval::walls::{self, Wall, WallConfig, WallHeading, WallWindow};
use mapwright_engine::eval::{relations, trajectory};
use mapwright_engine::logs::{self, LogError, LogReader};
use mapwright_engine::slam::SlamConfig;

/// A log's scans as a run with `config` matched them (its scan stream and
/// range filter), for the map entropy.
pub fn run_scans(
    reader: Box<dyn LogReader + '_>,
    config: &SlamConfig,
) -> Result<Vec<StampedPoints>, LogError> {
    consistency::read_scans(reader, config.input.clone(), &config.local.range_filter)
}

/// The map entropy of `scans` placed at a run's `trajectory` (its scan
/// poses by their logged stamps), as `run`'s summary and `compare` give it.
pub fn run_entropy(scans: &[StampedPoints], trajectory: &Trajectory) -> Option<MapEntropy> {
    consistency::entropy_at(
        scans,
        |t| trajectory::pose_at(trajectory, t),
        &EntropyConfig::default(),
    )
}

/// The straight walls of each of `scans`, in its sensor's frame: fitted once
/// and scored at any number of trajectories ([`run_walls`]).
pub fn run_wall_segments(scans: &[StampedPoints]) -> Vec<(i64, Vec<Wall>)> {
    walls::walls_of(scans, &WallConfig::default())
}

/// How straight a run's headings are by the building's walls: the
/// wall-heading spread of the scans' `segments` ([`run_wall_segments`])
/// placed at its `trajectory`, and the time windows behind it, as `run`'s
/// summary and `compare` give them.
pub fn run_walls(
    segments: &[(i64, Vec<Wall>)],
    trajectory: &Trajectory,
) -> Option<(WallHeading, Vec<WallWindow>)> {
    walls::wall_heading_with_windows(
        segments,
        |t| trajectory::pose_at(trajectory, t),
        &WallConfig::default(),
    )
}

/// Opens a log file, a ROS 2 bag directory, or standard input for `-`,
/// with format detection.
pub fn open_log(path: &Path) -> anyhow::Result<Box<dyn LogReader>> {
    if path == Path::new("-") {
        return Ok(logs::open(std::io::stdin())?);
    }
    std::fs::metadata(path).with_context(|| format!("cannot open {}", path.display()))?;
    logs::open_path(path).with_context(|| format!("cannot read {}", path.display()))
}

/// Writes a file atomically: a temporary file beside it, fsync, rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    use std::io::Write;
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let mut tmp = tempfile::NamedTempFile::new_in(dir)
        .with_context(|| format!("cannot write in {}", dir.display()))?;
    tmp.write_all(bytes)?;
    tmp.as_file().sync_all()?;
    tmp.persist(path)
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}

/// The configuration: defaults, overridden by a TOML file if given.
pub fn load_config_file(path: Option<&Path>) -> anyhow::Result<SlamConfig> {
    let Some(p) = path else {
        return Ok(SlamConfig::default());
    };
    let text =
        std::fs::read_to_string(p).with_context(|| format!("cannot read {}", p.display()))?;
    SlamConfig::from_toml(&text).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))
}

/// `base/<log name without extensions>`: where a command writes for a log
/// when no `--out` is given.
pub fn default_out(base: &Path, log: &Path) -> std::path::PathBuf {
    let name = log.file_name().and_then(|s| s.to_str()).unwrap_or("log");
    base.join(name.split('.').next().unwrap_or(name))
}

/// Reads a ground-truth relations file.
pub fn load_relations(path: &Path) -> anyhow::Result<Vec<relations::Relation>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    relations::read_relations(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}

/// Reads a reference trajectory: TUM, or — given `original`, the raw log
/// the estimate was computed from — a corrected CARMEN log matched to it by
/// scan content.
pub fn load_reference(
    path: &Path,
    original: Option<&Path>,
) -> anyhow::Result<trajectory::Trajectory> {
    match original {
        Some(orig) => {
            let mut corrected = open_log(path)?;
            let mut original = open_log(orig)?;
            Ok(trajectory::reference_from_corrected(
                corrected.as_mut(),
                original.as_mut(),
            )?)
        }
        None => {
            let tum = std::fs::read_to_string(path)
                .map_err(anyhow::Error::from)
                .and_then(|text| trajectory::read_tum(&text).map_err(|e| anyhow::anyhow!(e)));
            tum.map_err(|e| {
                if open_log(path).is_ok() {
                    anyhow::anyhow!(
                        "{} is a log, not a TUM trajectory: for a corrected log give \
                         --original, the raw log the trajectory was computed from",
                        path.display()
                    )
                } else {
                    e.context(format!(
                        "cannot read {} as a TUM trajectory",
                        path.display()
                    ))
                }
            })
        }
    }
}
