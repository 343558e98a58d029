//! An occupancy grid of probabilities, stored as 15-bit values with lookup
//! tables for the hit and miss odds updates (Cartographer's scheme).
//!
//! Value 0 means unknown; 1..=32767 map linearly to probabilities in
//! [`MIN_PROBABILITY`, `MAX_PROBABILITY`]. While a scan is being inserted,
//! updated cells carry a marker bit so that each cell is updated at most once
//! per scan.

use nalgebra::Point2;

/// Lowest probability a cell can hold (Cartographer's kMinProbability).
pub const MIN_PROBABILITY: f32 = 0.1;
/// Highest probability a cell can hold (Cartographer's kMaxProbability).
pub const MAX_PROBABILITY: f32 = 0.9;

/// Most cells a grid spans along either axis: 640 m at Cartographer's
/// 5 cm, 312 MiB. A submap that would grow past it holds a pose that jumped
/// (a reset or damaged odometry): its points are left out, never allocated.
pub const MAX_SIDE_CELLS: i32 = 12_800;

const UNKNOWN: u16 = 0;
const UPDATE_MARKER: u16 = 1 << 15;
const MAX_VALUE: u16 = UPDATE_MARKER - 1;

/// `⌊v⌋` as an integer, without a libm call (the baseline x86-64 target has
/// no rounding instruction, and this runs for every point of every candidate).
#[inline]
pub fn floor_i32(v: f64) -> i32 {
    let i = v as i32; // saturates, so far points stay far and NaN is 0
    if f64::from(i) > v {
        i.saturating_sub(1)
    } else {
        i
    }
}

/// Integer cell coordinates; x grows with world x, y with world y.
pub type CellIndex = (i32, i32);

/// The placement of a grid in its frame: the world position of cell
/// (0, 0)'s lower-left corner, the cell size and the size in cells.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MapLimits {
    /// World x of the lower-left corner of cell (0, 0).
    pub origin_x: f64,
    /// World y of the lower-left corner of cell (0, 0).
    pub origin_y: f64,
    /// Cell size, metres.
    pub resolution: f64,
    /// Cells along x.
    pub width: i32,
    /// Cells along y.
    pub height: i32,
}

impl MapLimits {
    /// The cell that contains a world point (may be outside the grid).
    #[inline]
    pub fn cell_of(&self, p: &Point2<f64>) -> CellIndex {
        (
            floor_i32((p.x - self.origin_x) / self.resolution),
            floor_i32((p.y - self.origin_y) / self.resolution),
        )
    }

    /// The world position of a cell's centre.
    pub fn center_of(&self, c: CellIndex) -> Point2<f64> {
        Point2::new(
            self.origin_x + (f64::from(c.0) + 0.5) * self.resolution,
            self.origin_y + (f64::from(c.1) + 0.5) * self.resolution,
        )
    }

    /// Whether a cell lies inside the grid.
    pub fn contains(&self, c: CellIndex) -> bool {
        c.0 >= 0 && c.1 >= 0 && c.0 < self.width && c.1 < self.height
    }
}

/// A raw cell value's weight in probability sums: probability is affine in
/// the value, `p = MIN + (v − 1)·(MAX − MIN)/(32766)`, and unknown cells count
/// as [`MIN_PROBABILITY`], i.e. weight 0.
#[inline]
pub fn raw_weight(v: u16) -> u32 {
    u32::from(v.max(1) - 1)
}

fn probability_to_value(p: f32) -> u16 {
    let p = p.clamp(MIN_PROBABILITY, MAX_PROBABILITY);
    let scaled = (p - MIN_PROBABILITY) / (MAX_PROBABILITY - MIN_PROBABILITY);
    1 + (scaled * f32::from(MAX_VALUE - 1)).round() as u16
}

const fn value_to_probability(v: u16) -> f32 {
    let scaled = (v - 1) as f32 / (MAX_VALUE - 1) as f32;
    MIN_PROBABILITY + scaled * (MAX_PROBABILITY - MIN_PROBABILITY)
}

