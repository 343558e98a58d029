//! How late the scans are stamped: the lag at which the odometry's heading
//! best explains the matched headings.
//!
//! A scan taken at `t − δ` and stamped `t` is matched where the robot was at
//! `t − δ`, so the heading change local SLAM finds between two scans is the
//! odometry's between the two stamps shifted back by `δ`. Only a change of
//! turn rate tells lags apart (a steady turn gives every lag the same
//! change), so each scan is compared with one about half a second older,
//! which spans the start or end of a turn, and each candidate lag's cost
//! is a sum of clipped squared residuals, so that odometry glitches and bad
//! matches cost a bounded amount. The estimate does not depend on
//! [`crate::slam::config::LocalSlamConfig::scan_latency_s`] or on whether
//! local SLAM applies the estimate: those move the prediction, not where the
//! scan matches.

use std::collections::VecDeque;

use crate::geometry::normalize_angle;

/// Candidate lags: 0 to 0.4 s in 10 ms steps. A negative lag (scans stamped
/// early) would need odometry from after the scan and is not tried.
const LAG_STEP_NS: i64 = 10_000_000;
const LAGS: usize = 41;
/// A scan is compared with the newest one at least this much older.
const BASELINE_NS: i64 = 500_000_000;
/// Pairs further apart (the robot stood still, the log has a gap) are skipped.
const MAX_BASELINE_NS: i64 = 1_000_000_000;
/// Residuals are clipped here (5°).
const CLIP_RAD: f64 = 5.0 * std::f64::consts::PI / 180.0;
/// Pairs below which there is no estimate.
const MIN_PAIRS: u64 = 50;
/// Pairs from which the estimate is [`ScanLatencyEstimator::settled`]. The
/// first estimates swing: intel's read 0.24 s at 150 pairs (its log's
/// first 20 s), then 0 from 177 on; mit-csail's 0.09–0.25 s before 100
/// pairs, 0.13–0.15 s from 300 on; aces' 0.06–0.07 s from 170 on.
const SETTLED_PAIRS: u64 = 300;
/// A lag is reported only where it lowers the cost by this fraction of
/// lag 0's: a flat cost (no change of turn rate, or odometry that follows
/// the matches) shows no lag.
const MIN_GAIN: f64 = 0.02;

/// The lag estimate so far.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct LatencyEstimate {
    /// How much later than taken the scans are stamped, s (0 to 0.4).
    pub lag_s: f64,
    /// Scan pairs compared.
    pub pairs: u64,
    /// Root mean clipped residual at the estimate, degrees.
    pub rms_deg: f64,
    /// The same at lag 0 (the stamps taken as they are), degrees.
    pub rms_at_zero_deg: f64,
}

/// Accumulates the cost of each candidate lag, one scan at a time, in
/// constant memory.
///
/// ```
/// use mapwright_engine::slam::latency::ScanLatencyEstimator;
/// // The robot turns at 0.5 rad/s for a second, then stops turning, and
/// // so on; scans every 0.1 s are stamped 0.15 s late.
/// let heading = |t_ns: i64| {
///     let t = t_ns as f64 * 1e-9;
///     let (whole, part) = ((t / 2.0).floor(), t % 2.0);
///     0.5 * (whole + part.min(1.0))
/// };
/// let mut estimator = ScanLatencyEstimator::default();
/// for i in 10..400 {
///     let stamp = i * 100_000_000;
///     estimator.add(stamp, heading(stamp - 150_000_000), |a, b| {
///         Some(heading(b) - heading(a))
///     });
/// }
/// let estimate = estimator.estimate().unwrap();
/// assert!((estimate.lag_s - 0.15).abs() < 0.011);
/// assert!(estimate.rms_deg < estimate.rms_at_zero_deg);
/// ```
#[derive(Debug, Clone)]
pub struct ScanLatencyEstimator {
    /// Recent scans: stamp, matched heading.
    recent: VecDeque<(i64, f64)>,
    cost: [f64; LAGS],
    pairs: u64,
}

