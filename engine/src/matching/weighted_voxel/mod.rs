//! The weighted voxel filter (paper §III.B, eqs. 20–26): the improved mode's
//! replacement for Cartographer's adaptive voxel filter.
//!
//! 1. Voxelize the scan; each voxel keeps its centroid and point count (20).
//! 2. Place each centroid in the active submap with the predicted pose (21).
//! 3. Weight it (22–23): a *redundancy* term, low where the submap cell is
//!    already confidently occupied (the grid's odds encode how many scans
//!    hit it: the point adds little), high where the cell is unknown, free
//!    or uncertain; times a *support* term, low for an isolated return
//!    (likely noise): one alone in its voxel whose neighbours in beam order
//!    are further than two voxels or two beam spacings at its range. Both
//!    terms are off by default (`redundancy_floor` 1, `support_points` 1):
//!    on the Freiburg logs each cost accuracy (see the defaults). What
//!    weighs by default is the voxel's point count: a centroid stands for
//!    the returns averaged into it, so the returns share the matching cost
//!    as in the baseline, with fewer points.
//! 4. Screen (24–25, `screening`): drop centroids whose weight is below a
//!    fraction of the mean, then resample by weight down to a target count
//!    (a centroid drawn more than once weighs its draws), never below a
//!    floor that keeps the scan matchable (the heaviest of the rest top the
//!    kept ones up).
//! 5. The kept points' weights become the matcher's per-point weights (26);
//!    the per-cell state the redundancy term reads is the submap's grid,
//!    which the insertion after matching updates.
//!
//! Systematic resampling runs over the centroids in beam order, so the kept
//! points keep the scan's angular spread; it is deterministic (offset ½).

mod screening;

use std::collections::HashMap;

use nalgebra::Point2;

use crate::geometry::Rigid2;
use crate::grid::{MAX_PROBABILITY, ProbabilityGrid};
use crate::sensor::filters::voxel_key;

pub use screening::Resampling;
use screening::{screen, surface_normal};

/// Weighted voxel filter parameters.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WeightedVoxelConfig {
    /// Voxel edge, metres (eq. 20).
    pub voxel_size: f64,
    /// Points wanted after screening.
    pub target_points: usize,
    /// Never fewer points than this (or all there are): the heaviest of
    /// the centroids screening left out join, at their own weight, and
    /// the kept ones keep theirs. (Replacing the kept ones by the
    /// heaviest overall, as before, undid systematic screening's draws
    /// wherever it drew fewer distinct centroids than the floor: intel's
    /// ATE 0.0704 m then, 0.0683 m now, over three translation weights;
    /// see docs/EXPERIMENTS.md.)
    pub min_points: usize,
    /// Centroids lighter than this fraction of the mean weight are dropped.
    /// With the point count in the weight, at 0.5 that is a voxel of one
    /// return where the scan's voxels average more than two returns (a
    /// sparse patch in a dense scan).
    pub min_relative_weight: f64,
    /// Redundancy of a cell at the grid's maximum probability: a point there
    /// keeps this fraction of its weight (1 = no redundancy weighting, the
    /// default: see [`WeightedVoxelConfig::default`]).
    pub redundancy_floor: f64,
    /// Points in a voxel plus neighbouring centroids in beam order within
    /// reach (two voxels or two beam spacings at its range) for full
    /// support; fewer scale the weight down proportionally. 1 (the
    /// default: see [`WeightedVoxelConfig::default`]) supports every voxel
    /// fully.
    pub support_points: usize,
    /// A centroid's weight is multiplied by its voxel's point count to this
    /// power. At 1 (the default: see [`WeightedVoxelConfig::default`]) a
    /// centroid weighs the returns it averages, as the baseline's matcher
    /// weighs each return alike; systematic screening keeps that share in
    /// expectation, a kept centroid weighing its draws. 0 weighs every
    /// centroid alike.
    pub count_exponent: f64,
    /// How the screened centroids are cut to `target_points`.
    pub resampling: Resampling,
}

