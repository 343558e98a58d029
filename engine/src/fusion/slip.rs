//! Wheel-slip detection for the adaptive UKF ("gyrodometry", Borenstein &
//! Feng 1996): the wheels' yaw rate is checked against the gyro's, and a
//! sustained disagreement means a wheel slips, so neither the wheels' yaw
//! rate nor their speed is to be trusted until it ends.
//!
//! One sample cannot tell a slip from noise: a slip of 2σ passes a χ² gate
//! on every sample while it drags the gyro-bias estimate along, since to the
//! filter a constant yaw-rate offset looks like a bias. The mean of the last
//! few normalised yaw-rate innovations can: a slip of 2σ held for eight
//! samples is a 5.7σ mean. The detector tests that mean (each innovation
//! clipped at the gate's bound, so one glitch cannot pass for a slip), and
//! gives up after `max_seconds`: a disagreement that long is a real change
//! (a bias step), which the filter must then learn rather than reject
//! forever.
//!
//! Wheel odometry often lags the IMU (the Husky bag's by about 0.4 s): then
//! every turn's start and end look like a slip. So the detector compares the
//! wheels with the gyro as it read up to `max_lag_seconds` earlier, at the
//! lag that has fitted the wheels best over the last few hundred updates.

use std::collections::VecDeque;

/// Settings of the slip detector.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SlipConfig {
    /// Odometry updates whose yaw-rate innovations are averaged; 0 turns
    /// the detector off.
    pub window: usize,
    /// Two-sided probability of the test on the mean: a consistent filter
    /// flags a slip on one window in 1 / (1 − p).
    pub probability: f64,
    /// Longest slip, s: a disagreement that lasts longer is taken as real.
    pub max_seconds: f64,
    /// Longest odometry lag behind the gyro that is searched for, s; 0
    /// compares the two at the same time.
    pub max_lag_seconds: f64,
    /// When a slip is detected, re-run the filter from before the slip's
    /// first reading (the change point of the window's mean, see
    /// [`SlipDetector::slip_readings`]) with the slip's readings rejected
    /// (`fusion/rewind.rs`): accepted, the readings that led up to the
    /// detection bend the heading and the gyro-bias estimate.
    pub rewind: bool,
}

impl Default for SlipConfig {
    fn default() -> Self {
        Self {
            window: 8,
            probability: 0.9999,
            max_seconds: 3.0,
            max_lag_seconds: 1.0,
            rewind: true,
        }
    }
}

impl SlipConfig {
    /// Checks ranges; the error names the field.
    pub fn validate(&self) -> Result<(), String> {
        if self.window > 1000 {
            return Err(format!(
                "slip.window must be at most 1000, got {}",
                self.window
            ));
        }
        if !(0.5..1.0).contains(&self.probability) {
            return Err(format!(
                "slip.probability must be in [0.5, 1), got {}",
                self.probability
            ));
        }
        if !(self.max_seconds.is_finite() && self.max_seconds > 0.0) {
            return Err(format!(
                "slip.max_seconds must be > 0, got {}",
                self.max_seconds
            ));
        }
        if !(0.0..=10.0).contains(&self.max_lag_seconds) {
            return Err(format!(
                "slip.max_lag_seconds must be in [0, 10], got {}",
                self.max_lag_seconds
            ));
        }
        Ok(())
    }
}

/// Spacing of the lags tried, s.
const LAG_STEP_S: f64 = 0.05;
/// Weight of the newest squared residual in each lag's running mean.
const LAG_FORGETTING: f64 = 0.02;

/// The detector's state: the last innovations, the gyro's recent readings,
/// how well each lag fits and how long a slip lasts.
#[derive(Debug, Clone)]
pub struct SlipDetector {
    config: SlipConfig,
    /// The bound on |mean| · √n, a standard normal quantile.
    bound: f64,
    /// Each innovation is clipped to ± this before it is averaged.
    clip: f64,
    recent: VecDeque<f64>,
    /// Seconds the current slip has lasted, if one is flagged.
    slipping_s: Option<f64>,
    /// Whether the last observation began a slip.
    began: bool,
    /// Time of the filter, s, as the predictions advanced it.
    now_s: f64,
    /// `(time s, yaw rate)` of the gyro over the last `max_lag_seconds`.
    gyro: VecDeque<(f64, f64)>,
    /// Running mean squared residual of the wheels' yaw rate at each lag
    /// `i · LAG_STEP_S`.
    lag_fit: Vec<f64>,
}

