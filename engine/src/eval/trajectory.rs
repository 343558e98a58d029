//! Trajectories: TUM files, interpolation, SE(2) alignment, ATE and RPE, and
//! reference trajectories from corrected CARMEN logs.

use std::collections::HashMap;

use nalgebra::{Matrix2, Vector2};

use crate::geometry::{Rigid2, interpolate, normalize_angle, rigid, xyt};
use crate::logs::{self, LogReader, MessageData, parse_time_ns};
use crate::sensor::Quaternion;

/// Poses by time (ns), in time order.
pub type Trajectory = Vec<(i64, Rigid2)>;

/// TUM lines for a trajectory (time in seconds with 9 decimals).
pub fn write_tum(trajectory: &[(i64, Rigid2)]) -> String {
    use std::fmt::Write;
    let mut out = String::with_capacity(trajectory.len() * 80);
    for (t, pose) in trajectory {
        let q = Quaternion::from_yaw(pose.rotation.angle());
        let secs = t.div_euclid(1_000_000_000);
        let nanos = t.rem_euclid(1_000_000_000);
        let _ = writeln!(
            out,
            "{secs}.{nanos:09} {:.6} {:.6} 0 0 0 {:.9} {:.9}",
            pose.translation.x, pose.translation.y, q.z, q.w
        );
    }
    out
}

/// Reads a TUM trajectory (`t x y z qx qy qz qw`, `#` comments).
pub fn read_tum(text: &str) -> Result<Trajectory, String> {
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let f: Vec<&str> = line.split_whitespace().collect();
        if f.len() < 8 {
            return Err(format!(
                "line {}: a TUM line has 8 fields, this has {}",
                i + 1,
                f.len()
            ));
        }
        let t =
            parse_time_ns(f[0]).ok_or_else(|| format!("line {}: bad time '{}'", i + 1, f[0]))?;
        let v: Result<Vec<f64>, _> = f[1..8].iter().map(|s| s.parse::<f64>()).collect();
        let v = v.map_err(|_| format!("line {}: not a number", i + 1))?;
        let q = Quaternion {
            x: v[3],
            y: v[4],
            z: v[5],
            w: v[6],
        };
        out.push((t, rigid(v[0], v[1], q.yaw())));
    }
    out.sort_by_key(|p| p.0);
    Ok(out)
}

/// The pose at `t`, interpolated; `None` outside the trajectory.
pub fn pose_at(traj: &[(i64, Rigid2)], t: i64) -> Option<Rigid2> {
    let i = traj.partition_point(|p| p.0 < t);
    if i < traj.len() && traj[i].0 == t {
        return Some(traj[i].1);
    }
    if i == 0 || i == traj.len() {
        return None;
    }
    let (t0, p0) = traj[i - 1];
    let (t1, p1) = traj[i];
    Some(interpolate(&p0, &p1, (t - t0) as f64 / (t1 - t0) as f64))
}

/// ATE and RPE figures.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct AteRpe {
    /// Reference poses with an estimate at their time.
    pub matched: usize,
    /// Absolute trajectory error, position RMSE after alignment, m.
    pub ate_rmse_m: f64,
    /// Mean absolute position error after alignment, m.
    pub ate_mean_m: f64,
    /// Largest position error after alignment, m.
    pub ate_max_m: f64,
    /// Position error at the last matched reference pose after alignment, m.
    pub final_error_m: f64,
    /// Relative pose error between consecutive reference poses: translation RMSE, m.
    pub rpe_trans_rmse_m: f64,
    /// Relative pose error: rotation RMSE, degrees.
    pub rpe_rot_rmse_deg: f64,
    /// The worst step between consecutive estimate poses: the largest
    /// difference between the distance the estimate moved and the distance
    /// the (interpolated) reference moved over the same time, m. ATE sees
    /// the estimate only at reference times; a pose thrown metres away and
    /// back between two of them shows here.
    pub max_step_error_m: f64,
}