impl Default for WeightedVoxelConfig {
    fn default() -> Self {
        Self {
            // 10 cm, twice the submap grid's cell: a centroid then
            // averages the one to three returns a near wall puts in it
            // instead of resampling dropping two in seven of them. On aces
            // the improved mode's rotation error was 0.374° at 5 cm and
            // 0.360 / 0.337 / 0.342 / 0.345 / 0.347° at 7.5 / 9 / 10 /
            // 12.5 / 15 cm (the baseline's 0.336°); see docs/EXPERIMENTS.md.
            voxel_size: 0.1,
            // 30 % below what the adaptive filter keeps on the Freiburg
            // logs (≈ 170 per scan), with the floor well above what a
            // match needs.
            target_points: 120,
            min_points: 90,
            min_relative_weight: 0.5,
            // The paper's redundancy term, off. Down-weighting what the
            // submap already holds down-weights the walls that fix the
            // heading: with the weighted filter alone, aces' relation
            // errors were 0.0413 m / 0.489° at 0.3, 0.0389 m / 0.416° at
            // 0.6 and 0.0389 m / 0.386° at 1 (the adaptive filter: 0.0380
            // m / 0.371°); intel's ATE 0.0732 m at 0.3, 0.0690 m at 1;
            // mit-csail's 0.245 m and 0.099 m.
            redundancy_floor: 1.0,
            // The support term, off. An isolated return on these logs is
            // mostly a far one (on aces a fifth of the 10 cm centroids are
            // isolated, 70 % of those beyond 5 m against 32 % of all), and
            // far returns fix the heading. Over 11 of the matcher's translation weights
            // (2.75–3.25), aces' improved mode averaged 0.0377 m / 0.348°
            // at 2 (an isolated voxel at half weight) and 0.0380 m /
            // 0.336° at 1, the baseline 0.0380 m / 0.338°; mit-csail's ATE
            // 0.191 and 0.167 m, the baseline's 0.161 m; intel's (2.9–3.1)
            // 0.0752 and 0.0748 m, the baseline's 0.0722 m.
            support_points: 1,
            // Each centroid weighed by the returns it stands for. Means
            // over the matcher's translation weights 2.8–3.2, improved
            // mode, every centroid weighing the same / at ½ (a kept one
            // weighing its own weight) / at 1 with its draws: mit-csail's
            // ATE over 9, 10 and 12.5 cm voxels 0.150 / 0.134 / 0.127 m
            // (the baseline 0.140 m); intel (2.9–3.1) 0.0722 / 0.0706 /
            // 0.0704 m (the baseline 0.0696 m); aces 0.0366 m / 0.335°,
            // 0.0367 m / 0.334°, 0.0369 m / 0.334° (the baseline 0.0364
            // m / 0.335°). See docs/EXPERIMENTS.md.
            count_exponent: 1.0,
            resampling: Resampling::Systematic,
        }
    }
}

impl WeightedVoxelConfig {
    /// Rejects values the filter cannot work with.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.voxel_size.is_finite() && self.voxel_size > 0.0) {
            return Err(format!(
                "voxel_size must be positive, is {}",
                self.voxel_size
            ));
        }
        if self.target_points == 0 || self.min_points > self.target_points {
            return Err("need 0 < min_points <= target_points".into());
        }
        if !(0.0..=1.0).contains(&self.redundancy_floor)
            || !(0.0..=1.0).contains(&self.min_relative_weight)
        {
            return Err("redundancy_floor and min_relative_weight must be in [0, 1]".into());
        }
        if !(0.0..=2.0).contains(&self.count_exponent) {
            return Err(format!(
                "count_exponent must be in [0, 2], is {}",
                self.count_exponent
            ));
        }
        if self.support_points == 0 {
            return Err("support_points must be at least 1".into());
        }
        Ok(())
    }
}

/// Points with their weights, for the matcher.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct WeightedPoints {
    /// Voxel centroids kept, tracking frame, in beam order.
    pub points: Vec<Point2<f64>>,
    /// Their weights, summing to 1.
    pub weights: Vec<f64>,
    /// Centroids before screening.
    pub voxels: usize,
}

/// Min, mean and max of the kept weights, times the number kept (so 1 is
/// uniform).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct WeightSummary {
    /// Lightest, relative to uniform.
    pub min: f64,
    /// Heaviest, relative to uniform.
    pub max: f64,
    /// Fraction of kept points whose cell was unknown in the submap.
    pub unknown_fraction: f64,
}

