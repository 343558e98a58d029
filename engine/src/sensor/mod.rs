//! What sensors deliver, and the first processing of range data.
//!
//! - `messages` — scan, IMU, odometry and transform messages as the log
//!   readers produce them;
//! - [`range_data`] — a scan turned into points (returns) and no-return rays
//!   (misses) in some frame;
//! - [`filters`] — the range filter, the voxel filter and Cartographer's
//!   adaptive voxel filter.

pub mod filters;
mod messages;
pub mod range_data;

pub use messages::*;
pub use range_data::RangeData;
