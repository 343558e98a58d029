//! The SLAM pipeline that ties the components together.
//!
//! - [`config`] — one typed struct per component, Cartographer's defaults,
//!   overridable from TOML;
//! - [`local`] — local SLAM: filters, motion prediction, scan matching,
//!   motion filter, submap insertion;
//! - [`latency`] — how late the scans are stamped, from the matched and
//!   odometry headings;
//! - [`events`] — what the pipeline reports, the one seam to the server;
//! - [`pipeline`] — messages in, events out, a result at the end.

pub mod config;
pub mod events;
pub mod latency;
pub mod local;
pub mod pipeline;

pub use config::{Mode, MotionModelKind, PointFilterKind, SlamConfig};
pub use events::{Event, EventSink};
pub use pipeline::{OdometryUsed, RunResult, Slam, SlamError, run_log, run_log_with_snapshots};
