//! Loop-closure constraint search: a node's scan matched against a finished
//! submap by branch and bound, refined by least squares (Cartographer's
//! `ConstraintBuilder2D`, local search only: one trajectory).

use std::sync::Arc;

use nalgebra::Point2;

use crate::geometry::Rigid2;
use crate::grid::submaps::Submap;
use crate::matching::branch_and_bound::{self, BranchAndBoundConfig, PrecomputedGrids};
use crate::matching::least_squares::{self, LeastSquaresConfig};

/// Constraint search parameters (Cartographer's `constraint_builder`).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ConstraintBuilderConfig {
    /// Fraction of node–submap pairs tried.
    pub sampling_ratio: f64,
    /// Pairs farther apart than this are not tried, metres.
    pub max_constraint_distance: f64,
    /// Lowest branch-and-bound score accepted.
    pub min_score: f64,
    /// The branch-and-bound window.
    pub fast_correlative: BranchAndBoundConfig,
    /// The refinement (Cartographer: translation 10, rotation 1, 10 iterations).
    pub refinement: LeastSquaresConfig,
    /// Weight of loop-closure translation.
    pub loop_closure_translation_weight: f64,
    /// Weight of loop-closure rotation.
    pub loop_closure_rotation_weight: f64,
    /// Threads for the searches: the pose-graph worker's own and
    /// `threads − 1` helpers; 0 (the default): helpers from one share of a
    /// helper per core but one, held by the searches of every session in
    /// the process at once (Cartographer runs them on a pool of its own).
    /// A batch is the searches for a new node, or for all nodes against a
    /// newly finished submap. The result does not depend on it.
    pub threads: usize,
}

impl Default for ConstraintBuilderConfig {
    fn default() -> Self {
        Self {
            sampling_ratio: 0.3,
            max_constraint_distance: 15.0,
            min_score: 0.55,
            fast_correlative: BranchAndBoundConfig::default(),
            refinement: LeastSquaresConfig {
                occupied_space_weight: 20.0,
                translation_weight: 10.0,
                rotation_weight: 1.0,
                max_iterations: 10,
            },
            loop_closure_translation_weight: 1.1e4,
            loop_closure_rotation_weight: 1e5,
            threads: 0,
        }
    }
}

/// Cartographer's `FixedRatioSampler`: pulses so that the fraction of
/// accepted calls approaches `ratio`, deterministically.
#[derive(Debug, Clone, Default)]
pub struct FixedRatioSampler {
    ratio: f64,
    pulses: u64,
    samples: u64,
}

impl FixedRatioSampler {
    /// A sampler accepting `ratio` of the calls.
    pub fn new(ratio: f64) -> Self {
        Self {
            ratio,
            pulses: 0,
            samples: 0,
        }
    }

    /// Whether this call is sampled.
    pub fn pulse(&mut self) -> bool {
        self.pulses += 1;
        if (self.samples as f64) / (self.pulses as f64) < self.ratio {
            self.samples += 1;
            return true;
        }
        false
    }
}

/// A finished submap ready for loop closure.
#[derive(Debug)]
pub struct MatchableSubmap {
    /// The submap.
    pub submap: Arc<Submap>,
    /// Its branch-and-bound grid stack.
    pub grids: PrecomputedGrids,
}

impl MatchableSubmap {
    /// Precomputes the grid stack.
    pub fn new(submap: Arc<Submap>, cfg: &ConstraintBuilderConfig) -> Self {
        let fast = &cfg.fast_correlative;
        let grids =
            PrecomputedGrids::new(&submap.grid, fast.branch_and_bound_depth, fast.level_step);
        Self { submap, grids }
    }
}

/// A found loop closure: the node's pose in the submap's frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FoundConstraint {
    /// Pose of the node in the submap frame.
    pub relative: Rigid2,
    /// Branch-and-bound score.
    pub score: f64,
}

/// Tries to match `points` (node frame) into `submap`, starting from the
/// estimated relative pose `submap_from_node`.
pub fn match_node(
    submap: &MatchableSubmap,
    submap_from_node: &Rigid2,
    points: &[Point2<f64>],
    cfg: &ConstraintBuilderConfig,
) -> Option<FoundConstraint> {
    // Grid coordinates are local-frame: grid_from_node = L · submap_from_node.
    let local = submap.submap.local_pose;
    let initial = local * submap_from_node;
    let found = branch_and_bound::search(
        &submap.grids,
        &initial,
        points,
        cfg.min_score,
        &cfg.fast_correlative,
    )?;
    let refined = least_squares::match_scan(
        &submap.submap.grid,
        &found.pose,
        &found.pose,
        points,
        None,
        &cfg.refinement,
    );
    Some(FoundConstraint {
        relative: local.inverse() * refined.pose,
        score: found.score,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sampler_hits_its_ratio() {
        let mut s = FixedRatioSampler::new(0.3);
        let hits = (0..1000).filter(|_| s.pulse()).count();
        assert_eq!(hits, 300);
    }
}
