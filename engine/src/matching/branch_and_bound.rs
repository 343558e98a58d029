//! The fast correlative scan matcher for loop closure, eq. (3) of the paper:
//! branch and bound over a stack of max-pooled grids (Olson's multi-resolution
//! method as Cartographer's `FastCorrelativeScanMatcher2D` uses it).
//!
//! Level `d` holds, for every cell, the maximum over the 2ᵈ × 2ᵈ block of
//! cells above and to the right of it, so the score of a candidate offset at
//! level `d` bounds the score of every offset in its block. Scores are mean
//! probabilities in [0.1, 0.9], stored as bytes.
//!
//! The stack is most of a run's memory: each level is a little larger than
//! the submap's grid, in bytes. With `level_step` n > 1 only every n-th
//! level is kept (and the coarsest), and a candidate branches into 4ⁿ
//! children on the next kept level instead of 4 on the next one; the bound
//! holds from any coarser level, so the result is the same.

use nalgebra::Point2;

use super::angular_step;
use crate::geometry::{Rigid2, rigid, xyt};
use crate::grid::{CellIndex, MAX_PROBABILITY, MIN_PROBABILITY, MapLimits, ProbabilityGrid};

/// Search window and depth (Cartographer's `fast_correlative_scan_matcher`).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BranchAndBoundConfig {
    /// Half-width of the translation window, metres.
    pub linear_search_window: f64,
    /// Half-width of the rotation window, degrees.
    pub angular_search_window_deg: f64,
    /// Levels of the grid stack (2⁽ᵈᵉᵖᵗʰ⁻¹⁾ cells at the coarsest).
    pub branch_and_bound_depth: u32,
    /// Keep every n-th level of the stack (and the coarsest); 1 keeps all,
    /// as Cartographer does. Memory against time: on aces, 2 (4 of 7
    /// levels) took the run's peak RSS from 285 to 222 MiB, the same
    /// trajectory, and 33 % longer (loop closure bounds the run's wall time
    /// on two cores).
    pub level_step: u32,
}

impl Default for BranchAndBoundConfig {
    fn default() -> Self {
        Self {
            linear_search_window: 7.0,
            angular_search_window_deg: 30.0,
            branch_and_bound_depth: 7,
            level_step: 1,
        }
    }
}

fn to_byte(p: f32) -> u8 {
    ((p - MIN_PROBABILITY) * (255.0 / (MAX_PROBABILITY - MIN_PROBABILITY)))
        .round()
        .clamp(0.0, 255.0) as u8
}

fn from_score(sum: u32, n: usize) -> f64 {
    let mean = f64::from(sum) / (255.0 * n as f64);
    f64::from(MIN_PROBABILITY) + mean * f64::from(MAX_PROBABILITY - MIN_PROBABILITY)
}

/// One level: max-pooled bytes over an extended cell range.
#[derive(Debug, Clone)]
struct Level {
    /// log₂ of the block width the level pools over.
    shift: u32,
    /// Cell (x0, y0) of the first stored value (≤ 0: the level extends
    /// below and left of the grid by its block width − 1).
    x0: i32,
    y0: i32,
    width: i32,
    height: i32,
    values: Vec<u8>,
}

impl Level {
    /// The value at cell `c`, 0 off the level (a negative coordinate
    /// wraps to a large unsigned one: one compare per axis).
    #[inline]
    fn get(&self, c: CellIndex) -> u8 {
        let (x, y) = ((c.0 - self.x0) as u32, (c.1 - self.y0) as u32);
        if x < self.width as u32 && y < self.height as u32 {
            self.values[(y * self.width as u32 + x) as usize]
        } else {
            0
        }
    }
}

/// The precomputed grid stack of one submap.
#[derive(Debug, Clone)]
pub struct PrecomputedGrids {
    limits: MapLimits,
    levels: Vec<Level>,
}

