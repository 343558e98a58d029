//! Screening (paper eqs. 24–25): which of a scan's weighted centroids the
//! matcher gets, and at what weight. Four ways to cut them to the target
//! count ([`Resampling`]), and the floor that tops a cut up when it leaves
//! too few distinct points.

use std::collections::HashMap;

use nalgebra::{Matrix3, Point2, Vector2, Vector3};

use super::WeightedVoxelConfig;
use crate::sensor::filters::{AdaptiveVoxelConfig, coarsest_keeping, voxel_key};

/// How the screened centroids are cut down to the target count.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Resampling {
    /// Systematic (low-variance) resampling by weight; a centroid drawn
    /// more than once is kept once and weighs its draws, as a particle
    /// filter's resampled particles do.
    #[default]
    Systematic,
    /// The `target_points` heaviest centroids; of those tied at the cut,
    /// evenly spaced ones in beam order.
    TopK,
    /// Geometric-stability (covariance) sampling, Gelfand et al. 2003:
    /// centroids chosen so that the pose's translation and rotation stay
    /// constrained alike — the points a 30 % cut can least spare (a
    /// corridor's end walls, far walls seen at a slant) go last.
    Stability,
    /// Spread in space, as the baseline's adaptive voxel filter spreads its
    /// points: the heaviest centroid of each coarse voxel, at the coarsest
    /// edge (at most the adaptive filter's 0.5 m) that keeps the target,
    /// then the heaviest of those down to the target.
    Spatial,
}

/// The centroids that survive screening, ascending by index, each with
/// its weight in the matcher before normalising: its own weight, or, after
/// systematic resampling, the weight its draws carry. Below the floor the
/// heaviest of the rest top the kept ones up, at their own weights: the
/// draws' weights stay, so the floor does not undo the resampling.
/// `normal` gives a centroid's surface normal (stability sampling only).
pub(super) fn screen(
    weights: &[f64],
    centroids: &[Point2<f64>],
    normal: impl Fn(usize) -> Vector2<f64>,
    cfg: &WeightedVoxelConfig,
) -> Vec<(usize, f64)> {
    let n = weights.len();
    let floor = cfg.min_points.min(n);
    let mean = weights.iter().sum::<f64>() / n.max(1) as f64;
    let own = |kept: Vec<usize>| -> Vec<(usize, f64)> {
        kept.into_iter().map(|i| (i, weights[i])).collect()
    };
    let candidates: Vec<usize> = (0..n)
        .filter(|&i| weights[i] > 0.0 && weights[i] >= cfg.min_relative_weight * mean)
        .collect();
    let k = cfg.target_points;
    let kept = if candidates.len() <= k {
        own(candidates)
    } else {
        match cfg.resampling {
            Resampling::TopK => own(heaviest(&candidates, weights, k)),
            Resampling::Systematic => systematic(&candidates, weights, k),
            Resampling::Stability => own(stable(&candidates, centroids, normal, k)),
            Resampling::Spatial => own(spread(&candidates, weights, centroids, k)),
        }
    };
    if kept.len() < floor {
        let mut rest: Vec<usize> = (0..n).collect();
        rest.retain(|i| kept.binary_search_by_key(i, |&(j, _)| j).is_err());
        let mut topped = kept;
        topped.extend(own(heaviest(&rest, weights, floor - topped.len())));
        topped.sort_unstable_by_key(|&(i, _)| i);
        return topped;
    }
    kept
}

/// The surface normal at `c` from its neighbours in beam order (the
/// perpendicular of the chord through them), or the beam's direction back
/// to the sensor for a lone return.
pub(super) fn surface_normal(
    c: &Point2<f64>,
    before: Option<&Point2<f64>>,
    after: Option<&Point2<f64>>,
) -> Vector2<f64> {
    let chord = match (before, after) {
        (Some(a), Some(b)) => b - a,
        (Some(a), None) => c - a,
        (None, Some(b)) => b - c,
        (None, None) => Vector2::zeros(),
    };
    Vector2::new(-chord.y, chord.x)
        .try_normalize(1e-9)
        .or_else(|| (-c.coords).try_normalize(1e-12))
        .unwrap_or_else(Vector2::x)
}

