//! Sparse pose adjustment over SE(2): Levenberg–Marquardt on the sparse
//! normal equations, solved by faer's sparse Cholesky (with a fill-reducing
//! ordering), with an optional Huber loss per constraint.
//!
//! A constraint between poses a and b with measurement z has the error of
//! g2o's `EDGE_SE2`: e = t2v(z⁻¹ · (a⁻¹ · b)), i.e.
//! e_t = R_zᵀ (R_aᵀ (t_b − t_a) − t_z), e_θ = wrap(θ_b − θ_a − θ_z), and
//! costs eᵀ Ω e. For translation-isotropic Ω (Cartographer's weights) this is
//! exactly Cartographer's SPA cost.

use std::collections::BTreeMap;

use faer::linalg::solvers::Solve;
use faer::sparse::{SparseColMat, Triplet};
use nalgebra::{Matrix3, Vector3};

use crate::geometry::normalize_angle;

/// A relative-pose constraint between variables `a` and `b`.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseConstraint {
    /// First pose (the frame the measurement is expressed in).
    pub a: usize,
    /// Second pose.
    pub b: usize,
    /// Measured pose of b in a's frame, (x, y, θ).
    pub measurement: Vector3<f64>,
    /// Information matrix Ω (inverse covariance).
    pub information: Matrix3<f64>,
    /// Huber scale δ on √(eᵀΩe), if robust.
    pub huber: Option<f64>,
}

/// Iteration limits.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OptimizerConfig {
    /// Iteration limit.
    pub max_iterations: usize,
    /// Stop when the relative cost decrease falls below this.
    pub function_tolerance: f64,
}

impl Default for OptimizerConfig {
    fn default() -> Self {
        Self {
            max_iterations: 50,
            function_tolerance: 1e-8,
        }
    }
}

/// What an optimisation did.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct OptimizeSummary {
    /// Robust cost before.
    pub initial_cost: f64,
    /// Robust cost after.
    pub final_cost: f64,
    /// χ² = Σ eᵀΩe after (no robust loss).
    pub chi2: f64,
    /// Iterations run.
    pub iterations: usize,
}

/// Error of one constraint and its Jacobians with respect to a and b.
fn error_and_jacobians(
    c: &PoseConstraint,
    a: &Vector3<f64>,
    b: &Vector3<f64>,
) -> (Vector3<f64>, Matrix3<f64>, Matrix3<f64>) {
    let (sa, ca) = a.z.sin_cos();
    let (sz, cz) = c.measurement.z.sin_cos();
    let (dx, dy) = (b.x - a.x, b.y - a.y);
    // Translation of b in a's frame, then relative to the measurement.
    let (lx, ly) = (
        ca * dx + sa * dy - c.measurement.x,
        -sa * dx + ca * dy - c.measurement.y,
    );
    let e = Vector3::new(
        cz * lx + sz * ly,
        -sz * lx + cz * ly,
        normalize_angle(b.z - a.z - c.measurement.z),
    );
    // ∂(lx, ly)/∂a and /∂b before the R_zᵀ rotation.
    let la = Matrix3::new(
        -ca,
        -sa,
        -sa * dx + ca * dy,
        sa,
        -ca,
        -ca * dx - sa * dy,
        0.0,
        0.0,
        -1.0,
    );
    let lb = Matrix3::new(ca, sa, 0.0, -sa, ca, 0.0, 0.0, 0.0, 1.0);
    let rz = Matrix3::new(cz, sz, 0.0, -sz, cz, 0.0, 0.0, 0.0, 1.0);
    (e, rz * la, rz * lb)
}

/// ρ(s) and ρ'(s) of the Huber loss on s = eᵀΩe.
fn robust(s: f64, huber: Option<f64>) -> (f64, f64) {
    match huber {
        Some(d) if s > d * d => {
            let r = s.sqrt();
            (2.0 * d * r - d * d, d / r)
        }
        _ => (s, 1.0),
    }
}

/// χ² and robust cost of `poses` under `constraints`.
pub fn cost(poses: &[Vector3<f64>], constraints: &[PoseConstraint]) -> (f64, f64) {
    let mut chi2 = 0.0;
    let mut total = 0.0;
    for c in constraints {
        let (e, _, _) = error_and_jacobians(c, &poses[c.a], &poses[c.b]);
        let s = (e.transpose() * c.information * e)[(0, 0)];
        chi2 += s;
        total += robust(s, c.huber).0;
    }
    (chi2, total)
}

