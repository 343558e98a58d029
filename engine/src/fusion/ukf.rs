//! The unscented Kalman filter of IMU and wheel odometry, and its adaptive
//! variant (ALGORITHM.md §4, paper §III.A).
//!
//! State `X = [x, y, θ, v, ω, b_g]`: planar pose, forward speed, yaw rate and
//! gyro bias. The gyro drives the prediction (a unicycle, ω = ω_gyro − b_g);
//! wheel odometry (forward speed, yaw rate) and scan-matched poses are
//! measurements. The step order follows filterpy's `UnscentedKalmanFilter`
//! exactly (the update reuses the sigma points the prediction propagated), so
//! a committed filterpy run checks this code to 1e-9.
//!
//! The adaptive filter adds two things, both off in the plain `ukf`:
//! - a χ² gate on each component of the innovation (speed, yaw rate): for a
//!   component above the 1-degree-of-freedom bound its measurement noise is
//!   inflated, for that update only, until its NIS equals the bound (a
//!   Huber-like weight; a measurement the prediction alone contradicts is in
//!   effect rejected), so a wheel-slip burst or an encoder glitch cannot drag
//!   the state while the growing prediction uncertainty lets a genuine change
//!   back in. Per component, because the wheels' speed and yaw rate fail
//!   apart: a glitch in one should not discard the other (a joint gate cost
//!   the simulator's heavy-tailed scenario a third of the gain);
//! - wheel-slip detection ([`super::slip`]): while the mean of the last few
//!   yaw-rate innovations says the wheels disagree with the gyro, both
//!   odometry components are rejected, since a slipping wheel corrupts the
//!   speed too and a slip held for a second would otherwise be learnt as a
//!   gyro bias;
//! - Sage–Husa estimation of the measurement noise Ψ (= R) and process noise
//!   Φ (= Q) with forgetting factor φ, from updates that passed the gate,
//!   clamped to [min_scale, max_scale] × their configured values:
//!   Ψ ← (1−φ)Ψ + φ(ννᵀ − P_zz + Ψ) and Φ ← (1−φ)Φ + φ(Kννᵀ Kᵀ − K S Kᵀ + Φ),
//!   both diagonal. The Φ estimate subtracts K S Kᵀ, what Kννᵀ Kᵀ averages to
//!   when Φ is right, just as the Ψ one subtracts P_zz; without it (the
//!   paper's eq. 19 as printed) Φ only grows, and on data that fits the model
//!   the adaptive filter loses to the plain one. Φ is a rate (per second) and
//!   the estimate is divided by the time since the last update.

use nalgebra::{SMatrix, SVector};

use super::slip::{SlipConfig, SlipDetector};
use super::unscented::{self, AngleMask, SigmaParams, Weights};
use crate::geometry::normalize_angle;

/// State dimension.
pub const N: usize = 6;
/// The state vector `[x, y, θ, v, ω, b_g]`.
pub type State = SVector<f64, N>;
/// A state covariance.
pub type Cov = SMatrix<f64, N, N>;

const STATE_ANGLES: AngleMask<N> = [false, false, true, false, false, false];

/// Noise and adaptation settings of the filter. Standard deviations are
/// given per √s for process noise (a random walk), per sample otherwise.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct UkfConfig {
    /// Sigma-point parameters.
    pub sigma: SigmaParams,
    /// Process noise densities of `[x, y, θ, v, ω, b_g]`, std per √s.
    pub process_std: [f64; N],
    /// Wheel odometry noise `[v m/s, ω rad/s]`, std.
    pub odometry_std: [f64; 2],
    /// Scan-matched pose noise `[x m, y m, θ rad]`, std.
    pub pose_std: [f64; 3],
    /// Initial uncertainty of `[x, y, θ, v, ω, b_g]`, std.
    pub initial_std: [f64; N],
    /// While no absolute pose is fused (dead reckoning), the pose states
    /// are re-anchored ([`Ukf::rebase`]) at the first odometry message
    /// this long after the last re-anchoring, s; 0 re-anchors after every
    /// odometry message. In between, the pose stays correlated with the
    /// gyro bias, so a better bias estimate also corrects the heading and
    /// position integrated with the worse one. Every 30 s beat every
    /// message in all four simulator scenarios and on the Husky bag
    /// (anything in 15–60 s did, there).
    pub rebase_interval_s: f64,
    /// Dead reckoning also re-anchors, sooner than `rebase_interval_s`, at
    /// the first odometry message where the heading's std has reached
    /// this, rad: an unscented step then falls short by at
    /// most 1 − exp(−σ²_θ / 2) = 0.5 %. The simulator's heading never gets
    /// there within 30 s; a gyro whose bias the wheels hardly observe
    /// does.
    pub rebase_heading_std: f64,
    /// The adaptive terms, used by the AUKF ([`Ukf::adaptive`]).
    pub adaptive: AdaptiveConfig,
}