/// `1 − probability` for every cell value, unknown at the highest cost
/// (`1 − MIN_PROBABILITY`): the least-squares matcher reads 16 cells per
/// point and iteration, and a lookup costs less than the conversion's
/// division (on aces the interpolation's samples fell by a fifth with it).
static CORRESPONDENCE_COST: [f64; MAX_VALUE as usize + 1] = {
    let mut table = [1.0 - MIN_PROBABILITY as f64; MAX_VALUE as usize + 1];
    let mut v = 1;
    while v <= MAX_VALUE {
        table[v as usize] = 1.0 - value_to_probability(v) as f64;
        v += 1;
    }
    table
};

fn odds(p: f32) -> f32 {
    p / (1.0 - p)
}

fn probability_from_odds(o: f32) -> f32 {
    o / (1.0 + o)
}

/// The table mapping a cell value to its value after an observation with
/// the given odds, marker bit set. Unknown cells take the observation's
/// probability itself.
pub(crate) fn update_table(observation_probability: f32) -> Vec<u16> {
    let o = odds(observation_probability);
    let mut table = Vec::with_capacity(usize::from(UPDATE_MARKER));
    table.push(probability_to_value(observation_probability) + UPDATE_MARKER);
    for v in 1..=MAX_VALUE {
        let p = probability_from_odds(odds(value_to_probability(v)) * o);
        table.push(probability_to_value(p) + UPDATE_MARKER);
    }
    table
}

/// A growable probability grid.
#[derive(Debug, Clone, PartialEq)]
pub struct ProbabilityGrid {
    limits: MapLimits,
    cells: Vec<u16>,
    /// Cells updated during the current insertion (marker bit set).
    updated: Vec<usize>,
    /// Bounding box of known cells, inclusive, or None.
    known: Option<(CellIndex, CellIndex)>,
}

impl ProbabilityGrid {
    /// An empty grid of `width × height` cells whose centre is at `center`.
    pub fn new(center: Point2<f64>, resolution: f64, width: i32, height: i32) -> Self {
        let limits = MapLimits {
            origin_x: center.x - f64::from(width) * resolution / 2.0,
            origin_y: center.y - f64::from(height) * resolution / 2.0,
            resolution,
            width,
            height,
        };
        Self {
            limits,
            cells: vec![UNKNOWN; (width * height) as usize],
            updated: Vec::new(),
            known: None,
        }
    }

    /// Where the grid lies.
    pub fn limits(&self) -> &MapLimits {
        &self.limits
    }

    /// The bounding box of known cells (inclusive), if any cell is known.
    pub fn known_bounds(&self) -> Option<(CellIndex, CellIndex)> {
        self.known
    }

    fn index(&self, c: CellIndex) -> Option<usize> {
        self.limits
            .contains(c)
            .then(|| (c.1 * self.limits.width + c.0) as usize)
    }

    /// The probability of a cell, `None` when unknown or outside.
    pub fn probability(&self, c: CellIndex) -> Option<f32> {
        let v = self.cells[self.index(c)?] & MAX_VALUE;
        (v != UNKNOWN).then(|| value_to_probability(v))
    }

    /// The probability of a cell, with unknown and outside cells at
    /// [`MIN_PROBABILITY`] — what scan matching scores against.
    #[inline]
    pub fn probability_or_min(&self, c: CellIndex) -> f32 {
        self.probability(c).unwrap_or(MIN_PROBABILITY)
    }

    /// `1 − probability_or_min(c)`: the correspondence cost the
    /// least-squares matcher interpolates.
    #[inline]
    pub fn correspondence_cost(&self, c: CellIndex) -> f64 {
        match self.index(c) {
            Some(i) => CORRESPONDENCE_COST[usize::from(self.cells[i] & MAX_VALUE)],
            None => 1.0 - f64::from(MIN_PROBABILITY),
        }
    }