impl PrecomputedGrids {
    /// Builds `depth` levels from a grid and keeps every `level_step`-th
    /// one and the coarsest.
    pub fn new(grid: &ProbabilityGrid, depth: u32, level_step: u32) -> Self {
        let limits = *grid.limits();
        let (w, h) = (limits.width, limits.height);
        let (top, level_step) = (depth.max(1) - 1, level_step.max(1));
        let keep = |d: u32| d % level_step == 0 || d == top;
        let mut base = Level {
            shift: 0,
            x0: 0,
            y0: 0,
            width: w,
            height: h,
            values: vec![0; (w * h) as usize],
        };
        for y in 0..h {
            for x in 0..w {
                base.values[(y * w + x) as usize] = to_byte(grid.probability_or_min((x, y)));
            }
        }
        let mut levels = vec![base];
        // The level below the one being built, if it is not kept.
        let mut dropped: Option<Level> = None;
        for d in 1..=top {
            let half = 1 << (d - 1);
            let prev = dropped.as_ref().or(levels.last()).expect("level 0 is kept");
            // M_d(c) = max of M_{d−1} at c, c+(h,0), c+(0,h), c+(h,h).
            let (x0, y0) = (prev.x0 - half, prev.y0 - half);
            let (lw, lh) = (prev.width + half, prev.height + half);
            let mut values = vec![0u8; (lw * lh) as usize];
            for y in 0..lh {
                for x in 0..lw {
                    let c = (x0 + x, y0 + y);
                    let v = prev
                        .get(c)
                        .max(prev.get((c.0 + half, c.1)))
                        .max(prev.get((c.0, c.1 + half)))
                        .max(prev.get((c.0 + half, c.1 + half)));
                    values[(y * lw + x) as usize] = v;
                }
            }
            let level = Level {
                shift: d,
                x0,
                y0,
                width: lw,
                height: lh,
                values,
            };
            if keep(d) {
                levels.push(level);
                dropped = None;
            } else {
                dropped = Some(level);
            }
        }
        Self { limits, levels }
    }

    /// Bytes held.
    pub fn memory_bytes(&self) -> usize {
        self.levels.iter().map(|l| l.values.len()).sum()
    }

    /// Sum of the level's bytes under the scan's cells shifted by `offset`.
    fn score(&self, depth: usize, scan: &ScanCells, offset: (i32, i32)) -> u32 {
        let level = &self.levels[depth];
        match scan.linear_on(level, depth, offset, 0) {
            Some((linear, base)) => linear
                .iter()
                .map(|&i| u32::from(level.values[(i + base) as usize]))
                .sum(),
            None => scan
                .cells
                .iter()
                .map(|&(x, y)| u32::from(level.get((x + offset.0, y + offset.1))))
                .sum(),
        }
    }

    /// The scores of the four offsets `corner`, `corner + (0, step)`,
    /// `corner + (step, 0)` and `corner + (step, step)`, in that order: a
    /// candidate's children, or four roots, read in one pass over the scan
    /// (neighbouring bytes, mostly the same cache lines).
    fn score_quad(
        &self,
        depth: usize,
        scan: &ScanCells,
        corner: (i32, i32),
        step: i32,
    ) -> [u32; 4] {
        let level = &self.levels[depth];
        let (across, up) = (step as usize, step as usize * level.width as usize);
        let mut sums = [0u32; 4];
        let add_block = |sums: &mut [u32; 4], j: usize| {
            sums[0] += u32::from(level.values[j]);
            sums[1] += u32::from(level.values[j + up]);
            sums[2] += u32::from(level.values[j + across]);
            sums[3] += u32::from(level.values[j + up + across]);
        };
        if let Some((linear, base)) = scan.linear_on(level, depth, corner, step) {
            for &i in linear {
                add_block(&mut sums, (i + base) as usize);
            }
            return sums;
        }
        // Some cells leave the level: one bounds check per cell for its
        // four reads, and a check per read only at the level's edges.
        let (w, h) = (level.width as u32, level.height as u32);
        for &(x, y) in &scan.cells {
            let (lx, ly) = (x + corner.0 - level.x0, y + corner.1 - level.y0);
            let (far_x, far_y) = ((lx + step) as u32, (ly + step) as u32);
            if (lx as u32) < w && far_x < w && (ly as u32) < h && far_y < h {
                add_block(&mut sums, ly as usize * level.width as usize + lx as usize);
            } else {
                let c = (x + corner.0, y + corner.1);
                let edge = [(0, 0), (0, step), (step, 0), (step, step)]
                    .map(|(i, j)| u32::from(level.get((c.0 + i, c.1 + j))));
                for (sum, v) in sums.iter_mut().zip(edge) {
                    *sum += v;
                }
            }
        }
        sums
    }
}

