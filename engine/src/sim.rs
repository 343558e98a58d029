//! The fusion simulator (paper §IV.A): a planar drive with a yaw sweep to
//! 190°, IMU at 100 Hz, wheel odometry at 25 Hz, ground truth, and the noise
//! a real robot meets; each filter runs on the same measurements through
//! [`Fuser`] and is scored against the truth.
//!
//! Scenarios (every constant below is the scenario, not a tuning knob). In
//! all of them the gyro has a constant turn-on bias drawn from N(0, 0.005
//! rad/s), as a calibrated MEMS gyro does.
//! - `gaussian`: white Gaussian noise on the gyro (σ 0.01 rad/s) and on the
//!   wheel speed and yaw rate (σ 0.05 m/s, 0.05 rad/s) — the filter's model;
//! - `heavy-tailed`: the same scales, Student-t with 2 degrees of freedom
//!   (bumps, encoder glitches);
//! - `slip`: Gaussian, plus wheel-slip bursts (on average one per 10 s,
//!   0.5–2 s long) in which the wheels over-report speed by 30–100% and
//!   yaw rate by ±0.1–0.3 rad/s;
//! - `bias`: Gaussian, plus a gyro bias starting at 0.01 rad/s and drifting
//!   as a random walk (0.002 rad/s/√s).

use rand::{Rng, SeedableRng, rngs::StdRng};
use rand_distr::{Distribution, Normal, StudentT};

use crate::fusion::fuser::{FilterKind, Fuser};
use crate::fusion::ukf::UkfConfig;
use crate::sensor::Pose2;

/// A noise scenario.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Scenario {
    /// White Gaussian noise, the filter's own model.
    Gaussian,
    /// Student-t (ν = 2) noise of the same scale.
    HeavyTailed,
    /// Gaussian plus wheel-slip bursts.
    Slip,
    /// Gaussian plus a drifting gyro bias.
    Bias,
}

impl Scenario {
    /// All scenarios.
    pub const ALL: [Scenario; 4] = [Self::Gaussian, Self::HeavyTailed, Self::Slip, Self::Bias];

    /// The name used on the command line and in JSON.
    pub fn name(self) -> &'static str {
        match self {
            Self::Gaussian => "gaussian",
            Self::HeavyTailed => "heavy-tailed",
            Self::Slip => "slip",
            Self::Bias => "bias",
        }
    }
}

impl std::str::FromStr for Scenario {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Self::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| format!("unknown scenario '{s}' (gaussian, heavy-tailed, slip or bias)"))
    }
}

/// Duration of the drive, s.
const DURATION_S: f64 = 120.0;
/// Ground truth is integrated at 1 kHz.
const TRUTH_DT_NS: i64 = 1_000_000;
const IMU_EVERY: i64 = 10; // 100 Hz
const ODOM_EVERY: i64 = 40; // 25 Hz
const GYRO_STD: f64 = 0.01;
/// A calibrated MEMS gyro's residual turn-on bias (0.3°/s), rad/s.
const TURN_ON_BIAS_STD: f64 = 0.005;
const SPEED_STD: f64 = 0.05;
const YAW_RATE_STD: f64 = 0.05;

/// The true yaw: 0 → 190° → 0 over the drive (a raised cosine).
fn true_yaw(t: f64) -> f64 {
    let peak = 190f64.to_radians();
    0.5 * peak * (1.0 - (std::f64::consts::TAU * t / DURATION_S).cos())
}

fn true_yaw_rate(t: f64) -> f64 {
    let peak = 190f64.to_radians();
    0.5 * peak * std::f64::consts::TAU / DURATION_S * (std::f64::consts::TAU * t / DURATION_S).sin()
}

fn true_speed(t: f64) -> f64 {
    1.0 + 0.3 * (std::f64::consts::TAU * t / 40.0).sin()
}

/// Errors of one estimator on one run.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct RunErrors {
    /// Largest |x − x_true|, m.
    pub x_max_m: f64,
    /// Mean |x − x_true|, m.
    pub x_mean_m: f64,
    /// Largest |y − y_true|, m.
    pub y_max_m: f64,
    /// Mean |y − y_true|, m.
    pub y_mean_m: f64,
    /// Root mean square position error, m.
    pub pos_rmse_m: f64,
}

struct Noise {
    scenario: Scenario,
    normal: Normal<f64>,
    student: StudentT<f64>,
}