impl SlipDetector {
    /// A detector, or `None` if the config turns it off; `clip` bounds what
    /// one normalised innovation counts in the mean.
    pub fn new(config: &SlipConfig, clip: f64) -> Option<Self> {
        let lags = (config.max_lag_seconds / LAG_STEP_S).round() as usize + 1;
        (config.window > 0).then(|| Self {
            bound: super::ukf::chi2_quantile(1, config.probability).sqrt(),
            clip,
            recent: VecDeque::with_capacity(config.window),
            slipping_s: None,
            began: false,
            now_s: 0.0,
            gyro: VecDeque::new(),
            lag_fit: vec![0.0; lags],
            config: config.clone(),
        })
    }

    /// Records the gyro's yaw rate `dt` seconds after the previous one.
    pub fn add_gyro(&mut self, dt: f64, yaw_rate: f64) {
        self.now_s += dt.max(0.0);
        self.gyro.push_back((self.now_s, yaw_rate));
        let horizon = self.now_s - self.config.max_lag_seconds - LAG_STEP_S;
        while self.gyro.len() > 1 && self.gyro[1].0 <= horizon {
            self.gyro.pop_front();
        }
    }

    /// The gyro's reading nearest to `lag_s` seconds ago.
    fn gyro_ago(&self, lag_s: f64) -> Option<f64> {
        let t = self.now_s - lag_s;
        self.gyro
            .iter()
            .min_by(|a, b| (a.0 - t).abs().total_cmp(&(b.0 - t).abs()))
            .map(|&(_, g)| g)
    }

    /// Takes one odometry yaw-rate innovation `innovation` (the wheels'
    /// rate minus the filter's, which follows the gyro now) with its
    /// predicted standard deviation `std`, `dt` seconds after the previous
    /// one; true if the wheels slip now.
    ///
    /// ```
    /// use mapwright_engine::fusion::slip::{SlipConfig, SlipDetector};
    /// let mut d = SlipDetector::new(&SlipConfig::default(), 2.6).unwrap();
    /// let noise = [0.3, -1.1, 0.8, -0.2, 1.4, -0.9];
    /// assert!(noise.iter().all(|&e| !d.observe(e, 1.0, 0.04)));
    /// // A 2σ offset held for the eight samples of the default window is
    /// // flagged.
    /// let flags: Vec<bool> = (0..8).map(|_| d.observe(2.0, 1.0, 0.04)).collect();
    /// assert_eq!(flags.last(), Some(&true));
    /// ```
    pub fn observe(&mut self, innovation: f64, std: f64, dt: f64) -> bool {
        // The residual at lag L: the wheels against the gyro of L ago.
        let now = self.gyro_ago(0.0);
        let mut best = (f64::INFINITY, innovation);
        for i in 0..self.lag_fit.len() {
            let shift = match (now, self.gyro_ago(i as f64 * LAG_STEP_S)) {
                (Some(g_now), Some(g_then)) => g_now - g_then,
                _ => 0.0,
            };
            let residual = innovation + shift;
            let fit = &mut self.lag_fit[i];
            *fit += LAG_FORGETTING * (residual * residual - *fit);
            if *fit < best.0 {
                best = (*fit, residual);
            }
        }
        if self.recent.len() == self.config.window {
            self.recent.pop_front();
        }
        self.recent
            .push_back((best.1 / std).clamp(-self.clip, self.clip));
        let n = self.recent.len() as f64;
        let z = self.recent.iter().sum::<f64>() / n.sqrt();
        let disagrees = self.recent.len() == self.config.window && z.abs() > self.bound;
        self.began = disagrees && self.slipping_s.is_none();
        self.slipping_s = match (disagrees, self.slipping_s) {
            (false, _) => None,
            (true, None) => Some(0.0),
            (true, Some(s)) => Some(s + dt.max(0.0)),
        };
        self.slipping_s
            .is_some_and(|s| s <= self.config.max_seconds)
    }

