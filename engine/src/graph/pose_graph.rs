//! The pose graph: trajectory nodes and submaps as variables, constraints
//! between them, periodic sparse pose adjustment.
//!
//! Constraints (Cartographer 2D's):
//! - intra-submap: a node in each submap it was inserted into, from local SLAM;
//! - loop closure: a node matched into an older finished submap (Huber loss);
//! - consecutive nodes: their local-SLAM relative pose, and the odometry
//!   increment when the log has odometry, weighted by the motion model's
//!   covariance when it reports one.

use std::collections::BTreeSet;
use std::sync::Arc;

use nalgebra::{Matrix3, Point2, Vector3};

use super::constraints::{ConstraintBuilderConfig, FixedRatioSampler, MatchableSubmap, match_node};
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
            let information = input
                .motion_information
                .unwrap_or_else(|| diag(w.odometry_translation_weight, w.odometry_rotation_weight));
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
        let searches: Vec<Search> = (0..self.submaps.len())
            .filter_map(|sid| self.sample_search(id, sid))
            .collect();
        update.loop_closures = self.search_loop_closures(&searches);
        self.nodes_since_optimization += 1;
        if self.cfg.optimize_every_n_nodes > 0
            && self.nodes_since_optimization >= self.cfg.optimize_every_n_nodes
        {
            update.optimized = Some(self.optimize(false));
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
        let searches: Vec<Search> = (0..self.nodes.len())
            .filter_map(|nid| self.sample_search(nid, sid))
            .collect();
        update.loop_closures = self.search_loop_closures(&searches);
        update
    }

    /// Whether to search node `nid` in submap `sid`: it must be finished,
    /// not hold the node, be near it, and be sampled. Called in a fixed
    /// order, since each call may advance the submap's sampler.
    fn sample_search(&mut self, nid: usize, sid: usize) -> Option<Search> {
        let cb = &self.cfg.constraint_builder;
        let s = &mut self.submaps[sid];
        if s.matchable.is_none() || s.nodes.contains(&nid) {
            return None;
        }
        let submap_from_node = s.global.inverse() * self.nodes[nid].global;
        if submap_from_node.translation.vector.norm() > cb.max_constraint_distance
            || !s.sampler.pulse()
        {
            return None;
        }
        Some(Search {
            nid,
            sid,
            submap_from_node,
        })
    }

    /// Runs the searches on the constraint builder's threads and adds a
    /// constraint for each match, in the searches' order: the graph is the
    /// same for any thread count.
    fn search_loop_closures(&mut self, searches: &[Search]) -> Vec<(usize, usize, f64)> {
        let cb = &self.cfg.constraint_builder;
        let (nodes, submaps) = (&self.nodes, &self.submaps);
        let found = parallel::map_in_order(searches, cb.threads, |q| {
            let matchable = submaps[q.sid].matchable.as_ref()?;
            match_node(matchable, &q.submap_from_node, &nodes[q.nid].points, cb)
        });
        let mut closures = Vec::new();
        for (q, found) in searches.iter().zip(found) {
            let Some(found) = found else { continue };
            self.constraints.push(GraphConstraint {
                kind: ConstraintKind::LoopClosure,
                a: Var::Submap(q.sid),
                b: Var::Node(q.nid),
                relative: found.relative,
                information: diag(
                    cb.loop_closure_translation_weight,
                    cb.loop_closure_rotation_weight,
                ),
                score: found.score,
            });
            closures.push((q.nid, q.sid, found.score));
        }
        closures
    }

    /// Runs sparse pose adjustment over all submaps and nodes; the first
    /// submap is held fixed.
    pub fn optimize(&mut self, final_run: bool) -> OptimizeSummary {
        self.nodes_since_optimization = 0;
        let ns = self.submaps.len();
        let index = |v: Var| match v {
            Var::Submap(i) => i,
            Var::Node(j) => ns + j,
        };
        let to_vec = |t: &Rigid2| {
            let (x, y, th) = xyt(t);
            Vector3::new(x, y, th)
        };
        let mut poses: Vec<Vector3<f64>> = self
            .submaps
            .iter()
            .map(|s| to_vec(&s.global))
            .chain(self.nodes.iter().map(|n| to_vec(&n.global)))
            .collect();
        let mut fixed = vec![false; poses.len()];
        if let Some(f) = fixed.first_mut() {
            *f = true;
        }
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
        let cfg = if final_run {
            &self.cfg.final_optimizer
        } else {
            &self.cfg.optimizer
        };
        let summary = optimize(&mut poses, &fixed, &constraints, cfg);
        for (s, p) in self.submaps.iter_mut().zip(&poses) {
            s.global = rigid(p.x, p.y, p.z);
        }
        for (n, p) in self.nodes.iter_mut().zip(&poses[ns..]) {
            n.global = rigid(p.x, p.y, p.z);
        }
        self.last_summary = summary;
        summary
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
