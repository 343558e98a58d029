//! How straight a map's headings are, without a reference: each scan's
//! straight walls against a rectilinear building's two wall directions.
//!
//! Where a building's walls meet at right angles, every straight wall a
//! scan sees, turned into the map by the scan's heading, should lie along
//! one of two perpendicular directions. A scan whose heading is off by δ
//! shows its walls turned by δ, so the length-weighted mean deviation of a
//! scan's walls from the map's main direction (modulo 90°) estimates its
//! heading error, plus whatever the building departs from right angles
//! there. That departure is the same for every trajectory of the same
//! scans, so the figure compares trajectories (two modes, or an estimate
//! and a reference); where a map is twisted, regions turned against each
//! other, the mean deviations of its time windows spread more.
//!
//! The figure judges headings only, not positions along a corridor, and
//! only where walls are rectilinear: [`WallHeading::aligned_share`] says how
//! much of the walls seen lie near the main directions. On aces and intel,
//! where truth exists, it ranks runs as the truth does (docs/EXPERIMENTS.md,
//! *The building's walls as a third reference*);
//! `tests/python/tools/wall_orientation.py` is the independent version a
//! test checks this one against.

use std::collections::BTreeMap;

use nalgebra::Point2;

use crate::geometry::{Rigid2, normalize_angle};

use super::consistency::StampedPoints;

/// Settings of the wall-heading figure.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WallConfig {
    /// Consecutive returns that make one wall segment.
    pub segment_returns: usize,
    /// Returns farther than this from the tracking frame are not used, m:
    /// far walls are noisier in direction and few.
    pub max_range: f64,
    /// A segment's least extent along its direction, m.
    pub min_length: f64,
    /// A segment's largest spread across it (standard deviation), m.
    pub max_thickness: f64,
    /// The largest step between consecutive returns of a segment, m.
    pub max_gap: f64,
    /// Segments within this of a main direction count, degrees.
    pub band_deg: f64,
    /// Time window whose mean offsets spread, s.
    pub window_s: f64,
}

impl Default for WallConfig {
    fn default() -> Self {
        Self {
            segment_returns: 11,
            max_range: 12.0,
            min_length: 0.3,
            max_thickness: 0.01,
            max_gap: 0.2,
            band_deg: 3.0,
            window_s: 20.0,
        }
    }
}

/// A straight piece of wall in a scan's frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Wall {
    /// Direction, rad (a line's: modulo π).
    pub direction: f64,
    /// Extent along it, m.
    pub length: f64,
}

/// The wall-heading figure of one trajectory.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct WallHeading {
    /// Scans placed.
    pub scans: usize,
    /// Total length of their wall segments, m (segments overlap: windows
    /// start every second return).
    pub wall_m: f64,
    /// The share of that length within the band of the main directions:
    /// near 1 in a rectilinear building, low where the figure means little.
    pub aligned_share: f64,
    /// Time windows with walls in the band.
    pub windows: usize,
    /// Length-weighted standard deviation of the windows' mean offsets,
    /// degrees: lower is straighter.
    pub spread_deg: f64,
}

/// One time window of [`wall_heading_with_windows`].
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct WallWindow {
    /// Its start, seconds after the first scan placed.
    pub start_s: f64,
    /// Its start as a stamp (the scans' time base), ns.
    pub start_ns: i64,
    /// Wall length in the band of the main directions, m: what its mean
    /// rests on.
    pub wall_m: f64,
    /// The length-weighted mean offset of those walls from the map's main
    /// direction, degrees: the window's heading error, plus whatever the
    /// building departs from right angles there.
    pub offset_deg: f64,
}

