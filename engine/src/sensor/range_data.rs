//! A scan as points: where the beams hit (returns) and where no-return beams
//! are taken to end (misses), with the sensor origin they were cast from.

use nalgebra::Point2;

use crate::geometry::Rigid2;

/// Points of one scan in a frame, with the origin of their rays.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RangeData {
    /// The sensor's position in this frame.
    pub origin: Point2<f64>,
    /// Beam end points of returns.
    pub returns: Vec<Point2<f64>>,
    /// End points of no-return beams, cut at `missing_data_ray_length`.
    pub misses: Vec<Point2<f64>>,
}

impl RangeData {
    /// The same data in another frame: every point mapped through `t`.
    pub fn transformed(&self, t: &Rigid2) -> Self {
        Self {
            origin: t * self.origin,
            returns: self.returns.iter().map(|p| t * p).collect(),
            misses: self.misses.iter().map(|p| t * p).collect(),
        }
    }

    /// Every point the data touches: the origin, the returns and the misses.
    pub fn points(&self) -> impl Iterator<Item = Point2<f64>> + '_ {
        std::iter::once(self.origin)
            .chain(self.returns.iter().copied())
            .chain(self.misses.iter().copied())
    }
}
