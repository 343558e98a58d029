//! Runs a [`Fuser`] over a whole log: IMU and wheel odometry only, no laser
//! (`mapwright fuse`). GNSS fixes, when the log has them, are collected as a
//! reference track.

use super::fuser::{FilterKind, Fuser};
use super::ukf::{UkfConfig, UpdateDiagnostics};
use crate::eval::Trajectory;
use crate::geometry::Rigid2;
use crate::logs::select::{PassedOver, SelectOptions, Selection};
use crate::logs::{LogError, LogReader, MessageData};
use crate::sensor::{NavSatFix, Pose2, TfOdometry};

/// What a replay produced.
#[derive(Debug, Clone, Default)]
pub struct Replay {
    /// The estimate at every odometry message.
    pub trajectory: Trajectory,
    /// The wheel odometry's own poses, as the log has them.
    pub raw_odometry: Trajectory,
    /// GNSS fixes of the log.
    pub fixes: Vec<(i64, NavSatFix)>,
    /// IMU messages used.
    pub imu_messages: u64,
    /// The AUKF's fit of the wheel odometry's lag behind the gyro, s.
    pub odometry_lag_s: Option<f64>,
    /// Gyro readings the AUKF's spike screen replaced.
    pub gyro_spikes: u64,
    /// Streams left out for another of their kind (warnings to give).
    pub passed_over: Vec<PassedOver>,
}

/// Fuses the IMU and odometry of `reader` with one estimator; `on_update`
/// sees every filter update with its time.
pub fn replay(
    reader: Box<dyn LogReader + '_>,
    options: SelectOptions,
    kind: FilterKind,
    config: &UkfConfig,
    mut on_update: impl FnMut(i64, &UpdateDiagnostics),
) -> Result<Replay, LogError> {
    let mut tf_odometry = options
        .tf_odometry
        .then(|| TfOdometry::new(&options.odom_frame, options.base_frame.as_deref()));
    let mut selection = Selection::new(reader, options);
    let mut fuser = Fuser::new(kind, config);
    let mut out = Replay::default();
    while let Some(msg) = selection.next_message()? {
        out.passed_over.extend(selection.take_passed_over());
        let t = msg.time_ns;
        match &msg.data {
            MessageData::Imu(imu) => {
                fuser.add_imu(t, imu);
                out.imu_messages += 1;
            }
            MessageData::Odometry(odom) => {
                if let Some(tf) = &mut tf_odometry {
                    tf.odometry_topic_spoke();
                }
                if let Some(d) = fuser.add_odometry(t, odom) {
                    on_update(t, &d);
                }
                out.raw_odometry.push((t, Rigid2::from(odom.pose2())));
                out.trajectory.push((t, Rigid2::from(fuser.pose())));
            }
            MessageData::Scan(scan) => {
                // CARMEN logs carry odometry on the scan lines.
                if let Some(p) = scan.odom_pose {
                    odometry_pose(&mut fuser, &mut out, &mut on_update, t, p);
                }
            }
            MessageData::NavSatFix(fix) => out.fixes.push((t, fix.clone())),
            // Odometry from /tf where the log has no odometry topic, as in SLAM.
            MessageData::Transforms {
                is_static: false,
                transforms,
            } => {
                for (t, p) in tf_odometry
                    .iter_mut()
                    .flat_map(|tf| tf.poses(transforms, t))
                {
                    odometry_pose(&mut fuser, &mut out, &mut on_update, t, p);
                }
            }
            MessageData::Transforms { .. } | MessageData::Other(_) => {}
        }
    }
    out.passed_over.extend(selection.take_passed_over());
    out.odometry_lag_s = fuser.filter().and_then(|f| f.odometry_lag_s());
    out.gyro_spikes = fuser.gyro_spikes();
    Ok(out)
}

/// Fuses an odometry pose (from a scan line or `/tf`) and records it.
fn odometry_pose(
    fuser: &mut Fuser,
    out: &mut Replay,
    on_update: &mut impl FnMut(i64, &UpdateDiagnostics),
    t: i64,
    p: Pose2,
) {
    if let Some(d) = fuser.add_odometry_pose(t, p) {
        on_update(t, &d);
    }
    out.raw_odometry.push((t, Rigid2::from(p)));
    out.trajectory.push((t, Rigid2::from(fuser.pose())));
}
