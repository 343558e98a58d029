//! Inserting a scan into a probability grid: a hit update for every return's
//! cell, a miss update for every cell a beam passed through (free space by
//! ray casting). Each cell is updated at most once per scan, hits first, so a
//! cell that holds a return is not also cleared by another beam.

use nalgebra::Point2;

use super::ProbabilityGrid;
use super::probability_grid::update_table;
use crate::sensor::RangeData;

/// Odds update parameters (Cartographer's `probability_grid_range_data_inserter`).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct InserterConfig {
    /// Probability a return's cell is occupied.
    pub hit_probability: f32,
    /// Probability a traversed cell is occupied.
    pub miss_probability: f32,
    /// Whether to update free space along beams at all.
    pub insert_free_space: bool,
}

impl Default for InserterConfig {
    fn default() -> Self {
        Self {
            hit_probability: 0.55,
            miss_probability: 0.49,
            insert_free_space: true,
        }
    }
}

/// Inserts scans into grids with precomputed odds tables.
#[derive(Debug, Clone)]
pub struct RangeDataInserter {
    hit: Vec<u16>,
    miss: Vec<u16>,
    insert_free_space: bool,
}

impl RangeDataInserter {
    /// Builds the lookup tables for a configuration.
    pub fn new(config: &InserterConfig) -> Self {
        Self {
            hit: update_table(config.hit_probability),
            miss: update_table(config.miss_probability),
            insert_free_space: config.insert_free_space,
        }
    }

    /// Inserts `data`, given in the grid's frame, growing the grid as needed.
    pub fn insert(&self, data: &RangeData, grid: &mut ProbabilityGrid) {
        grid.grow_to_include_points(data.points());
        let limits = *grid.limits();
        for p in &data.returns {
            grid.apply(limits.cell_of(p), &self.hit);
        }
        if self.insert_free_space {
            for p in &data.returns {
                cast(grid, &data.origin, p, false, &self.miss);
            }
            for p in &data.misses {
                cast(grid, &data.origin, p, true, &self.miss);
            }
        }
        grid.finish_update();
    }
}

/// Visits the cells a ray crosses from `from` to `to` (Amanatides–Woo),
/// applying `table`; the end cell only if `include_end`.
fn cast(
    grid: &mut ProbabilityGrid,
    from: &Point2<f64>,
    to: &Point2<f64>,
    include_end: bool,
    table: &[u16],
) {
    let limits = *grid.limits();
    let res = limits.resolution;
    let start = limits.cell_of(from);
    let end = limits.cell_of(to);
    let (sx, sy) = (
        (from.x - limits.origin_x) / res,
        (from.y - limits.origin_y) / res,
    );
    let (dx, dy) = ((to.x - from.x) / res, (to.y - from.y) / res);
    let step_x = if dx > 0.0 { 1 } else { -1 };
    let step_y = if dy > 0.0 { 1 } else { -1 };
    // Ray parameter t ∈ [0, 1] at which the next x / y cell border is crossed.
    let next_border = |s: f64, c: i32, step: i32| {
        if step > 0 {
            f64::from(c + 1) - s
        } else {
            s - f64::from(c)
        }
    };
    let mut t_max_x = if dx != 0.0 {
        next_border(sx, start.0, step_x) / dx.abs()
    } else {
        f64::INFINITY
    };
    let mut t_max_y = if dy != 0.0 {
        next_border(sy, start.1, step_y) / dy.abs()
    } else {
        f64::INFINITY
    };
    let t_delta_x = if dx != 0.0 {
        1.0 / dx.abs()
    } else {
        f64::INFINITY
    };
    let t_delta_y = if dy != 0.0 {
        1.0 / dy.abs()
    } else {
        f64::INFINITY
    };
    let mut c = start;
    // A ray crosses at most |Δx| + |Δy| + 2 cells; the bound guards against
    // rounding at the end cell.
    let max_steps = (dx.abs() + dy.abs()) as usize + 2;
    for _ in 0..=max_steps {
        if c == end {
            break;
        }
        grid.apply(c, table);
        if t_max_x < t_max_y {
            t_max_x += t_delta_x;
            c.0 += step_x;
        } else {
            t_max_y += t_delta_y;
            c.1 += step_y;
        }
    }
    if include_end {
        grid.apply(end, table);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_beam_clears_its_path_and_marks_its_end() {
        let inserter = RangeDataInserter::new(&InserterConfig::default());
        let mut g = ProbabilityGrid::new(Point2::origin(), 0.1, 20, 20);
        let data = RangeData {
            origin: Point2::new(0.05, 0.05),
            returns: vec![Point2::new(0.75, 0.35)],
            misses: vec![Point2::new(-0.55, 0.05)],
        };
        inserter.insert(&data, &mut g);
        let l = *g.limits();
        let at = |x: f64, y: f64| g.probability(l.cell_of(&Point2::new(x, y)));
        assert!((at(0.75, 0.35).unwrap() - 0.55).abs() < 1e-3, "hit cell");
        assert!(
            (at(0.05, 0.05).unwrap() - 0.49).abs() < 1e-3,
            "origin cell is free"
        );
        assert!(
            (at(0.45, 0.25).unwrap() - 0.49).abs() < 1e-3,
            "a cell on the ray"
        );
        assert!(
            (at(-0.55, 0.05).unwrap() - 0.49).abs() < 1e-3,
            "miss end is free"
        );
        assert_eq!(at(0.05, 0.75), None, "off the rays stays unknown");
        // Every cell on the ray is 4-connected to the next: count them.
        let known = (0..l.width)
            .flat_map(|x| (0..l.height).map(move |y| (x, y)))
            .filter(|&c| g.probability(c).is_some())
            .count();
        // 7 + 3 cells of the return ray (Manhattan length 10, end excluded)
        // plus 6 of the miss ray excluding the shared origin cell, plus the hit.
        assert_eq!(known, 10 + 6 + 1);
    }
}
