//! The real-time correlative scan matcher: an exhaustive search over a small
//! window of translations and rotations around the prior, scoring the mean
//! grid probability of the points, penalised by the distance from the prior
//! (Cartographer's `RealTimeCorrelativeScanMatcher2D`). Its result seeds the
//! least-squares matcher.

use nalgebra::Point2;

use super::angular_step;
use crate::geometry::{Rigid2, rigid, xyt};
use crate::grid::{ProbabilityGrid, raw_weight};

/// Search window and penalties (Cartographer's defaults).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CorrelativeConfig {
    /// Whether the search runs at all (Cartographer: off by default in 2D).
    pub enabled: bool,
    /// Half-width of the translation window, metres.
    pub linear_search_window: f64,
    /// Half-width of the rotation window, degrees.
    pub angular_search_window_deg: f64,
    /// Penalty weight on the translation from the prior.
    pub translation_delta_cost_weight: f64,
    /// Penalty weight on the rotation from the prior.
    pub rotation_delta_cost_weight: f64,
}

impl Default for CorrelativeConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            linear_search_window: 0.1,
            angular_search_window_deg: 20.0,
            translation_delta_cost_weight: 1e-1,
            rotation_delta_cost_weight: 1e-1,
        }
    }
}

/// Returns the best pose near `initial` and its (penalised) score.
///
/// Scores are summed as raw cell weights with index arithmetic (the score
/// is affine in them), the hot loop of local SLAM.
pub fn search(
    grid: &ProbabilityGrid,
    initial: &Rigid2,
    points: &[Point2<f64>],
    cfg: &CorrelativeConfig,
) -> (Rigid2, f64) {
    if points.is_empty() {
        return (*initial, 0.0);
    }
    let l = *grid.limits();
    let res = l.resolution;
    let raw = grid.raw_cells();
    let (x0, y0, t0) = xyt(initial);
    let step = angular_step(res, points);
    let window = cfg.angular_search_window_deg.to_radians();
    let n_angles = (window / step).ceil() as i32;
    let n = (cfg.linear_search_window / res).ceil() as i32;
    let mut best = (*initial, f64::NEG_INFINITY);
    let mut cells: Vec<(i32, i32)> = Vec::with_capacity(points.len());
    let side = (2 * n + 1) as usize;
    let mut sums = vec![0u64; side * side];
    for a in -n_angles..=n_angles {
        let dtheta = f64::from(a) * step;
        let rot = rigid(x0, y0, t0 + dtheta);
        cells.clear();
        cells.extend(points.iter().map(|p| l.cell_of(&(rot * p))));
        sums.iter_mut().for_each(|s| *s = 0);
        let inside = cells
            .iter()
            .all(|&(x, y)| x - n >= 0 && y - n >= 0 && x + n < l.width && y + n < l.height);
        if inside {
            let width = l.width as usize;
            match side {
                5 if cells.len() <= MAX_POINTS_U32 => {
                    accumulate::<5>(&cells, raw, width, &mut sums)
                }
                _ => accumulate_any(&cells, raw, width, n, side, &mut sums),
            }
        } else {
            for dy in -n..=n {
                for dx in -n..=n {
                    let s: u64 = cells
                        .iter()
                        .map(|&(x, y)| {
                            let (cx, cy) = (x + dx, y + dy);
                            if l.contains((cx, cy)) {
                                u64::from(raw_weight(raw[(cy * l.width + cx) as usize]))
                            } else {
                                0
                            }
                        })
                        .sum();
                    sums[((dy + n) as usize) * side + (dx + n) as usize] = s;
                }
            }
        }
        for dy in -n..=n {
            for dx in -n..=n {
                let sum = sums[((dy + n) as usize) * side + (dx + n) as usize];
                let score = ProbabilityGrid::mean_probability_from_weights(sum, cells.len());
                let dist = res * f64::from(dx * dx + dy * dy).sqrt();
                let penalty = cfg.translation_delta_cost_weight * dist
                    + cfg.rotation_delta_cost_weight * dtheta.abs();
                let score = score * (-penalty * penalty).exp();
                if score > best.1 {
                    best = (
                        rigid(
                            x0 + res * f64::from(dx),
                            y0 + res * f64::from(dy),
                            t0 + dtheta,
                        ),
                        score,
                    );
                }
            }
        }
    }
    best
}