/// A scan's points at one rotation, as cells of the grid, with their
/// bounding box and (filled as the search reaches each level) their
/// indices on each level.
struct ScanCells {
    cells: Vec<CellIndex>,
    min: CellIndex,
    max: CellIndex,
    linear: Vec<std::cell::OnceCell<Vec<isize>>>,
}

impl ScanCells {
    /// If the cells shifted by `offset` to `offset + (reach, reach)` all
    /// land on `level` (level `depth`), their row-major indices on it
    /// (computed once per scan and level) and the index offset to add:
    /// one add per cell instead of a bounds check per axis.
    fn linear_on(
        &self,
        level: &Level,
        depth: usize,
        offset: (i32, i32),
        reach: i32,
    ) -> Option<(&[isize], isize)> {
        let (dx, dy) = (offset.0 - level.x0, offset.1 - level.y0);
        // (An empty scan's box is inverted, i32::MAX to i32::MIN.)
        let inside = !self.cells.is_empty()
            && self.min.0 + dx >= 0
            && self.max.0 + dx + reach < level.width
            && self.min.1 + dy >= 0
            && self.max.1 + dy + reach < level.height;
        if !inside {
            return None;
        }
        let width = level.width as isize;
        let linear = self.linear[depth].get_or_init(|| {
            self.cells
                .iter()
                .map(|&(x, y)| y as isize * width + x as isize)
                .collect()
        });
        Some((linear, dy as isize * width + dx as isize))
    }

