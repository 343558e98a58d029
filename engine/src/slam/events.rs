//! What the pipeline reports while it runs: the one seam between the engine
//! and whoever watches it (the CLI's progress bar, the server's sessions).

use std::sync::Arc;

use nalgebra::Point2;

use crate::fusion::ukf::UpdateDiagnostics;
use crate::geometry::Rigid2;
use crate::graph::optimizer::OptimizeSummary;
use crate::grid::ProbabilityGrid;
use crate::slam::local::PointCounts;

/// A scan's matched points, tracking frame, shared with whoever keeps them.
pub type ScanPoints = Arc<Vec<Point2<f64>>>;

/// One thing that happened.
#[derive(Debug, Clone)]
pub enum Event {
    /// A scan was matched.
    Pose {
        /// Scan time.
        time_ns: i64,
        /// Matched pose in the local frame.
        local_pose: Rigid2,
        /// The node it became, if the motion filter let it through.
        node: Option<usize>,
        /// Mean grid probability of the matched points (0 before a submap exists).
        score: f64,
        /// Points through each filter, and the matcher's weights.
        points: PointCounts,
        /// The points matched, tracking frame (at `local_pose`).
        scan: ScanPoints,
    },
    /// A submap's grid changed (every few insertions, and when finished).
    SubmapUpdated {
        /// Submap id.
        id: usize,
        /// Its pose in the local frame.
        local_pose: Rigid2,
        /// Scans inserted so far.
        num_range_data: usize,
        /// Whether it is finished.
        finished: bool,
        /// A snapshot of the grid (local-frame coordinates).
        grid: Arc<ProbabilityGrid>,
    },
    /// A loop closure was found.
    LoopClosure {
        /// Node index.
        node: usize,
        /// Submap index.
        submap: usize,
        /// Match score.
        score: f64,
    },
    /// The pose graph was optimised.
    GraphOptimized {
        /// All node poses (time, global pose).
        nodes: Vec<(i64, Rigid2)>,
        /// All submap poses (global).
        submaps: Vec<Rigid2>,
        /// Optimiser summary.
        summary: OptimizeSummary,
        /// True for the final optimisation at the end of a run.
        is_final: bool,
    },
    /// The UKF / AUKF motion model fused a measurement.
    FilterUpdate {
        /// Measurement time.
        time_ns: i64,
        /// Innovation, NIS, gate, diag Q / R / P.
        update: UpdateDiagnostics,
    },
    /// Progress through the input.
    Progress {
        /// Bytes of input consumed.
        bytes_read: u64,
        /// Log time reached, seconds since the first message.
        log_time_s: f64,
        /// Scans processed.
        scans: u64,
        /// How late the scans are stamped, seconds, as estimated so far
        /// ([`crate::slam::latency`]); None without odometry or before
        /// enough turning.
        scan_latency_s: Option<f64>,
    },
    /// A message was dropped or repaired; counted, not fatal.
    Warning {
        /// What happened.
        message: String,
    },
}

/// Receives events. Implemented for closures.
pub trait EventSink {
    /// Called for every event, in order.
    fn event(&mut self, event: &Event);
}

impl<F: FnMut(&Event)> EventSink for F {
    fn event(&mut self, event: &Event) {
        self(event)
    }
}

/// A sink that ignores everything.
pub fn ignore() -> impl EventSink {
    |_: &Event| {}
}
