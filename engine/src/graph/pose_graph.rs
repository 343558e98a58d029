//! The pose graph: trajectory nodes and submaps as variables, constraints
//! between them, periodic sparse pose adjustment.
//!
//! Constraints (Cartographer 2D's):
//! - intra-submap: a node in each submap it was inserted into, from local SLAM;
//! - loop closure: a node matched into an older finished submap (Huber loss);
//! - consecutive nodes: their local-SLAM relative pose, and the odometry
//!   increment when the log has odometry, weighted by the fixed odometry
//!   weights, or by the motion model's covariance when it reports one
//!   (times `motion_covariance_weight`; by default both leave it out).

use std::collections::BTreeSet;
use std::sync::Arc;

use nalgebra::{Matrix3, Point2, Vector3};

use super::constraints::{ConstraintBuilderConfig, FixedRatioSampler, MatchableSubmap, match_node};
use super::g2o::G2oGraph;
use super::optimizer::{OptimizeSummary, OptimizerConfig, PoseConstraint, optimize};
use crate::geometry::{Rigid2, rigid, xyt};
use crate::grid::submaps::Submap;
use crate::parallel;

/// Pose graph parameters (Cartographer's `pose_graph` defaults).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PoseGraphConfig {
    /// Optimise after this many new nodes (0: only at the end).
    pub optimize_every_n_nodes: usize,
    /// Loop-closure search.
    pub constraint_builder: ConstraintBuilderConfig,
    /// Weight of intra-submap translation.
    pub matcher_translation_weight: f64,
    /// Weight of intra-submap rotation.
    pub matcher_rotation_weight: f64,
    /// Weight of consecutive local-SLAM translation.
    pub local_slam_pose_translation_weight: f64,
    /// Weight of consecutive local-SLAM rotation.
    pub local_slam_pose_rotation_weight: f64,
    /// Weights of the consecutive wheel odometry increment, translation
    /// and rotation, when the motion model reports no covariance (the
    /// extrapolator). 0 by default, unlike Cartographer's 1e5: at equal
    /// weight with the local-SLAM pose the graph splits every step between
    /// the wheels and the scan matcher, and the wheels are worse. The
    /// odometry still predicts every scan match. Rotation off: aces relation
    /// rotation 0.701° → 0.512°; translation off as well: intel ATE against
    /// the radish-corrected log 0.167 → 0.075 m, mit-csail 0.322 → 0.302 m,
    /// aces 0.0431 → 0.0424 m.
    pub odometry_translation_weight: f64,
    /// See `odometry_translation_weight`.
    pub odometry_rotation_weight: f64,
    /// Scale of the motion model's information (inverse covariance) on the
    /// odometry constraint when it reports one (the UKF and AUKF): 1 weighs
    /// the filter's predicted motion by its covariance as is, 0 (the
    /// default, like the fixed weights above) leaves it out. On the
    /// Freiburg logs at 1 the AUKF's intel ATE was 0.0717 m against 0.0689
    /// m at 0 (the extrapolator's 0.0691 m), the improved mode's 0.0725
    /// against 0.0707 m; aces' and mit-csail's did not move (AUKF 0.0374 m
    /// / 0.329° and 0.0374 m / 0.330°; 0.1495 and 0.1504 m).
    pub motion_covariance_weight: f64,
    /// Huber scale of loop-closure constraints.
    pub huber_scale: f64,
    /// The periodic optimisation.
    pub optimizer: OptimizerConfig,
    /// The final optimisation at the end of a run.
    pub final_optimizer: OptimizerConfig,
}

impl Default for PoseGraphConfig {
    fn default() -> Self {
        Self {
            optimize_every_n_nodes: 90,
            constraint_builder: ConstraintBuilderConfig::default(),
            matcher_translation_weight: 5e2,
            matcher_rotation_weight: 1.6e3,
            local_slam_pose_translation_weight: 1e5,
            local_slam_pose_rotation_weight: 1e5,
            odometry_translation_weight: 0.0,
            odometry_rotation_weight: 0.0,
            motion_covariance_weight: 0.0,
            huber_scale: 1e1,
            optimizer: OptimizerConfig {
                max_iterations: 50,
                function_tolerance: 1e-8,
            },
            final_optimizer: OptimizerConfig {
                max_iterations: 200,
                function_tolerance: 1e-10,
            },
        }
    }
}

