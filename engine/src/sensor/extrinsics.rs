//! Where each sensor sits on the robot: the tracking frame's pose of each
//! sensor frame, from a log's static transforms.

use std::collections::HashMap;

use super::Transform;
use crate::geometry::{Rigid2, rigid};

/// Sensor frame → its pose in the tracking frame (planar part).
#[derive(Debug, Clone, Default)]
pub struct Extrinsics(HashMap<String, Rigid2>);

impl Extrinsics {
    /// Takes in static transforms; a frame seen again is replaced.
    pub fn add(&mut self, transforms: &[Transform]) {
        for t in transforms {
            let pose = rigid(t.translation.x, t.translation.y, t.rotation.yaw());
            self.0.insert(t.child_frame_id.clone(), pose);
        }
    }

    /// The pose of `frame_id`; the identity for a frame no transform names.
    pub fn of(&self, frame_id: &str) -> Rigid2 {
        self.0
            .get(frame_id)
            .copied()
            .unwrap_or_else(Rigid2::identity)
    }
}
