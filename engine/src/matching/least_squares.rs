//! The least-squares scan matcher, eq. (2) of the paper:
//!
//! minimise Σₖ wₖ (1 − M_smooth(T_ξ hₖ))² · w_occ² + λ_t ‖t − t_prior‖² + λ_r (θ − θ₀)²
//!
//! with M_smooth the bicubic interpolation of the grid, by Levenberg–Marquardt
//! on the three pose parameters. Without explicit weights wₖ = 1/N, which is
//! Cartographer's Ceres scan matcher exactly.

use nalgebra::{Matrix3, Point2, Vector3};

use super::interpolation::cost_and_gradient;
use crate::geometry::{Rigid2, rigid, xyt};
use crate::grid::ProbabilityGrid;

/// Weights and iterations (Cartographer's `ceres_scan_matcher` defaults,
/// but for the translation weight: see [`LeastSquaresConfig::default`]).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LeastSquaresConfig {
    /// Weight of the occupied-space term.
    pub occupied_space_weight: f64,
    /// Weight pulling the translation to the prior.
    pub translation_weight: f64,
    /// Weight pulling the rotation to the initial estimate.
    pub rotation_weight: f64,
    /// Iteration limit.
    pub max_iterations: usize,
}

impl Default for LeastSquaresConfig {
    /// Cartographer's, but for `translation_weight` 3 (its 10) and
    /// `rotation_weight` 10 (its 40).
    ///
    /// In a corridor the pull to the prior decides the position along it,
    /// and the prior is the wheel odometry. With 10 the matched poses
    /// followed the odometry step for step there, which aces' relations put
    /// ±5 cm off over a few scans; 3 took aces to 0.038 m / 0.37° and
    /// mit-csail's ATE from 0.29 to 0.10 m, intel unchanged (2 was better
    /// on aces but worse on mit-csail, 1 worse everywhere).
    ///
    /// The rotation is pulled to the real-time correlative search's
    /// heading, a scan estimate on a grid of 5 cm and its angular step, not
    /// a prior from the robot (pulled to the odometry's heading instead,
    /// aces' rotation error was 0.89°). At 10 aces' rotation error is
    /// lower at every translation weight from 2.8 to 3.2 (means 0.0380 m /
    /// 0.334° against 0.0385 m / 0.357° at 40), intel's ATE 0.0691 m
    /// against 0.0715 m, and each dataset's map crisper by the map entropy
    /// (docs/EXPERIMENTS.md: the local matcher's weights).
    fn default() -> Self {
        Self {
            occupied_space_weight: 1.0,
            translation_weight: 3.0,
            rotation_weight: 10.0,
            max_iterations: 20,
        }
    }
}

/// The result of a match.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LeastSquaresResult {
    /// The matched pose (tracking → grid frame).
    pub pose: Rigid2,
    /// Final cost (½ Σ r²).
    pub cost: f64,
    /// Iterations used.
    pub iterations: usize,
    /// Mean probability of the points at the matched pose (0.1 … 0.9).
    pub mean_probability: f64,
}

struct Problem<'a> {
    grid: &'a ProbabilityGrid,
    points: &'a [Point2<f64>],
    sqrt_weights: Vec<f64>,
    target: (f64, f64),
    theta0: f64,
    cfg: &'a LeastSquaresConfig,
}

impl Problem<'_> {
    /// Cost, and optionally the normal equations JᵀJ and Jᵀr.
    fn evaluate(&self, p: &Vector3<f64>, with_jacobian: bool) -> (f64, Matrix3<f64>, Vector3<f64>) {
        let (s, c) = p.z.sin_cos();
        let mut h = Matrix3::zeros();
        let mut g = Vector3::zeros();
        let mut cost = 0.0;
        for (pt, &sw) in self.points.iter().zip(&self.sqrt_weights) {
            let qx = c * pt.x - s * pt.y + p.x;
            let qy = s * pt.x + c * pt.y + p.y;
            let (f, fx, fy) = cost_and_gradient(self.grid, qx, qy);
            let scale = self.cfg.occupied_space_weight * sw;
            let r = scale * f;
            cost += r * r;
            if with_jacobian {
                let dq_dtheta = (-s * pt.x - c * pt.y, c * pt.x - s * pt.y);
                let j = Vector3::new(
                    scale * fx,
                    scale * fy,
                    scale * (fx * dq_dtheta.0 + fy * dq_dtheta.1),
                );
                h += j * j.transpose();
                g += j * r;
            }
        }
        let (tw, rw) = (self.cfg.translation_weight, self.cfg.rotation_weight);
        let rt = [tw * (p.x - self.target.0), tw * (p.y - self.target.1)];
        let rr = rw * (p.z - self.theta0);
        cost += rt[0] * rt[0] + rt[1] * rt[1] + rr * rr;
        if with_jacobian {
            h[(0, 0)] += tw * tw;
            h[(1, 1)] += tw * tw;
            h[(2, 2)] += rw * rw;
            g += Vector3::new(tw * rt[0], tw * rt[1], rw * rr);
        }
        (0.5 * cost, h, g)
    }
}