impl Default for UkfConfig {
    fn default() -> Self {
        Self {
            sigma: SigmaParams::default(),
            // Position and heading move only through v and ω; their own
            // noise is small. v changes as the robot accelerates (0.2 m/s
            // per √s), ω as it turns; a calibrated gyro's bias drifts
            // slowly.
            process_std: [0.001, 0.001, 0.001, 0.2, 0.1, 0.0002],
            odometry_std: [0.05, 0.05],
            // A scan match on a 5 cm grid is good to millimetres; the filter
            // should follow it rather than smooth it.
            pose_std: [0.002, 0.002, 0.001],
            initial_std: [1e-3, 1e-3, 1e-3, 1.0, 0.5, 0.01],
            rebase_interval_s: 30.0,
            rebase_heading_std: 0.1,
            adaptive: AdaptiveConfig::default(),
        }
    }
}

/// The adaptive terms of the AUKF.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AdaptiveConfig {
    /// Sage–Husa forgetting factor φ of the measurement noise Ψ, in [0, 1);
    /// 0 turns its estimation off.
    pub forgetting: f64,
    /// Forgetting factor of the process noise Φ, in [0, 1); 0 turns its
    /// estimation off. In the simulator it loosens the gyro bias's drift
    /// (to about 75× the configured variance, where the `bias` scenario's
    /// truth is 100×; as much in the Gaussian scenario) and beats the
    /// plain filter in every scenario, the Gaussian one included; 0.01
    /// and 0.1 give the same within 4 %.
    pub process_forgetting: f64,
    /// Probability of the χ² gate on each odometry component's NIS; `None`
    /// turns gating off. At 0.99 a consistent filter gates one component in
    /// a hundred, and a gated one still counts (Huber-like), so the model's
    /// own noise costs little; 0.95 cost the simulator's Gaussian scenario
    /// accuracy. Only odometry measurement updates are gated: the wheel
    /// odometry of a log without an IMU (CARMEN) is the control input and
    /// is never gated.
    pub gate_probability: Option<f64>,
    /// Lower clamp of an adapted noise variance, × its configured value.
    pub min_scale: f64,
    /// Upper clamp of an adapted noise variance, × its configured value.
    pub max_scale: f64,
    /// Wheel-slip detection (with the gate on): while the wheels' yaw rate
    /// stays off the gyro's, both odometry components are rejected.
    pub slip: SlipConfig,
    /// The gyro spike screen's threshold, in robust standard deviations of
    /// consecutive readings' differences; 0 turns it off. A reading this far
    /// off both its neighbours, on one side, where they lie nearer each
    /// other than half that, is replaced by their mean before it is
    /// integrated (`fusion::despike`).
    pub gyro_spike_k: f64,
}

impl Default for AdaptiveConfig {
    fn default() -> Self {
        Self {
            forgetting: 0.03,
            process_forgetting: 0.03,
            gate_probability: Some(0.99),
            min_scale: 0.1,
            max_scale: 100.0,
            slip: SlipConfig::default(),
            gyro_spike_k: 4.0,
        }
    }
}

