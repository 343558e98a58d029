//! Re-running a [`Fuser`] without a slip's first readings.
//!
//! The slip detector ([`super::slip`]) flags a slip only once the mean of
//! its window of yaw-rate innovations crosses the bound, four to eight
//! readings after the wheels began to slip. Those readings were accepted
//! (the gate only inflates them), and they bend the heading and the
//! gyro-bias estimate for the rest of the run. So the fuser keeps, for the
//! last `window` odometry updates, its state before each and every input
//! since; when a slip begins it restores the state from before the slip's
//! first reading (the change point the detector locates) and feeds the
//! inputs again with those readings rejected.
//!
//! In the simulator's `slip` scenario (400 seeds) this takes the AUKF's
//! position RMSE from 3.101 m to 2.547 m. It costs the `heavy-tailed` one
//! 3.9 % (3.434 → 3.568 m): there a run of same-signed outliers can pass
//! for a slip, and taking such a run back biases what is left. The
//! Gaussian and bias scenarios move by 0.3 % or less.
//!
//! What was already reported stays reported (the diagnostics of the
//! re-run updates, poses a caller read in between); the estimate from the
//! detection on is the re-run one.

use std::collections::VecDeque;

use super::fuser::Fuser;
use crate::geometry::Rigid2;
use crate::sensor::{Imu, Odometry, Pose2};

/// One call into a [`Fuser`], as it was made.
#[derive(Debug, Clone)]
pub(super) enum Input {
    Imu(i64, Box<Imu>),
    YawRate(i64, f64),
    Odometry(i64, Box<Odometry>),
    OdometryPose(i64, Pose2),
    Pose(i64, Rigid2),
    SetPose(i64, Rigid2),
    Advance(i64),
}

impl Input {
    pub(super) fn time_ns(&self) -> i64 {
        match self {
            Self::Imu(t, _)
            | Self::YawRate(t, _)
            | Self::Odometry(t, _)
            | Self::OdometryPose(t, _)
            | Self::Pose(t, _)
            | Self::SetPose(t, _)
            | Self::Advance(t) => *t,
        }
    }

    /// Whether the input may update the filter with wheel odometry.
    pub(super) fn is_odometry(&self) -> bool {
        matches!(self, Self::Odometry(..) | Self::OdometryPose(..))
    }
}

/// The fuser before one odometry update, and every input from that update
/// on up to the next.
#[derive(Debug)]
struct Checkpoint {
    before: Fuser,
    inputs: Vec<Input>,
}

/// The last few checkpoints of a fuser. A copy of a fuser starts without
/// one (`clone` gives an empty history that records nothing), so a
/// checkpoint or a look-ahead copy does not carry the history along.
#[derive(Debug, Default)]
pub(super) struct History {
    /// Odometry updates kept; 0 records nothing.
    depth: usize,
    /// A checkpoint older than this (by its update's time) is dropped, ns.
    max_age_ns: i64,
    checkpoints: VecDeque<Checkpoint>,
}

impl Clone for History {
    fn clone(&self) -> Self {
        Self::default()
    }
}

impl History {
    /// A history of the last `depth` odometry updates, none older than
    /// `max_age_s` seconds (a rewind longer than the longest slip is never
    /// wanted, and the inputs after the last update would otherwise pile
    /// up when the odometry stops).
    pub(super) fn new(depth: usize, max_age_s: f64) -> Self {
        Self {
            depth,
            max_age_ns: (max_age_s * 1e9) as i64,
            checkpoints: VecDeque::with_capacity(depth + 1),
        }
    }

    /// Whether it records.
    pub(super) fn is_on(&self) -> bool {
        self.depth > 0
    }

    /// Records `input`; `before` is the fuser's state before it if it
    /// updated the filter with odometry.
    pub(super) fn record(&mut self, input: Input, before: Option<Fuser>) {
        let now = input.time_ns();
        match before {
            Some(before) => {
                self.checkpoints.push_back(Checkpoint {
                    before,
                    inputs: vec![input],
                });
                if self.checkpoints.len() > self.depth {
                    self.checkpoints.pop_front();
                }
            }
            None => {
                if let Some(last) = self.checkpoints.back_mut() {
                    last.inputs.push(input);
                }
            }
        }
        while let Some(first) = self.checkpoints.front()
            && first
                .inputs
                .first()
                .is_some_and(|i| now - i.time_ns() > self.max_age_ns)
        {
            self.checkpoints.pop_front();
        }
    }

    /// Empties the history: the state before the `updates`-th last
    /// odometry update (or the oldest kept), every input since in order,
    /// and the number of odometry updates among them.
    pub(super) fn rewind(&mut self, updates: usize) -> Option<(Fuser, Vec<Input>, usize)> {
        let updates = updates.min(self.checkpoints.len());
        let skip = self.checkpoints.len() - updates;
        let mut all = self.checkpoints.drain(..).skip(skip);
        let first = all.next()?;
        let mut inputs = first.inputs;
        for c in all {
            inputs.extend(c.inputs);
        }
        Some((first.before, inputs, updates))
    }
}

#[cfg(test)]
mod tests {
    use super::super::fuser::FilterKind;
    use super::super::ukf::UkfConfig;
    use super::*;

    /// A straight drive at 1 m/s for 20 s, no noise; from 8 s to 9 s the
    /// wheels slip, reporting 1.5 m/s and a 0.15 rad/s turn. The final
    /// pose of the AUKF, with and without the rewind, and what the updates
    /// that rewound report.
    fn drive(rewind: bool, slip: bool) -> (Pose2, Vec<usize>) {
        let mut config = UkfConfig::default();
        config.adaptive.slip.rewind = rewind;
        let mut f = Fuser::new(FilterKind::Aukf, &config);
        let mut odom = Pose2::default();
        let mut rewound = Vec::new();
        for i in 0..=2000 {
            let t = i64::from(i) * 10_000_000;
            f.add_yaw_rate(t, 0.0);
            if i % 4 == 0 {
                let slipping = slip && (800..900).contains(&i);
                let (v, w) = if slipping { (1.5, 0.15) } else { (1.0, 0.0) };
                if i > 0 {
                    let mid = odom.theta + 0.5 * w * 0.04;
                    odom.x += v * 0.04 * mid.cos();
                    odom.y += v * 0.04 * mid.sin();
                    odom.theta += w * 0.04;
                }
                if let Some(d) = f.add_odometry_pose(t, odom) {
                    rewound.extend((d.rewound > 0).then_some(d.rewound));
                }
            }
        }
        (f.pose(), rewound)
    }

    #[test]
    fn a_slips_first_readings_are_taken_back() {
        let (off, none) = drive(false, true);
        let (on, rewound) = drive(true, true);
        // Flagged at the fifth slipping reading: those five are re-run.
        assert!(none.is_empty());
        assert_eq!(rewound, [5]);
        // Truth: (20, 0), heading 0. Without the rewind the five readings
        // up to the detection turned the heading by 2 mrad and added
        // 1.5 cm; with it the run ends where the same drive without a slip
        // does (a dead-reckoned UKF falls short of the truth by a little,
        // see `Ukf::rebase`).
        let (clean, _) = drive(true, false);
        assert!(off.theta.abs() > 1e-3, "{off:?}");
        assert!(on.theta.abs() < 1e-6 && on.y.abs() < 1e-4, "{on:?}");
        assert!(
            (on.x - clean.x).abs() < 0.1 * (off.x - clean.x).abs(),
            "{on:?} {off:?} {clean:?}"
        );
    }

    #[test]
    fn without_a_slip_the_history_changes_nothing() {
        assert_eq!(drive(true, false), drive(false, false));
    }
}
