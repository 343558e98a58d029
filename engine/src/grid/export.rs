//! The map: submaps merged at their optimised poses into one occupancy grid,
//! and its files — PGM + YAML as ROS `map_server` loads them, and PNG.

use nalgebra::Point2;

use super::submaps::Submap;
use crate::geometry::Rigid2;

/// `map_server` thresholds.
pub const OCCUPIED_THRESH: f64 = 0.65;
/// `map_server` thresholds.
pub const FREE_THRESH: f64 = 0.196;

/// A merged map: occupancy probabilities in the global frame, row 0 at the
/// bottom (lowest y).
#[derive(Debug, Clone, PartialEq)]
pub struct OccupancyMap {
    /// Cell size, metres.
    pub resolution: f64,
    /// Global (x, y) of the lower-left corner of cell (0, 0).
    pub origin: (f64, f64),
    /// Cells along x.
    pub width: usize,
    /// Cells along y.
    pub height: usize,
    /// Probability per cell, row-major from the bottom row; NaN = unknown.
    pub cells: Vec<f32>,
}

/// Most cells a merged map holds: 11 585 a side, 580 m square at 5 cm (and
/// 640 MiB while merging).
pub const MAX_MAP_CELLS: usize = 1 << 27;

/// Merges submaps placed at `global_poses[i]` (the pose of submap `i`'s
/// frame) into one grid by summing the log-odds of their known cells. A map
/// that would hold more than [`MAX_MAP_CELLS`] at `resolution` is merged at
/// the finest power-of-two multiple of it that fits (its `resolution` says
/// which).
pub fn merge(submaps: &[&Submap], global_poses: &[Rigid2], resolution: f64) -> OccupancyMap {
    // Grid-frame (local) coordinates → global: G · L⁻¹.
    let to_global: Vec<Rigid2> = submaps
        .iter()
        .zip(global_poses)
        .map(|(s, g)| g * s.local_pose.inverse())
        .collect();
    let (mut lo, mut hi) = (
        Point2::new(f64::INFINITY, f64::INFINITY),
        Point2::new(f64::NEG_INFINITY, f64::NEG_INFINITY),
    );
    for (s, t) in submaps.iter().zip(&to_global) {
        let Some((a, b)) = s.grid.known_bounds() else {
            continue;
        };
        let l = s.grid.limits();
        for c in [(a.0, a.1), (a.0, b.1), (b.0, a.1), (b.0, b.1)] {
            for corner in [(0.0, 0.0), (1.0, 1.0)] {
                let p = Point2::new(
                    l.origin_x + (f64::from(c.0) + corner.0) * l.resolution,
                    l.origin_y + (f64::from(c.1) + corner.1) * l.resolution,
                );
                let g = t * p;
                lo = lo.inf(&g);
                hi = hi.sup(&g);
            }
        }
    }
    // (No known cell, or poses the optimiser lost: NaN or infinite.)
    if ![lo.x, lo.y, hi.x - lo.x, hi.y - lo.y]
        .iter()
        .all(|v| v.is_finite())
    {
        return OccupancyMap {
            resolution,
            origin: (0.0, 0.0),
            width: 0,
            height: 0,
            cells: vec![],
        };
    }
    let cells = |resolution: f64| {
        (((hi.x - lo.x) / resolution).ceil() + 1.0) * (((hi.y - lo.y) / resolution).ceil() + 1.0)
    };
    let mut resolution = resolution;
    while cells(resolution) > MAX_MAP_CELLS as f64 {
        resolution *= 2.0;
    }
    let width = ((hi.x - lo.x) / resolution).ceil() as usize + 1;
    let height = ((hi.y - lo.y) / resolution).ceil() as usize + 1;
    let mut log_odds = vec![0.0f32; width * height];
    let mut seen = vec![false; width * height];
    for (s, t) in submaps.iter().zip(&to_global) {
        let Some((a, b)) = s.grid.known_bounds() else {
            continue;
        };
        let l = s.grid.limits();
        for y in a.1..=b.1 {
            for x in a.0..=b.0 {
                let Some(p) = s.grid.probability((x, y)) else {
                    continue;
                };
                let g = t * l.center_of((x, y));
                let gx = ((g.x - lo.x) / resolution).floor() as usize;
                let gy = ((g.y - lo.y) / resolution).floor() as usize;
                let i = gy * width + gx;
                log_odds[i] += (p / (1.0 - p)).ln();
                seen[i] = true;
            }
        }
    }
    let cells = log_odds
        .iter()
        .zip(&seen)
        .map(|(&l, &s)| {
            if s {
                1.0 - 1.0 / (1.0 + l.exp())
            } else {
                f32::NAN
            }
        })
        .collect();
    OccupancyMap {
        resolution,
        origin: (lo.x, lo.y),
        width,
        height,
        cells,
    }
}

impl OccupancyMap {
    /// Fractions of cells (occupied, free, unknown) by the map_server thresholds.
    pub fn fractions(&self) -> (f64, f64, f64) {
        let n = self.cells.len().max(1) as f64;
        let occ = self
            .cells
            .iter()
            .filter(|p| f64::from(**p) > OCCUPIED_THRESH)
            .count() as f64;
        let free = self
            .cells
            .iter()
            .filter(|p| f64::from(**p) < FREE_THRESH)
            .count() as f64;
        (occ / n, free / n, 1.0 - (occ + free) / n)
    }

    /// Rows from the top (highest y) down, as images store them.
    fn image_rows(&self) -> impl Iterator<Item = &[f32]> {
        (0..self.height)
            .rev()
            .map(move |r| &self.cells[r * self.width..(r + 1) * self.width])
    }

