//! Global SLAM: the pose graph of trajectory nodes and submaps, loop-closure
//! constraint search and sparse pose adjustment, on a background worker.

pub mod constraints;
pub mod g2o;
pub mod optimizer;
pub mod pose_graph;
pub mod worker;
