//! The pipeline: time-ordered messages in, events out, and at the end the
//! optimised trajectory and submaps.

use std::collections::{BTreeMap, HashMap};
use std::sync::Arc;

use super::config::{MotionModelKind, SlamConfig};
use super::events::{Event, EventSink};
use super::local::{LocalSlam, Skipped};
use crate::fusion::MotionModel;
use crate::fusion::extrapolator::Extrapolator;
use crate::fusion::filter_motion::FilterMotion;
use crate::fusion::fuser::FilterKind;
use crate::geometry::Rigid2;
use crate::graph::g2o::G2oGraph;
use crate::graph::pose_graph::NodeInput;
use crate::graph::worker::{GraphEvent, GraphWorker};
use crate::grid::export::{OccupancyMap, merge};
use crate::grid::submaps::Submap;
use crate::logs::select::Selection;
use crate::logs::{LogError, LogReader, Message, MessageData};
use crate::sensor::{Extrinsics, TfOdometry};

/// Why a run failed.
#[derive(Debug, thiserror::Error)]
pub enum SlamError {
    /// The log could not be read.
    #[error(transparent)]
    Log(#[from] LogError),
    /// The log holds no usable scan.
    #[error("the log has no usable laser scans ({0})")]
    NoScans(String),
    /// The configuration is invalid.
    #[error("invalid configuration: {0}")]
    Config(String),
    /// The pose-graph worker could not start or died.
    #[error("pose graph worker: {0}")]
    Worker(String),
}

/// The outcome of a run.
#[derive(Debug, Clone)]
pub struct RunResult {
    /// Trajectory nodes, in order: (scan time, optimised global pose).
    pub trajectory: Vec<(i64, Rigid2)>,
    /// Every matched scan: (scan time, pose in the optimised map). A scan
    /// the motion filter kept out of the graph is placed by the correction
    /// of the node before it; a node's entry is its graph pose.
    pub scan_trajectory: Vec<(i64, Rigid2)>,
    /// All submaps, by id.
    pub submaps: Vec<Arc<Submap>>,
    /// Optimised global pose of each submap.
    pub submap_poses: Vec<Rigid2>,
    /// Loop-closure constraints in the final graph.
    pub loop_closures: usize,
    /// Scans read.
    pub scans: u64,
    /// Scans skipped (no usable beam, or beyond their submap).
    pub skipped_scans: u64,
    /// First to last message time, seconds.
    pub log_duration_s: f64,
    /// Final optimisation's χ².
    pub final_chi2: f64,
    /// The final pose graph ([`PoseGraph::to_g2o`](crate::graph::pose_graph::PoseGraph::to_g2o)).
    pub graph: G2oGraph,
    /// How late the scans were stamped, judged against the odometry.
    pub scan_latency: Option<super::latency::LatencyEstimate>,
    /// Scan time → the stamp the log printed, where the reader repaired
    /// it ([`Message::logged_time_ns`]).
    pub logged_stamps: HashMap<i64, i64>,
    /// Where the wheel odometry came from.
    pub odometry: OdometryUsed,
}

/// The wheel odometry a run had, by source (all zero: scan matching alone
/// placed the scans).
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize)]
pub struct OdometryUsed {
    /// Odometry-topic messages (`nav_msgs/Odometry`, CARMEN `ODOM`).
    pub topic_messages: u64,
    /// Poses carried by scan lines (CARMEN).
    pub scan_poses: u64,
    /// `/tf` odometry transforms, used while no odometry topic spoke.
    pub tf_transforms: u64,
    /// Their frames, `odom → base_footprint`.
    pub tf_frames: Option<String>,
}

impl std::fmt::Display for OdometryUsed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let mut parts = Vec::new();
        if self.topic_messages > 0 {
            parts.push(format!("{} odometry messages", self.topic_messages));
        }
        if self.scan_poses > 0 {
            parts.push(format!("{} poses on scan lines", self.scan_poses));
        }
        if self.tf_transforms > 0 {
            let frames = self.tf_frames.as_deref().unwrap_or("?");
            parts.push(format!("{} /tf transforms ({frames})", self.tf_transforms));
        }
        if parts.is_empty() {
            write!(f, "none: scan matching alone placed the scans")
        } else {
            write!(f, "{}", parts.join(", "))
        }
    }
}

