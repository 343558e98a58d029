//! What sensors deliver, and the first processing of range data.
//!
//! - `messages` — scan, IMU, odometry and transform messages as the log
//!   readers produce them;
//! - [`extrinsics`] — each sensor's mounting on the robot (its pose, and
//!   whether it hangs upside down), from static transforms;
//! - [`tf_odometry`] — wheel odometry from `/tf`, for logs with no
//!   odometry topic;
//! - [`range_data`] — a scan turned into points (returns) and no-return rays
//!   (misses) in some frame;
//! - [`filters`] — the range filter, the voxel filter and Cartographer's
//!   adaptive voxel filter.

pub mod extrinsics;
pub mod filters;
mod messages;
pub mod range_data;
pub mod tf_odometry;

pub use extrinsics::{Extrinsics, Mounting};
pub use messages::*;
pub use range_data::RangeData;
pub use tf_odometry::TfOdometry;