impl Default for ScanLatencyEstimator {
    fn default() -> Self {
        Self {
            recent: VecDeque::new(),
            cost: [0.0; LAGS],
            pairs: 0,
        }
    }
}

impl ScanLatencyEstimator {
    /// Adds a matched scan: its stamp, its heading in the local frame, and
    /// the odometry's heading change between two times (None where the
    /// odometry does not cover them).
    pub fn add(
        &mut self,
        time_ns: i64,
        heading: f64,
        odometry_turn: impl Fn(i64, i64) -> Option<f64>,
    ) {
        // The newest earlier scan at least BASELINE_NS older.
        while self
            .recent
            .get(1)
            .is_some_and(|&(t, _)| t <= time_ns - BASELINE_NS)
        {
            self.recent.pop_front();
        }
        if let Some(&(t0, heading0)) = self.recent.front() {
            let span = time_ns - t0;
            if (BASELINE_NS..=MAX_BASELINE_NS).contains(&span) {
                self.add_pair(
                    t0,
                    time_ns,
                    normalize_angle(heading - heading0),
                    &odometry_turn,
                );
            }
        }
        self.recent.push_back((time_ns, heading));
    }

    fn add_pair(
        &mut self,
        from_ns: i64,
        to_ns: i64,
        matched_turn: f64,
        odometry_turn: &impl Fn(i64, i64) -> Option<f64>,
    ) {
        let mut cost = [0.0; LAGS];
        for (k, c) in cost.iter_mut().enumerate() {
            let lag = k as i64 * LAG_STEP_NS;
            // Every lag or none, so that the costs stay comparable.
            let Some(turn) = odometry_turn(from_ns - lag, to_ns - lag) else {
                return;
            };
            *c = normalize_angle(matched_turn - turn)
                .abs()
                .min(CLIP_RAD)
                .powi(2);
        }
        for (total, c) in self.cost.iter_mut().zip(cost) {
            *total += c;
        }
        self.pairs += 1;
    }

    /// The estimated lag, s, once enough pairs were compared for it to be
    /// acted on (see `SETTLED_PAIRS`).
    pub fn settled(&self) -> Option<f64> {
        self.estimate()
            .filter(|e| e.pairs >= SETTLED_PAIRS)
            .map(|e| e.lag_s)
    }

    /// The lag of least cost, once enough scan pairs were compared (0 when
    /// no lag lowers the cost by 2 %).
    pub fn estimate(&self) -> Option<LatencyEstimate> {
        if self.pairs < MIN_PAIRS {
            return None;
        }
        let (best, cost) = self
            .cost
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(b.1))
            .filter(|&(_, &c)| c < (1.0 - MIN_GAIN) * self.cost[0])
            .unwrap_or((0, &self.cost[0]));
        let rms = |c: f64| (c / self.pairs as f64).sqrt().to_degrees();
        Some(LatencyEstimate {
            lag_s: (best as i64 * LAG_STEP_NS) as f64 / 1e9,
            pairs: self.pairs,
            rms_deg: rms(*cost),
            rms_at_zero_deg: rms(self.cost[0]),
        })
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// An estimator fed `scans` scans 75 ms apart of a robot [`turning`],
    /// stamped `lag_ns` late, with exact odometry.
    pub(crate) fn fed(lag_ns: i64, scans: i64) -> ScanLatencyEstimator {
        let mut estimator = ScanLatencyEstimator::default();
        for i in 20..20 + scans {
            let stamp = i * 75_000_000;
            estimator.add(stamp, turning(stamp - lag_ns), |a, b| {
                Some(turning(b) - turning(a))
            });
        }
        estimator
    }

    /// Turns at 0.6 rad/s for two seconds, then straight for two.
    fn turning(t_ns: i64) -> f64 {
        let t = t_ns as f64 * 1e-9;
        let (cycle, phase) = ((t / 4.0).floor(), t % 4.0);
        0.6 * (2.0 * cycle + phase.min(2.0))
    }

