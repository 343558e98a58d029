//! The range filter, the voxel filter and Cartographer's adaptive voxel
//! filter.

use std::collections::HashSet;

use nalgebra::Point2;

use super::{LaserScan, Mounting, RangeData};
use crate::geometry::{Rigid2, interpolate};

/// Range filter parameters (Cartographer's `trajectory_builder_2d`).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RangeFilterConfig {
    /// Returns closer than this are dropped, metres.
    pub min_range: f64,
    /// Returns farther than this become misses, metres.
    pub max_range: f64,
    /// Length of the free-space ray cast for a no-return beam, metres.
    pub missing_data_ray_length: f64,
}

impl Default for RangeFilterConfig {
    fn default() -> Self {
        Self {
            min_range: 0.0,
            max_range: 30.0,
            missing_data_ray_length: 5.0,
        }
    }
}

/// What the range filter did to one scan.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct RangeFilterStats {
    /// Beams kept as returns.
    pub returns: usize,
    /// Beams turned into misses (no return, or beyond `max_range`).
    pub misses: usize,
    /// Beams dropped (NaN, negative, below `min_range`).
    pub dropped: usize,
}

/// How the tracking frame moves during a sweep, for de-skewing: `motion`
/// in `seconds`, at constant velocity (the motion model's prediction from
/// the last matched pose).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SweepMotion {
    /// The motion, in the frame at its start.
    pub motion: Rigid2,
    /// The time it takes, seconds (> 0).
    pub seconds: f64,
}

impl SweepMotion {
    /// The frame `dt` seconds after the stamp, in the frame at the stamp
    /// (extrapolated past `seconds` when the sweep outlasts the motion's
    /// interval: `interpolate` is linear beyond [0, 1] too).
    fn after(&self, dt: f64) -> Rigid2 {
        interpolate(&Rigid2::identity(), &self.motion, dt / self.seconds)
    }
}

/// The longest sweep that is de-skewed, s: real 2D lasers sweep in well
/// under that, and an absurd `time_increment` must not fling beams far.
const MAX_SWEEP_S: f64 = 1.0;

/// Turns a scan into range data in the tracking frame at the scan's stamp.
///
/// `mounting` places the sensor (laser → base). Readings at or
/// beyond the scan's own `range_max`, and +∞, are no-returns. With a
/// `sweep` and a scan that times its beams (`time_increment` > 0, beam
/// `i` taken `i · time_increment` after the stamp, as ROS has it), each
/// beam is placed where the frame was when it was taken (de-skewing);
/// a sweep said to last over 1 s is taken as it is.
pub fn range_filter(
    scan: &LaserScan,
    mounting: &Mounting,
    config: &RangeFilterConfig,
    sweep: Option<&SweepMotion>,
) -> (RangeData, RangeFilterStats) {
    let sensor_to_tracking = &mounting.pose;
    let sweep_s = f64::from(scan.time_increment) * scan.ranges.len() as f64;
    let sweep = sweep.filter(|_| sweep_s > 0.0 && sweep_s <= MAX_SWEEP_S);
    let mut data = RangeData {
        origin: sensor_to_tracking * Point2::origin(),
        ..Default::default()
    };
    let mut stats = RangeFilterStats::default();
    let no_return_at = if scan.range_max > 0.0 {
        f64::from(scan.range_max)
    } else {
        f64::INFINITY
    };
    for (i, &r) in scan.ranges.iter().enumerate() {
        let r = f64::from(r);
        let angle = f64::from(scan.angle_min) + i as f64 * f64::from(scan.angle_increment);
        let place = sweep.map_or(*sensor_to_tracking, |m| {
            m.after(i as f64 * f64::from(scan.time_increment)) * sensor_to_tracking
        });
        if r.is_nan() || r < config.min_range.max(0.0) || r < f64::from(scan.range_min) {
            stats.dropped += 1;
        } else if r >= no_return_at || r > config.max_range {
            let l = config.missing_data_ray_length;
            data.misses.push(mounting.point(&place, angle, l));
            stats.misses += 1;
        } else {
            data.returns.push(mounting.point(&place, angle, r));
            stats.returns += 1;
        }
    }
    (data, stats)
}