/// Covariance sampling (Gelfand, Ikemoto, Rusinkiewicz, Levoy 2003): each
/// point constrains the pose along `[n, (p × n) / L]` (its normal and the
/// torque about the sensor, `L` the mean range making radians comparable
/// to metres). The constraint covariance's eigenvectors are its directions;
/// points are taken in turn for the direction constrained least so far, the
/// one constraining it most first. Returns `k` of `candidates`, ascending.
fn stable(
    candidates: &[usize],
    centroids: &[Point2<f64>],
    normal: impl Fn(usize) -> Vector2<f64>,
    k: usize,
) -> Vec<usize> {
    let length = candidates
        .iter()
        .map(|&i| centroids[i].coords.norm())
        .sum::<f64>()
        / candidates.len().max(1) as f64;
    let vs: Vec<Vector3<f64>> = candidates
        .iter()
        .map(|&i| {
            let (p, n) = (centroids[i], normal(i));
            Vector3::new(n.x, n.y, (p.x * n.y - p.y * n.x) / length.max(1e-9))
        })
        .collect();
    let cov = vs
        .iter()
        .fold(Matrix3::zeros(), |m, v| m + v * v.transpose());
    let axes = nalgebra::SymmetricEigen::new(cov).eigenvectors;
    // Each candidate's constraint along each direction, computed once.
    let along: Vec<Vector3<f64>> = vs.iter().map(|v| axes.transpose() * v).collect();
    // Per direction, candidates by how much they constrain it, most first.
    let queues: Vec<Vec<usize>> = (0..3)
        .map(|d| {
            let mut order: Vec<usize> = (0..vs.len()).collect();
            order.sort_by(|&a, &b| {
                along[b][d]
                    .abs()
                    .total_cmp(&along[a][d].abs())
                    .then(a.cmp(&b))
            });
            order
        })
        .collect();
    let mut taken = vec![false; vs.len()];
    let mut heads = [0usize; 3];
    let mut totals = [0.0f64; 3];
    let mut out = Vec::with_capacity(k);
    while out.len() < k.min(vs.len()) {
        let d = (0..3)
            .min_by(|&a, &b| totals[a].total_cmp(&totals[b]))
            .unwrap_or(0);
        while taken[queues[d][heads[d]]] {
            heads[d] += 1;
        }
        let j = queues[d][heads[d]];
        taken[j] = true;
        for (e, total) in totals.iter_mut().enumerate() {
            *total += along[j][e].powi(2);
        }
        out.push(candidates[j]);
    }
    out.sort_unstable();
    out
}

/// The `k` heaviest of `candidates` (ascending by index), ties at the cut
/// taken evenly spaced among themselves: with every weight equal (the
/// weighting terms off) that spreads the points over the scan instead of
/// keeping its first `k` in beam order.
fn heaviest(candidates: &[usize], weights: &[f64], k: usize) -> Vec<usize> {
    if candidates.len() <= k {
        return candidates.to_vec();
    }
    let mut by_weight: Vec<f64> = candidates.iter().map(|&i| weights[i]).collect();
    by_weight.sort_by(|a, b| b.total_cmp(a));
    let cut = by_weight[k.saturating_sub(1)];
    let mut kept: Vec<usize> = candidates
        .iter()
        .copied()
        .filter(|&i| weights[i] > cut)
        .collect();
    let mut tied: Vec<usize> = candidates
        .iter()
        .copied()
        .filter(|&i| weights[i] == cut)
        .collect();
    // In index order whatever order the candidates came in (a hash map's,
    // for the spatial screening); `need` ≤ `tied.len()` (less only were a
    // weight NaN), so the middles of `need` equal parts are distinct.
    tied.sort_unstable();
    let need = (k - kept.len()).min(tied.len());
    kept.extend((0..need).map(|j| tied[(2 * j + 1) * tied.len() / (2 * need)]));
    kept.sort_unstable();
    kept
}

/// The heaviest of `candidates` in each voxel of the coarsest edge that
/// keeps `k` (the adaptive voxel filter's search), cut to the `k` heaviest.
fn spread(
    candidates: &[usize],
    weights: &[f64],
    centroids: &[Point2<f64>],
    k: usize,
) -> Vec<usize> {
    let heaviest_per_voxel = |edge: f64| {
        let mut best: HashMap<(i64, i64), usize> = HashMap::with_capacity(candidates.len());
        for &i in candidates {
            best.entry(voxel_key(&centroids[i], edge))
                .and_modify(|b| {
                    if weights[i] > weights[*b] {
                        *b = i;
                    }
                })
                .or_insert(i);
        }
        best.into_values().collect::<Vec<usize>>()
    };
    let max_edge = AdaptiveVoxelConfig::default().max_length;
    heaviest(
        &coarsest_keeping(max_edge, k, heaviest_per_voxel),
        weights,
        k,
    )
}