/// Optimises `poses` in place; `fixed[i]` poses do not move (at least one
/// should be fixed to remove the gauge freedom).
pub fn optimize(
    poses: &mut [Vector3<f64>],
    fixed: &[bool],
    constraints: &[PoseConstraint],
    cfg: &OptimizerConfig,
) -> OptimizeSummary {
    // Column block of each free variable.
    let mut column = vec![usize::MAX; poses.len()];
    let mut n_free = 0;
    for (i, col) in column.iter_mut().enumerate() {
        if !fixed.get(i).copied().unwrap_or(false) {
            *col = n_free;
            n_free += 1;
        }
    }
    let (_, initial_cost) = cost(poses, constraints);
    let mut summary = OptimizeSummary {
        initial_cost,
        final_cost: initial_cost,
        chi2: 0.0,
        iterations: 0,
    };
    if n_free == 0 || constraints.is_empty() {
        summary.chi2 = cost(poses, constraints).0;
        return summary;
    }
    let mut current_cost = initial_cost;
    // Nielsen's damping schedule: λ shrinks with the gain ratio ρ on
    // success, and grows by a doubling factor ν on failure.
    let mut lambda = 1e-4;
    let mut nu = 2.0;
    let mut system = normal_equations(poses, constraints, &column, n_free);
    while summary.iterations < cfg.max_iterations {
        summary.iterations += 1;
        let Some(step) = solve_damped(&system, lambda, n_free) else {
            lambda *= nu;
            nu *= 2.0;
            if lambda > 1e12 {
                break;
            }
            continue;
        };
        let mut candidate = poses.to_vec();
        for (i, &col) in column.iter().enumerate() {
            if col != usize::MAX {
                let d = Vector3::new(step[3 * col], step[3 * col + 1], step[3 * col + 2]);
                candidate[i] += d;
                candidate[i].z = normalize_angle(candidate[i].z);
            }
        }
        let (_, new_cost) = cost(&candidate, constraints);
        // Gain ratio: actual decrease over the decrease the linear model predicts.
        let predicted = predicted_decrease(&system, &step);
        let rho = (current_cost - new_cost) / predicted.max(1e-300);
        if new_cost < current_cost && rho > 0.0 {
            let decrease = (current_cost - new_cost) / current_cost.max(1e-300);
            poses.copy_from_slice(&candidate);
            current_cost = new_cost;
            lambda *= (1.0 - (2.0 * rho - 1.0).powi(3)).max(1.0 / 3.0);
            lambda = lambda.max(1e-12);
            nu = 2.0;
            if decrease < cfg.function_tolerance {
                break;
            }
            system = normal_equations(poses, constraints, &column, n_free);
        } else {
            lambda *= nu;
            nu *= 2.0;
            if lambda > 1e12 {
                break;
            }
        }
    }
    summary.final_cost = current_cost;
    summary.chi2 = cost(poses, constraints).0;
    summary
}

/// The Gauss–Newton system: lower-triangle 3×3 blocks of H and the gradient.
struct NormalEquations {
    blocks: BTreeMap<(usize, usize), Matrix3<f64>>,
    gradient: Vec<f64>,
}

fn normal_equations(
    poses: &[Vector3<f64>],
    constraints: &[PoseConstraint],
    column: &[usize],
    n_free: usize,
) -> NormalEquations {
    let mut blocks: BTreeMap<(usize, usize), Matrix3<f64>> = BTreeMap::new();
    let mut gradient = vec![0.0; 3 * n_free];
    for c in constraints {
        let (e, ja, jb) = error_and_jacobians(c, &poses[c.a], &poses[c.b]);
        let s = (e.transpose() * c.information * e)[(0, 0)];
        let (_, w) = robust(s, c.huber);
        let omega = c.information * w;
        let parts = [(column[c.a], ja), (column[c.b], jb)];
        for &(ci, ji) in &parts {
            if ci == usize::MAX {
                continue;
            }
            let gi = ji.transpose() * omega * e;
            for k in 0..3 {
                gradient[3 * ci + k] += gi[k];
            }
            for &(cj, jj) in &parts {
                if cj == usize::MAX || cj > ci {
                    continue;
                }
                *blocks.entry((ci, cj)).or_insert_with(Matrix3::zeros) +=
                    ji.transpose() * omega * jj;
            }
        }
    }
    NormalEquations { blocks, gradient }
}

/// The cost decrease the damped linear model predicts for `step`:
/// −(gᵀδ + ½ δᵀHδ), evaluated on the undamped H.
fn predicted_decrease(system: &NormalEquations, step: &[f64]) -> f64 {
    let mut g_dot = 0.0;
    for (g, d) in system.gradient.iter().zip(step) {
        g_dot += g * d;
    }
    let mut quad = 0.0;
    for (&(bi, bj), m) in &system.blocks {
        let di = Vector3::new(step[3 * bi], step[3 * bi + 1], step[3 * bi + 2]);
        let dj = Vector3::new(step[3 * bj], step[3 * bj + 1], step[3 * bj + 2]);
        let v = (di.transpose() * m * dj)[(0, 0)];
        quad += if bi == bj { v } else { 2.0 * v };
    }
    // The robust cost is Σρ(s) with s = eᵀΩe, so its model is 2gᵀδ + δᵀHδ.
    -(2.0 * g_dot + quad)
}

