//! Submaps: a scan is inserted into the two active submaps; once the newer
//! one has `num_range_data` scans a third is started and the oldest, then at
//! twice that, is finished; when the trajectory ends, both are. Matching is
//! against the oldest active submap, the one with most data (Cartographer's
//! `ActiveSubmaps2D`).

use std::sync::Arc;

use nalgebra::Point2;

use super::ProbabilityGrid;
use super::insert::{InserterConfig, RangeDataInserter};
use crate::geometry::{Rigid2, rigid};
use crate::sensor::RangeData;

/// Submap parameters.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SubmapsConfig {
    /// Scans after which a new submap is started (a submap holds twice this).
    pub num_range_data: usize,
    /// Cell size, metres.
    pub resolution: f64,
    /// Odds updates.
    pub inserter: InserterConfig,
}

impl Default for SubmapsConfig {
    fn default() -> Self {
        Self {
            num_range_data: 90,
            resolution: 0.05,
            inserter: InserterConfig::default(),
        }
    }
}

/// One submap: a probability grid in the local frame.
#[derive(Debug, Clone)]
pub struct Submap {
    /// Index in the trajectory, from 0.
    pub id: usize,
    /// The submap's pose in the local frame: the translation of the first
    /// scan's origin (no rotation, as in Cartographer 2D). The grid itself
    /// is kept in local-frame coordinates.
    pub local_pose: Rigid2,
    /// The grid, in local-frame coordinates. Shared, so that a snapshot or
    /// a finished submap reaches the graph and the event sinks without a
    /// copy; an insertion copies it only while a snapshot is still held.
    pub grid: Arc<ProbabilityGrid>,
    /// Scans inserted.
    pub num_range_data: usize,
    /// No more scans will be inserted.
    pub finished: bool,
}

/// What an insertion did.
#[derive(Debug, Default)]
pub struct InsertionResult {
    /// Ids of the submaps the scan went into.
    pub inserted_into: Vec<usize>,
    /// The submap finished by this insertion, cropped, if any.
    pub finished: Option<Arc<Submap>>,
    /// A submap started by this insertion.
    pub started: Option<usize>,
}

/// Range data a submap could not hold: a point lay farther from it than a
/// grid may grow (the pose jumped).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BeyondSubmap {
    /// The submap.
    pub submap: usize,
}

/// A submap marked finished, its grid cropped to what it saw.
fn finish(mut submap: Submap) -> Arc<Submap> {
    submap.finished = true;
    submap.grid = Arc::new(submap.grid.cropped(2));
    Arc::new(submap)
}

/// The active submaps of one trajectory.
#[derive(Debug)]
pub struct ActiveSubmaps {
    config: SubmapsConfig,
    inserter: RangeDataInserter,
    submaps: Vec<Submap>,
    next_id: usize,
}

impl ActiveSubmaps {
    /// No submaps yet.
    pub fn new(config: SubmapsConfig) -> Self {
        let inserter = RangeDataInserter::new(&config.inserter);
        Self {
            config,
            inserter,
            submaps: Vec::new(),
            next_id: 0,
        }
    }

    /// The submap to match against: the oldest active one.
    pub fn matching_submap(&self) -> Option<&Submap> {
        self.submaps.first()
    }

    /// The active submaps, oldest first.
    pub fn active(&self) -> &[Submap] {
        &self.submaps
    }

    /// Inserts range data given in the local frame; changes nothing and
    /// names the submap if one could not hold it within
    /// [`MAX_SIDE_CELLS`](super::MAX_SIDE_CELLS).
    pub fn insert(&mut self, data: &RangeData) -> Result<InsertionResult, BeyondSubmap> {
        let mut result = InsertionResult::default();
        let new = self
            .submaps
            .last()
            .is_none_or(|s| s.num_range_data >= self.config.num_range_data)
            .then(|| ProbabilityGrid::new(data.origin, self.config.resolution, 100, 100));
        let beyond = self
            .submaps
            .iter()
            .map(|s| (s.id, &*s.grid))
            .chain(new.as_ref().map(|g| (self.next_id, g)))
            .find(|(_, g)| !g.can_include(data.points()));
        if let Some((submap, _)) = beyond {
            return Err(BeyondSubmap { submap });
        }
        if let Some(grid) = new {
            self.start_submap(data.origin, grid);
            result.started = Some(self.next_id - 1);
        }
        for s in &mut self.submaps {
            self.inserter.insert(data, Arc::make_mut(&mut s.grid));
            s.num_range_data += 1;
            result.inserted_into.push(s.id);
        }
        if self.submaps[0].num_range_data >= 2 * self.config.num_range_data {
            result.finished = Some(finish(self.submaps.remove(0)));
        }
        Ok(result)
    }

    /// Finishes the active submaps, oldest first: the trajectory has ended,
    /// so no more scans will go into them.
    pub fn finish_all(&mut self) -> Vec<Arc<Submap>> {
        self.submaps.drain(..).map(finish).collect()
    }

    /// Starts a submap at `origin` with `grid`: 100 × 100 cells, as
    /// Cartographer's, grown as needed.
    fn start_submap(&mut self, origin: Point2<f64>, grid: ProbabilityGrid) {
        self.submaps.push(Submap {
            id: self.next_id,
            local_pose: rigid(origin.x, origin.y, 0.0),
            grid: Arc::new(grid),
            num_range_data: 0,
            finished: false,
        });
        self.next_id += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn submaps_overlap_and_finish_at_twice_num_range_data() {
        let config = SubmapsConfig {
            num_range_data: 3,
            ..Default::default()
        };
        let mut a = ActiveSubmaps::new(config);
        let data = RangeData {
            origin: Point2::origin(),
            returns: vec![Point2::new(1.0, 0.0)],
            misses: vec![],
        };
        let mut finished = vec![];
        let mut into = vec![];
        for _ in 0..8 {
            let r = a.insert(&data).unwrap();
            into.push(r.inserted_into.clone());
            if let Some(f) = r.finished {
                finished.push((f.id, f.num_range_data));
            }
        }
        assert_eq!(into[0], vec![0]);
        assert_eq!(into[3], vec![0, 1]);
        assert_eq!(into[6], vec![1, 2]);
        assert_eq!(finished, vec![(0, 6)]);
        assert_eq!(a.matching_submap().map(|s| s.id), Some(1));
    }

    #[test]
    fn data_beyond_a_submap_changes_nothing() {
        let mut a = ActiveSubmaps::new(SubmapsConfig::default());
        let at = |x: f64| RangeData {
            origin: Point2::new(x, 0.0),
            returns: vec![Point2::new(x + 1.0, 0.0)],
            misses: vec![],
        };
        a.insert(&at(0.0)).unwrap();
        let grid = a.active()[0].grid.clone();
        assert_eq!(a.insert(&at(1e4)).unwrap_err(), BeyondSubmap { submap: 0 });
        assert_eq!(a.active().len(), 1);
        assert_eq!(a.active()[0].num_range_data, 1);
        assert!(
            Arc::ptr_eq(&a.active()[0].grid, &grid),
            "the grid was copied"
        );
        // A scan that is itself wider than a grid may grow, in a new submap.
        let mut b = ActiveSubmaps::new(SubmapsConfig::default());
        let wide = RangeData {
            returns: vec![Point2::new(1e4, 0.0)],
            ..at(0.0)
        };
        assert_eq!(b.insert(&wide).unwrap_err(), BeyondSubmap { submap: 0 });
        assert!(b.active().is_empty());
    }
}