    /// Deterministic pseudo-random numbers in [-1, 1] (xorshift).
    fn uniform(seed: &mut u64) -> f64 {
        *seed ^= *seed << 13;
        *seed ^= *seed >> 7;
        *seed ^= *seed << 17;
        (*seed % 2001) as f64 / 1000.0 - 1.0
    }

    /// Scans every 75 ms stamped `lag_ns` late, uniform noise of up to
    /// `noise_rad` on the matches and every `glitch_every`th match 20° off.
    fn estimate(lag_ns: i64, noise_rad: f64, glitch_every: i64) -> Option<LatencyEstimate> {
        let mut estimator = ScanLatencyEstimator::default();
        let mut seed = 1u64;
        for i in 20..800 {
            let stamp = i * 75_000_000;
            let noise = noise_rad * uniform(&mut seed);
            let glitch = if i % glitch_every == 0 { 0.35 } else { 0.0 };
            estimator.add(stamp, turning(stamp - lag_ns) + noise + glitch, |a, b| {
                Some(turning(b) - turning(a))
            });
        }
        estimator.estimate()
    }

    #[test]
    fn finds_the_lag_it_was_given() {
        for lag_ms in [0, 40, 100, 250, 400] {
            let e = estimate(lag_ms * 1_000_000, 0.005, i64::MAX).unwrap();
            assert!(
                (e.lag_s - lag_ms as f64 * 1e-3).abs() < 0.0101,
                "{lag_ms} ms: {e:?}"
            );
            assert!(e.rms_deg <= e.rms_at_zero_deg);
        }
    }

    #[test]
    fn glitches_cost_a_bounded_amount() {
        // Every fifth match 20° off: the clipped cost still finds the lag.
        let e = estimate(120_000_000, 0.005, 5).unwrap();
        assert!((e.lag_s - 0.12).abs() < 0.0101, "{e:?}");
    }

    #[test]
    fn a_steady_turn_shows_no_lag() {
        // A constant turn rate gives every lag the same odometry turn: only
        // the noise differs between lags, and no lag is reported.
        let mut estimator = ScanLatencyEstimator::default();
        let mut seed = 7u64;
        for i in 20..800i64 {
            let stamp = i * 75_000_000;
            let noise = 0.01 * uniform(&mut seed);
            let turn = |t: i64| 0.3 * t as f64 * 1e-9;
            estimator.add(stamp, turn(stamp - 200_000_000) + noise, |a, b| {
                Some(turn(b) - turn(a))
            });
        }
        assert_eq!(estimator.estimate().map(|e| e.lag_s), Some(0.0));
    }

    #[test]
    fn an_estimate_settles_only_after_enough_pairs() {
        let pairs = |scans| fed(100_000_000, scans).estimate().map(|e| e.pairs);
        // Each scan after the first half second makes a pair.
        let scans = (1..800).find(|&n| pairs(n) == Some(SETTLED_PAIRS)).unwrap();
        assert_eq!(fed(100_000_000, scans - 1).settled(), None);
        assert!(fed(100_000_000, scans - 1).estimate().is_some());
        assert_eq!(fed(100_000_000, scans).settled(), Some(0.1));
    }

    #[test]
    fn no_estimate_without_odometry_or_enough_pairs() {
        let mut blind = ScanLatencyEstimator::default();
        for i in 0..1000i64 {
            blind.add(i * 50_000_000, 0.0, |_, _| None);
        }
        assert_eq!(blind.estimate(), None);
        let mut few = ScanLatencyEstimator::default();
        for i in 0..20i64 {
            few.add(i * 50_000_000, turning(i * 50_000_000), |a, b| {
                Some(turning(b) - turning(a))
            });
        }
        assert_eq!(few.estimate(), None);
    }
}
