//! Where each sensor sits on the robot: the tracking frame's pose of each
//! sensor frame, from a log's static transforms. A chain of them
//! (`base_footprint` → `base_link` → `laser`) is composed, in 3D, up to the
//! robot's frame, or to the top of the chain where that is not known; a
//! laser mounted upside down (its z axis pointing down) sees the plane
//! mirrored, which its [`Mounting`] says.

use std::collections::HashMap;

use nalgebra::{
    Isometry3, Quaternion as NaQuaternion, Translation3, UnitQuaternion, Vector3 as NaVector3,
};

use super::Transform;
use crate::geometry::{Rigid2, rigid};

/// A sensor's place on the robot, in the plane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mounting {
    /// The sensor's pose in the robot's frame: its origin and the heading
    /// of its x axis, projected on the plane.
    pub pose: Rigid2,
    /// Mounted upside down: its angles turn clockwise seen from above, so
    /// a beam at angle `a` points at `heading − a`.
    pub upside_down: bool,
}

impl Mounting {
    /// A sensor mounted upright at `pose`.
    pub fn upright(pose: Rigid2) -> Self {
        Self {
            pose,
            upside_down: false,
        }
    }

    /// Where a reading at `angle` and `range` in the sensor's plane lies
    /// in the robot's frame, placed at `place` (the pose, or the pose where
    /// a de-skewed beam was taken).
    pub fn point(&self, place: &Rigid2, angle: f64, range: f64) -> nalgebra::Point2<f64> {
        let (s, c) = angle.sin_cos();
        let s = if self.upside_down { -s } else { s };
        place * nalgebra::Point2::new(c * range, s * range)
    }
}

/// Longest chain of static transforms composed (a cycle stops there too).
const MAX_CHAIN: usize = 32;

/// Sensor frame → its parent frame and its pose there.
#[derive(Debug, Clone, Default)]
pub struct Extrinsics(HashMap<String, (String, Isometry3<f64>)>);

impl Extrinsics {
    /// Takes in static transforms; a frame seen again is replaced.
    pub fn add(&mut self, transforms: &[Transform]) {
        for t in transforms {
            let (v, q) = (t.translation, t.rotation);
            // A mounting off at infinity is none: the frame keeps its last.
            if ![v.x, v.y, v.z].iter().all(|c| c.is_finite()) {
                continue;
            }
            let rotation = UnitQuaternion::from_quaternion(NaQuaternion::new(q.w, q.x, q.y, q.z));
            // A zero quaternion normalises to NaN: such a mounting is none.
            let rotation = if rotation.coords.iter().all(|c| c.is_finite()) {
                rotation
            } else {
                UnitQuaternion::identity()
            };
            let pose = Isometry3::from_parts(Translation3::new(v.x, v.y, v.z), rotation);
            self.0
                .insert(t.child_frame_id.clone(), (t.frame_id.clone(), pose));
        }
    }

    /// The mounting of `frame_id` at the top of its chain of static
    /// transforms; upright at the origin for a frame no transform names.
    pub fn of(&self, frame_id: &str) -> Mounting {
        self.of_in(frame_id, None)
    }

    /// The mounting of `frame_id` in `base` (the robot's frame, as the
    /// odometry names it), composed up the chain until `base` or the top.
    ///
    /// ```
    /// # use mapwright_engine::sensor::{Extrinsics, Transform, Quaternion, Vector3};
    /// let link = |parent: &str, child: &str, x: f64, roll: f64| Transform {
    ///     time_ns: 0,
    ///     frame_id: parent.into(),
    ///     child_frame_id: child.into(),
    ///     translation: Vector3 { x, y: 0.0, z: 0.2 },
    ///     rotation: Quaternion { x: (roll / 2.0).sin(), y: 0.0, z: 0.0, w: (roll / 2.0).cos() },
    /// };
    /// let mut e = Extrinsics::default();
    /// e.add(&[link("base_footprint", "base_link", 0.5, 0.0), link("base_link", "laser", 0.25, 0.0)]);
    /// assert_eq!(e.of("laser").pose.translation.x, 0.75);
    /// assert_eq!(e.of_in("laser", Some("base_link")).pose.translation.x, 0.25);
    /// // Hung upside down under the base.
    /// e.add(&[link("base_link", "laser", 0.25, std::f64::consts::PI)]);
    /// assert!(e.of("laser").upside_down);
    /// ```
    pub fn of_in(&self, frame_id: &str, base: Option<&str>) -> Mounting {
        let mut pose = Isometry3::identity();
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
        let x_axis = pose.rotation * NaVector3::x();
        let z_axis = pose.rotation * NaVector3::z();
        let t = pose.translation.vector;
        Mounting {
            pose: rigid(t.x, t.y, x_axis.y.atan2(x_axis.x)),
            upside_down: z_axis.z < 0.0,
        }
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
        let got = e.of("laser").pose;
        assert!((got.translation.vector - expected.translation.vector).norm() < 1e-12);
        assert!((got.rotation.angle() - expected.rotation.angle()).abs() < 1e-12);
        // Up to the robot's frame only; a frame no transform names is where
        // the robot is.
        let in_link = e.of_in("laser", Some("base_link")).pose;
        assert!((in_link.translation.x - b.0).abs() < 1e-12);
        assert_eq!(e.of("imu"), Mounting::upright(Rigid2::identity()));
        assert_eq!(
            e.of_in("base_link", Some("base_link")),
            Mounting::upright(Rigid2::identity())
        );
    }

    #[test]
    fn a_cycle_of_static_transforms_ends() {
        let mut e = Extrinsics::default();
        e.add(&[link("a", "b", 1.0, 0.0, 0.0), link("b", "a", 1.0, 0.0, 0.0)]);
        assert!((e.of("a").pose.translation.x - MAX_CHAIN as f64).abs() < 1e-9);
    }

    #[test]
    fn a_reading_lies_where_the_3d_mounting_puts_it_upright_or_upside_down() {
        for (roll, yaw) in [
            (0.0, 0.4),
            (std::f64::consts::PI, 0.4),
            (std::f64::consts::PI, -2.0),
        ] {
            let (x, y) = (0.3, -0.2);
            let q = UnitQuaternion::from_euler_angles(roll, 0.0, yaw);
            let mut e = Extrinsics::default();
            e.add(&[Transform {
                time_ns: 0,
                frame_id: "base_link".into(),
                child_frame_id: "laser".into(),
                translation: Vector3 { x, y, z: 0.1 },
                rotation: Quaternion {
                    x: q.i,
                    y: q.j,
                    z: q.k,
                    w: q.w,
                },
            }]);
            let m = e.of("laser");
            assert_eq!(m.upside_down, roll != 0.0);
            for (angle, range) in [(0.0, 2.0), (0.7, 1.5), (-1.2, 3.0)] {
                let beam =
                    q * NaVector3::new(range * f64::cos(angle), range * f64::sin(angle), 0.0);
                let p = m.point(&m.pose, angle, range);
                assert!(
                    (p.x - (x + beam.x)).abs() < 1e-12 && (p.y - (y + beam.y)).abs() < 1e-12,
                    "roll {roll}, yaw {yaw}, angle {angle}: {p:?} against {beam:?}"
                );
            }
        }
    }
}