/// Systematic resampling of `k` draws from `candidates` by weight: each
/// drawn index once, with the weight its draws carry (draws × the step
/// between draws, in expectation its own weight).
fn systematic(candidates: &[usize], weights: &[f64], k: usize) -> Vec<(usize, f64)> {
    let total: f64 = candidates.iter().map(|&i| weights[i]).sum();
    if total <= 0.0 || k == 0 {
        return Vec::new();
    }
    let step = total / k as f64;
    let mut next = 0.5 * step;
    let mut cumulative = 0.0;
    let mut out = Vec::with_capacity(k);
    for &i in candidates {
        cumulative += weights[i];
        let mut draws = 0.0;
        while cumulative > next {
            draws += 1.0;
            next += step;
        }
        if draws > 0.0 {
            out.push((i, draws * step));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn screening_hits_the_target_and_respects_the_floor() {
        let weights: Vec<f64> = (0..1000).map(|i| 1.0 + (i % 7) as f64).collect();
        // A circle of centroids, so every one has a normal.
        let centroids: Vec<Point2<f64>> = (0..1000)
            .map(|i| {
                let a = i as f64 * std::f64::consts::TAU / 1000.0;
                Point2::new(3.0 * a.cos(), 3.0 * a.sin())
            })
            .collect();
        let normals: Vec<Vector2<f64>> = centroids.iter().map(|c| -c.coords / 3.0).collect();
        for resampling in [
            Resampling::Systematic,
            Resampling::TopK,
            Resampling::Stability,
            Resampling::Spatial,
        ] {
            let c = WeightedVoxelConfig {
                target_points: 100,
                min_points: 60,
                resampling,
                ..WeightedVoxelConfig::default()
            };
            let kept = screen(&weights, &centroids, |i| normals[i], &c);
            assert!(
                kept.len() <= 100 && kept.len() >= 60,
                "{resampling:?}: {}",
                kept.len()
            );
            assert!(kept.windows(2).all(|w| w[0].0 < w[1].0));
        }
        // Everything below the relative threshold: the floor still holds.
        let mut w = vec![1e-6; 300];
        w[0] = 1.0;
        let c = WeightedVoxelConfig {
            min_points: 50,
            ..WeightedVoxelConfig::default()
        };
        assert_eq!(screen(&w, &centroids[..300], |i| normals[i], &c).len(), 50);
    }

    #[test]
    fn top_k_keeps_the_heaviest_and_spreads_its_ties() {
        // Weights 2 on every 50th of 300 centroids, 1 elsewhere: the six
        // heavy ones are kept, and the 54 lighter ones needed for 60 are
        // spread over the rest, not the first 54 in beam order.
        let weights: Vec<f64> = (0..300)
            .map(|i| if i % 50 == 7 { 2.0 } else { 1.0 })
            .collect();
        let all: Vec<usize> = (0..300).collect();
        let kept = heaviest(&all, &weights, 60);
        assert_eq!(kept.len(), 60);
        assert!(kept.windows(2).all(|w| w[0] < w[1]), "ascending, distinct");
        assert!((0..6).all(|h| kept.contains(&(50 * h + 7))));
        let gaps: Vec<usize> = kept.windows(2).map(|w| w[1] - w[0]).collect();
        assert!(gaps.iter().all(|&g| g <= 6), "{gaps:?}");
        assert!(
            kept[0] <= 6 && kept[59] >= 293,
            "{} … {}",
            kept[0],
            kept[59]
        );
        // All alike: evenly spaced; fewer than k: all of them.
        let alike = heaviest(&all, &vec![1.0; 300], 100);
        assert!(
            alike.iter().enumerate().all(|(j, &i)| i == 3 * j + 1),
            "{alike:?}"
        );
        assert_eq!(heaviest(&all[..40], &weights, 60), all[..40]);
    }

    #[test]
    fn systematic_resampling_draws_in_proportion_to_weight() {
        // Two halves, the second three times heavier: of 100 draws about
        // 25 land in the first half (each index at most once).
        let weights: Vec<f64> = (0..1000).map(|i| if i < 500 { 1.0 } else { 3.0 }).collect();
        let all: Vec<usize> = (0..1000).collect();
        let kept = systematic(&all, &weights, 100);
        let first = kept.iter().filter(|&&(i, _)| i < 500).count();
        assert_eq!(kept.len(), 100);
        // One draw each, and a draw carries the step: total 2000 / 100.
        assert!(kept.iter().all(|&(_, w)| w == 20.0));
        assert!((first as i64 - 25).abs() <= 1, "{first}");
        // Weights over the step (2): an index drawn twice is kept once and
        // carries both draws.
        let kept = systematic(&all[..4], &[1.0, 4.0, 1.0, 2.0], 4);
        assert_eq!(kept, [(1, 4.0), (2, 2.0), (3, 2.0)]);
    }

    #[test]
    fn the_floor_tops_the_draws_up_without_undoing_them() {
        // Two heavy centroids take 9 of 10 draws and one light one the
        // tenth (step 21.8): three distinct, below the floor of six, so
        // the three heaviest of the rest join at their own weight while
        // the drawn keep their draws' weight.
        let mut weights = vec![1.0; 20];
        weights[..2].fill(100.0);
        let c = WeightedVoxelConfig {
            target_points: 10,
            min_points: 6,
            min_relative_weight: 0.0,
            ..WeightedVoxelConfig::default()
        };
        let kept = screen(&weights, &[Point2::origin(); 20], |_| Vector2::x(), &c);
        assert_eq!(kept.len(), 6);
        assert!(kept.windows(2).all(|w| w[0].0 < w[1].0));
        let weight = |i: usize| kept.iter().find(|&&(j, _)| j == i).map(|&(_, w)| w);
        let step = 218.0 / 10.0;
        for (i, draws) in [(0, 5.0), (1, 4.0), (9, 1.0)] {
            let w = weight(i).unwrap_or_default();
            assert!((w - draws * step).abs() < 1e-9, "{i}: {w}");
        }
        let added: Vec<f64> = kept
            .iter()
            .filter(|&&(i, _)| ![0, 1, 9].contains(&i))
            .map(|&(_, w)| w)
            .collect();
        assert_eq!(added, [1.0; 3]);
    }
}
