//! Where each sensor sits on the robot: the tracking frame's pose of each
//! sensor frame, from a log's static transforms. A chain of them
//! (`base_footprint` → `base_link` → `laser`) is composed up to the robot's
//! frame, or to the top of the chain where that is not known.

use std::collections::HashMap;

use super::Transform;
use crate::geometry::{Rigid2, rigid};

/// Longest chain of static transforms composed (a cycle stops there too).
const MAX_CHAIN: usize = 32;

/// Sensor frame → its parent frame and its pose there (planar part).
#[derive(Debug, Clone, Default)]
pub struct Extrinsics(HashMap<String, (String, Rigid2)>);

impl Extrinsics {
    /// Takes in static transforms; a frame seen again is replaced.
    pub fn add(&mut self, transforms: &[Transform]) {
        for t in transforms {
            let pose = rigid(t.translation.x, t.translation.y, t.rotation.yaw());
            self.0
                .insert(t.child_frame_id.clone(), (t.frame_id.clone(), pose));
        }
    }

    /// The pose of `frame_id` at the top of its chain of static transforms;
    /// the identity for a frame no transform names.
    pub fn of(&self, frame_id: &str) -> Rigid2 {
        self.of_in(frame_id, None)
    }

    /// The pose of `frame_id` in `base` (the robot's frame, as the
    /// odometry names it), composed up the chain until `base` or the top.
    ///
    /// ```
    /// # use mapwright_engine::sensor::{Extrinsics, Transform, Quaternion, Vector3};
    /// let link = |parent: &str, child: &str, x: f64| Transform {
    ///     time_ns: 0,
    ///     frame_id: parent.into(),
    ///     child_frame_id: child.into(),
    ///     translation: Vector3 { x, y: 0.0, z: 0.0 },
    ///     rotation: Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.0 },
    /// };
    /// let mut e = Extrinsics::default();
    /// e.add(&[link("base_footprint", "base_link", 0.5), link("base_link", "laser", 0.25)]);
    /// assert_eq!(e.of("laser").translation.x, 0.75);
    /// assert_eq!(e.of_in("laser", Some("base_link")).translation.x, 0.25);
    /// ```
    pub fn of_in(&self, frame_id: &str, base: Option<&str>) -> Rigid2 {
        let mut pose = Rigid2::identity();
        let mut frame = frame_id;
        for _ in 0..MAX_CHAIN {
            if base == Some(frame) {
                break;
            }
            let Some((parent, in_parent)) = self.0.get(frame) else {
                break;
            };
            pose = in_parent * pose;
            frame = parent;
        }
        pose
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sensor::{Quaternion, Vector3};

    fn link(parent: &str, child: &str, x: f64, y: f64, yaw: f64) -> Transform {
        let h = 0.5 * yaw;
        Transform {
            time_ns: 0,
            frame_id: parent.into(),
            child_frame_id: child.into(),
            translation: Vector3 { x, y, z: 0.3 },
            rotation: Quaternion {
                x: 0.0,
                y: 0.0,
                z: h.sin(),
                w: h.cos(),
            },
        }
    }

    #[test]
    fn a_chain_composes_as_its_rigid_transforms() {
        let mut e = Extrinsics::default();
        let (a, b) = ((1.0, 0.5, 0.3), (0.2, -0.1, -1.1));
        e.add(&[
            link("base_link", "laser", b.0, b.1, b.2),
            link("base_footprint", "base_link", a.0, a.1, a.2),
        ]);
        let expected = rigid(a.0, a.1, a.2) * rigid(b.0, b.1, b.2);
        let got = e.of("laser");
        assert!((got.translation.vector - expected.translation.vector).norm() < 1e-12);
        assert!((got.rotation.angle() - expected.rotation.angle()).abs() < 1e-12);
        // Up to the robot's frame only; a frame no transform names is where
        // the robot is.
        let in_link = e.of_in("laser", Some("base_link"));
        assert!((in_link.translation.x - b.0).abs() < 1e-12);
        assert_eq!(e.of("imu"), Rigid2::identity());
        assert_eq!(e.of_in("base_link", Some("base_link")), Rigid2::identity());
    }

    #[test]
    fn a_cycle_of_static_transforms_ends() {
        let mut e = Extrinsics::default();
        e.add(&[link("a", "b", 1.0, 0.0, 0.0), link("b", "a", 1.0, 0.0, 0.0)]);
        assert!((e.of("a").translation.x - MAX_CHAIN as f64).abs() < 1e-9);
    }
}