/// Point by point, the (2n+1)² neighbourhood is 2n+1 contiguous row
/// slices: cache-friendly and free of per-cell bounds checks. Every cell of
/// the neighbourhoods must lie on the grid.
fn accumulate_any(
    cells: &[(i32, i32)],
    raw: &[u16],
    width: usize,
    n: i32,
    side: usize,
    sums: &mut [u64],
) {
    for &(x, y) in cells {
        let corner = ((y - n) as usize) * width + (x - n) as usize;
        for (dy, acc) in sums.chunks_exact_mut(side).enumerate() {
            let row = &raw[corner + dy * width..corner + dy * width + side];
            for (a, &v) in acc.iter_mut().zip(row) {
                *a += u64::from(raw_weight(v));
            }
        }
    }
}

/// The most points whose summed raw weights fit a `u32`.
const MAX_POINTS_U32: usize = (u32::MAX / u16::MAX as u32) as usize;

/// [`accumulate_any`] for a window known at compile time (the default
/// 0.1 m at 5 cm: 5 × 5) and at most [`MAX_POINTS_U32`] points: the
/// compiler unrolls it and vectorises the `u32` sums.
fn accumulate<const SIDE: usize>(
    cells: &[(i32, i32)],
    raw: &[u16],
    width: usize,
    sums: &mut [u64],
) {
    let n = (SIDE / 2) as i32;
    let mut acc = [[0u32; SIDE]; SIDE];
    for &(x, y) in cells {
        let corner = ((y - n) as usize) * width + (x - n) as usize;
        for (dy, acc) in acc.iter_mut().enumerate() {
            let start = corner + dy * width;
            let row = &raw[start..start + SIDE];
            for (a, &v) in acc.iter_mut().zip(row) {
                *a += raw_weight(v);
            }
        }
    }
    for (out, a) in sums.chunks_exact_mut(SIDE).zip(&acc) {
        for (o, &a) in out.iter_mut().zip(a) {
            *o = u64::from(a);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::matching::least_squares::tests::{room_grid, room_points};

    #[test]
    fn finds_a_rotation_the_least_squares_matcher_alone_would_not() {
        let grid = room_grid();
        let truth = rigid(0.05, 0.05, 0.25);
        let pts: Vec<Point2<f64>> = room_points().iter().map(|p| truth.inverse() * p).collect();
        let (pose, score) = search(
            &grid,
            &rigid(0.0, 0.0, 0.0),
            &pts,
            &CorrelativeConfig::default(),
        );
        let (x, y, t) = xyt(&pose);
        assert!(
            (x - 0.05).abs() <= 0.051 && (y - 0.05).abs() <= 0.051 && (t - 0.25).abs() < 0.03,
            "{x} {y} {t}"
        );
        assert!(score > 0.5);
    }

    #[test]
    fn the_fixed_window_sums_equal_the_general_ones() {
        // Pseudo-random raw cells (any u16, the update marker included) and
        // cells whose 5 × 5 neighbourhoods lie on a 40 × 30 grid.
        let mut state = 12345u64;
        let mut next = move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 33) as u32
        };
        let (width, height) = (40usize, 30usize);
        let raw: Vec<u16> = (0..width * height).map(|_| next() as u16).collect();
        let cells: Vec<(i32, i32)> = (0..500)
            .map(|_| (2 + (next() % 36) as i32, 2 + (next() % 26) as i32))
            .collect();
        let mut general = vec![0u64; 25];
        accumulate_any(&cells, &raw, width, 2, 5, &mut general);
        let mut fixed = vec![7u64; 25];
        accumulate::<5>(&cells, &raw, width, &mut fixed);
        assert_eq!(fixed, general);
        assert!(general.iter().all(|&s| s > 0));
    }
}
