//! Local SLAM: a scan in, a matched pose out, and — when the robot moved
//! enough — a node inserted into the active submaps.
//!
//! range filter → motion prediction → voxel filter → adaptive (baseline) or
//! weighted (improved) voxel filter → real-time correlative search →
//! least-squares match → motion filter → submap insertion (Cartographer's
//! `LocalTrajectoryBuilder2D`).

use std::sync::Arc;

use nalgebra::Point2;

use super::config::{LocalSlamConfig, MotionFilterConfig, PointFilterKind};
use super::latency::{LatencyEstimate, ScanLatencyEstimator};
use crate::fusion::{MotionModel, OdometryBuffer};
use crate::geometry::{Rigid2, normalize_angle};
use crate::grid::submaps::{ActiveSubmaps, Submap};
use crate::matching::weighted_voxel::{WeightSummary, weighted_voxel_filter};
use crate::matching::{correlative, least_squares};
use crate::sensor::filters::{SweepMotion, adaptive_voxel_filter, range_filter, voxel_filter};
use crate::sensor::{LaserScan, Mounting, Odometry, Pose2, RangeData};

/// A scan that became a node.
#[derive(Debug, Clone)]
pub struct Insertion {
    /// Points for loop closure, tracking frame.
    pub node_points: Arc<Vec<Point2<f64>>>,
    /// Submaps inserted into: (id, local pose).
    pub inserted_into: Vec<(usize, Rigid2)>,
    /// A submap finished by this insertion.
    pub finished: Option<Arc<Submap>>,
}

/// The outcome of one scan.
#[derive(Debug, Clone)]
pub struct ScanResult {
    /// Scan time.
    pub time_ns: i64,
    /// Matched pose, local frame.
    pub local_pose: Rigid2,
    /// Mean probability of the matched points (0 with no submap yet).
    pub score: f64,
    /// Points through each filter.
    pub points: PointCounts,
    /// The points matched, tracking frame (at `local_pose`).
    pub matched: Arc<Vec<Point2<f64>>>,
    /// Set when the scan became a node.
    pub insertion: Option<Insertion>,
}

/// A scan's points through each filter (the diagnostics of §2.3–2.4 and
/// the weighted voxel filter).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct PointCounts {
    /// Returns after the range filter.
    pub returns: usize,
    /// After the fine voxel filter (what is inserted).
    pub voxel: usize,
    /// Voxel centroids of the weighted filter before screening (0 with the
    /// adaptive filter).
    pub weighted_voxels: usize,
    /// Points the matcher used.
    pub matched: usize,
    /// The weights of the matched points (weighted filter only).
    pub weights: Option<WeightSummary>,
}

/// Why a scan was not used.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Skipped {
    /// No beam survived the range filter.
    NoReturns,
    /// The scan, matched at `pose`, lay farther from an active submap than
    /// a grid may grow: the pose had jumped (an odometry reset, a damaged
    /// log), and inserting it would have grown the grid without bound.
    BeyondSubmap {
        /// The submap.
        submap: usize,
        /// The matched pose.
        pose: Rigid2,
    },
}

#[derive(Debug, Clone, Copy)]
struct MotionFilter {
    cfg_time_ns: i64,
    max_distance: f64,
    max_angle: f64,
    last: Option<(i64, Rigid2)>,
}

impl MotionFilter {
    fn new(cfg: &MotionFilterConfig) -> Self {
        Self {
            cfg_time_ns: (cfg.max_time_seconds * 1e9) as i64,
            max_distance: cfg.max_distance_meters,
            max_angle: cfg.max_angle_degrees.to_radians(),
            last: None,
        }
    }

    /// True if the pose is too close to the last inserted one (drop it).
    fn is_similar(&mut self, time_ns: i64, pose: &Rigid2) -> bool {
        if let Some((t, last)) = self.last {
            let d = last.inverse() * pose;
            if time_ns - t <= self.cfg_time_ns
                && d.translation.vector.norm() <= self.max_distance
                && normalize_angle(d.rotation.angle()).abs() <= self.max_angle
            {
                return true;
            }
        }
        self.last = Some((time_ns, *pose));
        false
    }
}