impl RunResult {
    /// The merged map at `resolution`.
    pub fn map(&self) -> OccupancyMap {
        let refs: Vec<&Submap> = self.submaps.iter().map(|s| s.as_ref()).collect();
        let res = self
            .submaps
            .first()
            .map_or(0.05, |s| s.grid.limits().resolution);
        merge(&refs, &self.submap_poses, res)
    }

    /// `poses` (of [`Self::trajectory`] or [`Self::scan_trajectory`]) on
    /// the log's printed stamps, in their order: what relation files and
    /// reference trajectories key scans by.
    ///
    /// ```
    /// # use mapwright_engine::{geometry::Rigid2, slam::RunResult};
    /// # fn f(result: &RunResult) {
    /// let scored = result.logged(&result.scan_trajectory);
    /// assert_eq!(scored.len(), result.scan_trajectory.len());
    /// # }
    /// ```
    pub fn logged(&self, poses: &[(i64, Rigid2)]) -> Vec<(i64, Rigid2)> {
        let mut out = poses.to_vec();
        if !self.logged_stamps.is_empty() {
            for (t, _) in &mut out {
                *t = self.logged_stamps.get(t).copied().unwrap_or(*t);
            }
            out.sort_by_key(|p| p.0);
        }
        out
    }

    /// The trajectory in TUM format: `t x y z qx qy qz qw` per node, `t` the
    /// log's stamp ([`Self::logged`]).
    pub fn trajectory_tum(&self) -> String {
        crate::eval::trajectory::write_tum(&self.logged(&self.trajectory))
    }

    /// [`Self::scan_trajectory`] in TUM format, one line per scan, on the
    /// log's stamps.
    pub fn scan_trajectory_tum(&self) -> String {
        crate::eval::trajectory::write_tum(&self.logged(&self.scan_trajectory))
    }
}

/// A running SLAM pipeline.
pub struct Slam {
    local: LocalSlam,
    graph: GraphWorker,
    /// Sensor frame → tracking frame, from static transforms.
    extrinsics: Extrinsics,
    first_time_ns: Option<i64>,
    last_time_ns: i64,
    scans: u64,
    skipped: u64,
    /// Of those, the scans matched beyond their submap.
    beyond_submaps: u64,
    nodes: usize,
    last_node_time_ns: Option<i64>,
    finished_submaps: BTreeMap<usize, Arc<Submap>>,
    insertions_since_snapshot: usize,
    /// Emit a submap snapshot every this many insertions (None: only when finished).
    snapshot_every: Option<usize>,
    /// Each matched scan: time, the node at or before it, and its pose
    /// relative to that node's (None: it is the node).
    scan_poses: Vec<(i64, usize, Option<Rigid2>)>,
    /// Local pose of the latest node.
    last_node_local: Rigid2,
    /// Scan time → the stamp the log printed, where the reader repaired it.
    logged_stamps: HashMap<i64, i64>,
    /// Odometry-topic messages handled.
    odometry_messages: u64,
    /// Odometry poses carried by scans (CARMEN).
    scan_odometry_poses: u64,
    /// Odometry from `/tf` (`input.tf_odometry`), used until an odometry
    /// topic speaks.
    tf_odometry: Option<TfOdometry>,
}

impl Slam {
    /// Log time from the first message to the latest, seconds.
    fn log_time_s(&self) -> f64 {
        (self.last_time_ns - self.first_time_ns.unwrap_or(0)) as f64 * 1e-9
    }

