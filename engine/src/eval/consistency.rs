//! How self-consistent a map is, without a reference: the mean map entropy
//! (MME, Razlaws et al., "Entropy-based evaluation of 3D LiDAR SLAM",
//! 2016) of the scans' returns placed at a trajectory's poses.
//!
//! Around each point the returns within a radius are summarised by their
//! covariance Σ, and the point scores the differential entropy of a
//! Gaussian with that covariance, ln(2πe) + ½ ln det Σ (nats). Along a wall
//! Σ spans the wall's length and its thickness; a misplaced scan thickens
//! the wall and raises the score. Lower is crisper. The figure compares
//! trajectories of the same scans (two modes, or an estimate and a
//! reference); it is no absolute measure.

use std::collections::HashMap;

use nalgebra::{Matrix2, Point2};

use crate::geometry::Rigid2;
use crate::logs::select::{SelectOptions, Selection};
use crate::logs::{LogError, LogReader, MessageData};
use crate::sensor::Extrinsics;
use crate::sensor::filters::{RangeFilterConfig, range_filter};

/// Settings of the mean map entropy.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EntropyConfig {
    /// Neighbourhood radius, m.
    pub radius: f64,
    /// A point with fewer neighbours (itself included) is not scored.
    pub min_neighbours: usize,
    /// At most this many points are scored, evenly spread over the cloud
    /// (every point still counts as a neighbour): the cost is bounded and
    /// the figure steady.
    pub max_scored: usize,
}

impl Default for EntropyConfig {
    fn default() -> Self {
        Self {
            // Razlaws et al.'s radius: it spans a wall's thickness and the
            // few centimetres a misplaced scan adds (0.1 m judged only the
            // scan matcher's local fit on mit-csail; see docs/EXPERIMENTS.md).
            radius: 0.3,
            min_neighbours: 5,
            max_scored: 20_000,
        }
    }
}

/// The mean map entropy of a point cloud.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct MapEntropy {
    /// Points in the cloud.
    pub points: usize,
    /// Points scored (enough neighbours, a non-degenerate Σ).
    pub scored: usize,
    /// Their mean entropy, nats; lower is crisper.
    pub mean_entropy: f64,
}

/// The mean map entropy of `points`; `None` if no point could be scored.
///
/// ```
/// use mapwright_engine::eval::consistency::{EntropyConfig, mean_map_entropy};
/// use nalgebra::Point2;
/// // Two scans of a wall, one 2 cm off: the pair is less crisp than one.
/// let wall = |dy: f64| (0..200).map(move |i| Point2::new(i as f64 * 0.01, dy + 0.003 * ((i * 7 % 5) as f64)));
/// let one: Vec<_> = wall(0.0).chain(wall(0.0)).collect();
/// let two: Vec<_> = wall(0.0).chain(wall(0.02)).collect();
/// let cfg = EntropyConfig::default();
/// assert!(mean_map_entropy(&two, &cfg).unwrap().mean_entropy
///     > mean_map_entropy(&one, &cfg).unwrap().mean_entropy);
/// ```
pub fn mean_map_entropy(points: &[Point2<f64>], cfg: &EntropyConfig) -> Option<MapEntropy> {
    let r = cfg.radius;
    if !(r.is_finite() && r > 0.0) || points.is_empty() {
        return None;
    }
    let cell = |p: &Point2<f64>| ((p.x / r).floor() as i64, (p.y / r).floor() as i64);
    let mut grid: HashMap<(i64, i64), Vec<usize>> = HashMap::new();
    for (i, p) in points.iter().enumerate() {
        if p.x.is_finite() && p.y.is_finite() {
            grid.entry(cell(p)).or_default().push(i);
        }
    }
    let stride = points.len().div_ceil(cfg.max_scored.max(1));
    let (mut sum, mut scored) = (0.0, 0usize);
    for p in points.iter().step_by(stride) {
        if !(p.x.is_finite() && p.y.is_finite()) {
            continue;
        }
        let (cx, cy) = cell(p);
        // Moments about the query point, for precision far from the origin.
        let (mut n, mut sx, mut sy, mut sxx, mut sxy, mut syy) = (0usize, 0.0, 0.0, 0.0, 0.0, 0.0);
        for gx in cx - 1..=cx + 1 {
            for gy in cy - 1..=cy + 1 {
                for &j in grid.get(&(gx, gy)).map_or(&[][..], Vec::as_slice) {
                    let d = points[j] - p;
                    if d.norm_squared() <= r * r {
                        n += 1;
                        sx += d.x;
                        sy += d.y;
                        sxx += d.x * d.x;
                        sxy += d.x * d.y;
                        syy += d.y * d.y;
                    }
                }
            }
        }
        if n < cfg.min_neighbours.max(2) {
            continue;
        }
        let k = n as f64;
        let (mx, my) = (sx / k, sy / k);
        let cov = Matrix2::new(
            sxx / k - mx * mx,
            sxy / k - mx * my,
            sxy / k - mx * my,
            syy / k - my * my,
        );
        let det = cov.determinant();
        // Coincident or exactly collinear neighbours say nothing about spread.
        if det > 1e-18 {
            sum += (2.0 * std::f64::consts::PI * std::f64::consts::E).ln() + 0.5 * det.ln();
            scored += 1;
        }
    }
    (scored > 0).then(|| MapEntropy {
        points: points.len(),
        scored,
        mean_entropy: sum / scored as f64,
    })
}

/// A scan's stamp and its returns in the tracking frame.
pub type StampedPoints = (i64, Vec<Point2<f64>>);