impl PoseGraphConfig {
    /// Rejects constraint weights the optimiser cannot use (negative or
    /// not finite), naming the field.
    pub fn validate(&self) -> Result<(), String> {
        let weights = [
            (
                "matcher_translation_weight",
                self.matcher_translation_weight,
            ),
            ("matcher_rotation_weight", self.matcher_rotation_weight),
            (
                "local_slam_pose_translation_weight",
                self.local_slam_pose_translation_weight,
            ),
            (
                "local_slam_pose_rotation_weight",
                self.local_slam_pose_rotation_weight,
            ),
            (
                "odometry_translation_weight",
                self.odometry_translation_weight,
            ),
            ("odometry_rotation_weight", self.odometry_rotation_weight),
            ("motion_covariance_weight", self.motion_covariance_weight),
        ];
        for (name, v) in weights {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("{name} must be a number >= 0, is {v}"));
            }
        }
        Ok(())
    }
}

/// A node as local SLAM hands it over.
#[derive(Debug, Clone)]
pub struct NodeInput {
    /// The scan's time.
    pub time_ns: i64,
    /// Its pose in the local frame.
    pub local_pose: Rigid2,
    /// Points for loop closure (tracking frame).
    pub points: Arc<Vec<Point2<f64>>>,
    /// The submaps it was inserted into: (id, local pose of the submap).
    pub inserted_into: Vec<(usize, Rigid2)>,
    /// Odometry increment from the previous node, if the log has odometry.
    pub odometry_from_previous: Option<Rigid2>,
    /// Information (inverse covariance) of the motion from the previous
    /// node, if the motion model estimates one.
    pub motion_information: Option<Matrix3<f64>>,
}

/// What kind of constraint.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ConstraintKind {
    /// Node inserted into a submap.
    Intra,
    /// Loop closure.
    LoopClosure,
    /// Consecutive nodes, local SLAM.
    LocalSlam,
    /// Consecutive nodes, odometry.
    Odometry,
}

/// A variable of the graph.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Var {
    /// A submap's pose.
    Submap(usize),
    /// A node's pose.
    Node(usize),
}

/// A constraint of the graph.
#[derive(Debug, Clone)]
pub struct GraphConstraint {
    /// Its kind.
    pub kind: ConstraintKind,
    /// First variable.
    pub a: Var,
    /// Second variable.
    pub b: Var,
    /// Pose of b in a's frame.
    pub relative: Rigid2,
    /// Information matrix.
    pub information: Matrix3<f64>,
    /// Loop-closure score, for closures.
    pub score: f64,
}

#[derive(Debug)]
struct NodeState {
    time_ns: i64,
    local: Rigid2,
    global: Rigid2,
    points: Arc<Vec<Point2<f64>>>,
}

#[derive(Debug)]
struct SubmapState {
    local: Rigid2,
    global: Rigid2,
    matchable: Option<MatchableSubmap>,
    sampler: FixedRatioSampler,
    /// Nodes inserted into this submap (no loop closure against it).
    nodes: BTreeSet<usize>,
}

/// The pose graph of one trajectory.
#[derive(Debug)]
pub struct PoseGraph {
    cfg: PoseGraphConfig,
    nodes: Vec<NodeState>,
    submaps: Vec<SubmapState>,
    constraints: Vec<GraphConstraint>,
    /// Searches queued and not yet run, each with the number of constraints
    /// there were when it was queued: where its constraint goes.
    pending: Vec<(usize, Search)>,
    nodes_since_optimization: usize,
    /// Summary of the last optimisation.
    pub last_summary: OptimizeSummary,
}

/// A node–submap pair to search for a loop closure.
#[derive(Debug)]
struct Search {
    nid: usize,
    sid: usize,
    /// The node's pose in the submap's frame, as the graph has it now.
    submap_from_node: Rigid2,
}

/// What a call changed, for events.
#[derive(Debug, Default)]
pub struct GraphUpdate {
    /// Loop closures found: (node, submap, score).
    pub loop_closures: Vec<(usize, usize, f64)>,
    /// Set when an optimisation ran.
    pub optimized: Option<OptimizeSummary>,
}