fn solve_damped(system: &NormalEquations, lambda: f64, n_free: usize) -> Option<Vec<f64>> {
    let n = 3 * n_free;
    let mut triplets = Vec::with_capacity(system.blocks.len() * 9);
    for (&(bi, bj), m) in &system.blocks {
        for r in 0..3 {
            for c in 0..3 {
                let (row, col) = (3 * bi + r, 3 * bj + c);
                if row < col {
                    continue; // lower triangle only
                }
                let mut v = m[(r, c)];
                if row == col {
                    v += lambda * v.abs().max(1e-6);
                }
                triplets.push(Triplet::new(row, col, v));
            }
        }
    }
    let h = SparseColMat::<usize, f64>::try_new_from_triplets(n, n, &triplets).ok()?;
    let llt = h.sp_cholesky(faer::Side::Lower).ok()?;
    let rhs = faer::Col::<f64>::from_fn(n, |i| -system.gradient[i]);
    let x = llt.solve(&rhs);
    let out: Vec<f64> = (0..n).map(|i| x[i]).collect();
    out.iter().all(|v| v.is_finite()).then_some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn c(a: usize, b: usize, x: f64, y: f64, t: f64) -> PoseConstraint {
        PoseConstraint {
            a,
            b,
            measurement: Vector3::new(x, y, t),
            information: Matrix3::identity(),
            huber: None,
        }
    }

    #[test]
    fn a_square_loop_closes() {
        let mut poses = vec![
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(1.1, 0.1, 1.5),
            Vector3::new(1.2, 0.9, 3.0),
            Vector3::new(-0.1, 1.2, -1.4),
        ];
        let q = std::f64::consts::FRAC_PI_2;
        let cs = vec![
            c(0, 1, 1.0, 0.0, q),
            c(1, 2, 1.0, 0.0, q),
            c(2, 3, 1.0, 0.0, q),
            c(3, 0, 1.0, 0.0, q),
        ];
        let s = optimize(
            &mut poses,
            &[true, false, false, false],
            &cs,
            &OptimizerConfig::default(),
        );
        assert!(s.chi2 < 1e-12, "{s:?}");
        assert!(
            (poses[2] - Vector3::new(1.0, 1.0, std::f64::consts::PI)).norm() < 1e-6
                || (poses[2].z.abs() - std::f64::consts::PI).abs() < 1e-6
        );
        assert!((poses[1].x - 1.0).abs() < 1e-6 && (poses[3].y - 1.0).abs() < 1e-6);
    }

    #[test]
    fn huber_limits_an_outlier() {
        let mut plain = vec![Vector3::zeros(), Vector3::new(1.0, 0.0, 0.0)];
        let mut cs = vec![
            c(0, 1, 1.0, 0.0, 0.0),
            c(0, 1, 1.0, 0.0, 0.0),
            c(0, 1, 1.0, 0.0, 0.0),
            c(0, 1, 5.0, 0.0, 0.0),
        ];
        optimize(&mut plain, &[true, false], &cs, &OptimizerConfig::default());
        for k in &mut cs {
            k.huber = Some(0.1);
        }
        let mut robust = vec![Vector3::zeros(), Vector3::new(1.0, 0.0, 0.0)];
        optimize(
            &mut robust,
            &[true, false],
            &cs,
            &OptimizerConfig::default(),
        );
        assert!(
            (plain[1].x - 2.0).abs() < 1e-6,
            "least squares averages: {}",
            plain[1].x
        );
        assert!(
            robust[1].x < 1.2,
            "Huber resists the outlier: {}",
            robust[1].x
        );
    }
}

#[cfg(test)]
mod jacobian_tests {
    use super::*;

    #[test]
    fn jacobians_match_finite_differences() {
        let c = PoseConstraint {
            a: 0,
            b: 1,
            measurement: Vector3::new(0.7, -0.2, 0.4),
            information: Matrix3::identity(),
            huber: None,
        };
        let a = Vector3::new(1.0, 2.0, 0.3);
        let b = Vector3::new(1.5, 3.1, 1.2);
        let (_, ja, jb) = error_and_jacobians(&c, &a, &b);
        let h = 1e-7;
        for k in 0..3 {
            let mut ap = a;
            ap[k] += h;
            let mut am = a;
            am[k] -= h;
            let d = (error_and_jacobians(&c, &ap, &b).0 - error_and_jacobians(&c, &am, &b).0)
                / (2.0 * h);
            assert!(
                (d - ja.column(k)).norm() < 1e-6,
                "∂e/∂a[{k}] {d} vs {}",
                ja.column(k)
            );
            let mut bp = b;
            bp[k] += h;
            let mut bm = b;
            bm[k] -= h;
            let d = (error_and_jacobians(&c, &a, &bp).0 - error_and_jacobians(&c, &a, &bm).0)
                / (2.0 * h);
            assert!(
                (d - jb.column(k)).norm() < 1e-6,
                "∂e/∂b[{k}] {d} vs {}",
                jb.column(k)
            );
        }
    }
}