    /// A binary PGM (P5) in map_server's trinary convention: occupied 0,
    /// free 254, unknown 205.
    pub fn to_pgm(&self) -> Vec<u8> {
        let mut out = format!(
            "P5\n# mapwright map, resolution {} m\n{} {}\n255\n",
            self.resolution, self.width, self.height
        )
        .into_bytes();
        for row in self.image_rows() {
            out.extend(row.iter().map(|&p| {
                let p = f64::from(p);
                if p.is_nan() {
                    205
                } else if p > OCCUPIED_THRESH {
                    0
                } else if p < FREE_THRESH {
                    254
                } else {
                    205
                }
            }));
        }
        out
    }

    /// The map_server YAML for an image named `image`.
    pub fn to_yaml(&self, image: &str) -> String {
        format!(
            "image: {image}\nmode: trinary\nresolution: {}\norigin: [{:.6}, {:.6}, 0.0]\nnegate: 0\n\
             occupied_thresh: {OCCUPIED_THRESH}\nfree_thresh: {FREE_THRESH}\n",
            self.resolution, self.origin.0, self.origin.1
        )
    }

    /// A greyscale PNG shaded by probability (white free, black occupied,
    /// grey unknown).
    pub fn to_png(&self) -> Vec<u8> {
        let mut pixels = Vec::with_capacity(self.width * self.height);
        for row in self.image_rows() {
            pixels.extend(row.iter().map(|&p| {
                if p.is_nan() {
                    205
                } else {
                    (255.0 * (1.0 - p)).round() as u8
                }
            }));
        }
        encode_gray_png(self.width as u32, self.height as u32, &pixels)
    }
}

/// Encodes 8-bit greyscale pixels (rows top to bottom) as PNG.
pub fn encode_gray_png(width: u32, height: u32, pixels: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, width.max(1), height.max(1));
        enc.set_color(png::ColorType::Grayscale);
        enc.set_depth(png::BitDepth::Eight);
        let blank = [205u8];
        let data = if width == 0 || height == 0 {
            &blank[..]
        } else {
            pixels
        };
        // Writing to a Vec cannot fail; dimensions match the data by construction.
        if let Ok(mut w) = enc.write_header() {
            let _ = w.write_image_data(data);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::rigid;
    use crate::grid::{ProbabilityGrid, submaps::Submap};

    #[test]
    fn a_map_too_large_to_hold_is_merged_coarser() {
        let submap = |x: f64| {
            let mut grid = ProbabilityGrid::new(Point2::new(x, 0.0), 0.05, 20, 20);
            grid.set_probability_at(&Point2::new(x, 0.0), 0.9);
            Submap {
                id: 0,
                local_pose: rigid(0.0, 0.0, 0.0),
                grid: std::sync::Arc::new(grid),
                num_range_data: 1,
                finished: true,
            }
        };
        let (near, far) = (submap(0.0), submap(0.0));
        let at = |x: f64| [rigid(0.0, 0.0, 0.0), rigid(x, x, 0.0)];
        // 100 m apart, a cell each: 100.05 m at 5 cm, as asked.
        let map = merge(&[&near, &far], &at(100.0), 0.05);
        assert_eq!((map.resolution, map.width), (0.05, 2002));
        // A pose 10 km off (a jump the submaps survived): 0.05 · 2⁵ = 1.6 m
        // cells, the finest that fit, with both submaps' cells on the map.
        let map = merge(&[&near, &far], &at(10_000.0), 0.05);
        assert_eq!(map.resolution, 1.6);
        assert!(map.width * map.height <= MAX_MAP_CELLS, "{}", map.width);
        assert_eq!(map.cells.iter().filter(|&&p| p > 0.65).count(), 2);
        // Poses the optimiser lost: an empty map, not an allocation.
        let map = merge(&[&near, &far], &at(f64::INFINITY), 0.05);
        assert_eq!((map.width, map.height), (0, 0));
    }

    #[test]
    fn merge_places_cells_at_their_global_pose() {
        let mut grid = ProbabilityGrid::new(Point2::origin(), 0.1, 20, 20);
        grid.set_probability_at(&Point2::new(0.55, 0.05), 0.9);
        let submap = Submap {
            id: 0,
            local_pose: rigid(0.0, 0.0, 0.0),
            grid: std::sync::Arc::new(grid),
            num_range_data: 1,
            finished: true,
        };
        // Rotate the submap by 90° about the global origin: (0.55, 0.05) → (-0.05, 0.55).
        let map = merge(
            &[&submap],
            &[rigid(0.0, 0.0, std::f64::consts::FRAC_PI_2)],
            0.1,
        );
        let (w, h) = (map.width, map.height);
        assert!(w >= 1 && h >= 1);
        let occupied: Vec<(f64, f64)> = (0..h)
            .flat_map(|y| (0..w).map(move |x| (x, y)))
            .filter(|&(x, y)| map.cells[y * w + x] > 0.65)
            .map(|(x, y)| {
                (
                    map.origin.0 + (x as f64 + 0.5) * 0.1,
                    map.origin.1 + (y as f64 + 0.5) * 0.1,
                )
            })
            .collect();
        assert_eq!(occupied.len(), 1);
        assert!(
            (occupied[0].0 + 0.05).abs() < 0.1 && (occupied[0].1 - 0.55).abs() < 0.1,
            "{occupied:?}"
        );
        let pgm = map.to_pgm();
        assert!(pgm.starts_with(b"P5\n"));
        assert!(map.to_yaml("map.pgm").contains("resolution: 0.1"));
        assert!(map.to_png().starts_with(&[0x89, b'P', b'N', b'G']));
    }
}
