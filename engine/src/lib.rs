//! Mapwright's engine: everything that turns a robot log into a map.
//!
//! The crate does no I/O of its own beyond reading what callers pass in:
//!
//! - [`sensor`] — the sensor message types every other module speaks
//!   (range scans, IMU, wheel odometry, static transforms);
//! - [`logs`] — streaming readers for ROS 2 MCAP, ROS 1 bags and CARMEN logs,
//!   stream selection and time ordering, and an MCAP writer for `convert`;
//! - [`grid`], [`matching`], [`graph`], [`slam`] — Cartographer-style local
//!   and global SLAM;
//! - [`fusion`] — motion models: Cartographer's extrapolator and the
//!   (adaptive) unscented Kalman filter of IMU and wheel odometry;
//! - [`sim`] — the fusion simulator; [`eval`] — relation, ATE and RPE metrics;
//! - [`parallel`] — an order-preserving parallel map, so threads never change
//!   a result.
//!
//! Data flows one way: log bytes → [`logs::open`] → time-ordered
//! [`logs::Message`]s → the SLAM pipeline.

pub mod eval;
pub mod fusion;
pub mod geometry;
pub mod graph;
pub mod grid;
pub mod logs;
pub mod matching;
pub mod parallel;
pub mod sensor;
pub mod sim;
pub mod slam;
