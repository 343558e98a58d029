//! The relation metric of Kümmerle et al. 2009, as Cartographer's paper
//! reports it: for each ground-truth relation (t1, t2, relative pose), the
//! error transform E = (p1⁻¹ p2) · rel⁻¹ of the estimated poses at t1 and t2.

use crate::geometry::{Rigid2, normalize_angle, rigid, xyt};
use crate::logs::parse_time_ns;

use super::mean_std;
use super::trajectory::pose_at;

/// One ground-truth relation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Relation {
    /// First time, ns.
    pub t1: i64,
    /// Second time, ns.
    pub t2: i64,
    /// Pose at t2 in the frame of the pose at t1.
    pub relative: Rigid2,
}

/// Reads a relations file: `t1 t2 x y z roll pitch yaw` per line.
pub fn read_relations(text: &str) -> Result<Vec<Relation>, String> {
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let f: Vec<&str> = line.split_whitespace().collect();
        if f.is_empty() || f[0].starts_with('#') {
            continue;
        }
        if f.len() < 8 {
            return Err(format!(
                "line {}: a relation has 8 fields, this has {}",
                i + 1,
                f.len()
            ));
        }
        let t = |s: &str| parse_time_ns(s).ok_or_else(|| format!("line {}: bad time '{s}'", i + 1));
        let n = |s: &str| {
            s.parse::<f64>()
                .map_err(|_| format!("line {}: bad number '{s}'", i + 1))
        };
        out.push(Relation {
            t1: t(f[0])?,
            t2: t(f[1])?,
            relative: rigid(n(f[2])?, n(f[3])?, n(f[7])?),
        });
    }
    Ok(out)
}

/// Mean ± sample std of the relation errors.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct RelationErrors {
    /// Relations evaluated (both times inside the trajectory).
    pub relations: usize,
    /// Relations in the file whose times fall outside the trajectory.
    pub skipped: usize,
    /// Mean ‖t(E)‖, m.
    pub trans_abs_mean_m: f64,
    /// Sample std of ‖t(E)‖, m.
    pub trans_abs_std_m: f64,
    /// Mean ‖t(E)‖², m².
    pub trans_sq_mean_m2: f64,
    /// Sample std of ‖t(E)‖², m².
    pub trans_sq_std_m2: f64,
    /// Mean |θ(E)|, degrees.
    pub rot_abs_mean_deg: f64,
    /// Sample std of |θ(E)|, degrees.
    pub rot_abs_std_deg: f64,
    /// Mean θ(E)², deg².
    pub rot_sq_mean_deg2: f64,
    /// Sample std of θ(E)², deg².
    pub rot_sq_std_deg2: f64,
    /// Largest ‖t(E)‖, m.
    pub trans_abs_max_m: f64,
}

/// Evaluates a trajectory against relations; the trajectory is
/// interpolated at the relation times.
pub fn relation_errors(trajectory: &[(i64, Rigid2)], relations: &[Relation]) -> RelationErrors {
    let (mut t_abs, mut r_abs) = (Vec::new(), Vec::new());
    let mut skipped = 0;
    for rel in relations {
        let (Some(p1), Some(p2)) = (pose_at(trajectory, rel.t1), pose_at(trajectory, rel.t2))
        else {
            skipped += 1;
            continue;
        };
        let e = (p1.inverse() * p2) * rel.relative.inverse();
        let (x, y, th) = xyt(&e);
        t_abs.push((x * x + y * y).sqrt());
        r_abs.push(normalize_angle(th).abs().to_degrees());
    }
    let t_sq: Vec<f64> = t_abs.iter().map(|v| v * v).collect();
    let r_sq: Vec<f64> = r_abs.iter().map(|v| v * v).collect();
    let (tam, tas) = mean_std(&t_abs);
    let (tsm, tss) = mean_std(&t_sq);
    let (ram, ras) = mean_std(&r_abs);
    let (rsm, rss) = mean_std(&r_sq);
    RelationErrors {
        relations: t_abs.len(),
        skipped,
        trans_abs_mean_m: tam,
        trans_abs_std_m: tas,
        trans_sq_mean_m2: tsm,
        trans_sq_std_m2: tss,
        rot_abs_mean_deg: ram,
        rot_abs_std_deg: ras,
        rot_sq_mean_deg2: rsm,
        rot_sq_std_deg2: rss,
        trans_abs_max_m: t_abs.iter().copied().fold(0.0, f64::max),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_trajectory_has_zero_error_and_offsets_show() {
        let traj: Vec<(i64, Rigid2)> = (0..10)
            .map(|i| {
                (
                    i64::from(i) * 1_000_000_000,
                    rigid(f64::from(i), 0.0, 0.1 * f64::from(i)),
                )
            })
            .collect();
        let rel = |i: usize, j: usize| Relation {
            t1: traj[i].0,
            t2: traj[j].0,
            relative: traj[i].1.inverse() * traj[j].1,
        };
        let rels = vec![rel(0, 1), rel(2, 5), rel(3, 9)];
        let e = relation_errors(&traj, &rels);
        assert_eq!(e.relations, 3);
        assert!(e.trans_abs_mean_m < 1e-12 && e.rot_abs_mean_deg < 1e-9);
        let mut off = rels.clone();
        off[0].relative *= rigid(0.1, 0.0, 0.0);
        let e = relation_errors(&traj, &off);
        assert!((e.trans_abs_mean_m - 0.1 / 3.0).abs() < 1e-9, "{e:?}");
        let parsed =
            read_relations("90.239599 90.719599 0.422330 -0.000750 0 0 0 0.017260\n").unwrap();
        assert_eq!(parsed[0].t1, 90_239_599_000);
    }
}
