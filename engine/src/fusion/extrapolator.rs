//! The baseline motion model: Cartographer's pose extrapolator, using the
//! wheel odometry and the gyro when the log has them.
//!
//! The prediction starts from the last matched pose. With odometry covering
//! the interval, the odometry increment is applied (this is what carries the
//! ACES log across its 3 s scan gap); otherwise the velocity estimated from
//! the last two matched poses is extrapolated. With an IMU, the rotation is
//! the integrated gyro yaw rate instead.
//!
//! Odometry that does not change says nothing: the robot stands, or the
//! odometry lags. mit-csail's B21 reports one pose for the 1 s of an in-place
//! turn, then 85° at once. So the matched poses' velocity carries the
//! prediction while the odometry stands still, and once it moves again its
//! increment is composed onto the matched pose of the scan where it last
//! changed — not onto the last one, which would count the turn the scan
//! matcher already followed twice.

use std::collections::VecDeque;

use super::odometry_buffer::same_pose;
use super::{MotionModel, OdometryBuffer};
use crate::geometry::{Rigid2, rigid, xyt};
use crate::sensor::{Imu, Odometry, Pose2};

/// Gyro samples kept, ns.
const IMU_HISTORY_NS: i64 = 5_000_000_000;
/// Matched poses kept to measure the velocity over, ns.
const POSE_HISTORY_NS: i64 = 2_000_000_000;

/// Cartographer's pose extrapolator with odometry and gyro.
#[derive(Debug, Default)]
pub struct Extrapolator {
    /// The matched poses of the last `POSE_HISTORY_NS`.
    poses: VecDeque<(i64, Rigid2)>,
    odometry: OdometryBuffer,
    /// Time, matched pose and odometry reading of the scan where the
    /// odometry last changed.
    anchor: Option<(i64, Rigid2, Rigid2)>,
    /// Gyro yaw rate samples (time, ω_z).
    gyro: VecDeque<(i64, f64)>,
}

impl Extrapolator {
    /// An extrapolator with no data.
    pub fn new() -> Self {
        Self::default()
    }

    /// Integral of the gyro yaw rate over [from, to], if the gyro covers it.
    fn gyro_yaw(&self, from: i64, to: i64) -> Option<f64> {
        let first = self.gyro.front()?;
        let last = self.gyro.back()?;
        if first.0 > from || last.0 + 500_000_000 < to {
            return None;
        }
        // Piecewise-constant: each sample's rate holds until the next one.
        let mut yaw = 0.0;
        for (i, &(t, w)) in self.gyro.iter().enumerate() {
            let end = self.gyro.get(i + 1).map_or(i64::MAX, |s| s.0);
            let (a, b) = (t.max(from), end.min(to));
            if b > a {
                yaw += w * (b - a) as f64 * 1e-9;
            }
        }
        Some(yaw)
    }
}

impl MotionModel for Extrapolator {
    fn add_imu(&mut self, time_ns: i64, imu: &Imu) {
        if self.gyro.back().is_some_and(|&(t, _)| time_ns <= t)
            || !imu.angular_velocity.z.is_finite()
        {
            return;
        }
        self.gyro.push_back((time_ns, imu.angular_velocity.z));
        while self
            .gyro
            .front()
            .is_some_and(|&(t, _)| t < time_ns - IMU_HISTORY_NS)
        {
            self.gyro.pop_front();
        }
    }

    fn add_odometry(&mut self, time_ns: i64, odom: &Odometry) {
        self.add_odometry_pose(time_ns, odom.pose2());
    }

    fn add_odometry_pose(&mut self, time_ns: i64, pose: Pose2) {
        self.odometry.push_reading(time_ns, pose);
    }

    fn add_pose(&mut self, time_ns: i64, pose: &Rigid2) {
        self.poses.push_back((time_ns, *pose));
        while self.poses.len() > 2
            && self
                .poses
                .front()
                .is_some_and(|&(t, _)| t < time_ns - POSE_HISTORY_NS)
        {
            self.poses.pop_front();
        }
        if let Some(reading) = self.odometry.at(time_ns)
            && !self.anchor.is_some_and(|(_, _, a)| same_pose(&a, &reading))
        {
            self.anchor = Some((time_ns, *pose, reading));
        }
        self.odometry.trim_before(time_ns - 1_000_000_000);
    }

    fn predict(&mut self, time_ns: i64) -> Rigid2 {
        let Some(&(t1, p1)) = self.poses.back() else {
            return Rigid2::identity();
        };
        // The reading at the anchor as the buffer knows it now (odometry
        // that came since refines an extrapolated one), else as it was; no
        // odometry yet at the last matched pose: it may have come since.
        let anchor = match self.anchor {
            Some((t, pose, reading)) => Some((pose, self.odometry.at(t).unwrap_or(reading))),
            None => self.odometry.at(t1).map(|reading| (p1, reading)),
        };
        let from_odometry = match (anchor, self.odometry.at(time_ns)) {
            (Some((pose, a)), Some(b)) if !same_pose(&a, &b) => Some(pose * (a.inverse() * b)),
            _ => None,
        };
        let predicted = from_odometry.unwrap_or_else(|| {
            // The velocity is measured over at least as long as it is
            // extrapolated, and never extrapolated past the motion it was
            // measured from: a log written in bursts (intel after each gap)
            // stamps scans 1 ms apart, and their pose difference over 1 ms,
            // extrapolated over the next gap, put scans metres away.
            let horizon = time_ns - t1;
            let baseline = self
                .poses
                .iter()
                .rev()
                .find(|&&(t, _)| t1 - t >= horizon)
                .or(self.poses.front());
            let delta = match baseline {
                Some(&(t0, p0)) if t0 < t1 => {
                    let (dx, dy, dt) = xyt(&(p0.inverse() * p1));
                    let s = (horizon as f64 / (t1 - t0) as f64).min(1.0);
                    rigid(dx * s, dy * s, dt * s)
                }
                _ => Rigid2::identity(),
            };
            p1 * delta
        });
        match self.gyro_yaw(t1, time_ns) {
            // The gyro's rotation since the last matched pose.
            Some(yaw) => {
                let (x, y, _) = xyt(&predicted);
                rigid(x, y, p1.rotation.angle() + yaw)
            }
            None => predicted,
        }
    }

