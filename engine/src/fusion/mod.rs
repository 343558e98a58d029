//! Motion models: what predicts the pose of the next scan.
//!
//! [`MotionModel`] is the one interface the SLAM pipeline uses; the
//! baseline's [`extrapolator::Extrapolator`] is Cartographer's pose
//! extrapolator, using wheel odometry and the gyro when the log has them.
//! [`ukf`] is the (adaptive) unscented Kalman filter of the paper, built on
//! [`unscented`]; [`fuser::Fuser`] feeds it (or plain dead reckoning) from
//! time-stamped messages, screening the AUKF's gyro for isolated spikes
//! (`despike`), and [`replay`] runs it over a whole log.

mod despike;
pub mod extrapolator;
pub mod filter_motion;
pub mod fuser;
mod odometry_buffer;
pub mod replay;
mod rewind;
pub mod slip;
pub mod ukf;
pub mod unscented;

pub use odometry_buffer::OdometryBuffer;

use nalgebra::Matrix3;

use crate::geometry::Rigid2;
use crate::sensor::{Imu, Odometry, Pose2};

/// Predicts scan poses from IMU, odometry and matched poses.
pub trait MotionModel: Send {
    /// Feeds an IMU sample.
    fn add_imu(&mut self, time_ns: i64, imu: &Imu);
    /// Feeds a wheel-odometry sample.
    fn add_odometry(&mut self, time_ns: i64, odom: &Odometry);
    /// Feeds an odometry pose carried by a scan (CARMEN logs).
    fn add_odometry_pose(&mut self, time_ns: i64, pose: Pose2);
    /// Feeds back a matched pose in the local frame.
    fn add_pose(&mut self, time_ns: i64, pose: &Rigid2);
    /// The predicted pose in the local frame at `time_ns`.
    fn predict(&mut self, time_ns: i64) -> Rigid2;
    /// The relative motion between two times from odometry, if it covers them.
    fn odometry_between(&self, from_ns: i64, to_ns: i64) -> Option<Rigid2>;
    /// Covariance of the relative motion between two matched poses (x, y, θ
    /// in the frame of the first), if the model estimates one (the UKFs do;
    /// the baseline not).
    fn motion_covariance(&self, _from_ns: i64, _to_ns: i64) -> Option<Matrix3<f64>> {
        None
    }
    /// Filter updates since the last call, for diagnostics.
    fn take_diagnostics(&mut self) -> Vec<(i64, ukf::UpdateDiagnostics)> {
        Vec::new()
    }
}