/// Local SLAM for one trajectory.
pub struct LocalSlam {
    cfg: LocalSlamConfig,
    submaps: ActiveSubmaps,
    motion: Box<dyn MotionModel>,
    motion_filter: MotionFilter,
    point_filter: PointFilterKind,
    latency: ScanLatencyEstimator,
    /// The raw odometry of the last seconds, for the latency estimate (a
    /// UKF's `odometry_between` is its fused motion, which follows the
    /// matched poses).
    odometry: OdometryBuffer,
    /// The last scan's time and matched pose, for the velocity that
    /// de-skews the next.
    last_match: Option<(i64, Rigid2)>,
}

/// The longest gap between scans over which the predicted motion still
/// serves as the velocity for de-skewing, ns.
const MAX_SWEEP_GAP_NS: i64 = 1_000_000_000;

/// Raw odometry kept for the latency estimate, ns: its scan pairs look up
/// to 1.4 s back.
const ODOMETRY_HISTORY_NS: i64 = 2_000_000_000;

impl LocalSlam {
    /// Local SLAM with a point filter and a motion model.
    pub fn new(
        cfg: LocalSlamConfig,
        point_filter: PointFilterKind,
        motion: Box<dyn MotionModel>,
    ) -> Self {
        let submaps = ActiveSubmaps::new(cfg.submaps.clone());
        let motion_filter = MotionFilter::new(&cfg.motion_filter);
        Self {
            cfg,
            submaps,
            motion,
            motion_filter,
            point_filter,
            latency: ScanLatencyEstimator::default(),
            odometry: OdometryBuffer::default(),
            last_match: None,
        }
    }

    /// Feeds a wheel-odometry sample to the motion model.
    pub fn add_odometry(&mut self, time_ns: i64, odom: &Odometry) {
        self.keep_odometry(time_ns, odom.pose2());
        self.motion.add_odometry(time_ns, odom);
    }

    /// Feeds the odometry pose a scan carries (CARMEN) to the motion model.
    pub fn add_odometry_pose(&mut self, time_ns: i64, pose: Pose2) {
        self.keep_odometry(time_ns, pose);
        self.motion.add_odometry_pose(time_ns, pose);
    }

    fn keep_odometry(&mut self, time_ns: i64, pose: Pose2) {
        self.odometry.push_reading(time_ns, pose);
        self.odometry.trim_before(time_ns - ODOMETRY_HISTORY_NS);
    }

    /// The motion model, to feed IMU and odometry.
    pub fn motion(&mut self) -> &mut dyn MotionModel {
        self.motion.as_mut()
    }

    /// The active submaps.
    pub fn submaps(&self) -> &ActiveSubmaps {
        &self.submaps
    }

    /// Ends the trajectory: finishes the active submaps.
    pub fn finish_submaps(&mut self) -> Vec<Arc<Submap>> {
        self.submaps.finish_all()
    }

    /// How late the scans so far were stamped, judged against the odometry
    /// (None without odometry or before enough turning).
    pub fn scan_latency(&self) -> Option<LatencyEstimate> {
        self.latency.estimate()
    }