    fn odometry_between(&self, from_ns: i64, to_ns: i64) -> Option<Rigid2> {
        let a = self.odometry.at(from_ns)?;
        let b = self.odometry.at(to_ns)?;
        Some(a.inverse() * b)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sensor::Vector3;

    #[test]
    fn odometry_carries_the_prediction_across_a_gap() {
        let mut e = Extrapolator::new();
        e.add_pose(0, &rigid(10.0, 0.0, std::f64::consts::FRAC_PI_2));
        // Odometry frame differs from the local frame; only increments matter.
        for i in 0..=30 {
            let t = i64::from(i) * 100_000_000;
            e.add_odometry_pose(
                t,
                Pose2 {
                    x: 5.0 + 0.1 * f64::from(i),
                    y: -3.0,
                    theta: 0.0,
                },
            );
        }
        // 3 s later the robot drove 3 m forward, i.e. +y in the local frame.
        let (x, y, t) = xyt(&e.predict(3_000_000_000));
        assert!(
            (x - 10.0).abs() < 1e-9
                && (y - 3.0).abs() < 1e-9
                && (t - std::f64::consts::FRAC_PI_2).abs() < 1e-9
        );
    }

    #[test]
    fn scans_logged_in_a_burst_are_not_extrapolated_from() {
        // 1 m/s, then a scan 1 ms after the last one (intel writes its
        // buffered data in bursts after a gap); the next scan comes 0.3 s on.
        let mut e = Extrapolator::new();
        e.add_pose(0, &rigid(0.0, 0.0, 0.0));
        e.add_pose(1_000_000_000, &rigid(1.0, 0.0, 0.0));
        e.add_pose(1_001_000_000, &rigid(1.05, 0.0, 0.05));
        let (x, y, t) = xyt(&e.predict(1_301_000_000));
        // Extrapolating the last 1 ms would put it 15 m and 15 rad on.
        assert!(
            (1.2..1.5).contains(&x) && y.abs() < 0.1 && t.abs() < 0.1,
            "{x} {y} {t}"
        );
    }

    #[test]
    fn constant_velocity_without_odometry_and_gyro_rotation() {
        let mut e = Extrapolator::new();
        e.add_pose(0, &rigid(0.0, 0.0, 0.0));
        e.add_pose(1_000_000_000, &rigid(1.0, 0.0, 0.1));
        let (x, _, t) = xyt(&e.predict(2_000_000_000));
        assert!(x > 1.9 && (t - 0.2).abs() < 1e-9);
        for i in 0..30 {
            let imu = Imu {
                angular_velocity: Vector3 {
                    x: 0.0,
                    y: 0.0,
                    z: -0.5,
                },
                ..Default::default()
            };
            e.add_imu(900_000_000 + i64::from(i) * 50_000_000, &imu);
        }
        let (_, _, t) = xyt(&e.predict(2_000_000_000));
        assert!((t - (0.1 - 0.5)).abs() < 1e-9, "{t}");
    }

    #[test]
    fn a_frozen_odometry_that_catches_up_is_not_counted_twice() {
        let mut e = Extrapolator::new();
        let odom = |theta: f64| Pose2 {
            x: 0.0,
            y: 0.0,
            theta,
        };
        let ms = |m: i64| m * 1_000_000;
        // Turning in place at 1 rad/s; the odometry reports 0.2 rad at
        // 0.2 s, then the same pose for 1 s while the scan matcher follows
        // the turn, then catches up at 1.4 s.
        e.add_odometry_pose(0, odom(0.0));
        e.add_pose(0, &rigid(0.0, 0.0, 0.0));
        e.add_odometry_pose(ms(200), odom(0.2));
        e.add_pose(ms(200), &rigid(0.0, 0.0, 0.2));
        for t in [400, 600, 800, 1000, 1200] {
            e.add_odometry_pose(ms(t), odom(0.2));
            // Standing odometry: the matched poses' velocity predicts.
            let (_, _, theta) = xyt(&e.predict(ms(t)));
            assert!((theta - t as f64 * 1e-3).abs() < 1e-9, "{t}: {theta}");
            e.add_pose(ms(t), &rigid(0.0, 0.0, t as f64 * 1e-3));
        }
        e.add_odometry_pose(ms(1400), odom(1.4));
        let (_, _, theta) = xyt(&e.predict(ms(1400)));
        // Composed onto the last matched pose, the catch-up would give 2.4.
        assert!((theta - 1.4).abs() < 1e-9, "{theta}");
    }
}