/// Queued searches that make the graph run them without waiting for the
/// worker to fall idle: a bound on how late a loop closure is reported.
const MAX_PENDING_SEARCHES: usize = 64;

/// Inserts each item at its index in `items` as it was before any of them
/// (indices ascending; equal ones keep their order).
fn insert_at<T>(items: &mut Vec<T>, placed: Vec<(usize, T)>) {
    // Only the items from the first index on move: the queued searches are
    // recent, so that is the end of the list, not all of it.
    let Some(first) = placed.first().map(|(at, _)| *at) else {
        return;
    };
    let tail = items.split_off(first.min(items.len()));
    let mut placed = placed.into_iter().peekable();
    for (i, item) in (first..).zip(tail) {
        while let Some((_, c)) = placed.next_if(|(at, _)| *at == i) {
            items.push(c);
        }
        items.push(item);
    }
    items.extend(placed.map(|(_, c)| c));
}

fn diag(t: f64, r: f64) -> Matrix3<f64> {
    Matrix3::from_diagonal(&Vector3::new(t * t, t * t, r * r))
}

impl PoseGraph {
    /// An empty graph.
    pub fn new(cfg: PoseGraphConfig) -> Self {
        Self {
            cfg,
            nodes: Vec::new(),
            submaps: Vec::new(),
            constraints: Vec::new(),
            pending: Vec::new(),
            nodes_since_optimization: 0,
            last_summary: OptimizeSummary::default(),
        }
    }

    /// Local → global, from the newest submap's optimised pose.
    fn local_to_global(&self) -> Rigid2 {
        self.submaps
            .last()
            .map_or(Rigid2::identity(), |s| s.global * s.local.inverse())
    }

    /// Adds a node (and any submap it starts), searches loop closures for
    /// it, and optimises when due.
    pub fn add_node(&mut self, input: NodeInput) -> GraphUpdate {
        let mut update = GraphUpdate::default();
        let id = self.nodes.len();
        for &(sid, local) in &input.inserted_into {
            while self.submaps.len() <= sid {
                let global = self.local_to_global() * local;
                self.submaps.push(SubmapState {
                    local,
                    global,
                    matchable: None,
                    sampler: FixedRatioSampler::new(self.cfg.constraint_builder.sampling_ratio),
                    nodes: BTreeSet::new(),
                });
            }
        }
        let global = self.local_to_global() * input.local_pose;
        let w = &self.cfg;
        for &(sid, _) in &input.inserted_into {
            let s = &mut self.submaps[sid];
            s.nodes.insert(id);
            self.constraints.push(GraphConstraint {
                kind: ConstraintKind::Intra,
                a: Var::Submap(sid),
                b: Var::Node(id),
                relative: s.local.inverse() * input.local_pose,
                information: diag(w.matcher_translation_weight, w.matcher_rotation_weight),
                score: 0.0,
            });
        }
        if let Some(prev) = self.nodes.last() {
            let local_delta = prev.local.inverse() * input.local_pose;
            self.constraints.push(GraphConstraint {
                kind: ConstraintKind::LocalSlam,
                a: Var::Node(id - 1),
                b: Var::Node(id),
                relative: local_delta,
                information: diag(
                    w.local_slam_pose_translation_weight,
                    w.local_slam_pose_rotation_weight,
                ),
                score: 0.0,
            });
            let information = input.motion_information.map_or_else(
                || diag(w.odometry_translation_weight, w.odometry_rotation_weight),
                |i| i * w.motion_covariance_weight,
            );
            if let Some(odom) = input.odometry_from_previous
                && information != Matrix3::zeros()
            {
                self.constraints.push(GraphConstraint {
                    kind: ConstraintKind::Odometry,
                    a: Var::Node(id - 1),
                    b: Var::Node(id),
                    relative: odom,
                    information,
                    score: 0.0,
                });
            }
        }
        self.nodes.push(NodeState {
            time_ns: input.time_ns,
            local: input.local_pose,
            global,
            points: input.points,
        });
        for sid in 0..self.submaps.len() {
            self.queue_search(id, sid);
        }
        self.nodes_since_optimization += 1;
        if self.cfg.optimize_every_n_nodes > 0
            && self.nodes_since_optimization >= self.cfg.optimize_every_n_nodes
        {
            update = self.optimize(false);
        } else if self.pending.len() >= MAX_PENDING_SEARCHES {
            update.loop_closures = self.run_searches();
        }
        update
    }

