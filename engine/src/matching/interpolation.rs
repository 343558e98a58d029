//! Bicubic interpolation of a probability grid's correspondence cost
//! (1 − probability), with its gradient, as Ceres' `BiCubicInterpolator`
//! (Catmull–Rom) computes it. Unknown and outside cells cost
//! 1 − [`MIN_PROBABILITY`](crate::grid::MIN_PROBABILITY).

use crate::grid::{ProbabilityGrid, floor_i32};

/// Catmull–Rom cubic through p0..p3 at t ∈ [0, 1] between p1 and p2; value
/// and derivative.
#[inline]
fn cubic(p: [f64; 4], t: f64) -> (f64, f64) {
    let a = 0.5 * (-p[0] + 3.0 * p[1] - 3.0 * p[2] + p[3]);
    let b = 0.5 * (2.0 * p[0] - 5.0 * p[1] + 4.0 * p[2] - p[3]);
    let c = 0.5 * (-p[0] + p[2]);
    let d = p[1];
    (
        ((a * t + b) * t + c) * t + d,
        (3.0 * a * t + 2.0 * b) * t + c,
    )
}

/// The interpolated cost at world point (x, y) and its gradient (∂/∂x, ∂/∂y).
pub fn cost_and_gradient(grid: &ProbabilityGrid, x: f64, y: f64) -> (f64, f64, f64) {
    let l = grid.limits();
    // Continuous cell coordinates with cell centres at integers.
    let u = (x - l.origin_x) / l.resolution - 0.5;
    let v = (y - l.origin_y) / l.resolution - 0.5;
    let (iu, iv) = (floor_i32(u), floor_i32(v));
    let (tu, tv) = (u - f64::from(iu), v - f64::from(iv));
    let costs = grid.correspondence_costs_4x4((iu - 1, iv - 1));
    let mut rows = [0.0; 4];
    let mut drows = [0.0; 4];
    for (j, p) in costs.into_iter().enumerate() {
        let (f, df) = cubic(p, tu);
        rows[j] = f;
        drows[j] = df;
    }
    let (f, df_dv) = cubic(rows, tv);
    let (df_du, _) = cubic(drows, tv);
    (f, df_du / l.resolution, df_dv / l.resolution)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point2;

    #[test]
    fn interpolates_cell_centres_exactly_and_gradient_matches_differences() {
        let mut g = ProbabilityGrid::new(Point2::origin(), 0.1, 20, 20);
        for i in 0..20 {
            for j in 0..20 {
                let c = g.limits().center_of((i, j));
                let p = 0.5 + 0.3 * ((c.x * 3.0).sin() * (c.y * 2.0).cos()) as f32;
                g.set_probability_at(&c, p);
            }
        }
        let c = g.limits().center_of((7, 9));
        let (f, _, _) = cost_and_gradient(&g, c.x, c.y);
        assert!((f - (1.0 - f64::from(g.probability((7, 9)).unwrap()))).abs() < 1e-9);
        let (x, y) = (0.123, -0.234);
        let h = 1e-6;
        let (_, gx, gy) = cost_and_gradient(&g, x, y);
        let nx =
            (cost_and_gradient(&g, x + h, y).0 - cost_and_gradient(&g, x - h, y).0) / (2.0 * h);
        let ny =
            (cost_and_gradient(&g, x, y + h).0 - cost_and_gradient(&g, x, y - h).0) / (2.0 * h);
        assert!(
            (gx - nx).abs() < 1e-5 && (gy - ny).abs() < 1e-5,
            "{gx} {nx} {gy} {ny}"
        );
    }
}
