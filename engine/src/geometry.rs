//! SE(2) helpers on nalgebra's `Isometry2<f64>`.

use nalgebra::{Isometry2, Point2, Vector2};

use crate::sensor::Pose2;

/// A rigid planar transform: rotation then translation.
pub type Rigid2 = Isometry2<f64>;

/// Wraps an angle to (-π, π].
///
/// ```
/// use mapwright_engine::geometry::normalize_angle;
/// use std::f64::consts::PI;
/// assert!((normalize_angle(3.0 * PI) - PI).abs() < 1e-12);
/// assert!((normalize_angle(-PI) - PI).abs() < 1e-12);
/// assert!((normalize_angle(0.5) - 0.5).abs() < 1e-12);
/// ```
pub fn normalize_angle(a: f64) -> f64 {
    let two_pi = 2.0 * std::f64::consts::PI;
    let r = a.rem_euclid(two_pi); // [0, 2π)
    if r > std::f64::consts::PI {
        r - two_pi
    } else {
        r
    }
}

/// Builds a transform from `(x, y, θ)`.
pub fn rigid(x: f64, y: f64, theta: f64) -> Rigid2 {
    Isometry2::new(Vector2::new(x, y), theta)
}

/// `(x, y, θ)` of a transform, θ in (-π, π].
pub fn xyt(t: &Rigid2) -> (f64, f64, f64) {
    (
        t.translation.x,
        t.translation.y,
        normalize_angle(t.rotation.angle()),
    )
}

impl From<Pose2> for Rigid2 {
    fn from(p: Pose2) -> Self {
        rigid(p.x, p.y, p.theta)
    }
}

impl From<&Rigid2> for Pose2 {
    fn from(t: &Rigid2) -> Self {
        let (x, y, theta) = xyt(t);
        Pose2 { x, y, theta }
    }
}

/// Interpolates between two transforms (linear in translation, shortest
/// arc in rotation), `s` in [0, 1].
pub fn interpolate(a: &Rigid2, b: &Rigid2, s: f64) -> Rigid2 {
    let t = a.translation.vector.lerp(&b.translation.vector, s);
    let da = normalize_angle(b.rotation.angle() - a.rotation.angle());
    Isometry2::new(t, a.rotation.angle() + s * da)
}

/// Applies a transform to a point given as a vector.
pub fn transform_point(t: &Rigid2, p: &Point2<f64>) -> Point2<f64> {
    t * p
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn compose_and_invert(x in -50.0..50.0f64, y in -50.0..50.0f64, t in -4.0..4.0f64,
                              x2 in -5.0..5.0f64, y2 in -5.0..5.0f64, t2 in -4.0..4.0f64) {
            let a = rigid(x, y, t);
            let b = rigid(x2, y2, t2);
            let id = a.inverse() * a;
            let (ix, iy, it) = xyt(&id);
            prop_assert!(ix.abs() < 1e-9 && iy.abs() < 1e-9 && it.abs() < 1e-9);
            // (a b)⁻¹ = b⁻¹ a⁻¹
            let l = (a * b).inverse();
            let r = b.inverse() * a.inverse();
            let (lx, ly, lt) = xyt(&l);
            let (rx, ry, rt) = xyt(&r);
            prop_assert!((lx - rx).abs() < 1e-9 && (ly - ry).abs() < 1e-9);
            prop_assert!(normalize_angle(lt - rt).abs() < 1e-9);
            let n = normalize_angle(t * 3.0);
            prop_assert!(n > -std::f64::consts::PI && n <= std::f64::consts::PI);
        }
    }

    #[test]
    fn interpolation_takes_the_short_way() {
        let a = rigid(0.0, 0.0, 3.0);
        let b = rigid(2.0, 0.0, -3.0);
        let m = interpolate(&a, &b, 0.5);
        let (x, _, t) = xyt(&m);
        assert!((x - 1.0).abs() < 1e-12);
        assert!((t.abs() - std::f64::consts::PI).abs() < 1e-9, "{t}");
    }
}