impl Noise {
    fn sample(&self, rng: &mut StdRng, std: f64) -> f64 {
        std * match self.scenario {
            Scenario::HeavyTailed => self.student.sample(rng),
            _ => self.normal.sample(rng),
        }
    }
}

/// Wheel-slip state: remaining duration and the errors it causes.
#[derive(Default)]
struct Slip {
    until_s: f64,
    speed_gain: f64,
    yaw_rate: f64,
}

/// Runs one seed of a scenario through every filter kind; the errors are
/// sampled at each odometry message, in [`FilterKind::ALL`] order.
pub fn run(scenario: Scenario, seed: u64, config: &UkfConfig) -> [RunErrors; 3] {
    let mut rng = StdRng::seed_from_u64(seed);
    let noise = Noise {
        scenario,
        normal: Normal::new(0.0, 1.0).unwrap_or_else(|_| unreachable!()),
        student: StudentT::new(2.0).unwrap_or_else(|_| unreachable!()),
    };
    let mut fusers = FilterKind::ALL.map(|k| Fuser::new(k, config));
    let mut sums = [[0.0f64; 3]; 3]; // |dx|, |dy|, d² per filter
    let mut errors = [RunErrors::default(); 3];
    let mut samples = 0usize;
    let (mut x, mut y) = (0.0, 0.0);
    // The odometry's own integrated pose, from noisy increments.
    let mut odom = Pose2::default();
    // Every gyro has a turn-on bias; the `bias` scenario adds a large one
    // that drifts.
    let mut bias = TURN_ON_BIAS_STD * noise.normal.sample(&mut rng);
    if scenario == Scenario::Bias {
        bias += 0.01;
    }
    let mut slip = Slip::default();
    let steps = (DURATION_S * 1e9) as i64 / TRUTH_DT_NS;
    let dt = TRUTH_DT_NS as f64 * 1e-9;
    for step in 0..=steps {
        let t_ns = step * TRUTH_DT_NS;
        let t = t_ns as f64 * 1e-9;
        if step > 0 {
            let mid = t - 0.5 * dt;
            let heading = true_yaw(mid);
            x += true_speed(mid) * dt * heading.cos();
            y += true_speed(mid) * dt * heading.sin();
            if scenario == Scenario::Bias {
                bias += 0.002 * dt.sqrt() * noise.normal.sample(&mut rng);
            }
        }
        if step % IMU_EVERY == 0 {
            let gyro = true_yaw_rate(t) + bias + noise.sample(&mut rng, GYRO_STD);
            for f in &mut fusers {
                f.add_yaw_rate(t_ns, gyro);
            }
        }
        if step % ODOM_EVERY == 0 {
            let interval = (ODOM_EVERY * TRUTH_DT_NS) as f64 * 1e-9;
            if scenario == Scenario::Slip && t >= slip.until_s && rng.random_bool(interval / 10.0) {
                let sign = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
                slip = Slip {
                    until_s: t + rng.random_range(0.5..2.0),
                    speed_gain: rng.random_range(0.3..1.0),
                    yaw_rate: sign * rng.random_range(0.1..0.3),
                };
            }
            let slipping = t < slip.until_s;
            let mut v = true_speed(t) + noise.sample(&mut rng, SPEED_STD);
            let mut w = true_yaw_rate(t) + noise.sample(&mut rng, YAW_RATE_STD);
            if slipping {
                v += slip.speed_gain * true_speed(t);
                w += slip.yaw_rate;
            }
            if step > 0 {
                let mid = odom.theta + 0.5 * w * interval;
                odom.x += v * interval * mid.cos();
                odom.y += v * interval * mid.sin();
                odom.theta += w * interval;
            }
            for f in &mut fusers {
                f.add_odometry_pose(t_ns, odom);
            }
            samples += 1;
            for (i, f) in fusers.iter().enumerate() {
                let p = f.pose();
                let (dx, dy) = ((p.x - x).abs(), (p.y - y).abs());
                errors[i].x_max_m = errors[i].x_max_m.max(dx);
                errors[i].y_max_m = errors[i].y_max_m.max(dy);
                sums[i][0] += dx;
                sums[i][1] += dy;
                sums[i][2] += dx * dx + dy * dy;
            }
        }
    }
    let n = samples.max(1) as f64;
    for (e, s) in errors.iter_mut().zip(sums) {
        e.x_mean_m = s[0] / n;
        e.y_mean_m = s[1] / n;
        e.pos_rmse_m = (s[2] / n).sqrt();
    }
    errors
}