    /// Makes a finished submap available for loop closure and matches the
    /// older nodes against it.
    pub fn finish_submap(&mut self, submap: Arc<Submap>) -> GraphUpdate {
        let mut update = GraphUpdate::default();
        let sid = submap.id;
        if sid >= self.submaps.len() {
            return update; // never referenced by a node: nothing to anchor it
        }
        self.submaps[sid].matchable =
            Some(MatchableSubmap::new(submap, &self.cfg.constraint_builder));
        for nid in 0..self.nodes.len() {
            self.queue_search(nid, sid);
        }
        if self.pending.len() >= MAX_PENDING_SEARCHES {
            update.loop_closures = self.run_searches();
        }
        update
    }

    /// Runs the queued loop-closure searches now (the worker does when it
    /// has nothing else to do): returns the closures found.
    pub fn flush(&mut self) -> GraphUpdate {
        GraphUpdate {
            loop_closures: self.run_searches(),
            optimized: None,
        }
    }

    /// Queues a search of node `nid` in submap `sid` if it is due: the
    /// submap must be finished, not hold the node, be near it, and be
    /// sampled. Called in a fixed order, since each call may advance the
    /// submap's sampler. The search runs later, in a batch (so that the
    /// threads have more than one node's few searches to share), on what
    /// the graph holds now: optimisation, the one thing that moves the
    /// node's pose in the submap's frame, runs the queue first.
    fn queue_search(&mut self, nid: usize, sid: usize) {
        let cb = &self.cfg.constraint_builder;
        let s = &mut self.submaps[sid];
        if s.matchable.is_none() || s.nodes.contains(&nid) {
            return;
        }
        let submap_from_node = s.global.inverse() * self.nodes[nid].global;
        if submap_from_node.translation.vector.norm() > cb.max_constraint_distance
            || !s.sampler.pulse()
        {
            return;
        }
        let search = Search {
            nid,
            sid,
            submap_from_node,
        };
        self.pending.push((self.constraints.len(), search));
    }

    /// Runs the queued searches on the constraint builder's threads and
    /// puts a constraint for each match where a search right away would
    /// have put it: the graph is the same for any thread count and any
    /// batching.
    fn run_searches(&mut self) -> Vec<(usize, usize, f64)> {
        if self.pending.is_empty() {
            return Vec::new();
        }
        let pending = std::mem::take(&mut self.pending);
        let cb = &self.cfg.constraint_builder;
        let (nodes, submaps) = (&self.nodes, &self.submaps);
        let found = parallel::map_in_order(&pending, cb.threads, |(_, q)| {
            let matchable = submaps[q.sid].matchable.as_ref()?;
            match_node(matchable, &q.submap_from_node, &nodes[q.nid].points, cb)
        });
        let mut closures = Vec::new();
        let mut placed = Vec::new();
        for ((at, q), found) in pending.iter().zip(found) {
            let Some(found) = found else { continue };
            placed.push((
                *at,
                GraphConstraint {
                    kind: ConstraintKind::LoopClosure,
                    a: Var::Submap(q.sid),
                    b: Var::Node(q.nid),
                    relative: found.relative,
                    information: diag(
                        cb.loop_closure_translation_weight,
                        cb.loop_closure_rotation_weight,
                    ),
                    score: found.score,
                },
            ));
            closures.push((q.nid, q.sid, found.score));
        }
        insert_at(&mut self.constraints, placed);
        closures
    }

    /// Runs sparse pose adjustment over all submaps and nodes; the first
    /// submap is held fixed.
    /// Runs the queued searches first: their nodes' poses in the submaps'
    /// frames were taken before the poses move.
    pub fn optimize(&mut self, final_run: bool) -> GraphUpdate {
        let loop_closures = self.run_searches();
        GraphUpdate {
            loop_closures,
            optimized: Some(self.optimize_now(final_run)),
        }
    }