impl UkfConfig {
    /// Checks ranges; the error names the field.
    pub fn validate(&self) -> Result<(), String> {
        let positive = |name: &str, v: &[f64]| {
            if v.iter().all(|x| x.is_finite() && *x > 0.0) {
                Ok(())
            } else {
                Err(format!("{name} must be finite and > 0, got {v:?}"))
            }
        };
        positive("process_std", &self.process_std)?;
        positive("odometry_std", &self.odometry_std)?;
        positive("pose_std", &self.pose_std)?;
        positive("initial_std", &self.initial_std)?;
        // Finite, so that its nanoseconds fit an i64; a day is "never".
        if !(0.0..=86_400.0).contains(&self.rebase_interval_s) {
            return Err(format!(
                "rebase_interval_s must be in [0, 86400], got {}",
                self.rebase_interval_s
            ));
        }
        positive("rebase_heading_std", &[self.rebase_heading_std])?;
        let s = &self.sigma;
        if !(s.alpha > 0.0 && s.alpha <= 1.0 && s.beta >= 0.0 && s.kappa >= 0.0) {
            return Err(format!(
                "sigma: need 0 < alpha ≤ 1, beta ≥ 0, kappa ≥ 0, got {s:?}"
            ));
        }
        {
            let a = &self.adaptive;
            for (name, phi) in [
                ("forgetting", a.forgetting),
                ("process_forgetting", a.process_forgetting),
            ] {
                if !(0.0..1.0).contains(&phi) {
                    return Err(format!("adaptive.{name} must be in [0, 1), got {phi}"));
                }
            }
            if let Some(p) = a.gate_probability {
                if !(0.5..1.0).contains(&p) {
                    return Err(format!(
                        "adaptive.gate_probability must be in [0.5, 1), got {p}"
                    ));
                }
            }
            if !(a.min_scale > 0.0 && a.min_scale <= 1.0 && a.max_scale >= 1.0) {
                return Err("adaptive: need 0 < min_scale ≤ 1 ≤ max_scale".into());
            }
            if !(a.gyro_spike_k.is_finite() && a.gyro_spike_k >= 0.0) {
                return Err(format!(
                    "adaptive.gyro_spike_k must be finite and ≥ 0, got {}",
                    a.gyro_spike_k
                ));
            }
            a.slip.validate().map_err(|e| format!("adaptive.{e}"))?;
        }
        Ok(())
    }
}

/// What one measurement update did, for plots and CSV.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct UpdateDiagnostics {
    /// Which measurement: `"odometry"` or `"pose"`.
    pub sensor: &'static str,
    /// Innovation ν = z − ẑ.
    pub innovation: Vec<f64>,
    /// Normalised innovation squared νᵀ S⁻¹ ν (before any inflation).
    pub nis: f64,
    /// The χ² bound of the NIS at the gate's probability (all components;
    /// the gate itself tests each one), if gating is on.
    pub nis_bound: Option<f64>,
    /// True if the gate fired on some component and its noise was inflated.
    pub gated: bool,
    /// When this update made the slip detector flag a slip: the odometry
    /// updates, this one included, taken back and re-run rejected
    /// (`fusion/rewind.rs`); 0 otherwise. The diagnostics reported for the
    /// earlier ones were those of their first run.
    pub rewound: usize,
    /// Process noise variance rates diag(Φ), per second.
    pub q_diag: [f64; N],
    /// Measurement noise variances diag(Ψ) of this sensor.
    pub r_diag: Vec<f64>,
    /// State covariance diagonal after the update.
    pub p_diag: [f64; N],
}

/// The χ² bounds of the odometry gate at its probability.
#[derive(Debug, Clone, Copy)]
struct Gate {
    /// Of the whole innovation's NIS (2 degrees of freedom), for diagnostics.
    nis: f64,
    /// Of one component's, what the gate tests.
    component: f64,
}

/// The (adaptive) unscented Kalman filter.
#[derive(Debug, Clone)]
pub struct Ukf {
    config: UkfConfig,
    /// The AUKF's terms; `None` for the plain UKF.
    adaptive: Option<AdaptiveConfig>,
    weights: Weights,
    x: State,
    p: Cov,
    /// Process noise variance rates (diag Φ per second).
    q_rate: State,
    /// Measurement noise variances (diag Ψ).
    r_odometry: SVector<f64, 2>,
    r_pose: SVector<f64, 3>,
    /// Sigma points propagated by the last prediction, for the update.
    sigmas: Option<Vec<State>>,
    /// Seconds predicted since the last update (scales the Q estimate).
    since_update_s: f64,
    /// The odometry's χ² bounds, if gated.
    odometry_gate: Option<Gate>,
    /// The wheel-slip detector, if gated and configured.
    slip: Option<SlipDetector>,
    /// Seconds predicted since the last odometry update (for the detector).
    since_odometry_s: f64,
    /// Odometry updates still to be rejected as slipping whatever the
    /// detector says (a re-run of a slip's first readings).
    forced_rejections: usize,
}

