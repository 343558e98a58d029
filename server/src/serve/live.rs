//! The latest state of a running session, built from engine events: submap
//! snapshots, node poses and the last optimisation. It lets the REST API
//! serve the map and trajectory of a session that is still running.

use std::collections::BTreeMap;
use std::sync::Arc;

use mapwright_engine::eval::write_tum;
use mapwright_engine::geometry::Rigid2;
use mapwright_engine::grid::ProbabilityGrid;
use mapwright_engine::grid::export::{OccupancyMap, merge};
use mapwright_engine::grid::submaps::Submap;
use mapwright_engine::slam::Event;

/// Insertions between submap snapshots sent by the engine.
pub const SNAPSHOT_EVERY: usize = 10;

/// What a session looks like so far.
#[derive(Debug, Default)]
pub struct LiveMap {
    /// Submaps by id: local pose, grid snapshot, scans, finished.
    submaps: BTreeMap<usize, (Rigid2, Arc<ProbabilityGrid>, usize, bool)>,
    /// Node local poses by node index, with their scan times.
    local_nodes: Vec<(i64, Rigid2)>,
    /// The last optimisation: node and submap global poses.
    optimized_nodes: Vec<(i64, Rigid2)>,
    optimized_submaps: Vec<Rigid2>,
}

impl LiveMap {
    /// Takes in one engine event.
    pub fn apply(&mut self, e: &Event) {
        match e {
            Event::SubmapUpdated {
                id,
                local_pose,
                num_range_data,
                finished,
                grid,
            } => {
                self.submaps
                    .insert(*id, (*local_pose, grid.clone(), *num_range_data, *finished));
            }
            Event::Pose {
                time_ns,
                local_pose,
                node: Some(n),
                ..
            } if *n == self.local_nodes.len() => self.local_nodes.push((*time_ns, *local_pose)),
            Event::GraphOptimized { nodes, submaps, .. } => {
                self.optimized_nodes.clone_from(nodes);
                self.optimized_submaps.clone_from(submaps);
            }
            _ => {}
        }
    }

    /// The local → global correction of the newest optimised node, applied
    /// to everything the optimiser has not seen yet.
    fn correction(&self) -> Rigid2 {
        let n = self.optimized_nodes.len();
        match (n.checked_sub(1), self.optimized_nodes.last()) {
            (Some(i), Some(&(_, global))) if i < self.local_nodes.len() => {
                global * self.local_nodes[i].1.inverse()
            }
            _ => Rigid2::identity(),
        }
    }

    /// Node poses: optimised where known, corrected local poses after.
    pub fn trajectory(&self) -> Vec<(i64, Rigid2)> {
        let c = self.correction();
        let mut out = self.optimized_nodes.clone();
        out.extend(
            self.local_nodes
                .iter()
                .skip(self.optimized_nodes.len())
                .map(|&(t, p)| (t, c * p)),
        );
        out
    }

    /// The trajectory in TUM format.
    pub fn trajectory_tum(&self) -> String {
        write_tum(&self.trajectory())
    }

    /// The map of the submaps so far, at their latest global poses; `None`
    /// before the first submap snapshot.
    pub fn map(&self) -> Option<OccupancyMap> {
        let c = self.correction();
        let submaps: Vec<Submap> = self
            .submaps
            .iter()
            .map(|(&id, (local_pose, grid, n, finished))| Submap {
                id,
                local_pose: *local_pose,
                grid: (**grid).clone(),
                num_range_data: *n,
                finished: *finished,
            })
            .collect();
        let first = submaps.first()?;
        let resolution = first.grid.limits().resolution;
        let poses: Vec<Rigid2> = submaps
            .iter()
            .map(|s| {
                self.optimized_submaps
                    .get(s.id)
                    .copied()
                    .unwrap_or(c * s.local_pose)
            })
            .collect();
        let refs: Vec<&Submap> = submaps.iter().collect();
        Some(merge(&refs, &poses, resolution))
    }
}