    /// [`Self::correspondence_cost`] of the 4 × 4 cells from `corner` up,
    /// by row (y) then column (x): the bicubic interpolation's support,
    /// read as four row slices where it lies on the grid.
    #[inline]
    pub fn correspondence_costs_4x4(&self, corner: CellIndex) -> [[f64; 4]; 4] {
        let l = &self.limits;
        let (x, y) = corner;
        if x >= 0 && y >= 0 && x + 4 <= l.width && y + 4 <= l.height {
            let width = l.width as usize;
            let start = y as usize * width + x as usize;
            std::array::from_fn(|j| {
                let row = &self.cells[start + j * width..start + j * width + 4];
                std::array::from_fn(|i| CORRESPONDENCE_COST[usize::from(row[i] & MAX_VALUE)])
            })
        } else {
            std::array::from_fn(|j| {
                std::array::from_fn(|i| self.correspondence_cost((x + i as i32, y + j as i32)))
            })
        }
    }

    /// The raw cell values, row-major (value 0 unknown, else
    /// 1..=32767 linear in probability), for matchers that sum many cells.
    pub fn raw_cells(&self) -> &[u16] {
        &self.cells
    }

    /// The probability a sum of raw-cell weights (see [`raw_weight`])
    /// over `n` cells stands for, as a mean.
    pub fn mean_probability_from_weights(sum: u64, n: usize) -> f64 {
        let scale = f64::from(MAX_PROBABILITY - MIN_PROBABILITY) / f64::from(MAX_VALUE - 1);
        f64::from(MIN_PROBABILITY) + scale * sum as f64 / n.max(1) as f64
    }

    /// Sets the probability of the cell holding a world point, growing the
    /// grid if needed (map merging, tests).
    pub fn set_probability_at(&mut self, p: &Point2<f64>, probability: f32) {
        self.grow_to_include(self.limits.cell_of(p));
        let c = self.limits.cell_of(p);
        if let Some(i) = self.index(c) {
            self.cells[i] = probability_to_value(probability);
            self.mark_known(c);
        }
    }

    fn mark_known(&mut self, c: CellIndex) {
        self.known = Some(match self.known {
            None => (c, c),
            Some((lo, hi)) => (
                (lo.0.min(c.0), lo.1.min(c.1)),
                (hi.0.max(c.0), hi.1.max(c.1)),
            ),
        });
    }

    /// Applies an update table to a cell once per insertion; returns false
    /// if the cell is outside the grid.
    pub(crate) fn apply(&mut self, c: CellIndex, table: &[u16]) -> bool {
        let Some(i) = self.index(c) else { return false };
        let v = self.cells[i];
        if v & UPDATE_MARKER != 0 {
            return true;
        }
        self.cells[i] = table[usize::from(v)];
        self.updated.push(i);
        self.mark_known(c);
        true
    }

    /// Ends an insertion: clears the marker bits.
    pub(crate) fn finish_update(&mut self) {
        for &i in &self.updated {
            self.cells[i] &= MAX_VALUE;
        }
        self.updated.clear();
    }

    /// Grows the grid (doubling) until the world points' cells are inside.
    /// Returns true if it grew, which shifts cell indices.
    pub fn grow_to_include_points(
        &mut self,
        points: impl IntoIterator<Item = Point2<f64>>,
    ) -> bool {
        let mut grew = false;
        for p in points {
            let c = self.limits.cell_of(&p);
            grew |= self.grow_to_include(c);
        }
        grew
    }

    /// Whether the grid can grow to include every point within
    /// [`MAX_SIDE_CELLS`] (it does not grow).
    pub fn can_include(&self, points: impl IntoIterator<Item = Point2<f64>>) -> bool {
        points
            .into_iter()
            .all(|p| self.growth_for(self.limits.cell_of(&p)).is_some())
    }