/// Keeps the first point of every `size`-sided voxel, in input order.
///
/// ```
/// use mapwright_engine::sensor::filters::voxel_filter;
/// use nalgebra::Point2;
/// let pts = [Point2::new(0.01, 0.01), Point2::new(0.02, 0.03), Point2::new(0.2, 0.0)];
/// assert_eq!(voxel_filter(&pts, 0.05), vec![pts[0], pts[2]]);
/// ```
pub fn voxel_filter(points: &[Point2<f64>], size: f64) -> Vec<Point2<f64>> {
    let mut seen = HashSet::with_capacity(points.len());
    points
        .iter()
        .filter(|p| seen.insert(voxel_key(p, size)))
        .copied()
        .collect()
}

/// The voxel of a point.
pub fn voxel_key(p: &Point2<f64>, size: f64) -> (i64, i64) {
    ((p.x / size).floor() as i64, (p.y / size).floor() as i64)
}

/// Cartographer's adaptive voxel filter parameters.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AdaptiveVoxelConfig {
    /// Largest voxel edge tried, metres.
    pub max_length: f64,
    /// Fewest points wanted.
    pub min_num_points: usize,
    /// Points farther than this from the origin are dropped first, metres.
    pub max_range: f64,
}

impl Default for AdaptiveVoxelConfig {
    fn default() -> Self {
        Self {
            max_length: 0.5,
            min_num_points: 200,
            max_range: 50.0,
        }
    }
}

impl AdaptiveVoxelConfig {
    /// Cartographer's loop-closure variant (max_length 0.9, 100 points).
    pub fn loop_closure() -> Self {
        Self {
            max_length: 0.9,
            min_num_points: 100,
            max_range: 50.0,
        }
    }
}

/// The coarsest voxel filter that still leaves `min_num_points` points
/// (binary search to within 10 % of the edge length), as Cartographer does.
pub fn adaptive_voxel_filter(
    points: &[Point2<f64>],
    config: &AdaptiveVoxelConfig,
) -> Vec<Point2<f64>> {
    let max_r2 = config.max_range * config.max_range;
    let points: Vec<Point2<f64>> = points
        .iter()
        .filter(|p| p.coords.norm_squared() <= max_r2)
        .copied()
        .collect();
    if points.len() <= config.min_num_points {
        return points;
    }
    coarsest_keeping(config.max_length, config.min_num_points, |edge| {
        voxel_filter(&points, edge)
    })
}

