//! The `ukf` and `aukf` motion models for SLAM: the filter of [`super::ukf`]
//! fed with the IMU, the wheel odometry and every matched pose, predicting
//! the next scan's pose and reporting how uncertain the motion between two
//! scans was.
//!
//! With matched-pose feedback off, the filter sees only the IMU and the
//! odometry — a fused odometry, as the paper feeds Cartographer — and the
//! prediction composes its increment since the last scan onto the last
//! matched pose, as the extrapolator does with raw odometry; the pose graph
//! then weighs the odometry with its fixed weights.
//!
//! The motion covariance between two times is the sum of the filter's
//! prediction growth, P⁻(t_k) − P⁺(t_{k−1}) in the frame of the earlier pose,
//! over the scans between them: what the IMU and odometry alone say about the
//! motion, before the scan match at t_k is fused.

use std::collections::VecDeque;

use nalgebra::{Matrix3, Rotation2};

use super::fuser::{FilterKind, Fuser};
use super::ukf::{UkfConfig, UpdateDiagnostics};
use super::{MotionModel, OdometryBuffer};
use crate::geometry::Rigid2;
use crate::sensor::{Imu, Odometry, Pose2};

/// History kept for motion covariances, ns.
const HISTORY_NS: i64 = 30_000_000_000;
/// Smallest variance of a reported motion covariance (m², rad²).
const MIN_VARIANCE: f64 = 1e-8;

/// A UKF or AUKF as the SLAM motion model.
#[derive(Debug)]
pub struct FilterMotion {
    fuser: Fuser,
    odometry: OdometryBuffer,
    /// Per matched pose: (time, the predicted motion from the previous
    /// matched pose, its covariance in the frame of the previous pose).
    growth: VecDeque<(i64, Rigid2, Matrix3<f64>)>,
    /// Pose covariance after the last matched-pose update.
    last_posterior: Option<Matrix3<f64>>,
    diagnostics: Vec<(i64, UpdateDiagnostics)>,
    initialised: bool,
    /// `None`: matched poses are fused. Otherwise the last matched pose
    /// and the fused odometry pose at its time.
    without_feedback: Option<Option<(Rigid2, Rigid2)>>,
    /// Fused odometry poses (no feedback only), for graph odometry.
    fused: OdometryBuffer,
}

impl FilterMotion {
    /// A motion model running `kind` (`ukf` or `aukf`) with `config`;
    /// `feedback`: whether matched poses are fused too.
    pub fn new(kind: FilterKind, config: &UkfConfig, feedback: bool) -> Self {
        Self {
            without_feedback: (!feedback).then_some(None),
            fused: OdometryBuffer::default(),
            fuser: Fuser::new(kind, config),
            odometry: OdometryBuffer::default(),
            growth: VecDeque::new(),
            last_posterior: None,
            diagnostics: Vec::new(),
            initialised: false,
        }
    }

    fn pose_covariance(&self) -> Option<Matrix3<f64>> {
        self.fuser
            .filter()
            .map(|f| f.covariance().fixed_view::<3, 3>(0, 0).into_owned())
    }

    fn record(&mut self, time_ns: i64, d: Option<UpdateDiagnostics>) {
        if let Some(d) = d {
            self.diagnostics.push((time_ns, d));
        }
    }
}

impl FilterMotion {
    fn steps(
        &self,
        from_ns: i64,
        to_ns: i64,
    ) -> impl Iterator<Item = &(i64, Rigid2, Matrix3<f64>)> {
        self.growth
            .iter()
            .filter(move |(t, _, _)| *t > from_ns && *t <= to_ns)
    }
}

impl MotionModel for FilterMotion {
    fn add_imu(&mut self, time_ns: i64, imu: &Imu) {
        self.fuser.add_imu(time_ns, imu);
    }

    fn add_odometry(&mut self, time_ns: i64, odom: &Odometry) {
        self.odometry.push_reading(time_ns, odom.pose2());
        let d = self.fuser.add_odometry(time_ns, odom);
        self.record(time_ns, d);
    }

    fn add_odometry_pose(&mut self, time_ns: i64, pose: Pose2) {
        self.odometry.push_reading(time_ns, pose);
        let d = self.fuser.add_odometry_pose(time_ns, pose);
        self.record(time_ns, d);
    }