    /// Starts a pipeline (and its pose-graph worker).
    pub fn new(config: &SlamConfig) -> Result<Self, SlamError> {
        config.validate().map_err(SlamError::Config)?;
        let graph = GraphWorker::start(config.pose_graph.clone())
            .map_err(|e| SlamError::Worker(e.to_string()))?;
        let motion: Box<dyn MotionModel> = match config.motion_model() {
            MotionModelKind::Extrapolator => Box::new(Extrapolator::new()),
            MotionModelKind::Ukf => Box::new(FilterMotion::new(
                FilterKind::Ukf,
                &config.fusion,
                config.matched_pose_feedback,
            )),
            MotionModelKind::Aukf => Box::new(FilterMotion::new(
                FilterKind::Aukf,
                &config.fusion,
                config.matched_pose_feedback,
            )),
        };
        let local = LocalSlam::new(config.local.clone(), config.point_filter(), motion);
        Ok(Self {
            local,
            graph,
            extrinsics: Extrinsics::default(),
            first_time_ns: None,
            last_time_ns: 0,
            scans: 0,
            skipped: 0,
            beyond_submaps: 0,
            nodes: 0,
            last_node_time_ns: None,
            finished_submaps: BTreeMap::new(),
            insertions_since_snapshot: 0,
            snapshot_every: None,
            scan_poses: Vec::new(),
            last_node_local: Rigid2::identity(),
            logged_stamps: HashMap::new(),
            odometry_messages: 0,
            scan_odometry_poses: 0,
            tf_odometry: config.input.tf_odometry.then(|| {
                TfOdometry::new(&config.input.odom_frame, config.input.base_frame.as_deref())
            }),
        })
    }

    /// Emit submap snapshots every `n` insertions (for live viewers).
    pub fn with_snapshots_every(mut self, n: usize) -> Self {
        self.snapshot_every = Some(n.max(1));
        self
    }

    /// Handles one message (they must come in time order: see [`Selection`]).
    pub fn handle(&mut self, msg: &Message, sink: &mut dyn EventSink) {
        // The log's clock is that of its sensors: static transforms (a CARMEN
        // PARAM, say) may carry no time of their own.
        if !matches!(
            msg.data,
            MessageData::Transforms { .. } | MessageData::Other(_)
        ) {
            self.first_time_ns.get_or_insert(msg.time_ns);
            self.last_time_ns = self.last_time_ns.max(msg.time_ns);
        }
        match &msg.data {
            MessageData::Transforms {
                is_static: true,
                transforms,
            } => self.extrinsics.add(transforms),
            MessageData::Transforms {
                is_static: false,
                transforms,
            } => {
                if let Some(tf) = &mut self.tf_odometry {
                    for (time_ns, pose) in tf.poses(transforms, msg.time_ns) {
                        self.local.add_odometry_pose(time_ns, pose);
                    }
                }
            }
            MessageData::Imu(imu) => self.local.motion().add_imu(msg.time_ns, imu),
            MessageData::Odometry(odom) => {
                self.odometry_messages += 1;
                if let Some(tf) = &mut self.tf_odometry {
                    tf.odometry_topic_spoke();
                }
                self.local.add_odometry(msg.time_ns, odom);
            }
            MessageData::Scan(scan) => {
                if let Some(p) = scan.odom_pose {
                    self.scan_odometry_poses += 1;
                    self.local.add_odometry_pose(msg.time_ns, p);
                }
                if let Some(logged) = msg.logged_time_ns {
                    self.logged_stamps.insert(msg.time_ns, logged);
                }
                self.scans += 1;
                let base = self.tf_odometry.as_ref().and_then(TfOdometry::base_frame);
                let extrinsic = self.extrinsics.of_in(&scan.frame_id, base);
                match self.local.add_scan(msg.time_ns, scan, &extrinsic) {
                    Ok(result) => self.on_scan(result, sink),
                    Err(Skipped::NoReturns) => {
                        self.skipped += 1;
                        if self.skipped.is_power_of_two() {
                            sink.event(&Event::Warning {
                                message: format!(
                                    "{} scans had no usable range reading and were skipped",
                                    self.skipped
                                ),
                            });
                        }
                    }
                    Err(Skipped::BeyondSubmap { submap, pose }) => {
                        self.skipped += 1;
                        self.beyond_submaps += 1;
                        if self.beyond_submaps.is_power_of_two() {
                            let p = pose.translation.vector;
                            let m = |v: f64| {
                                if v.abs() < 1e7 {
                                    format!("{v:.0}")
                                } else {
                                    format!("{v:.2e}")
                                }
                            };
                            sink.event(&Event::Warning {
                                message: format!(
                                    "{} scans were skipped, matched too far from submap \
                                     {submap} to insert (the last at {:.1} s into the log, \
                                     at ({}, {}) m): the pose jumped — an odometry reset or \
                                     a damaged log?",
                                    self.beyond_submaps,
                                    self.log_time_s(),
                                    m(p.x),
                                    m(p.y),
                                ),
                            });
                        }
                    }
                }
            }
            MessageData::NavSatFix(_) | MessageData::Other(_) => {}
        }
        for (time_ns, update) in self.local.motion().take_diagnostics() {
            sink.event(&Event::FilterUpdate { time_ns, update });
        }
        self.forward_graph_events(sink);
    }