/// Cartographer's search for the coarsest voxel edge: `filter(edge)` at
/// `max_length`, else halving the edge until at least `min_points` are
/// kept and bisecting up to within 10 % of the edge. Returns the coarsest
/// result found, or the finest tried if none keeps enough.
pub fn coarsest_keeping<T>(
    max_length: f64,
    min_points: usize,
    filter: impl Fn(f64) -> Vec<T>,
) -> Vec<T> {
    let mut result = filter(max_length);
    if result.len() >= min_points {
        return result;
    }
    let mut high = max_length;
    while high > 1e-2 * max_length {
        let mut low = high / 2.0;
        result = filter(low);
        if result.len() >= min_points {
            while (high - low) / low > 1e-1 {
                let mid = (low + high) / 2.0;
                let candidate = filter(mid);
                if candidate.len() >= min_points {
                    low = mid;
                    result = candidate;
                } else {
                    high = mid;
                }
            }
            return result;
        }
        high /= 2.0;
    }
    result
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::rigid;

    #[test]
    fn range_filter_sorts_beams() {
        let scan = LaserScan {
            angle_min: 0.0,
            angle_increment: std::f32::consts::FRAC_PI_2,
            range_max: 20.0,
            ranges: vec![1.0, f32::NAN, 20.0, f32::INFINITY, 35.0, -1.0],
            ..Default::default()
        };
        let (d, s) = range_filter(
            &scan,
            &Mounting::upright(rigid(0.5, 0.0, 0.0)),
            &RangeFilterConfig::default(),
            None,
        );
        assert_eq!((s.returns, s.misses, s.dropped), (1, 3, 2));
        assert!((d.returns[0] - Point2::new(1.5, 0.0)).norm() < 1e-9);
        assert!((d.origin - Point2::new(0.5, 0.0)).norm() < 1e-12);
        // The 20 m reading at 180° is a no-return: a 5 m free ray.
        assert!((d.misses[0] - Point2::new(-4.5, 0.0)).norm() < 1e-6);
    }

    /// Distance from `o` along the unit `d` to the walls of the square
    /// room |x|, |y| ≤ 5 m, from inside.
    fn to_room_wall(o: Point2<f64>, d: nalgebra::Vector2<f64>) -> f64 {
        let along = |o: f64, d: f64| {
            if d.abs() < 1e-12 {
                f64::INFINITY
            } else {
                (5.0f64.copysign(d) - o) / d
            }
        };
        along(o.x, d.x).min(along(o.y, d.y))
    }

    #[test]
    fn deskewing_puts_the_beams_of_a_turning_sweep_back_on_the_walls() {
        // A sweep of 681 beams over 0.1 s (a Hokuyo's) while the robot
        // turns at 2 rad/s and drives at 1 m/s; the laser sits 0.3 m ahead.
        let sweep = SweepMotion {
            motion: rigid(0.1, 0.0, 0.2),
            seconds: 0.1,
        };
        let laser = rigid(0.3, 0.0, 0.0);
        let n = 681;
        let scan = LaserScan {
            angle_min: -2.0,
            angle_increment: 4.0 / (n - 1) as f32,
            time_increment: 0.1 / n as f32,
            range_max: 30.0,
            ranges: (0..n)
                .map(|i| {
                    let beam = f64::from(-2.0 + i as f32 * (4.0 / (n - 1) as f32));
                    let at = sweep.after(i as f64 * f64::from(0.1 / n as f32)) * laser;
                    let d = at.rotation * nalgebra::Vector2::new(beam.cos(), beam.sin());
                    to_room_wall(at * Point2::origin(), d) as f32
                })
                .collect(),
            ..Default::default()
        };
        let config = RangeFilterConfig::default();
        let off_wall = |p: &Point2<f64>| (5.0 - p.x.abs()).abs().min((5.0 - p.y.abs()).abs());
        let worst = |d: &RangeData| d.returns.iter().map(off_wall).fold(0.0, f64::max);
        let (deskewed, _) = range_filter(&scan, &Mounting::upright(laser), &config, Some(&sweep));
        let (raw, _) = range_filter(&scan, &Mounting::upright(laser), &config, None);
        assert_eq!(deskewed.returns.len(), n);
        // f32 ranges of up to 7 m: a few micrometres.
        assert!(worst(&deskewed) < 1e-5, "{}", worst(&deskewed));
        assert!(worst(&raw) > 0.1, "{}", worst(&raw));
        // A scan that does not time its beams is left as it is.
        let untimed = LaserScan {
            time_increment: 0.0,
            ..scan
        };
        assert_eq!(
            range_filter(&untimed, &Mounting::upright(laser), &config, Some(&sweep)).0,
            raw
        );
    }

    #[test]
    fn adaptive_filter_keeps_at_least_min_points() {
        let pts: Vec<Point2<f64>> = (0..2000)
            .map(|i| Point2::new((i % 50) as f64 * 0.02, (i / 50) as f64 * 0.02))
            .collect();
        let cfg = AdaptiveVoxelConfig {
            max_length: 0.5,
            min_num_points: 200,
            max_range: 50.0,
        };
        let out = adaptive_voxel_filter(&pts, &cfg);
        assert!(out.len() >= 200 && out.len() < 2000, "{}", out.len());
        // A coarser edge (+10 %) would give fewer than 200.
        let few = adaptive_voxel_filter(&pts[..150], &cfg);
        assert_eq!(few.len(), 150);
    }
}