    fn new(grids: &PrecomputedGrids, pose: &Rigid2, points: &[Point2<f64>]) -> Self {
        let cells: Vec<CellIndex> = points
            .iter()
            .map(|p| grids.limits.cell_of(&(pose * p)))
            .collect();
        let (min, max) = cells.iter().fold(
            ((i32::MAX, i32::MAX), (i32::MIN, i32::MIN)),
            |(lo, hi), &(x, y)| ((lo.0.min(x), lo.1.min(y)), (hi.0.max(x), hi.1.max(y))),
        );
        Self {
            cells,
            min,
            max,
            linear: (0..grids.levels.len())
                .map(|_| Default::default())
                .collect(),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Candidate {
    angle: usize,
    offset: (i32, i32),
    score: u32,
}

/// The search's order: a higher score first, then the lower angle, then
/// the lower offset (the greatest candidate is searched first).
impl Ord for Candidate {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.score
            .cmp(&other.score)
            .then(other.angle.cmp(&self.angle))
            .then(other.offset.cmp(&self.offset))
    }
}

impl PartialOrd for Candidate {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}

/// A loop-closure match: pose (tracking → grid frame) and mean probability.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Match {
    /// The best pose found.
    pub pose: Rigid2,
    /// Its score: mean probability of the points, 0.1 … 0.9.
    pub score: f64,
}

/// Searches the window around `initial` for the best pose scoring at least
/// `min_score`; `None` if there is none.
pub fn search(
    grids: &PrecomputedGrids,
    initial: &Rigid2,
    points: &[Point2<f64>],
    min_score: f64,
    cfg: &BranchAndBoundConfig,
) -> Option<Match> {
    if points.is_empty() {
        return None;
    }
    let res = grids.limits.resolution;
    let (x0, y0, t0) = xyt(initial);
    let step = angular_step(res, points);
    let n_angles = (cfg.angular_search_window_deg.to_radians() / step).ceil() as i32;
    let bound = (cfg.linear_search_window / res).ceil() as i32;
    let scans: Vec<(f64, ScanCells)> = (-n_angles..=n_angles)
        .map(|a| {
            let theta = t0 + f64::from(a) * step;
            (theta, ScanCells::new(grids, &rigid(x0, y0, theta), points))
        })
        .collect();
    let top = grids.levels.len() - 1;
    let width = 1i32 << grids.levels[top].shift;
    // The roots tile the window with the coarsest level's blocks, scored
    // four at a time as if they were the children of coarser candidates;
    // those past the window are dropped, as `branch` drops such children.
    let mut roots = Vec::new();
    for (angle, (_, cells)) in scans.iter().enumerate() {
        let mut ox = -bound;
        while ox <= bound {
            let mut oy = -bound;
            while oy <= bound {
                let quad = grids.score_quad(top, cells, (ox, oy), width);
                for (k, score) in quad.into_iter().enumerate() {
                    let offset = (ox + width * (k as i32 / 2), oy + width * (k as i32 % 2));
                    if offset.0 <= bound && offset.1 <= bound {
                        roots.push(Candidate {
                            angle,
                            offset,
                            score,
                        });
                    }
                }
                oy += 2 * width;
            }
            ox += 2 * width;
        }
    }
    let n = points.len();
    // The integer score a candidate must beat.
    let min_sum = ((min_score - f64::from(MIN_PROBABILITY))
        / f64::from(MAX_PROBABILITY - MIN_PROBABILITY)
        * 255.0
        * n as f64)
        .max(0.0)
        .ceil() as u32;
    let best = branch(grids, &scans, roots, top, bound, min_sum.saturating_sub(1))?;
    let (theta, _) = scans[best.angle];
    Some(Match {
        pose: rigid(
            x0 + res * f64::from(best.offset.0),
            y0 + res * f64::from(best.offset.1),
            theta,
        ),
        score: from_score(best.score, n),
    })
}

/// Depth-first branch and bound from the roots of level `depth`; returns
/// the best leaf scoring above `floor`.
fn branch(
    grids: &PrecomputedGrids,
    scans: &[(f64, ScanCells)],
    roots: Vec<Candidate>,
    depth: usize,
    bound: i32,
    floor: u32,
) -> Option<Candidate> {
    if depth == 0 {
        return roots.into_iter().max().filter(|c| c.score > floor);
    }
    // Highest score first (ties broken by angle and offset, so that the
    // result does not depend on the order of the input). The top level's
    // thousands of roots go into a heap: the search stops at the first
    // under the floor, and on aces about 1 in 5 is expanded.
    let mut roots = std::collections::BinaryHeap::from(roots);
    // One buffer of children per level below, reused by every expansion.
    let mut children = vec![Vec::new(); depth];
    let mut best: Option<Candidate> = None;
    let mut floor = floor;
    while let Some(c) = roots.pop() {
        if c.score <= floor {
            break;
        }
        if let Some(found) = expand(grids, scans, &c, bound, floor, &mut children) {
            floor = found.score;
            best = Some(found);
        }
    }
    best
}

/// The best leaf under candidate `c` scoring above `floor`; `c` is of the
/// level `children.len()`, and `children[d]` holds the children being
/// searched at level `d`.
fn expand(
    grids: &PrecomputedGrids,
    scans: &[(f64, ScanCells)],
    c: &Candidate,
    bound: i32,
    floor: u32,
    children: &mut [Vec<Candidate>],
) -> Option<Candidate> {
    let depth = children.len();
    let (mine, below) = children.split_last_mut()?;
    // The children tile the candidate's block with the next kept level's.
    let (coarse, fine) = (grids.levels[depth].shift, grids.levels[depth - 1].shift);
    let (step, per_axis) = (1i32 << fine, 1i32 << (coarse - fine));
    let scan = &scans[c.angle].1;
    let quad = (per_axis == 2).then(|| grids.score_quad(depth - 1, scan, c.offset, step));
    mine.clear();
    for i in 0..per_axis {
        for j in 0..per_axis {
            let offset = (c.offset.0 + i * step, c.offset.1 + j * step);
            if offset.0 > bound || offset.1 > bound {
                continue;
            }
            let score = match quad {
                Some(q) => q[(i * 2 + j) as usize],
                None => grids.score(depth - 1, scan, offset),
            };
            mine.push(Candidate {
                angle: c.angle,
                offset,
                score,
            });
        }
    }
    if depth == 1 {
        return mine.iter().copied().max().filter(|c| c.score > floor);
    }
    mine.sort_unstable();
    let mut best: Option<Candidate> = None;
    let mut floor = floor;
    for child in mine.iter().rev() {
        if child.score <= floor {
            break;
        }
        if let Some(found) = expand(grids, scans, child, bound, floor, below) {
            floor = found.score;
            best = Some(found);
        }
    }
    best
}

/// Exhaustive search over the same candidates (level 0 everywhere), for
/// testing the branch and bound.
pub fn exhaustive_search(
    grids: &PrecomputedGrids,
    initial: &Rigid2,
    points: &[Point2<f64>],
    cfg: &BranchAndBoundConfig,
) -> Match {
    let res = grids.limits.resolution;
    let (x0, y0, t0) = xyt(initial);
    let step = angular_step(res, points);
    let n_angles = (cfg.angular_search_window_deg.to_radians() / step).ceil() as i32;
    let bound = (cfg.linear_search_window / res).ceil() as i32;
    let mut best = Match {
        pose: *initial,
        score: f64::NEG_INFINITY,
    };
    for a in -n_angles..=n_angles {
        let theta = t0 + f64::from(a) * step;
        let cells = ScanCells::new(grids, &rigid(x0, y0, theta), points);
        for ox in -bound..=bound {
            for oy in -bound..=bound {
                let s = from_score(grids.score(0, &cells, (ox, oy)), points.len());
                if s > best.score {
                    best = Match {
                        pose: rigid(x0 + res * f64::from(ox), y0 + res * f64::from(oy), theta),
                        score: s,
                    };
                }
            }
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::matching::least_squares::tests::{room_grid, room_points};
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(24))]
        #[test]
        fn branch_and_bound_finds_the_exhaustive_optimum(
            x in -0.3..0.3f64, y in -0.3..0.3f64, t in -0.15..0.15f64, depth in 1u32..6,
            level_step in 1u32..4,
        ) {
            let grid = room_grid();
            let grids = PrecomputedGrids::new(&grid, depth, level_step);
            let truth = rigid(x, y, t);
            let pts: Vec<Point2<f64>> = room_points().iter().step_by(3).map(|p| truth.inverse() * p).collect();
            let cfg = BranchAndBoundConfig { linear_search_window: 0.4, angular_search_window_deg: 10.0, branch_and_bound_depth: depth, level_step };
            let start = rigid(0.0, 0.0, 0.0);
            let exhaustive = exhaustive_search(&grids, &start, &pts, &cfg);
            let bnb = search(&grids, &start, &pts, 0.0, &cfg).expect("a match above 0");
            prop_assert!((bnb.score - exhaustive.score).abs() < 1e-12, "{} vs {}", bnb.score, exhaustive.score);
        }
    }