    fn on_scan(&mut self, result: super::local::ScanResult, sink: &mut dyn EventSink) {
        let node = result.insertion.as_ref().map(|_| self.nodes);
        sink.event(&Event::Pose {
            time_ns: result.time_ns,
            local_pose: result.local_pose,
            node,
            score: result.score,
            points: result.points,
            scan: result.matched.clone(),
        });
        // The first scan is always a node, so every scan has one at or
        // before it.
        self.scan_poses.push(match node {
            Some(n) => (result.time_ns, n, None),
            None => (
                result.time_ns,
                self.nodes.saturating_sub(1),
                Some(self.last_node_local.inverse() * result.local_pose),
            ),
        });
        let Some(insertion) = result.insertion else {
            return;
        };
        self.last_node_local = result.local_pose;
        let odometry_from_previous = self
            .last_node_time_ns
            .and_then(|t| self.local.motion().odometry_between(t, result.time_ns));
        let motion_information = self
            .last_node_time_ns
            .and_then(|t| self.local.motion().motion_covariance(t, result.time_ns))
            .and_then(|c| c.try_inverse());
        self.graph.add_node(NodeInput {
            time_ns: result.time_ns,
            local_pose: result.local_pose,
            points: insertion.node_points,
            inserted_into: insertion.inserted_into,
            odometry_from_previous,
            motion_information,
        });
        self.nodes += 1;
        self.last_node_time_ns = Some(result.time_ns);
        if let Some(done) = insertion.finished {
            sink.event(&submap_event(&done));
            self.graph.submap_finished(done.clone());
            self.finished_submaps.insert(done.id, done);
        }
        self.insertions_since_snapshot += 1;
        if self
            .snapshot_every
            .is_some_and(|n| self.insertions_since_snapshot >= n)
        {
            self.insertions_since_snapshot = 0;
            for s in self.local.submaps().active() {
                sink.event(&submap_event(s));
            }
        }
    }

    fn forward_graph_events(&mut self, sink: &mut dyn EventSink) {
        for e in self.graph.poll() {
            forward(e, false, sink);
        }
    }

    /// Ends the run: finishes the active submaps, so that the graph
    /// searches every node against them too (otherwise where a log happens
    /// to end decides whether its last 20–40 s of map can close a loop),
    /// drains the pose graph, runs the final optimisation, returns the
    /// result.
    pub fn finish(mut self, sink: &mut dyn EventSink) -> Result<RunResult, SlamError> {
        let log_duration_s = self.log_time_s();
        for done in self.local.finish_submaps() {
            sink.event(&submap_event(&done));
            self.graph.submap_finished(done.clone());
            self.finished_submaps.insert(done.id, done);
        }
        let (graph, events) = self
            .graph
            .finish()
            .ok_or_else(|| SlamError::Worker("the worker panicked".into()))?;
        let n = events.len();
        for (i, e) in events.into_iter().enumerate() {
            forward(e, i + 1 == n, sink);
        }
        if self.scans == 0 || self.nodes == 0 {
            return Err(SlamError::NoScans(format!(
                "{} scans read, {} skipped",
                self.scans, self.skipped
            )));
        }
        let mut submaps: Vec<Arc<Submap>> = self.finished_submaps.into_values().collect();
        let submap_poses = graph.submap_poses();
        submaps.truncate(submap_poses.len());
        let trajectory = graph.node_poses();
        let scan_trajectory = self
            .scan_poses
            .iter()
            .filter_map(|&(t, node, offset)| {
                let global = trajectory.get(node)?.1;
                Some((t, offset.map_or(global, |o| global * o)))
            })
            .collect();
        Ok(RunResult {
            trajectory,
            scan_trajectory,
            submaps,
            submap_poses,
            loop_closures: graph.loop_closure_count(),
            scans: self.scans,
            skipped_scans: self.skipped,
            log_duration_s,
            final_chi2: graph.last_summary.chi2,
            graph: graph.to_g2o(),
            scan_latency: self.local.scan_latency(),
            logged_stamps: self.logged_stamps,
            odometry: OdometryUsed {
                topic_messages: self.odometry_messages,
                scan_poses: self.scan_odometry_poses,
                tf_transforms: self.tf_odometry.as_ref().map_or(0, |t| t.used),
                tf_frames: self
                    .tf_odometry
                    .as_ref()
                    .filter(|t| t.used > 0)
                    .and_then(|t| Some(format!("{} → {}", t.odom_frame(), t.base_frame()?))),
            },
        })
    }
}