/// The straight wall segments among a scan's returns, in its frame: windows
/// of consecutive returns, every second one, that lie within
/// `max_thickness` of a line at least `min_length` long.
///
/// ```
/// use mapwright_engine::eval::walls::{WallConfig, scan_walls};
/// use nalgebra::Point2;
/// // A wall 2 m ahead, seen at 1° steps, running at 30° to the x axis.
/// let (a, n) = (30f64.to_radians(), nalgebra::Vector2::new(-0.5, 3f64.sqrt() / 2.0));
/// let points: Vec<_> = (-20..=20)
///     .map(|i| {
///         let bearing = (i as f64).to_radians() + a + std::f64::consts::FRAC_PI_2;
///         let r = 2.0 / (bearing.cos() * n.x + bearing.sin() * n.y);
///         Point2::new(r * bearing.cos(), r * bearing.sin())
///     })
///     .collect();
/// let walls = scan_walls(&points, &WallConfig::default());
/// assert!(!walls.is_empty());
/// assert!(walls.iter().all(|w| (w.direction.rem_euclid(std::f64::consts::PI) - a).abs() < 1e-9));
/// ```
pub fn scan_walls(points: &[Point2<f64>], cfg: &WallConfig) -> Vec<Wall> {
    let n = cfg.segment_returns.max(3);
    let near = |p: &Point2<f64>| p.coords.norm() < cfg.max_range;
    let mut walls = Vec::new();
    for window in points.windows(n).step_by(2) {
        if !window.iter().all(near)
            || window
                .windows(2)
                .any(|w| (w[1] - w[0]).norm() > cfg.max_gap)
        {
            continue;
        }
        let k = n as f64;
        let mean = window
            .iter()
            .fold(nalgebra::Vector2::zeros(), |s, p| s + p.coords)
            / k;
        let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
        for p in window {
            let d = p.coords - mean;
            sxx += d.x * d.x;
            sxy += d.x * d.y;
            syy += d.y * d.y;
        }
        // The sample covariance (n − 1), as the Python tool's numpy.cov.
        let (a, b, c) = (sxx / (k - 1.0), sxy / (k - 1.0), syy / (k - 1.0));
        let half_gap = (0.25 * (a - c) * (a - c) + b * b).sqrt();
        let (major, minor) = (0.5 * (a + c) + half_gap, 0.5 * (a + c) - half_gap);
        // √12 σ: the extent of points spread evenly along a line.
        let length = (12.0 * major).sqrt();
        if length < cfg.min_length || minor.max(0.0).sqrt() > cfg.max_thickness {
            continue;
        }
        walls.push(Wall {
            direction: 0.5 * (2.0 * b).atan2(a - c),
            length,
        });
    }
    walls
}

/// An angle's offset from `reference` modulo 90°, degrees in (−45, 45].
fn deviation_deg(angle: f64, reference: f64) -> f64 {
    normalize_angle(4.0 * (angle - reference)).to_degrees() / 4.0
}

/// The main wall direction modulo 90° of walls given as (direction in the
/// map, length): the mode of a length-weighted histogram summed over the
/// band — a circular mean would land between two families of walls 45°
/// apart — then re-centred on the walls within the band.
fn main_direction(walls: &[(f64, f64)], band_deg: f64) -> f64 {
    const STEP_DEG: f64 = 0.25;
    let bins = (90.0 / STEP_DEG) as usize;
    let mut histogram = vec![0.0; bins];
    for &(a, w) in walls {
        let bin = ((deviation_deg(a, 0.0) + 45.0) / STEP_DEG).floor() as usize % bins;
        histogram[bin] += w;
    }
    let half = (band_deg / STEP_DEG) as usize;
    let mass: Vec<f64> = (0..bins)
        .map(|i| {
            (0..=2 * half)
                .map(|k| histogram[(i + bins + k - half) % bins])
                .sum()
        })
        .collect();
    // The first bin of the largest mass.
    let best = (0..bins).fold(0, |best, i| if mass[i] > mass[best] { i } else { best });
    let mut g = (-45.0 + STEP_DEG * best as f64).to_radians();
    for _ in 0..20 {
        let (mut sum, mut weight) = (0.0, 0.0);
        for &(a, w) in walls {
            let d = deviation_deg(a, g);
            if d.abs() < band_deg {
                sum += d * w;
                weight += w;
            }
        }
        if weight == 0.0 {
            break;
        }
        let step = sum / weight;
        g += step.to_radians();
        if step.abs() < 1e-6 {
            break;
        }
    }
    g
}

/// The wall-heading figure of the scans' walls placed at `pose(stamp)`
/// (scans without a pose are left out; windows start at the first placed
/// scan); `None` if no wall lies in the band.
pub fn wall_heading(
    walls: &[(i64, Vec<Wall>)],
    pose: impl Fn(i64) -> Option<Rigid2>,
    cfg: &WallConfig,
) -> Option<WallHeading> {
    wall_heading_with_windows(walls, pose, cfg).map(|(heading, _)| heading)
}

