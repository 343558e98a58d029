//! Wheel odometry read off `/tf`: the `odom` → robot transforms a ROS
//! robot broadcasts, for logs that recorded no odometry topic (what
//! slam_toolbox maps from): used until an odometry topic speaks, never
//! beside one. The robot's frame is the one named, or the first child of
//! the odometry frame seen.

use super::{Pose2, Transform};

/// Which transforms of `/tf` are odometry.
#[derive(Debug, Clone)]
pub struct TfOdometry {
    odom_frame: String,
    base_frame: Option<String>,
    /// An odometry topic has spoken: it is the odometry from then on.
    topic_spoke: bool,
    /// Poses taken so far.
    pub used: u64,
}

impl TfOdometry {
    /// Odometry from `odom_frame` to `base_frame` (`None`: the first child
    /// of `odom_frame` seen).
    pub fn new(odom_frame: &str, base_frame: Option<&str>) -> Self {
        Self {
            odom_frame: odom_frame.into(),
            base_frame: base_frame.map(str::to_string),
            topic_spoke: false,
            used: 0,
        }
    }

    /// An odometry-topic message arrived: `/tf` is no longer read for
    /// odometry.
    pub fn odometry_topic_spoke(&mut self) {
        self.topic_spoke = true;
    }

    /// The odometry frame.
    pub fn odom_frame(&self) -> &str {
        &self.odom_frame
    }

    /// The robot's frame, once known.
    pub fn base_frame(&self) -> Option<&str> {
        self.base_frame.as_deref()
    }

    /// The odometry poses among a `/tf` message's transforms, with their
    /// stamps (`message_ns` for a transform stamped 0); none once an
    /// odometry topic has spoken.
    pub fn poses(&mut self, transforms: &[Transform], message_ns: i64) -> Vec<(i64, Pose2)> {
        let mut out = Vec::new();
        if self.topic_spoke {
            return out;
        }
        for t in transforms {
            if t.frame_id != self.odom_frame {
                continue;
            }
            let base = self
                .base_frame
                .get_or_insert_with(|| t.child_frame_id.clone());
            if t.child_frame_id != *base {
                continue;
            }
            let time_ns = if t.time_ns == 0 {
                message_ns
            } else {
                t.time_ns
            };
            out.push((
                time_ns,
                Pose2 {
                    x: t.translation.x,
                    y: t.translation.y,
                    theta: t.rotation.yaw(),
                },
            ));
        }
        self.used += out.len() as u64;
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sensor::{Quaternion, Vector3};

    fn tf(parent: &str, child: &str, time_ns: i64, x: f64) -> Transform {
        Transform {
            time_ns,
            frame_id: parent.into(),
            child_frame_id: child.into(),
            translation: Vector3 { x, y: 2.0, z: 0.0 },
            rotation: Quaternion {
                x: 0.0,
                y: 0.0,
                z: 0.5f64.sin(),
                w: 0.5f64.cos(),
            },
        }
    }

    #[test]
    fn the_first_child_of_odom_is_the_robot_unless_one_is_named() {
        let mut odom = TfOdometry::new("odom", None);
        let first = [
            tf("base_link", "wheel", 5, 9.0),
            tf("odom", "base_footprint", 0, 1.0),
            tf("odom", "other", 7, 3.0),
        ];
        let poses = odom.poses(&first, 42);
        assert_eq!(poses.len(), 1);
        let (t, p) = poses[0];
        // Stamped 0: the message's time.
        assert_eq!(t, 42);
        assert!((p.x - 1.0).abs() < 1e-12 && (p.y - 2.0).abs() < 1e-12);
        assert!((p.theta - 1.0).abs() < 1e-12);
        assert_eq!(odom.base_frame(), Some("base_footprint"));
        assert_eq!(odom.poses(&[tf("odom", "other", 8, 0.0)], 50), []);
        assert_eq!(odom.used, 1);

        let mut named = TfOdometry::new("odom", Some("other"));
        let poses = named.poses(&first, 42);
        assert_eq!(poses.iter().map(|p| p.0).collect::<Vec<_>>(), [7]);
        // Beside an odometry topic, /tf is not odometry.
        named.odometry_topic_spoke();
        assert_eq!(named.poses(&first, 43), []);
    }
}