fn squares<const M: usize>(std: &[f64; M]) -> SVector<f64, M> {
    SVector::from_fn(|i, _| std[i] * std[i])
}

/// The unicycle process model driven by the gyro (or by ω when `gyro` is None).
pub fn process(s: &State, dt: f64, gyro: Option<f64>) -> State {
    let omega = gyro.map_or(s[4], |g| g - s[5]);
    let mid = s[2] + 0.5 * omega * dt;
    State::from([
        s[0] + s[3] * dt * mid.cos(),
        s[1] + s[3] * dt * mid.sin(),
        s[2] + omega * dt,
        s[3],
        omega,
        s[5],
    ])
}

/// The process model driven by a wheel odometry increment `(dx, dy,
/// dtheta)` in the robot's frame: the pose is composed with it and, when
/// given, `rates` (forward speed, yaw rate) replace the state's. Used when
/// there is no gyro to drive the prediction.
pub fn process_odometry(s: &State, [dx, dy, dtheta]: [f64; 3], rates: Option<[f64; 2]>) -> State {
    let (sin, cos) = s[2].sin_cos();
    let [v, omega] = rates.unwrap_or([s[3], s[4]]);
    State::from([
        s[0] + dx * cos - dy * sin,
        s[1] + dx * sin + dy * cos,
        s[2] + dtheta,
        v,
        omega,
        s[5],
    ])
}

impl Ukf {
    /// The plain UKF at rest at the origin (`config.adaptive` unused).
    pub fn new(config: UkfConfig) -> Self {
        Self::with_adaptation(config, None)
    }

    /// The adaptive UKF at rest at the origin.
    pub fn adaptive(config: UkfConfig) -> Self {
        let adaptive = config.adaptive.clone();
        Self::with_adaptation(config, Some(adaptive))
    }

    fn with_adaptation(config: UkfConfig, adaptive: Option<AdaptiveConfig>) -> Self {
        let p = Cov::from_diagonal(&squares(&config.initial_std));
        Self {
            weights: config.sigma.weights(N),
            x: State::zeros(),
            p,
            q_rate: squares(&config.process_std),
            r_odometry: squares(&config.odometry_std),
            r_pose: squares(&config.pose_std),
            sigmas: None,
            since_update_s: 0.0,
            since_odometry_s: 0.0,
            forced_rejections: 0,
            slip: adaptive
                .as_ref()
                .filter(|a| a.gate_probability.is_some())
                .and_then(|a| {
                    let gate = chi2_quantile(1, a.gate_probability?);
                    SlipDetector::new(&a.slip, gate.sqrt())
                }),
            odometry_gate: adaptive
                .as_ref()
                .and_then(|a| a.gate_probability)
                .map(|p| Gate {
                    nis: chi2_quantile(2, p),
                    component: chi2_quantile(1, p),
                }),
            adaptive,
            config,
        }
    }

    /// The state estimate.
    pub fn state(&self) -> &State {
        &self.x
    }

    /// The state covariance.
    pub fn covariance(&self) -> &Cov {
        &self.p
    }

    /// How far the wheel odometry's yaw rate lags the gyro's, s, as the
    /// slip detector has fitted it (`None` without a detector).
    pub fn odometry_lag_s(&self) -> Option<f64> {
        self.slip.as_ref().map(SlipDetector::lag_s)
    }

    /// The wheel-slip detector, if gated and configured.
    pub fn slip_detector(&self) -> Option<&SlipDetector> {
        self.slip.as_ref()
    }

    /// Rejects the next `n` odometry updates as if the wheels slipped (the
    /// detector still sees them).
    pub fn reject_odometry(&mut self, n: usize) {
        self.forced_rejections = n;
    }

    /// Sets the pose part of the state (and forgets propagated sigma points).
    pub fn set_pose(&mut self, x: f64, y: f64, theta: f64) {
        self.x[0] = x;
        self.x[1] = y;
        self.x[2] = normalize_angle(theta);
        self.sigmas = None;
    }