    #[test]
    fn quads_score_as_four_single_offsets_on_and_off_every_level() {
        // Pseudo-random cells up to the grid's edges, so that a read one
        // cell off (or one swapped) changes a sum.
        let mut state = 99u64;
        let mut next = move |n: u64| {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 33) % n
        };
        let (width, height) = (40, 30);
        let mut grid = ProbabilityGrid::new(Point2::origin(), 0.05, width, height);
        for y in 0..height {
            for x in 0..width {
                let p = 0.1 + 0.8 * next(1000) as f32 / 1000.0;
                grid.set_probability_at(&grid.limits().center_of((x, y)), p);
            }
        }
        let grids = PrecomputedGrids::new(&grid, 4, 1);
        let points: Vec<Point2<f64>> = (0..200)
            .map(|_| {
                grid.limits()
                    .center_of((next(30) as i32 + 5, next(20) as i32 + 5))
            })
            .collect();
        let scan = ScanCells::new(&grids, &Rigid2::identity(), &points);
        // The scan spans the grid's middle 30 × 20 cells: these corners put
        // it on, across and off every level's edges.
        for depth in 0..grids.levels.len() {
            for step in [1, 2, 4] {
                for corner in [
                    (-50, 3),
                    (-12, -9),
                    (0, 0),
                    (3, 2),
                    (6, -4),
                    (9, 8),
                    (30, 40),
                ] {
                    let quad = grids.score_quad(depth, &scan, corner, step);
                    let single = [(0, 0), (0, step), (step, 0), (step, step)]
                        .map(|(i, j)| grids.score(depth, &scan, (corner.0 + i, corner.1 + j)));
                    assert_eq!(
                        quad, single,
                        "depth {depth}, step {step}, corner {corner:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn min_score_rejects() {
        let grid = room_grid();
        let grids = PrecomputedGrids::new(&grid, 4, 2);
        let pts: Vec<Point2<f64>> = room_points()
            .iter()
            .map(|p| Point2::new(p.x + 30.0, p.y))
            .collect();
        let cfg = BranchAndBoundConfig {
            linear_search_window: 0.5,
            angular_search_window_deg: 5.0,
            branch_and_bound_depth: 4,
            level_step: 2,
        };
        assert!(search(&grids, &rigid(0.0, 0.0, 0.0), &pts, 0.55, &cfg).is_none());
    }
}
