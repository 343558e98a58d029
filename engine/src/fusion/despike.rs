//! Screening the gyro for isolated spikes, the one heavy tail the filter
//! cannot gate.
//!
//! The gyro drives the filter's prediction, so its errors are integrated
//! into the heading and no measurement update sees them one by one: the
//! wheels measure the yaw rate, not the heading, and a spike's heading
//! step outlives it. A spike is told from a change of rate by its
//! neighbours: the reading before and the one after both lie far, on the
//! same side, from the one between, and nearer each other than half that.
//! A turn that begins moves every later reading, so no reading of a step
//! or a ramp is isolated in that sense. The held reading is judged when
//! the next one arrives, which is when the filter integrates it (the rate
//! is held from one reading to the next); a spike is replaced by its
//! neighbours' mean. "Far" is `k` robust standard deviations of
//! consecutive differences, from the median of the last [`SCALE_WINDOW`].

/// How many recent consecutive differences set the scale.
pub const SCALE_WINDOW: usize = 64;

/// The median absolute value of a zero-mean Gaussian, in standard deviations.
const MEDIAN_ABS_NORMAL: f64 = 0.674_489_75;

/// The screen's state: the two latest readings and the recent differences.
#[derive(Debug, Clone)]
pub struct Despike {
    k: f64,
    before: Option<f64>,
    held: Option<f64>,
    /// The last consecutive differences, a ring once full.
    differences: [f64; SCALE_WINDOW],
    count: usize,
    replaced: u64,
}

impl Despike {
    /// A screen that replaces readings more than `k` robust standard
    /// deviations of the consecutive differences off both neighbours, on one
    /// side, where the neighbours lie nearer each other than half that.
    pub fn new(k: f64) -> Self {
        Self {
            k,
            before: None,
            held: None,
            differences: [0.0; SCALE_WINDOW],
            count: 0,
            replaced: 0,
        }
    }

    /// Takes the next reading; returns the held reading's replacement if it
    /// was a spike (then it stands as the next reading's predecessor).
    pub fn push(&mut self, next: f64) -> Option<f64> {
        let replacement = match (self.before, self.held) {
            (Some(a), Some(b)) => {
                let (up, down) = (b - a, b - next);
                let off = up.abs().min(down.abs());
                // The shape first: the median is needed only for a reading
                // that stands out on one side.
                let shaped = up * down > 0.0 && (next - a).abs() < 0.5 * off;
                let far = || self.scale().is_some_and(|scale| off > self.k * scale);
                (shaped && far()).then_some(0.5 * (a + next))
            }
            _ => None,
        };
        if replacement.is_some() {
            self.replaced += 1;
        }
        let held = replacement.or(self.held);
        if let Some(h) = held {
            self.differences[self.count % SCALE_WINDOW] = (next - h).abs();
            self.count += 1;
        }
        self.before = held;
        self.held = Some(next);
        replacement
    }

    /// How many readings were replaced so far.
    pub fn replaced(&self) -> u64 {
        self.replaced
    }

    /// The robust standard deviation of consecutive differences, once the
    /// window is full (None before: too few to tell a spike).
    fn scale(&self) -> Option<f64> {
        if self.count < SCALE_WINDOW {
            return None;
        }
        let mut scratch = self.differences;
        let (_, median, _) = scratch.select_nth_unstable_by(SCALE_WINDOW / 2, f64::total_cmp);
        Some(*median / MEDIAN_ABS_NORMAL)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn noise(i: usize) -> f64 {
        // A deterministic ±0.01 pattern of a noisy gyro.
        0.01 * ((i * 7919 % 13) as f64 / 6.0 - 1.0)
    }

    fn warmed(k: f64) -> Despike {
        let mut d = Despike::new(k);
        for i in 0..SCALE_WINDOW + 2 {
            assert_eq!(d.push(noise(i)), None);
        }
        d
    }

    #[test]
    fn an_isolated_spike_is_replaced_by_its_neighbours_mean() {
        let mut d = warmed(4.0);
        let i = SCALE_WINDOW + 2;
        assert_eq!(d.push(0.5), None); // held: judged with the next
        let replaced = d.push(noise(i + 1)).expect("a spike");
        let before = noise(i - 1);
        assert!((replaced - 0.5 * (before + noise(i + 1))).abs() < 1e-15);
        assert_eq!(d.replaced(), 1);
    }

    #[test]
    fn a_step_and_a_ramp_pass() {
        let mut d = warmed(4.0);
        for i in 0..50 {
            // A turn that begins: a step to 0.5 rad/s, then a ramp on.
            assert_eq!(d.push(0.5 + 0.02 * i as f64 + noise(i)), None);
        }
        assert_eq!(d.replaced(), 0);
    }

    #[test]
    fn nothing_is_judged_before_the_scale_is_known() {
        let mut d = Despike::new(4.0);
        for v in [0.0, 9.0, 0.0, 9.0, 0.0] {
            assert_eq!(d.push(v), None);
        }
    }
}