impl WeightedPoints {
    /// The weight summary of the kept points.
    pub fn summary(&self, unknown: usize) -> WeightSummary {
        let n = self.weights.len().max(1) as f64;
        let (min, max) = self
            .weights
            .iter()
            .fold((f64::INFINITY, 0.0f64), |(lo, hi), &w| {
                (lo.min(w), hi.max(w))
            });
        WeightSummary {
            min: if self.weights.is_empty() {
                0.0
            } else {
                min * n
            },
            max: max * n,
            unknown_fraction: unknown as f64 / n,
        }
    }
}

struct Voxel {
    sum: Point2<f64>,
    count: usize,
    first: usize,
}

/// Voxel centroids with their point counts, in the order of each voxel's
/// first point (beam order).
fn voxelize(points: &[Point2<f64>], size: f64) -> Vec<(Point2<f64>, usize)> {
    let mut voxels: HashMap<(i64, i64), Voxel> = HashMap::with_capacity(points.len());
    for (i, p) in points.iter().enumerate() {
        let v = voxels.entry(voxel_key(p, size)).or_insert(Voxel {
            sum: Point2::origin(),
            count: 0,
            first: i,
        });
        v.sum.coords += p.coords;
        v.count += 1;
    }
    let mut ordered: Vec<&Voxel> = voxels.values().collect();
    ordered.sort_unstable_by_key(|v| v.first);
    ordered
        .iter()
        .map(|v| (v.sum / v.count as f64, v.count))
        .collect()
}

/// The median angle between consecutive points seen from the origin (the
/// scan's beam spacing where returns are dense), radians.
fn angular_spacing(points: &[Point2<f64>]) -> f64 {
    let mut gaps: Vec<f64> = points
        .windows(2)
        .map(|w| {
            let d = w[1].y.atan2(w[1].x) - w[0].y.atan2(w[0].x);
            crate::geometry::normalize_angle(d).abs()
        })
        .collect();
    if gaps.is_empty() {
        return 0.0;
    }
    let mid = gaps.len() / 2;
    *gaps.select_nth_unstable_by(mid, f64::total_cmp).1
}

/// The redundancy term: 1 for an unknown, free or uncertain cell, falling
/// linearly to `floor` as the cell's probability reaches the grid maximum.
fn redundancy(probability: Option<f32>, floor: f64) -> f64 {
    match probability {
        None => 1.0,
        Some(p) => {
            let confidence =
                ((f64::from(p) - 0.5) / (f64::from(MAX_PROBABILITY) - 0.5)).clamp(0.0, 1.0);
            1.0 - (1.0 - floor) * confidence
        }
    }
}