    /// Processes one scan.
    pub fn add_scan(
        &mut self,
        time_ns: i64,
        scan: &LaserScan,
        mounting: &Mounting,
    ) -> Result<ScanResult, Skipped> {
        // A scan stamped late was taken where the odometry puts the robot
        // that much earlier: match it there, and hand the motion model the
        // pose at the stamp, carried forward by the odometry (the usual
        // treatment of a delayed measurement), so that every model — the
        // filters cannot step back in time — sees measurements in order.
        let latency_s = self
            .cfg
            .estimate_scan_latency
            .then(|| self.latency.settled())
            .flatten()
            .unwrap_or(self.cfg.scan_latency_s);
        let latency_ns = (latency_s * 1e9) as i64;
        let since_taken = (latency_ns > 0)
            .then(|| self.motion.odometry_between(time_ns - latency_ns, time_ns))
            .flatten();
        let at_stamp = self.motion.predict(time_ns);
        let prediction = since_taken.map_or(at_stamp, |d| at_stamp * d.inverse());
        let taken_ns = time_ns - latency_ns;
        // The velocity for de-skewing: the prediction since the last match.
        let sweep = self
            .last_match
            .filter(|&(t, _)| self.cfg.deskew && (1..=MAX_SWEEP_GAP_NS).contains(&(taken_ns - t)))
            .map(|(t, last)| SweepMotion {
                motion: last.inverse() * prediction,
                seconds: (taken_ns - t) as f64 * 1e-9,
            });
        let (data, _stats) = range_filter(scan, mounting, &self.cfg.range_filter, sweep.as_ref());
        if data.returns.is_empty() {
            return Err(Skipped::NoReturns);
        }
        // A prediction farther than the submap's grid may grow has jumped:
        // nothing there to match against (and cell indices would overflow),
        // so the scan keeps it and is skipped at the insertion below.
        let submap = self.submaps.matching_submap().filter(|s| {
            s.grid
                .can_include([Point2::from(prediction.translation.vector)])
        });
        let returns = voxel_filter(&data.returns, self.cfg.voxel_filter_size);
        let misses = voxel_filter(&data.misses, self.cfg.voxel_filter_size);
        let mut points = PointCounts {
            returns: data.returns.len(),
            voxel: returns.len(),
            ..Default::default()
        };
        let (matching_points, weights) = match self.point_filter {
            PointFilterKind::AdaptiveVoxel => (
                adaptive_voxel_filter(&returns, &self.cfg.adaptive_voxel_filter),
                None,
            ),
            PointFilterKind::WeightedVoxel => {
                let grid = submap.map(|s| &*s.grid);
                let (kept, unknown) = weighted_voxel_filter(
                    &returns,
                    grid,
                    &prediction,
                    &self.cfg.weighted_voxel_filter,
                );
                points.weighted_voxels = kept.voxels;
                points.weights = Some(kept.summary(unknown));
                (kept.points, Some(kept.weights))
            }
        };
        points.matched = matching_points.len();
        let (local_pose, score) = match submap {
            None => (prediction, 0.0),
            Some(submap) => {
                let grid = &submap.grid;
                let initial = if self.cfg.real_time_correlative.enabled {
                    correlative::search(
                        grid,
                        &prediction,
                        &matching_points,
                        &self.cfg.real_time_correlative,
                    )
                    .0
                } else {
                    prediction
                };
                let r = least_squares::match_scan(
                    grid,
                    &prediction,
                    &initial,
                    &matching_points,
                    weights.as_deref(),
                    &self.cfg.least_squares,
                );
                (r.pose, r.mean_probability)
            }
        };
        self.last_match = Some((taken_ns, local_pose));
        let odometry = &self.odometry;
        self.latency
            .add(time_ns, local_pose.rotation.angle(), |from, to| {
                Some(odometry.at(to)?.rotation.angle() - odometry.at(from)?.rotation.angle())
            });
        self.motion
            .add_pose(time_ns, &since_taken.map_or(local_pose, |d| local_pose * d));
        let mut result = ScanResult {
            time_ns,
            local_pose,
            score,
            points,
            matched: Arc::new(matching_points),
            insertion: None,
        };
        let last_inserted = self.motion_filter.last;
        if self.motion_filter.is_similar(time_ns, &local_pose) {
            return Ok(result);
        }
        let in_local = RangeData {
            origin: data.origin,
            returns,
            misses,
        }
        .transformed(&local_pose);
        let inserted = self.submaps.insert(&in_local).map_err(|e| {
            // Not inserted, so the next scan is judged against the last
            // scan that was.
            self.motion_filter.last = last_inserted;
            Skipped::BeyondSubmap {
                submap: e.submap,
                pose: local_pose,
            }
        })?;
        let inserted_into = inserted
            .inserted_into
            .iter()
            .map(|&id| {
                let pose = self
                    .submaps
                    .active()
                    .iter()
                    .find(|s| s.id == id)
                    .map(|s| s.local_pose);
                let pose = pose.or_else(|| {
                    inserted
                        .finished
                        .as_ref()
                        .filter(|f| f.id == id)
                        .map(|f| f.local_pose)
                });
                (id, pose.unwrap_or_else(Rigid2::identity))
            })
            .collect();
        let node_points =
            adaptive_voxel_filter(&data.returns, &self.cfg.loop_closure_adaptive_voxel_filter);
        result.insertion = Some(Insertion {
            node_points: Arc::new(node_points),
            inserted_into,
            finished: inserted.finished,
        });
        Ok(result)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fusion::extrapolator::Extrapolator;
    use crate::geometry::{rigid, xyt};
    use crate::sensor::Pose2;

    /// A robot driving along x at 1 m/s, odometry every 10 ms for 1 s.
    fn driving_robot(cfg: LocalSlamConfig) -> LocalSlam {
        let mut local = LocalSlam::new(
            cfg,
            PointFilterKind::AdaptiveVoxel,
            Box::new(Extrapolator::new()),
        );
        local.motion().add_pose(0, &rigid(0.0, 0.0, 0.0));
        for i in 0..=100 {
            let t = i64::from(i) * 10_000_000;
            let x = f64::from(i) * 0.01;
            local.motion().add_odometry_pose(
                t,
                Pose2 {
                    x,
                    y: 0.0,
                    theta: 0.0,
                },
            );
        }
        local
    }

    /// 21 beams at 2 m over ±1 rad, `time_increment` apart.
    fn arc_scan(time_increment: f32) -> LaserScan {
        LaserScan {
            angle_min: -1.0,
            angle_max: 1.0,
            angle_increment: 0.1,
            time_increment,
            range_min: 0.1,
            range_max: 30.0,
            ranges: vec![2.0; 21],
            ..Default::default()
        }
    }

    /// [`driving_robot`] and its scan stamped at 1 s.
    fn driving(latency_s: f64) -> (LocalSlam, ScanResult) {
        let mut local = driving_robot(LocalSlamConfig {
            scan_latency_s: latency_s,
            ..Default::default()
        });
        let result = local
            .add_scan(
                1_000_000_000,
                &arc_scan(0.0),
                &Mounting::upright(Rigid2::identity()),
            )
            .expect("the scan has returns");
        (local, result)
    }

    #[test]
    fn a_sweep_is_deskewed_with_the_predicted_velocity() {
        // Two scans 0.1 s apart; the second's beams 5 ms apart, so its last
        // is taken 0.1 s, 10 cm of driving, after its stamp.
        let matched = |deskew: bool, time_increment: f32| {
            let mut local = driving_robot(LocalSlamConfig {
                deskew,
                ..Default::default()
            });
            let scan = arc_scan(time_increment);
            let identity = Mounting::upright(Rigid2::identity());
            local
                .add_scan(900_000_000, &scan, &identity)
                .expect("returns");
            let second = local
                .add_scan(1_000_000_000, &scan, &identity)
                .expect("returns");
            second.matched.to_vec()
        };
        let (deskewed, raw) = (matched(true, 0.005), matched(false, 0.005));
        assert_eq!((deskewed.len(), raw.len()), (21, 21));
        for (i, (d, r)) in deskewed.iter().zip(&raw).enumerate() {
            // The prediction moved 0.1 m in 0.1 s: 1 m/s along x.
            let ahead = 0.005 * i as f64;
            assert!(
                (d - r - nalgebra::Vector2::new(ahead, 0.0)).norm() < 1e-6,
                "beam {i}: {d} vs {r}"
            );
        }
        // An absurd beam time (a 21 000 s sweep) is not taken at its word.
        assert_eq!(matched(true, 1000.0), raw);
    }

    #[test]
    fn a_late_stamped_scan_is_placed_where_it_was_taken() {
        // No submap yet: the scan's pose is the prediction.
        let (_, on_time) = driving(0.0);
        assert!((xyt(&on_time.local_pose).0 - 1.0).abs() < 1e-9);
        let (mut local, late) = driving(0.1);
        let (x, y, theta) = xyt(&late.local_pose);
        assert!(
            (x - 0.9).abs() < 1e-9 && y.abs() < 1e-9 && theta.abs() < 1e-9,
            "{x} {y} {theta}"
        );
        // The motion model was given the pose at the stamp, carried on by
        // the odometry: it predicts the stamp's pose, not 0.1 s behind.
        let (x, _, _) = xyt(&local.motion().predict(1_000_000_000));
        assert!((x - 1.0).abs() < 1e-9, "{x}");
        assert_eq!(late.time_ns, 1_000_000_000);
    }

    #[test]
    fn a_settled_latency_estimate_takes_the_place_of_the_configured_lag() {
        // As in the test above, with no lag configured: the scan's pose is
        // the prediction, and a settled estimate of 0.1 s puts it 0.1 m back.
        for (estimate_scan_latency, x_expected) in [(true, 0.9), (false, 1.0)] {
            let mut local = driving_robot(LocalSlamConfig {
                estimate_scan_latency,
                ..Default::default()
            });
            local.latency = crate::slam::latency::tests::fed(100_000_000, 1000);
            assert_eq!(local.latency.settled(), Some(0.1));
            let result = local
                .add_scan(
                    1_000_000_000,
                    &arc_scan(0.0),
                    &Mounting::upright(Rigid2::identity()),
                )
                .expect("the scan has returns");
            let (x, _, _) = xyt(&result.local_pose);
            assert!(
                (x - x_expected).abs() < 1e-9,
                "estimate applied: {estimate_scan_latency}, x {x}"
            );
        }
    }
}
