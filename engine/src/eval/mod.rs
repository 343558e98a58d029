//! Evaluation: the relation metric of the Freiburg benchmark (what
//! Cartographer's paper reports) and ATE / RPE against a reference
//! trajectory after SE(2) alignment.

pub mod gps;
pub mod relations;
pub mod trajectory;

pub use relations::{RelationErrors, relation_errors};
pub use trajectory::{Trajectory, ate_rpe, read_tum, write_tum};