/// Matches `points` (tracking frame) into `grid`, starting at `initial`,
/// with the translation pulled towards `prior`'s. `weights`, if given, are
/// per-point weights (normalised here to sum to 1).
pub fn match_scan(
    grid: &ProbabilityGrid,
    prior: &Rigid2,
    initial: &Rigid2,
    points: &[Point2<f64>],
    weights: Option<&[f64]>,
    cfg: &LeastSquaresConfig,
) -> LeastSquaresResult {
    let n = points.len().max(1) as f64;
    let sqrt_weights: Vec<f64> = match weights {
        Some(w) if w.len() == points.len() => {
            let sum: f64 = w.iter().filter(|v| v.is_finite() && **v > 0.0).sum();
            w.iter()
                .map(|&v| {
                    if sum > 0.0 && v.is_finite() && v > 0.0 {
                        (v / sum).sqrt()
                    } else {
                        0.0
                    }
                })
                .collect()
        }
        _ => vec![(1.0 / n).sqrt(); points.len()],
    };
    let (x0, y0, t0) = xyt(initial);
    let (px, py, _) = xyt(prior);
    let problem = Problem {
        grid,
        points,
        sqrt_weights,
        target: (px, py),
        theta0: t0,
        cfg,
    };
    let mut p = Vector3::new(x0, y0, t0);
    let (mut cost, mut h, mut g) = problem.evaluate(&p, true);
    let mut lambda = 1e-4;
    let mut iterations = 0;
    for _ in 0..cfg.max_iterations {
        iterations += 1;
        let mut damped = h;
        for i in 0..3 {
            damped[(i, i)] += lambda * h[(i, i)].max(1e-9);
        }
        let Some(step) = damped.cholesky().map(|ch| ch.solve(&(-g))) else {
            break;
        };
        let candidate = p + step;
        let (new_cost, _, _) = problem.evaluate(&candidate, false);
        if new_cost < cost {
            p = candidate;
            let converged = (cost - new_cost) <= 1e-10 * cost || step.norm() < 1e-7;
            (cost, h, g) = problem.evaluate(&p, true);
            lambda = (lambda * 0.3).max(1e-9);
            if converged {
                break;
            }
        } else {
            lambda *= 10.0;
            if lambda > 1e6 {
                break;
            }
        }
    }
    let pose = rigid(p.x, p.y, p.z);
    let mean_probability = mean_probability(grid, &pose, points);
    LeastSquaresResult {
        pose,
        cost,
        iterations,
        mean_probability,
    }
}

/// Mean grid probability of the points placed by `pose` (nearest cell).
pub fn mean_probability(grid: &ProbabilityGrid, pose: &Rigid2, points: &[Point2<f64>]) -> f64 {
    if points.is_empty() {
        return 0.0;
    }
    let l = grid.limits();
    let sum: f64 = points
        .iter()
        .map(|p| f64::from(grid.probability_or_min(l.cell_of(&(pose * p)))))
        .sum();
    sum / points.len() as f64
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::grid::insert::{InserterConfig, RangeDataInserter};
    use crate::sensor::RangeData;

    /// A room with an L of walls and a pillar: enough structure to pin all
    /// three degrees of freedom.
    pub(crate) fn room_points() -> Vec<Point2<f64>> {
        let mut pts: Vec<Point2<f64>> = Vec::new();
        for i in 0..80 {
            let t = f64::from(i) * 0.05;
            pts.push(Point2::new(-2.0 + t, 2.0)); // top wall
            pts.push(Point2::new(2.0, -2.0 + t)); // right wall
        }
        for i in 0..40 {
            let t = f64::from(i) * 0.05;
            pts.push(Point2::new(-2.0, -2.0 + t)); // half of the left wall
        }
        for i in 0..24 {
            let a = f64::from(i) * std::f64::consts::TAU / 24.0;
            pts.push(Point2::new(0.5 + 0.2 * a.cos(), -0.8 + 0.2 * a.sin()));
        }
        // Walls through cell centres, so the grid holds them where they are.
        pts.iter()
            .map(|p| Point2::new(p.x + 0.025, p.y + 0.025))
            .collect()
    }

    pub(crate) fn room_grid() -> ProbabilityGrid {
        let inserter = RangeDataInserter::new(&InserterConfig::default());
        let mut grid = ProbabilityGrid::new(Point2::origin(), 0.05, 100, 100);
        let data = RangeData {
            origin: Point2::origin(),
            returns: room_points(),
            misses: vec![],
        };
        for _ in 0..10 {
            inserter.insert(&data, &mut grid);
        }
        grid
    }

    #[test]
    fn recovers_a_known_offset() {
        let grid = room_grid();
        let truth = rigid(0.03, -0.025, 0.02);
        // Points as the sensor would see them if it stood at `truth`.
        let pts: Vec<Point2<f64>> = room_points().iter().map(|p| truth.inverse() * p).collect();
        let start = rigid(0.0, 0.0, 0.0);
        let cfg = LeastSquaresConfig {
            translation_weight: 0.0,
            rotation_weight: 0.0,
            ..Default::default()
        };
        let r = match_scan(&grid, &start, &start, &pts, None, &cfg);
        let (x, y, t) = xyt(&r.pose);
        assert!(
            (x - 0.03).abs() < 0.005 && (y + 0.025).abs() < 0.005 && (t - 0.02).abs() < 0.002,
            "{x} {y} {t}"
        );
        assert!(r.mean_probability > 0.6);
    }
}