    fn optimize_now(&mut self, final_run: bool) -> OptimizeSummary {
        self.nodes_since_optimization = 0;
        let (mut poses, constraints) = self.problem();
        let mut fixed = vec![false; poses.len()];
        if let Some(f) = fixed.first_mut() {
            *f = true;
        }
        let cfg = if final_run {
            &self.cfg.final_optimizer
        } else {
            &self.cfg.optimizer
        };
        let summary = optimize(&mut poses, &fixed, &constraints, cfg);
        let ns = self.submaps.len();
        for (s, p) in self.submaps.iter_mut().zip(&poses) {
            s.global = rigid(p.x, p.y, p.z);
        }
        for (n, p) in self.nodes.iter_mut().zip(&poses[ns..]) {
            n.global = rigid(p.x, p.y, p.z);
        }
        self.last_summary = summary;
        summary
    }

    /// The optimisation problem: every submap's then every node's global
    /// pose as (x, y, θ), and the constraints between them by that index,
    /// loop closures with the Huber loss.
    fn problem(&self) -> (Vec<Vector3<f64>>, Vec<PoseConstraint>) {
        let ns = self.submaps.len();
        let index = |v: Var| match v {
            Var::Submap(i) => i,
            Var::Node(j) => ns + j,
        };
        let to_vec = |t: &Rigid2| {
            let (x, y, th) = xyt(t);
            Vector3::new(x, y, th)
        };
        let poses: Vec<Vector3<f64>> = self
            .submaps
            .iter()
            .map(|s| to_vec(&s.global))
            .chain(self.nodes.iter().map(|n| to_vec(&n.global)))
            .collect();
        let huber = self.cfg.huber_scale;
        let constraints: Vec<PoseConstraint> = self
            .constraints
            .iter()
            .map(|c| PoseConstraint {
                a: index(c.a),
                b: index(c.b),
                measurement: to_vec(&c.relative),
                information: c.information,
                huber: (c.kind == ConstraintKind::LoopClosure).then_some(huber),
            })
            .collect();
        (poses, constraints)
    }

    /// The graph as it stands, in g2o's terms: vertices 0 … S−1 the
    /// submaps, S … S+N−1 the nodes in order (the lines of
    /// `trajectory.tum`), the first submap fixed; the loop closures are
    /// the robust edges.
    pub fn to_g2o(&self) -> G2oGraph {
        let (poses, constraints) = self.problem();
        G2oGraph {
            ids: (0..poses.len() as i64).collect(),
            poses,
            constraints,
        }
    }

    /// Optimised node poses, with their times.
    pub fn node_poses(&self) -> Vec<(i64, Rigid2)> {
        self.nodes.iter().map(|n| (n.time_ns, n.global)).collect()
    }

    /// Optimised submap poses.
    pub fn submap_poses(&self) -> Vec<Rigid2> {
        self.submaps.iter().map(|s| s.global).collect()
    }

    /// All constraints.
    pub fn constraints(&self) -> &[GraphConstraint] {
        &self.constraints
    }

    /// Number of loop-closure constraints.
    pub fn loop_closure_count(&self) -> usize {
        self.constraints
            .iter()
            .filter(|c| c.kind == ConstraintKind::LoopClosure)
            .count()
    }

