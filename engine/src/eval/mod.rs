//! Evaluation: the relation metric of the Freiburg benchmark (what
//! Cartographer's paper reports), ATE / RPE against a reference
//! trajectory after SE(2) alignment, and, without any reference, how
//! self-consistent the map a trajectory makes of its scans is and how
//! straight its headings are by a building's walls.

pub mod consistency;
pub mod gps;
pub mod relations;
pub mod trajectory;
pub mod walls;

pub use relations::{RelationErrors, relation_errors};
pub use trajectory::{Trajectory, ate_rpe, read_tum, write_tum};