    /// Moves the origin to the current pose: returns the pose and restarts
    /// the pose states at zero with their initial uncertainty, uncorrelated
    /// with the rest. Velocity, yaw rate and bias are untouched, and so is
    /// every later estimate of them, since no odometry or gyro measurement
    /// depends on the pose.
    ///
    /// Without absolute measurements the heading variance grows without
    /// bound, and the unscented mean of x + v·dt·cos θ then shrinks by
    /// exp(−σ²_θ / 2): the estimate covers less ground than the robot. Dead
    /// reckoning in re-anchored pieces keeps σ_θ small; the price is that
    /// a later bias estimate no longer corrects a finished piece, hence
    /// pieces of [`UkfConfig::rebase_interval_s`] rather than one per
    /// odometry message.
    pub fn rebase(&mut self) -> (f64, f64, f64) {
        let pose = (self.x[0], self.x[1], self.x[2]);
        let initial = squares(&self.config.initial_std);
        for i in 0..3 {
            self.x[i] = 0.0;
            for j in 0..N {
                self.p[(i, j)] = 0.0;
                self.p[(j, i)] = 0.0;
            }
            self.p[(i, i)] = initial[i];
        }
        self.sigmas = None;
        pose
    }

    /// Replaces the configured wheel odometry noise (standard deviations of
    /// speed and yaw rate), e.g. with what the odometry messages declare.
    pub fn set_odometry_std(&mut self, std: [f64; 2]) {
        if std.iter().all(|s| s.is_finite() && *s > 0.0) {
            self.config.odometry_std = std;
            self.r_odometry = squares(&std);
        }
    }

    /// Advances the state by `dt` seconds; `gyro` is the measured yaw rate.
    pub fn predict(&mut self, dt: f64, gyro: Option<f64>) {
        if let (Some(d), Some(g)) = (&mut self.slip, gyro) {
            d.add_gyro(dt, g);
        }
        self.propagate(dt, self.q_rate * dt, |s| process(s, dt, gyro));
    }

    /// Advances the state by a wheel odometry increment over `dt` seconds,
    /// the odometry as the control input (a robot without an IMU).
    /// `measured`, when the speed and yaw rate were just differenced over an
    /// interval, is that interval (s) and the rates, which replace the
    /// state's; the odometry's speed and yaw-rate noise integrated over the
    /// interval is then added to the position and heading, on top of Φ·dt.
    /// (Once per interval, so the noise does not depend on how finely the
    /// odometry's readings split it.)
    pub fn predict_odometry(
        &mut self,
        dt: f64,
        increment: [f64; 3],
        measured: Option<(f64, [f64; 2])>,
    ) {
        let finite = increment.iter().all(|v| v.is_finite())
            && measured.is_none_or(|(i, r)| i > 0.0 && r.iter().all(|v| v.is_finite()));
        if !(dt > 0.0 && finite) {
            return;
        }
        let mut q = self.q_rate * dt;
        if let Some((interval, _)) = measured {
            let i2 = interval * interval;
            q[0] += self.r_odometry[0] * i2;
            q[1] += self.r_odometry[0] * i2;
            q[2] += self.r_odometry[1] * i2;
        }
        let rates = measured.map(|(_, r)| r);
        self.propagate(dt, q, |s| process_odometry(s, increment, rates));
    }

    /// The unscented prediction: every sigma point through `model`, then
    /// mean and covariance plus the diagonal process noise `q`.
    fn propagate(&mut self, dt: f64, q: State, model: impl Fn(&State) -> State) {
        let moved: Vec<State> = self.sigma_points().iter().map(model).collect();
        let q = Cov::from_diagonal(&q);
        let (x, p) = unscented::transform(&moved, &self.weights, &q, &STATE_ANGLES);
        self.x = x;
        self.p = p;
        self.sigmas = Some(moved);
        self.since_update_s += dt;
        self.since_odometry_s += dt;
    }

    /// Updates with wheel odometry: forward speed and yaw rate.
    pub fn update_odometry(&mut self, v: f64, omega: f64) -> Option<UpdateDiagnostics> {
        let noise = (self.r_odometry, squares(&self.config.odometry_std));
        let z = SVector::<f64, 2>::new(v, omega);
        let (d, r) = self.update("odometry", &z, noise, [false; 2], |s| {
            SVector::<f64, 2>::new(s[3], s[4])
        })?;
        self.r_odometry = r;
        self.since_odometry_s = 0.0;
        Some(d)
    }