    /// Whether the last observation began a slip: the window's readings, not
    /// only the last one, were taken while the wheels slipped.
    pub fn began(&self) -> bool {
        self.began
    }

    /// How many of the last readings the slip took, by the change point of
    /// the window's mean: the `k` that maximises |sum of the last k| / √k
    /// (the likelihood ratio of a step in the mean k readings ago).
    pub fn slip_readings(&self) -> usize {
        let mut sum = 0.0;
        let mut best = (0.0, 0);
        for (k, e) in self.recent.iter().rev().enumerate() {
            sum += e;
            let score = sum.abs() / ((k + 1) as f64).sqrt();
            if score > best.0 {
                best = (score, k + 1);
            }
        }
        best.1
    }

    /// The lag behind the gyro that fits the wheels best so far, s.
    pub fn lag_s(&self) -> f64 {
        let best = (0..self.lag_fit.len())
            .min_by(|&a, &b| self.lag_fit[a].total_cmp(&self.lag_fit[b]))
            .unwrap_or(0);
        best as f64 * LAG_STEP_S
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_long_disagreement_is_taken_as_real() {
        let config = SlipConfig::default();
        let mut d = SlipDetector::new(&config, 2.6).unwrap();
        let flags: Vec<bool> = (0..100).map(|_| d.observe(3.0, 1.0, 0.04)).collect();
        let first = flags.iter().position(|&f| f).unwrap();
        let last = flags.iter().rposition(|&f| f).unwrap();
        assert_eq!(first, config.window - 1);
        // 3 s at 25 Hz (give or take the rounding of the summed steps),
        // then no more.
        assert!((74..=75).contains(&(last - first)), "{first}..{last}");
        // Agreement ends it; a new disagreement starts a new slip.
        for _ in 0..config.window {
            d.observe(0.0, 1.0, 0.04);
        }
        let flags: Vec<bool> = (0..5).map(|_| d.observe(5.0, 1.0, 0.04)).collect();
        assert!(flags.contains(&true));
    }

    #[test]
    fn a_lagging_odometry_is_not_a_slip() {
        // The gyro at 100 Hz, the wheels at 10 Hz reporting what the gyro
        // read 0.4 s earlier, through turns of ±0.5 rad/s.
        let mut d = SlipDetector::new(&SlipConfig::default(), 2.6).unwrap();
        let rate = |t: f64| 0.5 * (t * 0.8).sin().signum() * (t * 0.8).sin().abs().sqrt();
        let mut flagged = 0;
        for step in 1..=6000 {
            let t = step as f64 * 0.01;
            d.add_gyro(0.01, rate(t));
            if step % 10 == 0 {
                let innovation = rate(t - 0.4) - rate(t);
                flagged += usize::from(d.observe(innovation, 0.05, 0.1));
            }
        }
        assert!((d.lag_s() - 0.4).abs() < 0.026, "lag {}", d.lag_s());
        // Only while the lag is still being learnt.
        assert!(flagged < 20, "{flagged} of 600 flagged");
        // The same wheels, read as if on time, would be flagged at turns.
        let mut blind = SlipDetector::new(
            &SlipConfig {
                max_lag_seconds: 0.0,
                ..SlipConfig::default()
            },
            2.6,
        )
        .unwrap();
        let mut flagged = 0;
        for step in 1..=6000 {
            let t = step as f64 * 0.01;
            blind.add_gyro(0.01, rate(t));
            if step % 10 == 0 {
                flagged += usize::from(blind.observe(rate(t - 0.4) - rate(t), 0.05, 0.1));
            }
        }
        assert!(flagged > 100, "{flagged} of 600 flagged");
    }

    #[test]
    fn white_noise_is_rarely_flagged() {
        use rand::{SeedableRng, rngs::StdRng};
        use rand_distr::{Distribution, StandardNormal};
        let mut rng = StdRng::seed_from_u64(7);
        let mut d = SlipDetector::new(&SlipConfig::default(), 2.6).unwrap();
        let n = 100_000;
        let flagged = (0..n)
            .filter(|_| d.observe(StandardNormal.sample(&mut rng), 1.0, 0.04))
            .count();
        // One window in a thousand, for overlapping windows a few samples each.
        assert!(flagged < n / 200, "{flagged} of {n}");
    }
}