    /// Bytes held by the loop-closure grid stacks.
    pub fn precomputed_bytes(&self) -> usize {
        self.submaps
            .iter()
            .filter_map(|s| s.matchable.as_ref())
            .map(|m| m.grids.memory_bytes())
            .sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::matching::branch_and_bound::BranchAndBoundConfig;
    use crate::matching::least_squares::tests::{room_grid, room_points};

    #[test]
    fn insert_at_puts_each_item_where_it_was_due() {
        let mut items = vec!['a', 'b', 'c'];
        insert_at(&mut items, vec![(0, 'x'), (2, 'y'), (2, 'z'), (3, 'w')]);
        assert_eq!(items, ['x', 'a', 'b', 'y', 'z', 'c', 'w']);
        insert_at(&mut items, vec![(7, 'v')]);
        assert_eq!(items.last(), Some(&'v'));
    }

    /// A finished submap of the room, and nodes moving through it, each
    /// inserted into a second submap, so that every node is matched
    /// against the first.
    fn room_inputs() -> (Arc<Submap>, Vec<NodeInput>) {
        let submap = Arc::new(Submap {
            id: 0,
            local_pose: Rigid2::identity(),
            grid: Arc::new(room_grid()),
            num_range_data: 10,
            finished: true,
        });
        let nodes = (0..20)
            .map(|i| {
                let f = f64::from(i);
                // The local poses drift off the room's, as local SLAM's do.
                let truth = rigid(0.02 * f, -0.01 * f, 0.004 * f);
                let drifted = rigid(0.025 * f, -0.012 * f, 0.005 * f);
                NodeInput {
                    time_ns: i64::from(i) * 100_000_000,
                    local_pose: drifted,
                    points: Arc::new(room_points().iter().map(|p| truth.inverse() * p).collect()),
                    inserted_into: vec![(usize::from(i > 0), Rigid2::identity())],
                    odometry_from_previous: None,
                    motion_information: None,
                }
            })
            .collect();
        (submap, nodes)
    }

    #[test]
    fn the_motion_models_information_is_scaled_onto_the_odometry_constraint() {
        let information = Matrix3::from_diagonal(&Vector3::new(4e3, 2e3, 9e3));
        let odometry = |weight: f64| {
            let mut graph = PoseGraph::new(PoseGraphConfig {
                motion_covariance_weight: weight,
                ..Default::default()
            });
            for (i, mut node) in room_inputs().1.into_iter().take(3).enumerate() {
                node.odometry_from_previous = (i > 0).then(|| rigid(0.02, -0.01, 0.004));
                node.motion_information = Some(information);
                graph.add_node(node);
            }
            graph
                .constraints()
                .iter()
                .filter(|c| c.kind == ConstraintKind::Odometry)
                .map(|c| c.information)
                .collect::<Vec<_>>()
        };
        assert!(odometry(0.0).is_empty());
        assert_eq!(odometry(1.0), vec![information; 2]);
        assert_eq!(odometry(0.5), vec![information * 0.5; 2]);
    }

    #[test]
    fn batched_searches_give_the_graph_that_searches_at_once_give() {
        let cfg = PoseGraphConfig {
            optimize_every_n_nodes: 7,
            constraint_builder: ConstraintBuilderConfig {
                sampling_ratio: 1.0,
                threads: 1,
                fast_correlative: BranchAndBoundConfig {
                    linear_search_window: 0.5,
                    angular_search_window_deg: 10.0,
                    branch_and_bound_depth: 4,
                    level_step: 1,
                },
                ..Default::default()
            },
            ..Default::default()
        };
        // `flush_each`: every search runs as its node arrives (as the
        // worker does when it keeps up); otherwise they wait for the
        // optimisation, while later nodes' constraints go in.
        let run = |flush_each: bool| {
            let (submap, nodes) = room_inputs();
            let mut graph = PoseGraph::new(cfg.clone());
            let mut closures = Vec::new();
            for (i, node) in nodes.into_iter().enumerate() {
                closures.extend(graph.add_node(node).loop_closures);
                if i == 0 {
                    closures.extend(graph.finish_submap(submap.clone()).loop_closures);
                }
                if flush_each {
                    closures.extend(graph.flush().loop_closures);
                }
            }
            closures.extend(graph.optimize(true).loop_closures);
            let c = graph.constraints();
            let order: Vec<String> = c
                .iter()
                .map(|c| format!("{:?} {:?}-{:?}", c.kind, c.a, c.b))
                .collect();
            (closures, order, format!("{c:?}"), graph.node_poses())
        };
        let (at_once, batched) = (run(true), run(false));
        assert_eq!(
            at_once.0.len(),
            19,
            "every node but the first closes a loop"
        );
        assert_eq!(at_once.0, batched.0);
        assert_eq!(at_once.1, batched.1, "the constraints' order");
        assert!(at_once.2 == batched.2, "the constraints' values differ");
        assert_eq!(at_once.3, batched.3, "the optimised poses, to the bit");
    }
}