    /// Updates with a scan-matched pose (never gated, its noise not adapted).
    pub fn update_pose(&mut self, x: f64, y: f64, theta: f64) -> Option<UpdateDiagnostics> {
        let noise = (self.r_pose, squares(&self.config.pose_std));
        let z = SVector::<f64, 3>::new(x, y, theta);
        let (d, r) = self.update("pose", &z, noise, [false, false, true], |s| {
            SVector::<f64, 3>::new(s[0], s[1], s[2])
        })?;
        self.r_pose = r;
        Some(d)
    }

    /// Sigma points of the current estimate; repairs P if it lost definiteness.
    fn sigma_points(&mut self) -> Vec<State> {
        let mut jitter = 1e-12 * (self.p.trace() / N as f64).max(1e-12);
        loop {
            if let Some(points) = unscented::sigma_points(&self.x, &self.p, &self.weights) {
                return points;
            }
            // Rounding can leave a tiny negative eigenvalue; lift the
            // diagonal until the factorisation succeeds.
            self.p += Cov::identity() * jitter;
            jitter *= 10.0;
            if !jitter.is_finite() || jitter > 1e6 {
                self.p = Cov::from_diagonal(&squares(&self.config.initial_std));
            }
        }
    }

    /// The measurement update with model `h` and noise `(current, nominal)`
    /// variances; returns the diagnostics and the (possibly adapted)
    /// measurement noise. `None` if S is singular.
    fn update<const M: usize>(
        &mut self,
        sensor: &'static str,
        z: &SVector<f64, M>,
        (r_diag, nominal_r): (SVector<f64, M>, SVector<f64, M>),
        angles: AngleMask<M>,
        h: impl Fn(&State) -> SVector<f64, M>,
    ) -> Option<(UpdateDiagnostics, SVector<f64, M>)> {
        let sigmas = match self.sigmas.take() {
            Some(s) => s,
            None => self.sigma_points(),
        };
        let zs: Vec<SVector<f64, M>> = sigmas.iter().map(&h).collect();
        let (z_pred, pzz) = unscented::transform(&zs, &self.weights, &SMatrix::zeros(), &angles);
        let mut pxz = SMatrix::<f64, N, M>::zeros();
        for ((s, zi), &wc) in sigmas.iter().zip(&zs).zip(&self.weights.cov) {
            let dx = unscented::residual(s, &self.x, &STATE_ANGLES);
            let dz = unscented::residual(zi, &z_pred, &angles);
            pxz += dx * dz.transpose() * wc;
        }
        let nu = unscented::residual(z, &z_pred, &angles);
        let mut s = pzz + SMatrix::from_diagonal(&r_diag);
        let nis = nu.dot(&s.cholesky()?.solve(&nu));
        // Only the wheel odometry is gated and adapted: a scan-matched pose
        // is the reference the filter follows, not a noisy sensor.
        let adaptive = self.adaptive.clone().filter(|_| sensor == "odometry");
        let gate = adaptive.as_ref().and(self.odometry_gate);
        let mut gated_parts = [false; M];
        if let Some(g) = gate {
            // The odometry's yaw rate, against the gyro's prediction.
            let slipping = match (&mut self.slip, M) {
                (Some(d), 2) => d.observe(nu[1], s[(1, 1)].sqrt(), self.since_odometry_s),
                _ => false,
            };
            let forced = self.forced_rejections > 0;
            self.forced_rejections = self.forced_rejections.saturating_sub(1);
            let slipping = slipping || forced;
            let mut r_used = r_diag;
            for i in 0..M {
                let c = if slipping {
                    REJECTION
                } else {
                    inflation(nu[i], pzz[(i, i)], r_diag[i], g.component)
                };
                gated_parts[i] = c > 1.0;
                r_used[i] *= c;
            }
            s = pzz + SMatrix::from_diagonal(&r_used);
        }
        let gated = gated_parts.contains(&true);
        let s_chol = s.cholesky()?;
        // K = Pxz S⁻¹, computed as (S⁻¹ Pxzᵀ)ᵀ since S is symmetric.
        let k = s_chol.solve(&pxz.transpose()).transpose();
        let dx = k * nu;
        self.x += dx;
        self.x[2] = normalize_angle(self.x[2]);
        self.p -= k * s * k.transpose();
        self.p = (self.p + self.p.transpose()) * 0.5;

        let mut r_diag = r_diag;
        if let Some(a) = adaptive {
            let phi = a.forgetting;
            for i in (0..M).filter(|&i| phi > 0.0 && !gated_parts[i]) {
                let est = nu[i] * nu[i] - pzz[(i, i)];
                let v = (1.0 - phi) * r_diag[i] + phi * est;
                r_diag[i] = v.clamp(nominal_r[i] * a.min_scale, nominal_r[i] * a.max_scale);
            }
            let phi_q = a.process_forgetting;
            if self.since_update_s > 0.0 && phi_q > 0.0 && !gated {
                let nominal_q = squares(&self.config.process_std);
                // K S Kᵀ is what K ν νᵀ Kᵀ averages to when Φ is right.
                let expected = k * s * k.transpose();
                for i in 0..N {
                    let est =
                        self.q_rate[i] + (dx[i] * dx[i] - expected[(i, i)]) / self.since_update_s;
                    let v = (1.0 - phi_q) * self.q_rate[i] + phi_q * est;
                    self.q_rate[i] =
                        v.clamp(nominal_q[i] * a.min_scale, nominal_q[i] * a.max_scale);
                }
            }
        }
        self.since_update_s = 0.0;
        Some((
            UpdateDiagnostics {
                sensor,
                innovation: nu.as_slice().to_vec(),
                nis,
                nis_bound: gate.map(|g| g.nis),
                gated,
                rewound: 0,
                q_diag: self.q_rate.into(),
                r_diag: r_diag.as_slice().to_vec(),
                p_diag: self.p.diagonal().into(),
            },
            r_diag,
        ))
    }
}

