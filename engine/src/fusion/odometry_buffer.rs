//! A short history of odometry poses, interpolated at any time inside it and
//! extrapolated a little beyond it.

use std::collections::VecDeque;

use crate::geometry::{Rigid2, interpolate, rigid, xyt};
use crate::sensor::Pose2;

/// Odometry poses by time, oldest first.
#[derive(Debug, Clone, Default)]
pub struct OdometryBuffer {
    samples: VecDeque<(i64, Rigid2)>,
}

/// How far past the newest sample the buffer extrapolates, ns.
const MAX_EXTRAPOLATION_NS: i64 = 500_000_000;

impl OdometryBuffer {
    /// Adds a sample; samples older than the newest are ignored.
    pub fn push(&mut self, time_ns: i64, pose: Rigid2) {
        if self.samples.back().is_some_and(|&(t, _)| time_ns <= t) {
            return;
        }
        self.samples.push_back((time_ns, pose));
    }

    /// Adds an odometry reading; one with a non-finite value is ignored.
    pub fn push_reading(&mut self, time_ns: i64, reading: Pose2) {
        if reading.is_finite() {
            self.push(time_ns, reading.into());
        }
    }

    /// Drops samples older than `time_ns`, keeping one before it.
    pub fn trim_before(&mut self, time_ns: i64) {
        while self.samples.len() > 2 && self.samples[1].0 <= time_ns {
            self.samples.pop_front();
        }
    }

    /// Whether there is any sample.
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// The odometry pose at `time_ns`: interpolated inside the buffer,
    /// extrapolated at the last velocity up to 0.5 s beyond it.
    pub fn at(&self, time_ns: i64) -> Option<Rigid2> {
        let first = self.samples.front()?;
        if time_ns < first.0 {
            return None;
        }
        let i = self.samples.partition_point(|&(t, _)| t <= time_ns);
        if i < self.samples.len() {
            let (t0, p0) = self.samples[i - 1];
            let (t1, p1) = self.samples[i];
            let s = (time_ns - t0) as f64 / (t1 - t0) as f64;
            return Some(interpolate(&p0, &p1, s));
        }
        let (t1, p1) = *self.samples.back()?;
        if time_ns - t1 > MAX_EXTRAPOLATION_NS || self.samples.len() < 2 {
            // Too far past the data to trust a velocity: hold the last pose.
            return Some(p1);
        }
        let (t0, p0) = self.samples[self.samples.len() - 2];
        // Constant velocity in the robot frame over the last interval.
        let delta = p0.inverse() * p1;
        let (dx, dy, dt) = xyt(&delta);
        let s = (time_ns - t1) as f64 / (t1 - t0).max(1) as f64;
        Some(p1 * rigid(dx * s, dy * s, dt * s))
    }
}

/// Whether two odometry poses are the same reading (up to the rounding of a
/// yaw through a quaternion and back): odometry that has not changed.
pub(crate) fn same_pose(a: &Rigid2, b: &Rigid2) -> bool {
    let (dx, dy, dtheta) = xyt(&(a.inverse() * b));
    dx.abs().max(dy.abs()).max(dtheta.abs()) < 1e-9
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_pose_tolerates_a_quaternion_round_trip_only() {
        let a = rigid(1.0, 2.0, 0.3);
        let q = crate::sensor::Quaternion::from_yaw(0.3);
        assert!(same_pose(&a, &rigid(1.0, 2.0, q.yaw())));
        assert!(!same_pose(&a, &rigid(1.0, 2.0, 0.3 + 1e-6)));
        assert!(!same_pose(&a, &rigid(1.0 + 1e-6, 2.0, 0.3)));
    }

    #[test]
    fn interpolates_and_extrapolates() {
        let mut b = OdometryBuffer::default();
        b.push(0, rigid(0.0, 0.0, 0.0));
        b.push(1_000_000_000, rigid(1.0, 0.0, 0.2));
        b.push(500, rigid(9.0, 9.0, 9.0)); // older: ignored
        let (x, _, t) = xyt(&b.at(500_000_000).unwrap());
        assert!((x - 0.5).abs() < 1e-9 && (t - 0.1).abs() < 1e-9);
        let (x, _, t) = xyt(&b.at(1_250_000_000).unwrap());
        assert!(x > 1.2 && x < 1.3 && (t - 0.25).abs() < 1e-9);
        assert!(b.at(-1).is_none());
    }
}