/// [`wall_heading`] and the windows behind its figure, in time order,
/// those with walls in the band: where a map's headings turn, without a
/// reference.
pub fn wall_heading_with_windows(
    walls: &[(i64, Vec<Wall>)],
    pose: impl Fn(i64) -> Option<Rigid2>,
    cfg: &WallConfig,
) -> Option<(WallHeading, Vec<WallWindow>)> {
    let placed: Vec<(i64, f64, &[Wall])> = walls
        .iter()
        .filter_map(|(t, w)| Some((*t, pose(*t)?.rotation.angle(), w.as_slice())))
        .collect();
    let in_map: Vec<(f64, f64)> = placed
        .iter()
        .flat_map(|(_, h, w)| w.iter().map(move |w| (w.direction + h, w.length)))
        .collect();
    let g = main_direction(&in_map, cfg.band_deg);
    let t0 = placed.first()?.0;
    // Per window: Σ length × offset and Σ length, of the walls in the band
    // (a map, not a vector: a log's stamps may jump by years).
    let mut windows: BTreeMap<i64, (f64, f64)> = BTreeMap::new();
    let (mut wall_m, mut aligned_m) = (0.0, 0.0);
    for (t, h, w) in &placed {
        let i = (t.saturating_sub(t0) as f64 * 1e-9 / cfg.window_s).floor() as i64;
        for w in w.iter() {
            wall_m += w.length;
            let d = deviation_deg(w.direction + h, g);
            if d.abs() < cfg.band_deg {
                aligned_m += w.length;
                let sums = windows.entry(i).or_default();
                sums.0 += d * w.length;
                sums.1 += w.length;
            }
        }
    }
    let windows: Vec<WallWindow> = windows
        .into_iter()
        .map(|(i, (s, w))| WallWindow {
            start_s: i as f64 * cfg.window_s,
            start_ns: t0.saturating_add((i as f64 * cfg.window_s * 1e9) as i64),
            wall_m: w,
            offset_deg: s / w,
        })
        .collect();
    if windows.is_empty() {
        return None;
    }
    let total: f64 = windows.iter().map(|w| w.wall_m).sum();
    let mean = windows.iter().map(|w| w.offset_deg * w.wall_m).sum::<f64>() / total;
    let variance = windows
        .iter()
        .map(|w| w.wall_m * (w.offset_deg - mean).powi(2))
        .sum::<f64>()
        / total;
    let heading = WallHeading {
        scans: placed.len(),
        wall_m,
        aligned_share: aligned_m / wall_m,
        windows: windows.len(),
        spread_deg: variance.sqrt(),
    };
    Some((heading, windows))
}