    fn add_pose(&mut self, time_ns: i64, pose: &Rigid2) {
        if let Some(anchor) = &mut self.without_feedback {
            self.fuser.advance_to(time_ns);
            let fused: Rigid2 = self.fuser.pose().into();
            *anchor = Some((*pose, fused));
            self.fused.push(time_ns, fused);
            self.fused.trim_before(time_ns - HISTORY_NS);
            self.odometry.trim_before(time_ns - HISTORY_NS);
            return;
        }
        if !self.initialised {
            // The first scan defines the local frame.
            self.fuser.set_pose(time_ns, pose);
            self.initialised = true;
            self.last_posterior = self.pose_covariance();
            return;
        }
        let previous: Rigid2 = self.fuser.pose().into();
        let previous_heading = previous.rotation.angle();
        // The prior at this scan: the filter advanced to its time (which
        // the update would do first anyway).
        self.fuser.advance_to(time_ns);
        let predicted_motion = previous.inverse() * Rigid2::from(self.fuser.pose());
        let prior = self
            .fuser
            .filter()
            .map(|f| f.covariance().fixed_view::<3, 3>(0, 0).into_owned());
        let d = self.fuser.add_pose(time_ns, pose);
        if let (Some(before), Some(prior)) = (self.last_posterior, prior) {
            // Into the frame of the previous pose.
            let r = Rotation2::new(-previous_heading).into_inner();
            let mut g = prior - before;
            let xy = r * g.fixed_view::<2, 2>(0, 0) * r.transpose();
            let xt = r * g.fixed_view::<2, 1>(0, 2);
            g.fixed_view_mut::<2, 2>(0, 0).copy_from(&xy);
            g.fixed_view_mut::<2, 1>(0, 2).copy_from(&xt);
            g.fixed_view_mut::<1, 2>(2, 0).copy_from(&xt.transpose());
            self.growth.push_back((time_ns, predicted_motion, g));
        }
        self.last_posterior = self.pose_covariance();
        self.record(time_ns, d);
        while self
            .growth
            .front()
            .is_some_and(|&(t, _, _)| t < time_ns - HISTORY_NS)
        {
            self.growth.pop_front();
        }
        self.odometry.trim_before(time_ns - HISTORY_NS);
    }

    fn predict(&mut self, time_ns: i64) -> Rigid2 {
        match self.without_feedback {
            None => self.fuser.pose_at(time_ns).into(),
            Some(None) => Rigid2::identity(),
            Some(Some((matched, fused))) => {
                matched * fused.inverse() * Rigid2::from(self.fuser.pose_at(time_ns))
            }
        }
    }

    /// The filter's predicted motion (IMU + odometry, before each scan
    /// match) composed over the scans between the two times; the raw
    /// odometry where the filter has no record.
    fn odometry_between(&self, from_ns: i64, to_ns: i64) -> Option<Rigid2> {
        if self.without_feedback.is_some() {
            let a = self.fused.at(from_ns)?;
            let b = self.fused.at(to_ns)?;
            return Some(a.inverse() * b);
        }
        let steps: Vec<&(i64, Rigid2, Matrix3<f64>)> = self.steps(from_ns, to_ns).collect();
        if !steps.is_empty() {
            return Some(steps.iter().fold(Rigid2::identity(), |acc, s| acc * s.1));
        }
        let a = self.odometry.at(from_ns)?;
        let b = self.odometry.at(to_ns)?;
        Some(a.inverse() * b)
    }

    fn motion_covariance(&self, from_ns: i64, to_ns: i64) -> Option<Matrix3<f64>> {
        if self.without_feedback.is_some() {
            return None;
        }
        // Each step's covariance is in the frame of its start: rotate into
        // the frame of the first pose as the motions compose.
        let mut sum = Matrix3::zeros();
        let mut frame = Rigid2::identity();
        let mut any = false;
        for (_, motion, g) in self.steps(from_ns, to_ns) {
            let r = frame.rotation.to_rotation_matrix().into_inner();
            let mut rot = Matrix3::identity();
            rot.fixed_view_mut::<2, 2>(0, 0).copy_from(&r);
            sum += rot * g * rot.transpose();
            frame *= *motion;
            any = true;
        }
        if !any {
            return None;
        }
        // Rounding and the adaptive noise can leave the sum slightly
        // indefinite: clamp its eigenvalues.
        let sym = (sum + sum.transpose()) * 0.5;
        let mut eig = sym.symmetric_eigen();
        eig.eigenvalues.apply(|v| *v = v.max(MIN_VARIANCE));
        Some(eig.recompose())
    }

    fn take_diagnostics(&mut self) -> Vec<(i64, UpdateDiagnostics)> {
        std::mem::take(&mut self.diagnostics)
    }
}
