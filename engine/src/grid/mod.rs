//! Probability grids, submaps and the merged map.
//!
//! - [`ProbabilityGrid`] — occupancy probabilities on a growable grid with
//!   Cartographer's lookup-table odds updates and clamping;
//! - [`insert`] — ray casting of one scan (hits and free space) into a grid;
//! - [`submaps`] — the two active submaps a scan is inserted into;
//! - [`export`] — submaps merged at their optimised poses into one map,
//!   written as PGM + ROS map_server YAML and PNG.

pub mod export;
pub mod insert;
mod probability_grid;
pub mod submaps;

pub use probability_grid::{
    CellIndex, MAX_PROBABILITY, MAX_SIDE_CELLS, MIN_PROBABILITY, MapLimits, ProbabilityGrid,
    floor_i32, raw_weight,
};