    /// The size `(width, height)` and the shift `(dx, dy)` of the old cells
    /// that would include `c`, doubling as often as needed with the old grid
    /// centred; `None` past [`MAX_SIDE_CELLS`].
    fn growth_for(&self, c: CellIndex) -> Option<(i32, i32, i32, i32)> {
        let (mut w, mut h) = (self.limits.width, self.limits.height);
        let (mut dx, mut dy) = (0, 0); // new cells added below / left
        loop {
            let (cx, cy) = (
                i64::from(c.0) + i64::from(dx),
                i64::from(c.1) + i64::from(dy),
            );
            if cx >= 0 && cy >= 0 && cx < i64::from(w) && cy < i64::from(h) {
                return Some((w, h, dx, dy));
            }
            if w.max(h) > MAX_SIDE_CELLS / 2 {
                return None;
            }
            dx += w / 2;
            dy += h / 2;
            w *= 2;
            h *= 2;
        }
    }

    /// Grows the grid to include `c` if it can (see [`Self::growth_for`]);
    /// whether it grew.
    fn grow_to_include(&mut self, c: CellIndex) -> bool {
        if self.limits.contains(c) {
            return false;
        }
        let Some((w, h, dx, dy)) = self.growth_for(c) else {
            return false;
        };
        let mut cells = vec![UNKNOWN; (w * h) as usize];
        for y in 0..self.limits.height {
            let src = (y * self.limits.width) as usize;
            let dst = ((y + dy) * w + dx) as usize;
            cells[dst..dst + self.limits.width as usize]
                .copy_from_slice(&self.cells[src..src + self.limits.width as usize]);
        }
        self.cells = cells;
        self.limits.origin_x -= f64::from(dx) * self.limits.resolution;
        self.limits.origin_y -= f64::from(dy) * self.limits.resolution;
        self.limits.width = w;
        self.limits.height = h;
        self.known = self
            .known
            .map(|(lo, hi)| ((lo.0 + dx, lo.1 + dy), (hi.0 + dx, hi.1 + dy)));
        debug_assert!(self.updated.is_empty(), "grow during an insertion");
        true
    }

    /// A copy cropped to the known cells (plus a margin), to save memory
    /// once a submap is finished.
    pub fn cropped(&self, margin: i32) -> Self {
        let Some((lo, hi)) = self.known else {
            return self.clone();
        };
        let lo = ((lo.0 - margin).max(0), (lo.1 - margin).max(0));
        let hi = (
            (hi.0 + margin).min(self.limits.width - 1),
            (hi.1 + margin).min(self.limits.height - 1),
        );
        let (w, h) = (hi.0 - lo.0 + 1, hi.1 - lo.1 + 1);
        let mut cells = Vec::with_capacity((w * h) as usize);
        for y in lo.1..=hi.1 {
            let row = (y * self.limits.width) as usize;
            cells.extend_from_slice(&self.cells[row + lo.0 as usize..=row + hi.0 as usize]);
        }
        let limits = MapLimits {
            origin_x: self.limits.origin_x + f64::from(lo.0) * self.limits.resolution,
            origin_y: self.limits.origin_y + f64::from(lo.1) * self.limits.resolution,
            resolution: self.limits.resolution,
            width: w,
            height: h,
        };
        let known = self
            .known
            .map(|(a, b)| ((a.0 - lo.0, a.1 - lo.1), (b.0 - lo.0, b.1 - lo.1)));
        Self {
            limits,
            cells,
            updated: Vec::new(),
            known,
        }
    }