/// The rigid transform that best maps `est` points onto `reference` points
/// (least squares, no scale: Umeyama in 2D).
pub fn align(est: &[Vector2<f64>], reference: &[Vector2<f64>]) -> Rigid2 {
    let n = est.len().max(1) as f64;
    let me = est.iter().sum::<Vector2<f64>>() / n;
    let mr = reference.iter().sum::<Vector2<f64>>() / n;
    let mut cov = Matrix2::zeros();
    for (e, r) in est.iter().zip(reference) {
        cov += (r - mr) * (e - me).transpose();
    }
    // For 2D the optimal rotation angle is atan2 of the antisymmetric part.
    let angle = (cov[(1, 0)] - cov[(0, 1)]).atan2(cov[(0, 0)] + cov[(1, 1)]);
    let rot = nalgebra::Rotation2::new(angle);
    let t = mr - rot * me;
    rigid(t.x, t.y, angle)
}

/// One reference pose and the estimate at its time, after alignment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AlignedPose {
    /// Time, ns.
    pub time_ns: i64,
    /// The estimate, interpolated and moved by the alignment.
    pub estimate: Rigid2,
    /// The reference pose.
    pub reference: Rigid2,
}

impl AlignedPose {
    /// Position error, m.
    pub fn error_m(&self) -> f64 {
        (self.estimate.translation.vector - self.reference.translation.vector).norm()
    }
}

/// The estimate interpolated at the reference times and SE(2)-aligned to
/// the reference; `None` if fewer than two reference times fall inside it.
/// What ATE averages, pose by pose: where a run drifts from the reference.
pub fn aligned_poses(
    estimate: &[(i64, Rigid2)],
    reference: &[(i64, Rigid2)],
) -> Option<Vec<AlignedPose>> {
    let pairs: Vec<(i64, Rigid2, Rigid2)> = reference
        .iter()
        .filter_map(|&(t, r)| pose_at(estimate, t).map(|e| (t, e, r)))
        .collect();
    if pairs.len() < 2 {
        return None;
    }
    let est_pts: Vec<Vector2<f64>> = pairs.iter().map(|p| p.1.translation.vector).collect();
    let ref_pts: Vec<Vector2<f64>> = pairs.iter().map(|p| p.2.translation.vector).collect();
    let a = align(&est_pts, &ref_pts);
    Some(
        pairs
            .into_iter()
            .map(|(time_ns, e, reference)| AlignedPose {
                time_ns,
                estimate: a * e,
                reference,
            })
            .collect(),
    )
}

/// ATE and RPE of `estimate` against `reference`, estimate interpolated at
/// the reference times, after SE(2) alignment (as `evo` computes them).
pub fn ate_rpe(estimate: &[(i64, Rigid2)], reference: &[(i64, Rigid2)]) -> Option<AteRpe> {
    let aligned = aligned_poses(estimate, reference)?;
    let pairs: Vec<(Rigid2, Rigid2)> = aligned.iter().map(|p| (p.estimate, p.reference)).collect();
    let errors: Vec<f64> = aligned.iter().map(AlignedPose::error_m).collect();
    let n = errors.len() as f64;
    let (mut st, mut sr) = (0.0, 0.0);
    for w in pairs.windows(2) {
        let de = w[0].0.inverse() * w[1].0;
        let dr = w[0].1.inverse() * w[1].1;
        let err = dr.inverse() * de;
        let (x, y, th) = xyt(&err);
        st += x * x + y * y;
        sr += normalize_angle(th).to_degrees().powi(2);
    }
    let m = (pairs.len() - 1) as f64;
    let max_step_error_m = estimate
        .windows(2)
        .filter_map(|w| {
            let (a, b) = (pose_at(reference, w[0].0)?, pose_at(reference, w[1].0)?);
            let moved = (w[1].1.translation.vector - w[0].1.translation.vector).norm();
            let truth = (b.translation.vector - a.translation.vector).norm();
            Some((moved - truth).abs())
        })
        .fold(0.0, f64::max);
    Some(AteRpe {
        matched: pairs.len(),
        ate_rmse_m: (errors.iter().map(|e| e * e).sum::<f64>() / n).sqrt(),
        ate_mean_m: errors.iter().sum::<f64>() / n,
        ate_max_m: errors.iter().copied().fold(0.0, f64::max),
        final_error_m: errors.last().copied().unwrap_or(0.0),
        rpe_trans_rmse_m: (st / m).sqrt(),
        rpe_rot_rmse_deg: (sr / m).sqrt(),
        max_step_error_m,
    })
}

fn ranges_key(ranges: &[f32]) -> Vec<u32> {
    // Corrected logs print ranges with fewer digits than some raw logs:
    // compare at centimetres.
    ranges.iter().map(|r| (r * 100.0).round() as u32).collect()
}