/// Every scan of a log's selected scan stream, read as the SLAM pipeline
/// reads it (`select`: the stream chosen, time order, late messages
/// dropped): the stamp the log gives it (the one trajectories are written
/// with) and its returns in the tracking frame, range-filtered with `range`
/// and placed by the log's static transforms.
pub fn read_scans(
    reader: Box<dyn LogReader + '_>,
    select: SelectOptions,
    range: &RangeFilterConfig,
) -> Result<Vec<StampedPoints>, LogError> {
    let mut selection = Selection::new(reader, select);
    let mut extrinsics = Extrinsics::default();
    let mut scans = Vec::new();
    while let Some(m) = selection.next_message()? {
        match &m.data {
            MessageData::Transforms {
                is_static: true,
                transforms,
            } => extrinsics.add(transforms),
            MessageData::Scan(s) => {
                let (data, _) = range_filter(s, &extrinsics.of(&s.frame_id), range, None);
                scans.push((m.logged_ns(), data.returns));
            }
            _ => {}
        }
    }
    Ok(scans)
}

/// The returns of `scans` placed at `pose(stamp)`; scans without a pose are
/// left out.
pub fn place(scans: &[StampedPoints], pose: impl Fn(i64) -> Option<Rigid2>) -> Vec<Point2<f64>> {
    scans
        .iter()
        .filter_map(|(t, points)| Some((pose(*t)?, points)))
        .flat_map(|(p, points)| points.iter().map(move |q| p * q))
        .collect()
}

/// The mean map entropy of `scans` placed at `pose(stamp)`.
pub fn entropy_at(
    scans: &[StampedPoints],
    pose: impl Fn(i64) -> Option<Rigid2>,
    cfg: &EntropyConfig,
) -> Option<MapEntropy> {
    mean_map_entropy(&place(scans, pose), cfg)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::rigid;
    use rand::{SeedableRng, rngs::StdRng};
    use rand_distr::{Distribution, Normal};

    #[test]
    fn a_gaussian_blob_scores_its_closed_form_entropy() {
        // σ well inside the radius: truncation is negligible and the
        // estimate is the entropy of N(0, σ² I), ln(2πe σ²).
        let sigma = 0.01;
        let normal = Normal::new(0.0, sigma).unwrap();
        let mut rng = StdRng::seed_from_u64(7);
        let points: Vec<Point2<f64>> = (0..4000)
            .map(|_| {
                Point2::new(
                    5.0 + normal.sample(&mut rng),
                    -3.0 + normal.sample(&mut rng),
                )
            })
            .collect();
        let e = mean_map_entropy(&points, &EntropyConfig::default()).unwrap();
        let truth = (2.0 * std::f64::consts::PI * std::f64::consts::E * sigma * sigma).ln();
        assert_eq!(e.points, 4000);
        assert!(e.scored > 3900, "{e:?}");
        // Points at the blob's rim see a lopsided neighbourhood, which
        // lowers their spread a little.
        assert!(
            (e.mean_entropy - truth).abs() < 0.1,
            "{} vs {truth}",
            e.mean_entropy
        );
    }

    #[test]
    fn misplaced_scans_of_a_room_score_higher() {
        // A 6 m × 4 m room seen from ten poses; the scans at the true poses,
        // then at poses 1° and 3 cm off, alternately.
        let noise = Normal::new(0.0, 0.005).unwrap();
        let mut rng = StdRng::seed_from_u64(3);
        let room: Vec<Point2<f64>> = (0..600)
            .map(|i| {
                let s = i as f64 / 600.0 * 20.0;
                let (x, y) = match s {
                    s if s < 6.0 => (s, 0.0),
                    s if s < 10.0 => (6.0, s - 6.0),
                    s if s < 16.0 => (16.0 - s, 4.0),
                    s => (0.0, 20.0 - s),
                };
                Point2::new(x, y)
            })
            .collect();
        let poses: Vec<Rigid2> = (0..10)
            .map(|k| rigid(1.0 + 0.4 * k as f64, 2.0, 0.1 * k as f64))
            .collect();
        // Each scan in its own frame, with range noise.
        let scans: Vec<StampedPoints> = poses
            .iter()
            .enumerate()
            .map(|(k, pose)| {
                let local = room
                    .iter()
                    .map(|p| {
                        pose.inverse()
                            * Point2::new(
                                p.x + noise.sample(&mut rng),
                                p.y + noise.sample(&mut rng),
                            )
                    })
                    .collect();
                (k as i64, local)
            })
            .collect();
        let at = |t: i64| poses.get(t as usize).copied();
        let off = |t: i64| {
            let sign = if t % 2 == 0 { 1.0 } else { -1.0 };
            at(t).map(|p| p * rigid(0.03 * sign, 0.0, sign * 1f64.to_radians()))
        };
        let cfg = EntropyConfig::default();
        let crisp = mean_map_entropy(&place(&scans, at), &cfg).unwrap();
        let blurred = mean_map_entropy(&place(&scans, off), &cfg).unwrap();
        assert_eq!(crisp.points, 6000);
        assert!(
            blurred.mean_entropy > crisp.mean_entropy + 0.3,
            "{crisp:?} vs {blurred:?}"
        );
        // A scan without a pose is left out.
        assert_eq!(
            place(&scans, |t| (t < 5).then(|| at(t)).flatten()).len(),
            3000
        );
    }

    #[test]
    fn nothing_to_score_is_none() {
        let cfg = EntropyConfig::default();
        assert_eq!(mean_map_entropy(&[], &cfg), None);
        // Far-apart points have no neighbours; NaN is ignored.
        let sparse: Vec<Point2<f64>> = (0..10).map(|i| Point2::new(i as f64, 0.0)).collect();
        assert_eq!(mean_map_entropy(&sparse, &cfg), None);
        let nan = vec![Point2::new(f64::NAN, 0.0); 10];
        assert_eq!(mean_map_entropy(&nan, &cfg), None);
    }
}