    /// Bytes held by the cells.
    pub fn memory_bytes(&self) -> usize {
        self.cells.len() * 2
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn correspondence_costs_are_one_minus_probability_on_and_off_the_grid() {
        let mut g = ProbabilityGrid::new(Point2::origin(), 0.1, 6, 5);
        for (k, value) in [(0, 0.12f32), (3, 0.5), (7, 0.9), (11, 0.33), (29, 0.71)] {
            let (x, y) = (k % 6, k / 6);
            g.set_probability_at(&g.limits().center_of((x, y)), value);
        }
        let expected = |c| 1.0 - f64::from(g.probability_or_min(c));
        // Every corner whose block is on the grid, straddles an edge or
        // lies off it; unknown cells cost 1 − MIN_PROBABILITY.
        for cy in -5..=6 {
            for cx in -5..=7 {
                let block = g.correspondence_costs_4x4((cx, cy));
                for (j, row) in block.iter().enumerate() {
                    for (i, &cost) in row.iter().enumerate() {
                        let c = (cx + i as i32, cy + j as i32);
                        assert_eq!(cost.to_bits(), expected(c).to_bits(), "{c:?}");
                        assert_eq!(cost.to_bits(), g.correspondence_cost(c).to_bits());
                    }
                }
            }
        }
        assert_eq!(
            g.correspondence_cost((2, 2)),
            1.0 - f64::from(MIN_PROBABILITY)
        );
        assert!((g.correspondence_cost((1, 1)) - 0.1).abs() < 1e-4);
    }

    #[test]
    fn odds_updates_and_clamping() {
        let hit = update_table(0.55);
        let miss = update_table(0.49);
        let mut g = ProbabilityGrid::new(Point2::origin(), 0.05, 10, 10);
        let c = (3, 4);
        assert_eq!(g.probability(c), None);
        assert!(g.apply(c, &hit));
        g.finish_update();
        assert!((g.probability(c).unwrap() - 0.55).abs() < 1e-4);
        // Second hit: odds multiply, 0.55 → odds 1.2222² = 1.4938 → p 0.599.
        g.apply(c, &hit);
        // A second update within one insertion is ignored.
        g.apply(c, &hit);
        g.finish_update();
        assert!(
            (g.probability(c).unwrap() - 0.5990).abs() < 1e-3,
            "{:?}",
            g.probability(c)
        );
        for _ in 0..200 {
            g.apply(c, &hit);
            g.finish_update();
        }
        assert!((g.probability(c).unwrap() - MAX_PROBABILITY).abs() < 1e-6);
        for _ in 0..2000 {
            g.apply(c, &miss);
            g.finish_update();
        }
        assert!((g.probability(c).unwrap() - MIN_PROBABILITY).abs() < 1e-6);
        assert!(!g.apply((10, 0), &hit));
    }

    #[test]
    fn a_grid_grows_no_further_than_its_cap() {
        // 100 cells of 5 cm centred on the origin, doubled up to 12 800
        // cells: ±320 m.
        let mut g = ProbabilityGrid::new(Point2::origin(), 0.05, 100, 100);
        for far in [
            Point2::new(330.0, 0.0),
            Point2::new(0.0, -1e9),
            Point2::new(-1e300, 1e300),
        ] {
            assert!(!g.can_include([far]), "{far}");
            assert!(!g.grow_to_include_points([far]), "{far}");
            assert_eq!(g.limits().width, 100);
        }
        let near = Point2::new(300.0, -300.0);
        assert!(g.can_include([near]));
        assert!(g.grow_to_include_points([near]));
        assert_eq!(
            (g.limits().width, g.limits().height),
            (MAX_SIDE_CELLS, MAX_SIDE_CELLS)
        );
        assert!(g.limits().contains(g.limits().cell_of(&near)));
    }

    #[test]
    fn growing_keeps_cells_at_their_world_place() {
        let hit = update_table(0.55);
        let mut g = ProbabilityGrid::new(Point2::origin(), 0.1, 4, 4);
        let p = Point2::new(0.05, 0.05);
        let c = g.limits().cell_of(&p);
        g.apply(c, &hit);
        g.finish_update();
        let far = Point2::new(-3.0, 5.0);
        assert!(g.grow_to_include_points([far]));
        let c2 = g.limits().cell_of(&p);
        assert!(g.probability(c2).is_some());
        assert!(g.limits().contains(g.limits().cell_of(&far)));
        assert_eq!(g.known_bounds(), Some((c2, c2)));
        let cropped = g.cropped(1);
        assert_eq!((cropped.limits().width, cropped.limits().height), (3, 3));
        assert!(cropped.probability(cropped.limits().cell_of(&p)).is_some());
    }
}