/// The poses of a corrected CARMEN log (e.g. the radish "-corrected" logs,
/// whose scan lines carry the corrected pose) as a trajectory on the clock
/// of the raw log `original`, matching scans by their ranges: the corrected
/// logs' own timestamps are on another clock or printed too coarsely.
pub fn reference_from_corrected(
    corrected: &mut dyn LogReader,
    original: &mut dyn LogReader,
) -> Result<Trajectory, logs::LogError> {
    let mut by_ranges: HashMap<Vec<u32>, Vec<i64>> = HashMap::new();
    while let Some(m) = original.next_message()? {
        if let MessageData::Scan(s) = &m.data {
            by_ranges
                .entry(ranges_key(&s.ranges))
                .or_default()
                .push(m.logged_ns());
        }
    }
    let mut out = Vec::new();
    while let Some(m) = corrected.next_message()? {
        let MessageData::Scan(s) = &m.data else {
            continue;
        };
        let (Some(pose), Some(times)) = (s.odom_pose, by_ranges.get(&ranges_key(&s.ranges))) else {
            continue;
        };
        // A scan repeated in the raw log (a robot standing still) is ambiguous: skip it.
        if let [t] = times[..] {
            out.push((t, Rigid2::from(pose)));
        }
    }
    out.sort_by_key(|p| p.0);
    out.dedup_by_key(|p| p.0);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pose_thrown_away_between_reference_times_is_a_step_error() {
        // The reference at 1 s steps, the estimate at 0.1 s steps: ATE
        // looks only at whole seconds.
        let at = |t: f64| rigid(0.5 * t, 0.0, 0.0);
        let reference: Trajectory = (0..=10)
            .map(|i| (i * 1_000_000_000, at(i as f64)))
            .collect();
        let mut estimate: Trajectory = (0..=100)
            .map(|i| (i * 100_000_000, at(i as f64 / 10.0)))
            .collect();
        estimate[35].1 = rigid(0.5 * 3.5, 2.0, 0.0);
        let r = ate_rpe(&estimate, &reference).unwrap();
        assert!(r.ate_max_m < 1e-9, "ATE sees no error: {r:?}");
        // Out 2 m (against 0.05 m of reference motion) and back.
        assert!(
            (r.max_step_error_m - (2.0f64.hypot(0.05) - 0.05)).abs() < 1e-9,
            "{r:?}"
        );
    }

    #[test]
    fn alignment_recovers_a_rigid_motion() {
        let pts: Vec<Vector2<f64>> = (0..20)
            .map(|i| Vector2::new(f64::from(i).sin() * 3.0, f64::from(i) * 0.4))
            .collect();
        let t = rigid(1.0, -2.0, 0.7);
        let moved: Vec<Vector2<f64>> = pts
            .iter()
            .map(|p| (t * nalgebra::Point2::from(*p)).coords)
            .collect();
        let a = align(&pts, &moved);
        let (x, y, th) = xyt(&a);
        assert!((x - 1.0).abs() < 1e-9 && (y + 2.0).abs() < 1e-9 && (th - 0.7).abs() < 1e-9);
    }

    #[test]
    fn ate_is_zero_for_a_moved_copy_and_tum_round_trips() {
        let traj: Trajectory = (0..50)
            .map(|i| {
                (
                    i64::from(i) * 100_000_000,
                    rigid(
                        f64::from(i) * 0.1,
                        (f64::from(i) * 0.2).sin(),
                        f64::from(i) * 0.05,
                    ),
                )
            })
            .collect();
        let moved: Trajectory = traj
            .iter()
            .map(|&(t, p)| (t, rigid(3.0, 4.0, 1.0) * p))
            .collect();
        let r = ate_rpe(&moved, &traj).unwrap();
        assert!(
            r.ate_rmse_m < 1e-9 && r.rpe_trans_rmse_m < 1e-9 && r.rpe_rot_rmse_deg < 1e-6,
            "{r:?}"
        );
        assert!(r.max_step_error_m < 1e-9, "{r:?}");
        let text = write_tum(&traj);
        let back = read_tum(&text).unwrap();
        assert_eq!(back.len(), traj.len());
        assert_eq!(back[7].0, traj[7].0);
        assert!((back[7].1.translation.vector - traj[7].1.translation.vector).norm() < 1e-6);
    }
}