/// Filters and weights `points` (tracking frame) for matching against
/// `grid` from `prediction`. With no grid (the first scan) only the voxel,
/// support and screening steps apply. Returns the kept points and how many
/// of them fell on unknown cells.
///
/// ```
/// use mapwright_engine::matching::weighted_voxel::{weighted_voxel_filter, WeightedVoxelConfig};
/// use mapwright_engine::geometry::Rigid2;
/// use nalgebra::Point2;
/// // A 10 m wall sampled every 1 cm: 200 voxels of 5 cm.
/// let wall: Vec<_> = (0..1000).map(|i| Point2::new(2.0, -5.0 + 0.01 * i as f64)).collect();
/// let cfg = WeightedVoxelConfig {
///     voxel_size: 0.05,
///     target_points: 50,
///     min_points: 20,
///     ..Default::default()
/// };
/// let (kept, _) = weighted_voxel_filter(&wall, None, &Rigid2::identity(), &cfg);
/// assert_eq!(kept.voxels, 200);
/// assert!(kept.points.len() <= 50 && kept.points.len() >= 20);
/// assert!((kept.weights.iter().sum::<f64>() - 1.0).abs() < 1e-9);
/// ```
pub fn weighted_voxel_filter(
    points: &[Point2<f64>],
    grid: Option<&ProbabilityGrid>,
    prediction: &Rigid2,
    cfg: &WeightedVoxelConfig,
) -> (WeightedPoints, usize) {
    let (centroids, counts): (Vec<Point2<f64>>, Vec<usize>) =
        voxelize(points, cfg.voxel_size).into_iter().unzip();
    let voxels = centroids.len();
    let spacing = angular_spacing(points);
    // Neighbours are the centroids before and after in beam order within
    // reach of one: two voxels, or two beam spacings at its range (a far
    // wall's returns are further apart than any voxel neighbourhood, and
    // they fix the heading best).
    let neighbours = |i: usize| {
        let c = centroids[i];
        let reach = 2.0 * cfg.voxel_size.max(c.coords.norm() * spacing);
        let within = |j: Option<usize>| {
            j.and_then(|j| centroids.get(j))
                .filter(|n| (*n - c).norm() <= reach)
        };
        (within(i.checked_sub(1)), within(Some(i + 1)))
    };
    let mut unknown = Vec::with_capacity(voxels);
    let weights: Vec<f64> = centroids
        .iter()
        .enumerate()
        .map(|(i, c)| {
            // A voxel holds at least one point: at 1 (the default) every
            // voxel is fully supported, and its neighbours need no search.
            let support = if cfg.support_points <= 1 {
                1.0
            } else {
                let (before, after) = neighbours(i);
                let neighbours = usize::from(before.is_some()) + usize::from(after.is_some());
                ((counts[i] + neighbours).min(cfg.support_points)) as f64
                    / cfg.support_points as f64
            };
            let probability =
                grid.and_then(|g| g.probability(g.limits().cell_of(&(prediction * c))));
            unknown.push(probability.is_none());
            let count = (counts[i] as f64).powf(cfg.count_exponent);
            redundancy(probability, cfg.redundancy_floor) * support * count
        })
        .collect();
    // Normals only for the screening that reads them.
    let normal = |i: usize| {
        let (before, after) = neighbours(i);
        surface_normal(&centroids[i], before, after)
    };
    let kept = screen(&weights, &centroids, normal, cfg);
    let unknown_kept = kept.iter().filter(|&&(i, _)| unknown[i]).count();
    let sum: f64 = kept.iter().map(|&(_, w)| w).sum();
    let result = WeightedPoints {
        points: kept.iter().map(|&(i, _)| centroids[i]).collect(),
        weights: kept
            .iter()
            .map(|&(_, w)| {
                if sum > 0.0 {
                    w / sum
                } else {
                    1.0 / kept.len() as f64
                }
            })
            .collect(),
        voxels,
    };
    (result, unknown_kept)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::rigid;

    /// The default but for 5 cm voxels, on which the scans below are laid
    /// out, the support term on (an isolated voxel at half weight) and
    /// the point count left out of the weight.
    fn cfg() -> WeightedVoxelConfig {
        WeightedVoxelConfig {
            voxel_size: 0.05,
            support_points: 2,
            count_exponent: 0.0,
            ..WeightedVoxelConfig::default()
        }
    }

    /// `per_voxel` returns in each of `voxels` 10 cm voxels along a wall at
    /// x = `x`, starting at y = `y0`.
    fn wall(x: f64, y0: f64, voxels: usize, per_voxel: usize) -> Vec<Point2<f64>> {
        (0..voxels)
            .flat_map(|v| {
                (0..per_voxel).map(move |j| {
                    Point2::new(
                        x,
                        y0 + 0.1 * v as f64 + 0.01 + 0.08 * j as f64 / per_voxel as f64,
                    )
                })
            })
            .collect()
    }

    #[test]
    fn a_centroid_weighs_its_count_to_the_exponent() {
        // One voxel of four returns, one of a single return; no screening.
        let pts = [wall(1.05, 0.0, 1, 4), wall(1.05, 1.0, 1, 1)].concat();
        for exponent in [0.0, 0.5, 1.0] {
            let c = WeightedVoxelConfig {
                count_exponent: exponent,
                min_relative_weight: 0.0,
                min_points: 1,
                ..WeightedVoxelConfig::default()
            };
            let (out, _) = weighted_voxel_filter(&pts, None, &Rigid2::identity(), &c);
            assert_eq!(out.points.len(), 2);
            let ratio = out.weights[0] / out.weights[1];
            assert!(
                (ratio - 4f64.powf(exponent)).abs() < 1e-12,
                "{exponent}: {ratio}"
            );
        }
    }

    #[test]
    fn screened_centroids_share_the_cost_as_their_returns() {
        // A near wall of 50 voxels holding 3 returns each and a far one of
        // 50 holding 1: the near wall has 3 × the far wall's returns, and
        // its kept centroids carry about 3 × the far ones' weight, whether
        // the screening cuts to fewer points than either wall has (every
        // centroid lighter than the resampling's step), to more (a near
        // one drawn once or twice) or not at all; as much as the far ones
        // with the count left out.
        let pts = [wall(1.05, -5.0, 50, 3), wall(8.05, 0.0, 50, 1)].concat();
        let near_over_far = |count_exponent: f64, target_points: usize| {
            let c = WeightedVoxelConfig {
                target_points,
                min_points: 20,
                count_exponent,
                ..WeightedVoxelConfig::default()
            };
            let (out, _) = weighted_voxel_filter(&pts, None, &Rigid2::identity(), &c);
            assert_eq!(out.voxels, 100);
            let (mut near, mut far) = (0.0, 0.0);
            for (p, w) in out.points.iter().zip(&out.weights) {
                *if p.x < 2.0 { &mut near } else { &mut far } += w;
            }
            near / far
        };
        for target in [40, 80, 200] {
            let ratio = near_over_far(1.0, target);
            assert!((ratio - 3.0).abs() < 0.3, "{target}: {ratio}");
            let alike = near_over_far(0.0, target);
            assert!((alike - 1.0).abs() < 0.1, "{target}: {alike}");
        }
    }

    /// Cut to `target_points` (floor `min_points`), every voxel fully
    /// supported: only the resampling decides.
    fn every_voxel_alike(
        target_points: usize,
        min_points: usize,
        resampling: Resampling,
    ) -> WeightedVoxelConfig {
        WeightedVoxelConfig {
            target_points,
            min_points,
            support_points: 1,
            resampling,
            ..cfg()
        }
    }

    #[test]
    fn centroids_and_counts() {
        let pts = [
            Point2::new(0.01, 0.01),
            Point2::new(0.03, 0.03),
            Point2::new(0.5, 0.5),
        ];
        let v = voxelize(&pts, 0.05);
        assert_eq!(v.len(), 2);
        assert!((v[0].0 - Point2::new(0.02, 0.02)).norm() < 1e-12);
        assert!((v[1].0 - Point2::new(0.5, 0.5)).norm() < 1e-12);
        assert_eq!((v[0].1, v[1].1), (2, 1));
    }

    #[test]
    fn isolated_returns_weigh_less_than_supported_ones() {
        // A dense wall and one lone return far from it.
        let mut pts: Vec<Point2<f64>> =
            (0..40).map(|i| Point2::new(1.0, 0.01 * i as f64)).collect();
        pts.push(Point2::new(3.0, 3.0));
        let c = WeightedVoxelConfig {
            min_relative_weight: 0.0,
            ..cfg()
        };
        let (out, _) = weighted_voxel_filter(&pts, None, &Rigid2::identity(), &c);
        let lone = out.points.iter().position(|p| p.x == 3.0).expect("kept");
        let wall = out.weights[0];
        assert!((out.weights[lone] - 0.5 * wall).abs() < 1e-12);
    }

    #[test]
    fn a_far_wall_seen_by_sparse_beams_is_fully_supported() {
        // Beams 1° apart: 17 cm between returns on a wall at 10 m, more
        // than a voxel neighbourhood; 1.7 cm on a wall at 1 m.
        let pts: Vec<Point2<f64>> = (-20..=60)
            .map(|i| {
                let (a, r) = (f64::from(i).to_radians(), if i <= 20 { 10.0 } else { 1.0 });
                Point2::new(r * a.cos(), r * a.sin())
            })
            .collect();
        let c = WeightedVoxelConfig {
            min_relative_weight: 0.0,
            ..cfg()
        };
        let (out, _) = weighted_voxel_filter(&pts, None, &Rigid2::identity(), &c);
        let (lo, hi) = out
            .weights
            .iter()
            .fold((f64::INFINITY, 0.0f64), |(lo, hi), &w| {
                (lo.min(w), hi.max(w))
            });
        assert!((hi - lo) < 1e-12, "{lo} … {hi}");
    }

    #[test]
    fn confidently_mapped_cells_weigh_less_than_unknown_ones() {
        let mut grid = ProbabilityGrid::new(Point2::origin(), 0.05, 200, 200);
        let mapped = Point2::new(1.0, 0.0);
        grid.set_probability_at(&mapped, MAX_PROBABILITY);
        // Predicted pose shifts the tracking frame by +1 m in x.
        let pose = rigid(1.0, 0.0, 0.0);
        let pts: Vec<Point2<f64>> = (0..3)
            .flat_map(|i| {
                [
                    Point2::new(0.0 + 0.01 * i as f64, 0.01),
                    Point2::new(2.0 + 0.01 * i as f64, 0.01),
                ]
            })
            .collect();
        let c = WeightedVoxelConfig {
            min_relative_weight: 0.0,
            min_points: 1,
            redundancy_floor: 0.3,
            ..cfg()
        };
        let (out, unknown) = weighted_voxel_filter(&pts, Some(&grid), &pose, &c);
        assert_eq!((out.points.len(), unknown), (2, 1));
        let ratio = out.weights[0] / out.weights[1];
        assert!((ratio - c.redundancy_floor).abs() < 1e-6, "{ratio}");
    }

    #[test]
    fn stability_sampling_keeps_what_fixes_the_pose_along_a_corridor() {
        // A corridor 2 m wide along x, sampled every 1 cm: its side walls
        // (200 voxels each) fix y and the heading, only its end wall at
        // x = 5 (40 voxels) fixes x. Cut to 100 of the 440 centroids.
        let side = |y: f64| (0..1000).map(move |i| Point2::new(-5.0 + 0.01 * i as f64, y));
        let end = (0..200).map(|i| Point2::new(5.0, -1.0 + 0.01 * i as f64));
        let scan: Vec<Point2<f64>> = side(-1.0).chain(end).chain(side(1.0).rev()).collect();
        let on_end_wall = |kept: &WeightedPoints| {
            kept.points
                .iter()
                .filter(|p| p.x > 4.99 && p.y.abs() < 0.99)
                .count()
        };
        let kept = |resampling| {
            let c = every_voxel_alike(100, 50, resampling);
            weighted_voxel_filter(&scan, None, &Rigid2::identity(), &c).0
        };
        let (systematic, stable) = (kept(Resampling::Systematic), kept(Resampling::Stability));
        assert_eq!(stable.voxels, 440);
        assert_eq!(stable.points.len(), 100);
        // Systematic resampling keeps the end wall in proportion (10 of
        // 40); covariance sampling keeps all of it, the side walls' points
        // being the ones to spare.
        let (a, b) = (on_end_wall(&systematic), on_end_wall(&stable));
        assert!(
            a <= 12 && b >= 36,
            "end-wall centroids kept: {a} systematic, {b} stable"
        );
    }

    #[test]
    fn spatial_screening_spreads_points_evenly_in_space() {
        // A 10 m wall: its near 5 m sampled every 5 cm (100 centroids), its
        // far 5 m every 25 cm (20). Cut to 30, systematic resampling keeps
        // them in proportion to the centroids (25 near, 5 far); spreading
        // in space keeps them in proportion to the length (about 15 each).
        let scan: Vec<Point2<f64>> = (0..100)
            .map(|i| 0.025 + 0.05 * i as f64)
            .chain((0..20).map(|i| 5.125 + 0.25 * i as f64))
            .map(|x| Point2::new(x, 0.5))
            .collect();
        let far = |resampling| {
            let c = every_voxel_alike(30, 20, resampling);
            let kept = weighted_voxel_filter(&scan, None, &Rigid2::identity(), &c).0;
            assert_eq!(
                (kept.voxels, kept.points.len()),
                (120, 30),
                "{resampling:?}"
            );
            kept.points.iter().filter(|p| p.x > 5.0).count()
        };
        let (systematic, spatial) = (far(Resampling::Systematic), far(Resampling::Spatial));
        assert!(
            systematic <= 6 && (12..=18).contains(&spatial),
            "far centroids kept: {systematic} systematic, {spatial} spatial"
        );
    }
}