/// A snapshot event of a submap.
fn submap_event(s: &Submap) -> Event {
    Event::SubmapUpdated {
        id: s.id,
        local_pose: s.local_pose,
        num_range_data: s.num_range_data,
        finished: s.finished,
        grid: Arc::clone(&s.grid),
    }
}

fn forward(e: GraphEvent, is_final: bool, sink: &mut dyn EventSink) {
    match e {
        GraphEvent::LoopClosure {
            node,
            submap,
            score,
        } => sink.event(&Event::LoopClosure {
            node,
            submap,
            score,
        }),
        GraphEvent::Optimized {
            nodes,
            submaps,
            summary,
        } => sink.event(&Event::GraphOptimized {
            nodes,
            submaps,
            summary,
            is_final,
        }),
    }
}

/// Runs the pipeline over a whole log.
pub fn run_log(
    reader: Box<dyn LogReader + '_>,
    config: &SlamConfig,
    sink: &mut dyn EventSink,
) -> Result<RunResult, SlamError> {
    run_log_with_snapshots(reader, config, None, sink)
}

/// [`run_log`], with a snapshot of each active submap every `snapshot_every`
/// insertions (for live viewers).
pub fn run_log_with_snapshots(
    reader: Box<dyn LogReader + '_>,
    config: &SlamConfig,
    snapshot_every: Option<usize>,
    sink: &mut dyn EventSink,
) -> Result<RunResult, SlamError> {
    let mut slam = Slam::new(config)?;
    if let Some(n) = snapshot_every {
        slam = slam.with_snapshots_every(n);
    }
    let mut selection = Selection::new(reader, config.input.clone());
    let progress = |slam: &Slam, selection: &Selection<'_>| Event::Progress {
        bytes_read: selection.reader().bytes_read(),
        log_time_s: slam.log_time_s(),
        scans: slam.scans,
        scan_latency_s: slam.local.scan_latency().map(|l| l.lag_s),
    };
    let warn_passed_over = |selection: &mut Selection<'_>, sink: &mut dyn EventSink| {
        for passed in selection.take_passed_over() {
            sink.event(&Event::Warning {
                message: passed.to_string(),
            });
        }
    };
    let mut count = 0u64;
    while let Some(msg) = selection.next_message()? {
        warn_passed_over(&mut selection, sink);
        slam.handle(&msg, sink);
        count += 1;
        if count % 256 == 0 {
            sink.event(&progress(&slam, &selection));
        }
    }
    warn_passed_over(&mut selection, sink);
    // Where the log ended, whatever the count: a viewer watching live
    // would otherwise keep a figure from up to 255 messages before.
    sink.event(&progress(&slam, &selection));
    let dropped = selection.stats().dropped_late;
    if dropped > 0 {
        sink.event(&Event::Warning {
            message: format!("{dropped} messages arrived too late to order and were dropped"),
        });
    }
    slam.finish(sink)
}