/// The factor c ≥ 1 by which a component's noise variance `r` is inflated
/// so that its NIS ν² / (pzz + c·r) does not exceed `bound`: 1 when it is
/// within; at most 10⁶ (a rejection in effect, as when the prediction alone
/// contradicts the measurement).
fn inflation(nu: f64, pzz: f64, r: f64, bound: f64) -> f64 {
    if nu * nu <= bound * (pzz + r) {
        return 1.0;
    }
    ((nu * nu / bound - pzz) / r).clamp(1.0, REJECTION)
}

/// The largest inflation of a measurement noise: a rejection in effect.
const REJECTION: f64 = 1e6;

/// The `p`-quantile of the χ² distribution with `k` ≤ 3 degrees of freedom
/// (the measurement sizes here), by bisection on its CDF.
///
/// ```
/// use mapwright_engine::fusion::ukf::chi2_quantile;
/// assert!((chi2_quantile(2, 0.99) - 9.2103).abs() < 1e-3);
/// ```
pub fn chi2_quantile(k: usize, p: f64) -> f64 {
    let cdf = |x: f64| -> f64 {
        let h = x / 2.0;
        match k {
            1 => erf(h.sqrt()),
            2 => 1.0 - (-h).exp(),
            _ => erf(h.sqrt()) - (2.0 * x / std::f64::consts::PI).sqrt() * (-h).exp(),
        }
    };
    let (mut lo, mut hi) = (0.0, 200.0);
    for _ in 0..100 {
        let mid = 0.5 * (lo + hi);
        if cdf(mid) < p {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// The error function (Abramowitz & Stegun 7.1.26, |error| < 1.5e-7).
fn erf(x: f64) -> f64 {
    let t = 1.0 / (1.0 + 0.327_591_1 * x.abs());
    let poly = t
        * (0.254_829_592
            + t * (-0.284_496_736
                + t * (1.421_413_741 + t * (-1.453_152_027 + t * 1.061_405_429))));
    let y = 1.0 - poly * (-x * x).exp();
    if x >= 0.0 { y } else { -y }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chi2_quantiles_match_tables() {
        for (k, p, q) in [
            (1, 0.99, 6.635),
            (2, 0.99, 9.210),
            (3, 0.99, 11.345),
            (2, 0.95, 5.991),
            (3, 0.999, 16.266),
        ] {
            assert!((chi2_quantile(k, p) - q).abs() < 2e-3, "{k} {p}");
        }
    }

    #[test]
    fn odometry_updates_track_a_constant_motion() {
        let mut f = Ukf::new(UkfConfig::default());
        for _ in 0..200 {
            f.predict(0.05, Some(0.1));
            f.update_odometry(1.0, 0.1).unwrap();
        }
        let x = f.state();
        // 10 s along a circle of radius 10 m: θ = 1 rad.
        assert!(
            (x[3] - 1.0).abs() < 1e-3 && (x[2] - 1.0).abs() < 1e-2,
            "{x}"
        );
        assert!((x[0] - 10.0 * 1f64.sin()).abs() < 0.05, "{x}");
    }

    #[test]
    fn a_speed_glitch_does_not_discard_the_yaw_rate() {
        // The gyro reads 0.02 rad/s more than the wheels: the bias estimate
        // learns from each yaw-rate innovation, whatever the speed does.
        let mut f = Ukf::adaptive(UkfConfig::default());
        for _ in 0..100 {
            f.predict(0.04, Some(0.1));
            f.update_odometry(1.0, 0.08).unwrap();
        }
        let (mut clean, mut glitch) = (f.clone(), f.clone());
        let before = f.state()[5];
        clean.predict(0.04, Some(0.1));
        glitch.predict(0.04, Some(0.1));
        assert!(!clean.update_odometry(1.0, 0.08).unwrap().gated);
        let d = glitch.update_odometry(6.0, 0.08).unwrap();
        assert!(d.gated && d.nis > 100.0, "{d:?}");
        let (step_clean, step_glitch) = (clean.state()[5] - before, glitch.state()[5] - before);
        assert!(step_clean.abs() > 1e-7, "{step_clean}");
        assert!(
            (step_glitch - step_clean).abs() < 0.05 * step_clean.abs(),
            "bias step {step_glitch} with the glitch, {step_clean} without"
        );
        // The speed moved far less than a plain update would have moved it.
        assert!((glitch.state()[3] - 1.0).abs() < 0.1, "{}", glitch.state());
    }

    #[test]
    fn a_yaw_slip_burst_does_not_drag_the_bias() {
        // The wheels report 0.1 rad/s (2σ) too much for 1.5 s: each sample
        // passes the χ² gate, but not their mean.
        let bias_after_slip = |slip: SlipConfig| {
            let mut config = UkfConfig::default();
            config.adaptive.slip = slip;
            let mut f = Ukf::adaptive(config);
            let mut slipped = 0;
            for i in 0..500 {
                f.predict(0.04, Some(0.0));
                let w = if (300..338).contains(&i) { 0.1 } else { 0.0 };
                slipped += usize::from(f.update_odometry(1.0, w).unwrap().gated);
                if i == 299 {
                    assert!(f.state()[5].abs() < 1e-3, "{}", f.state());
                }
            }
            (f.state()[5], f.state()[2], slipped)
        };
        let off = SlipConfig {
            window: 0,
            ..SlipConfig::default()
        };
        let (b_off, theta_off, _) = bias_after_slip(off);
        let (b_on, theta_on, slipped) = bias_after_slip(SlipConfig::default());
        assert!(slipped >= 25, "{slipped} updates rejected");
        // Truth: no bias, no turn. Without the detector the slip reads as a
        // bias and a turn.
        assert!(b_off < -1e-3 && theta_off > 0.01, "{b_off} {theta_off}");
        assert!(
            b_on.abs() < 0.3 * b_off.abs(),
            "bias {b_on} with, {b_off} without"
        );
        assert!(
            theta_on.abs() < 0.3 * theta_off.abs(),
            "θ {theta_on} with, {theta_off} without"
        );
    }

    #[test]
    fn the_gate_resists_a_slip_burst() {
        let run = |adaptive: bool| {
            // A tighter gate than the default 0.99 (which lets more of a
            // burst through).
            let mut config = UkfConfig::default();
            config.adaptive.gate_probability = Some(0.95);
            let mut f = if adaptive {
                Ukf::adaptive(config)
            } else {
                Ukf::new(config)
            };
            let mut gated = 0;
            for i in 0..400 {
                f.predict(0.05, Some(0.0));
                // A 1 s burst of wheel slip reporting 3× the speed.
                let v = if (200..220).contains(&i) { 3.0 } else { 1.0 };
                gated += usize::from(f.update_odometry(v, 0.0).unwrap().gated);
            }
            (f.state()[0], gated)
        };
        let (x_ukf, g) = run(false);
        assert_eq!(g, 0);
        let (x_aukf, g) = run(true);
        assert!(g >= 10, "gate hits {g}");
        // Truth: 20 m. The plain filter follows the slip, the AUKF not.
        assert!(
            (x_aukf - 20.0).abs() < 0.5 * (x_ukf - 20.0).abs(),
            "{x_aukf} {x_ukf}"
        );
    }
}
