//! The scaled unscented transform (van der Merwe): sigma points, weights,
//! and the weighted mean and covariance of transformed points.
//!
//! Written to follow `filterpy`'s `MerweScaledSigmaPoints` and
//! `unscented_transform` step for step, so the UKF built on it can be checked
//! against filterpy to 1e-9 (see `tests/fixtures/ukf_filterpy.json`).

use nalgebra::{SMatrix, SVector};

/// The parameters of the scaled unscented transform.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SigmaParams {
    /// Spread of the sigma points around the mean.
    pub alpha: f64,
    /// Prior knowledge of the distribution (2 is optimal for Gaussians).
    pub beta: f64,
    /// Secondary scaling.
    pub kappa: f64,
}

impl Default for SigmaParams {
    /// α = 1, β = 2, κ = 0: every weight is non-negative (W_m⁰ = 0,
    /// W_c⁰ = 2), so the transformed covariance stays positive semidefinite;
    /// a small α (1e-3) gives W⁰ ≈ −10⁶ and loses that.
    fn default() -> Self {
        Self {
            alpha: 1.0,
            beta: 2.0,
            kappa: 0.0,
        }
    }
}

/// The weights of the 2n+1 sigma points of an n-dimensional state.
#[derive(Debug, Clone, PartialEq)]
pub struct Weights {
    /// Mean weights.
    pub mean: Vec<f64>,
    /// Covariance weights.
    pub cov: Vec<f64>,
    /// λ + n, the scale of the covariance whose square root spreads the points.
    pub scale: f64,
}

impl SigmaParams {
    /// The weights for an `n`-dimensional state.
    ///
    /// ```
    /// use mapwright_engine::fusion::unscented::SigmaParams;
    /// let w = SigmaParams::default().weights(6);
    /// assert_eq!(w.mean.len(), 13);
    /// assert!((w.mean.iter().sum::<f64>() - 1.0).abs() < 1e-12);
    /// ```
    pub fn weights(&self, n: usize) -> Weights {
        let nf = n as f64;
        let lambda = self.alpha * self.alpha * (nf + self.kappa) - nf;
        let scale = nf + lambda;
        let wi = 0.5 / scale;
        let mut mean = vec![wi; 2 * n + 1];
        let mut cov = mean.clone();
        mean[0] = lambda / scale;
        cov[0] = lambda / scale + (1.0 - self.alpha * self.alpha + self.beta);
        Weights { mean, cov, scale }
    }
}

/// The 2n+1 sigma points of `(x, p)`: x, then x ± the columns of the lower
/// Cholesky factor of (λ+n)P. `None` if P is not positive definite.
pub fn sigma_points<const N: usize>(
    x: &SVector<f64, N>,
    p: &SMatrix<f64, N, N>,
    w: &Weights,
) -> Option<Vec<SVector<f64, N>>> {
    let l = (p * w.scale).cholesky()?.unpack();
    let mut points = Vec::with_capacity(2 * N + 1);
    points.push(*x);
    for k in 0..N {
        points.push(x + l.column(k));
    }
    for k in 0..N {
        points.push(x - l.column(k));
    }
    Some(points)
}

/// Which components of a vector are angles (averaged on the circle, their
/// residuals wrapped to (−π, π]).
pub type AngleMask<const N: usize> = [bool; N];

/// Weighted mean of points, with circular means for the angle components.
pub fn mean<const N: usize>(
    points: &[SVector<f64, N>],
    weights: &[f64],
    angles: &AngleMask<N>,
) -> SVector<f64, N> {
    let mut m = SVector::<f64, N>::zeros();
    for (p, &w) in points.iter().zip(weights) {
        m += p * w;
    }
    for (i, _) in angles.iter().enumerate().filter(|(_, a)| **a) {
        let (s, c) = points
            .iter()
            .zip(weights)
            .fold((0.0, 0.0), |(s, c), (p, &w)| {
                (s + w * p[i].sin(), c + w * p[i].cos())
            });
        m[i] = s.atan2(c);
    }
    m
}

/// `a − b` with angle components wrapped.
pub fn residual<const N: usize>(
    a: &SVector<f64, N>,
    b: &SVector<f64, N>,
    angles: &AngleMask<N>,
) -> SVector<f64, N> {
    let mut d = a - b;
    for (i, _) in angles.iter().enumerate().filter(|(_, a)| **a) {
        d[i] = crate::geometry::normalize_angle(d[i]);
    }
    d
}

/// The unscented transform: mean and covariance (plus `noise`) of points.
pub fn transform<const N: usize>(
    points: &[SVector<f64, N>],
    w: &Weights,
    noise: &SMatrix<f64, N, N>,
    angles: &AngleMask<N>,
) -> (SVector<f64, N>, SMatrix<f64, N, N>) {
    let m = mean(points, &w.mean, angles);
    let mut cov = *noise;
    for (p, &wc) in points.iter().zip(&w.cov) {
        let d = residual(p, &m, angles);
        cov += d * d.transpose() * wc;
    }
    (m, cov)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix2, Vector2};

    #[test]
    fn a_linear_map_is_transformed_exactly() {
        // For y = A x the unscented transform is exact: mean A m, cov A P Aᵀ.
        let x = Vector2::new(1.0, -2.0);
        let p = Matrix2::new(2.0, 0.3, 0.3, 0.5);
        let a = Matrix2::new(0.5, 1.0, -1.0, 2.0);
        for params in [
            SigmaParams::default(),
            SigmaParams {
                alpha: 0.1,
                beta: 2.0,
                kappa: 1.0,
            },
        ] {
            let w = params.weights(2);
            let pts: Vec<_> = sigma_points(&x, &p, &w)
                .unwrap()
                .iter()
                .map(|s| a * s)
                .collect();
            let (m, c) = transform(&pts, &w, &Matrix2::zeros(), &[false; 2]);
            assert!((m - a * x).norm() < 1e-9);
            // β adds (1 − α² + β) of the centre point, which is zero here.
            assert!((c - a * p * a.transpose()).norm() < 1e-9, "{c}");
        }
    }

    #[test]
    fn angles_average_on_the_circle() {
        let pts = [Vector2::new(0.0, 3.1), Vector2::new(0.0, -3.1)];
        let m = mean(&pts, &[0.5, 0.5], &[false, true]);
        assert!((m[1].abs() - std::f64::consts::PI).abs() < 1e-9);
        let r = residual(&pts[0], &pts[1], &[false, true]);
        assert!((r[1] - (6.2 - 2.0 * std::f64::consts::PI)).abs() < 1e-9);
    }
}
