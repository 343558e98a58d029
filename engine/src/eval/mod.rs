//! Evaluation: the relation metric of the Freiburg benchmark (what
//! Cartographer's paper reports), ATE / RPE against a reference
//! trajectory after SE(2) alignment, and, without any reference, how
//! self-consistent the map a trajectory makes of its scans is and how
//! straight its headings are by a building's walls.

pub mod consistency;
pub mod gps;
pub mod relations;
pub mod trajectory;
pub mod walls;

pub use relations::{RelationErrors, relation_errors};
pub use trajectory::{Trajectory, ate_rpe, read_tum, write_tum};

/// Mean and sample standard deviation (0 for fewer than two values; both
/// 0 for none).
///
/// ```
/// use mapwright_engine::eval::mean_std;
/// assert_eq!(mean_std(&[1.0, 2.0, 3.0]), (2.0, 1.0));
/// assert_eq!(mean_std(&[4.0]), (4.0, 0.0));
/// ```
pub fn mean_std(values: &[f64]) -> (f64, f64) {
    if values.is_empty() {
        return (0.0, 0.0);
    }
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = if values.len() > 1 {
        values.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)
    } else {
        0.0
    };
    (mean, var.sqrt())
}