/// Each scan's wall segments, for [`wall_heading`].
pub fn walls_of(scans: &[StampedPoints], cfg: &WallConfig) -> Vec<(i64, Vec<Wall>)> {
    scans
        .iter()
        .map(|(t, points)| (*t, scan_walls(points, cfg)))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::rigid;
    use nalgebra::Vector2;
    use rand::{SeedableRng, rngs::StdRng};
    use rand_distr::{Distribution, Normal};

    /// A 10 m × 6 m room with one wall across a corner at 45°.
    const ROOM: [[(f64, f64); 2]; 5] = [
        [(0.0, 0.0), (8.0, 0.0)],
        [(10.0, 2.0), (10.0, 6.0)],
        [(10.0, 6.0), (0.0, 6.0)],
        [(0.0, 6.0), (0.0, 0.0)],
        [(8.0, 0.0), (10.0, 2.0)],
    ];

    /// Distance from `o` along the unit `d` to the nearest wall.
    fn cast(o: Point2<f64>, d: Vector2<f64>) -> f64 {
        let cross = |a: Vector2<f64>, b: Vector2<f64>| a.x * b.y - a.y * b.x;
        ROOM.iter()
            .filter_map(|[a, b]| {
                let (a, b) = (Point2::new(a.0, a.1), Point2::new(b.0, b.1));
                let e = b - a;
                let den = cross(d, e);
                if den.abs() < 1e-12 {
                    return None;
                }
                let t = cross(a - o, e) / den;
                let s = cross(a - o, d) / den;
                (t > 0.0 && (0.0..=1.0).contains(&s)).then_some(t)
            })
            .fold(f64::INFINITY, f64::min)
    }

    /// 120 scans, one a second, of 360 beams at 1° with 2 mm range noise,
    /// from poses on a loop inside the room; and those poses.
    fn scans() -> (Vec<StampedPoints>, Vec<Rigid2>) {
        let noise = Normal::new(0.0, 0.002).unwrap();
        let mut rng = StdRng::seed_from_u64(5);
        let poses: Vec<Rigid2> = (0..120)
            .map(|k| {
                let a = k as f64 / 120.0 * std::f64::consts::TAU;
                rigid(5.0 + 3.0 * a.cos(), 3.0 + 1.5 * a.sin(), a + 0.3)
            })
            .collect();
        let scans = poses
            .iter()
            .enumerate()
            .map(|(k, pose)| {
                let points = (0..360)
                    .map(|i| {
                        let beam = (i as f64).to_radians();
                        let r = cast(
                            pose * Point2::origin(),
                            pose.rotation * Vector2::new(beam.cos(), beam.sin()),
                        ) + noise.sample(&mut rng);
                        Point2::new(r * beam.cos(), r * beam.sin())
                    })
                    .collect();
                (k as i64 * 1_000_000_000, points)
            })
            .collect();
        (scans, poses)
    }

    fn figure(poses: &[Rigid2]) -> Option<WallHeading> {
        let cfg = WallConfig::default();
        let (scans, _) = scans();
        let pose = |t: i64| poses.get((t / 1_000_000_000) as usize).copied();
        wall_heading(&walls_of(&scans, &cfg), pose, &cfg)
    }

    #[test]
    fn true_poses_are_straight_and_the_45_degree_wall_is_not_aligned() {
        let (_, poses) = scans();
        let h = figure(&poses).unwrap();
        assert_eq!((h.scans, h.windows), (120, 6));
        assert!(h.spread_deg < 0.05, "{h:?}");
        // The diagonal is 2.8 m of the room's 34.8 m of wall.
        assert!(h.aligned_share > 0.8 && h.aligned_share < 0.99, "{h:?}");
    }

    #[test]
    fn turning_the_whole_map_changes_nothing() {
        let (_, poses) = scans();
        let turn = rigid(-2.0, 7.0, 0.4);
        let turned: Vec<Rigid2> = poses.iter().map(|p| turn * p).collect();
        let (a, b) = (figure(&poses).unwrap(), figure(&turned).unwrap());
        assert!((a.spread_deg - b.spread_deg).abs() < 1e-6, "{a:?} {b:?}");
        assert!((a.aligned_share - b.aligned_share).abs() < 1e-9);
    }

    #[test]
    fn a_map_twisted_by_one_degree_halfway_spreads_by_half_a_degree() {
        let (_, poses) = scans();
        let twisted: Vec<Rigid2> = poses
            .iter()
            .enumerate()
            .map(|(k, p)| {
                let turn = if k < 60 { 0.0 } else { 1f64.to_radians() };
                rigid(p.translation.x, p.translation.y, p.rotation.angle() + turn)
            })
            .collect();
        // Three windows at 0°, three at 1°: a standard deviation of 0.5°,
        // give or take the windows' unequal wall lengths.
        let h = figure(&twisted).unwrap();
        assert!((h.spread_deg - 0.5).abs() < 0.05, "{h:?}");
        // The windows say where: the last three turned 1° from the first.
        let cfg = WallConfig::default();
        let pose = |t: i64| twisted.get((t / 1_000_000_000) as usize).copied();
        let (_, w) = wall_heading_with_windows(&walls_of(&scans().0, &cfg), pose, &cfg).unwrap();
        let starts: Vec<f64> = w.iter().map(|w| w.start_s).collect();
        assert_eq!(starts, [0.0, 20.0, 40.0, 60.0, 80.0, 100.0]);
        assert!(w.iter().all(|w| w.start_ns == (w.start_s * 1e9) as i64));
        for (a, b) in w[..3].iter().zip(&w[3..]) {
            let turn = b.offset_deg - a.offset_deg;
            assert!((turn - 1.0).abs() < 0.05, "{a:?} {b:?}");
        }
    }

    #[test]
    fn a_stamp_years_later_is_one_window_more() {
        let (scans, poses) = scans();
        let cfg = WallConfig::default();
        let mut walls = walls_of(&scans, &cfg);
        walls[119].0 = i64::MAX / 2;
        let stamps: Vec<i64> = walls.iter().map(|w| w.0).collect();
        let pose = |t: i64| stamps.iter().position(|&s| s == t).map(|k| poses[k]);
        let h = wall_heading(&walls, pose, &cfg).unwrap();
        assert_eq!((h.scans, h.windows), (120, 7));
        assert!(h.spread_deg < 0.05, "{h:?}");
    }

    #[test]
    fn no_placed_scan_or_no_wall_gives_no_figure() {
        assert_eq!(figure(&[]), None);
        let cfg = WallConfig::default();
        let far = vec![(0, vec![Point2::new(20.0, 0.0); 20])];
        assert_eq!(
            wall_heading(&walls_of(&far, &cfg), |_| Some(rigid(0.0, 0.0, 0.0)), &cfg),
            None
        );
    }
}
