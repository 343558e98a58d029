//! Scan matching: finding the pose that best places a scan's points in a
//! probability grid.
//!
//! - [`least_squares`] — Gauss–Newton / Levenberg–Marquardt on the
//!   bicubically interpolated grid, eq. (2) of the paper (Cartographer's
//!   Ceres scan matcher);
//! - [`correlative`] — the real-time correlative search over a small window;
//! - [`weighted_voxel`] — the improved mode's point filter and per-point
//!   weights (paper §III.B);
//! - [`branch_and_bound`] — the fast correlative matcher over precomputed
//!   max-pooled grids, for loop closure, eq. (3).
//!
//! Every matcher takes points in the tracking frame and returns the pose that
//! maps them into the grid's frame.

pub mod branch_and_bound;
pub mod correlative;
pub mod interpolation;
pub mod least_squares;
pub mod weighted_voxel;

use nalgebra::Point2;

/// The angular step at which the farthest point moves by about one cell
/// (Cartographer's search-parameter rule): `acos(1 − r² / (2 d²))`.
pub fn angular_step(resolution: f64, points: &[Point2<f64>]) -> f64 {
    let max_range = points
        .iter()
        .map(|p| p.coords.norm())
        .fold(resolution, f64::max);
    let c = 1.0 - resolution * resolution / (2.0 * max_range * max_range);
    c.clamp(-1.0, 1.0).acos().max(1e-4)
}
