//! Drives an estimator from time-stamped IMU, wheel odometry and pose
//! messages: the one place where sensor timing, the gyro axis and odometry
//! differencing are handled, shared by `mapwright fuse`, the simulator and
//! the SLAM motion model.
//!
//! - The yaw rate is the gyro's angular velocity projected on the "up" axis,
//!   estimated as the mean accelerometer direction; this needs no IMU
//!   mounting transform (the Husky bag has none) and holds for a robot that
//!   is level on average.
//! - Wheel odometry poses are differenced into forward speed and yaw rate
//!   over the interval between two messages, so CARMEN `ODOM` lines and ROS
//!   `nav_msgs/Odometry` go through the same path.
//! - With a gyro, the odometry is a measurement of the filters; without
//!   one (a CARMEN log) nothing else could drive their prediction, and the
//!   differenced odometry pose is the control input instead, so the filter
//!   predicts what Cartographer's extrapolator does from the same data.
//! - `odom` (plain fusion, the traditional method) integrates the odometry
//!   distance along the gyro heading (the odometry heading when there is no
//!   IMU); `ukf` and `aukf` are the filters of [`super::ukf`].

use super::despike::Despike;
use super::odometry_buffer::same_pose;
use super::rewind::{History, Input};
use super::ukf::{Ukf, UkfConfig, UpdateDiagnostics};
use crate::geometry::{Rigid2, normalize_angle, rigid, xyt};
use crate::sensor::{Imu, Odometry, Pose2};

/// Which estimator a [`Fuser`] runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FilterKind {
    /// Plain fusion: odometry distance along the gyro heading.
    Odom,
    /// The unscented Kalman filter.
    Ukf,
    /// The adaptive unscented Kalman filter.
    Aukf,
}

impl FilterKind {
    /// All kinds, in table order.
    pub const ALL: [FilterKind; 3] = [Self::Odom, Self::Ukf, Self::Aukf];

    /// The name used on the command line and in JSON.
    pub fn name(self) -> &'static str {
        match self {
            Self::Odom => "odom",
            Self::Ukf => "ukf",
            Self::Aukf => "aukf",
        }
    }
}

impl std::str::FromStr for FilterKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Self::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| format!("unknown filter '{s}' (odom, ukf or aukf)"))
    }
}

/// A gyro sample older than this is not used to predict, ns.
const GYRO_STALE_NS: i64 = 500_000_000;
/// Odometry poses closer than this are not differenced, ns.
const ODOM_MIN_INTERVAL_NS: i64 = 20_000_000;
/// Odometry intervals longer than this are not differenced (a gap), ns.
const ODOM_GAP_NS: i64 = 1_000_000_000;
/// Predictions are split into steps no longer than this, s.
const MAX_STEP_S: f64 = 0.1;

#[derive(Debug, Clone)]
enum Estimator {
    DeadReckoning { x: f64, y: f64, theta: f64 },
    Filter(Box<Ukf>),
}

/// Fuses IMU and wheel odometry (and optionally matched poses) over time.
#[derive(Debug, Clone)]
pub struct Fuser {
    estimator: Estimator,
    /// Time of the current estimate, ns.
    time_ns: Option<i64>,
    /// Last yaw rate from the gyro.
    gyro: Option<(i64, f64)>,
    /// Sum of accelerometer readings: its direction is "up".
    accel_sum: [f64; 3],
    /// The odometry pose velocities are differenced from (at least
    /// `ODOM_MIN_INTERVAL_NS` old once replaced).
    odom: Option<(i64, Rigid2)>,
    /// The last odometry pose, when it is the control input.
    control_odom: Option<(i64, Rigid2)>,
    /// Last odometry pose a scan carried.
    scan_odometry: Option<Rigid2>,
    /// While the scan-carried odometry repeats itself (a stall), the
    /// filter's pose at the reading where it last changed.
    stall_origin: Option<Rigid2>,
    /// The filter's pose is relative to this one (see [`Ukf::rebase`]).
    anchor: Rigid2,
    /// When the filter was last re-anchored (or first re-anchorable), ns.
    rebased_ns: Option<i64>,
    /// [`UkfConfig::rebase_interval_s`] in ns.
    rebase_interval_ns: i64,
    /// [`UkfConfig::rebase_heading_std`] squared.
    rebase_heading_var: f64,
    /// Whether an odometry message has set the odometry noise.
    odometry_noise_set: bool,
    /// Set by the first absolute pose: from then on the filter's pose is
    /// observed and is no longer re-anchored.
    absolute: bool,
    /// The AUKF's recent inputs, to re-run a slip's first readings
    /// rejected (see [`super::rewind`]); off for the other kinds.
    history: History,
    /// The AUKF's gyro spike screen (see [`super::despike`]); off for the
    /// other kinds.
    despike: Option<Despike>,
}

impl Fuser {
    /// A fuser at the origin; `config` is used by `ukf` and `aukf` (the
    /// latter also reads `config.adaptive`).
    pub fn new(kind: FilterKind, config: &UkfConfig) -> Self {
        let slip = &config.adaptive.slip;
        let history = match kind {
            FilterKind::Aukf if slip.rewind && config.adaptive.gate_probability.is_some() => {
                History::new(slip.window, slip.max_seconds)
            }
            _ => History::default(),
        };
        let estimator = match kind {
            FilterKind::Odom => Estimator::DeadReckoning {
                x: 0.0,
                y: 0.0,
                theta: 0.0,
            },
            FilterKind::Ukf => Estimator::Filter(Box::new(Ukf::new(config.clone()))),
            FilterKind::Aukf => Estimator::Filter(Box::new(Ukf::adaptive(config.clone()))),
        };
        Self {
            estimator,
            time_ns: None,
            gyro: None,
            accel_sum: [0.0; 3],
            odom: None,
            control_odom: None,
            anchor: Rigid2::identity(),
            rebased_ns: None,
            rebase_interval_ns: (config.rebase_interval_s * 1e9) as i64,
            rebase_heading_var: config.rebase_heading_std.powi(2),
            odometry_noise_set: false,
            scan_odometry: None,
            stall_origin: None,
            absolute: false,
            history,
            despike: (kind == FilterKind::Aukf && config.adaptive.gyro_spike_k > 0.0)
                .then(|| Despike::new(config.adaptive.gyro_spike_k)),
        }
    }

    /// The filter, for `ukf` and `aukf`.
    pub fn filter(&self) -> Option<&Ukf> {
        match &self.estimator {
            Estimator::Filter(f) => Some(f),
            Estimator::DeadReckoning { .. } => None,
        }
    }

    /// The pose estimate at the time of the last message.
    pub fn pose(&self) -> Pose2 {
        match &self.estimator {
            Estimator::DeadReckoning { x, y, theta } => Pose2 {
                x: *x,
                y: *y,
                theta: *theta,
            },
            Estimator::Filter(f) => {
                let s = f.state();
                let (x, y, theta) = xyt(&(self.anchor * rigid(s[0], s[1], s[2])));
                Pose2 { x, y, theta }
            }
        }
    }

    /// The pose predicted at `time_ns` (the fuser itself is not advanced).
    pub fn pose_at(&self, time_ns: i64) -> Pose2 {
        let mut ahead = self.clone();
        ahead.advance(time_ns);
        ahead.pose()
    }

    /// Gyro readings the spike screen replaced (the AUKF's; 0 otherwise).
    pub fn gyro_spikes(&self) -> u64 {
        self.despike.as_ref().map_or(0, Despike::replaced)
    }

    /// Time of the estimate, ns.
    pub fn time_ns(&self) -> Option<i64> {
        self.time_ns
    }

    /// Feeds an IMU message: its yaw rate about the estimated up axis.
    pub fn add_imu(&mut self, time_ns: i64, imu: &Imu) {
        self.feed(Input::Imu(time_ns, Box::new(imu.clone())));
    }

    /// Feeds a yaw rate about the vertical, rad/s.
    pub fn add_yaw_rate(&mut self, time_ns: i64, rate: f64) {
        self.feed(Input::YawRate(time_ns, rate));
    }

    /// Feeds a wheel odometry message. A message that declares twist
    /// variances for forward speed and yaw rate is a twist measurement with
    /// that noise (the driver knows its wheels: a skid-steer robot's yaw
    /// rate is far worse than a differential drive's, and differencing poses
    /// would add the stamps' jitter); otherwise its pose is differenced.
    pub fn add_odometry(&mut self, time_ns: i64, odom: &Odometry) -> Option<UpdateDiagnostics> {
        self.feed(Input::Odometry(time_ns, Box::new(odom.clone())))
    }

    /// Feeds the wheel odometry pose a scan carries (differenced into speed
    /// and yaw rate); returns the filter's update diagnostics.
    ///
    /// The same pose as the previous scan's says nothing — the robot
    /// stands, or the odometry lags (see `Extrapolator`) — and is skipped:
    /// the filter's rates carry the prediction on. When the odometry
    /// drives the filter, its catch-up is composed onto the filter's pose
    /// where the odometry last changed, as the extrapolator does: what the
    /// filter extrapolated (and the scan matcher followed: along a corridor
    /// the scans hardly correct it) is replaced, not added to or left short.
    pub fn add_odometry_pose(&mut self, time_ns: i64, pose: Pose2) -> Option<UpdateDiagnostics> {
        self.feed(Input::OdometryPose(time_ns, pose))
    }

    /// Feeds an absolute pose (a scan match); dead reckoning adopts it.
    pub fn add_pose(&mut self, time_ns: i64, pose: &Rigid2) -> Option<UpdateDiagnostics> {
        self.feed(Input::Pose(time_ns, *pose))
    }

    /// Sets the pose without a measurement (the start of a trajectory); it
    /// is absolute from then on.
    pub fn set_pose(&mut self, time_ns: i64, pose: &Rigid2) {
        self.feed(Input::SetPose(time_ns, *pose));
    }

    /// Predicts the estimate forward to `time_ns` with the last gyro rate.
    pub fn advance_to(&mut self, time_ns: i64) {
        self.feed(Input::Advance(time_ns));
    }

    /// Applies `input`, recording it when the history is on; when it makes
    /// the slip detector flag a slip, re-runs the history with the
    /// detector's window rejected.
    fn feed(&mut self, input: Input) -> Option<UpdateDiagnostics> {
        if !self.history.is_on() {
            return self.apply(&input);
        }
        // A clone starts without a history, so this copies only the state;
        // none is taken for input that cannot update the filter (a
        // scan-carried pose without a gyro is the prediction's control).
        let may_update = match &input {
            Input::Odometry(..) => true,
            Input::OdometryPose(t, _) => self.gyro_at(*t).is_some(),
            _ => false,
        };
        let before = may_update.then(|| self.clone());
        let d = self.apply(&input);
        let slipped = match self.filter().and_then(Ukf::slip_detector) {
            Some(s) if d.is_some() && input.is_odometry() && s.began() => s.slip_readings(),
            _ => 0,
        };
        self.history.record(input, before.filter(|_| d.is_some()));
        if slipped == 0 {
            return d;
        }
        let Some((mut fuser, inputs, updates)) = self.history.rewind(slipped) else {
            return d;
        };
        if let Estimator::Filter(f) = &mut fuser.estimator {
            f.reject_odometry(updates);
        }
        let mut last = None;
        for i in &inputs {
            last = fuser.apply(i);
        }
        fuser.history = std::mem::take(&mut self.history);
        *self = fuser;
        last.map(|d| UpdateDiagnostics {
            rewound: updates,
            ..d
        })
    }

    fn apply(&mut self, input: &Input) -> Option<UpdateDiagnostics> {
        match input {
            Input::Imu(t, imu) => self.on_imu(*t, imu),
            Input::YawRate(t, rate) => self.on_yaw_rate(*t, *rate),
            Input::Odometry(t, odom) => return self.on_odometry(*t, odom),
            Input::OdometryPose(t, pose) => return self.on_odometry_pose(*t, *pose),
            Input::Pose(t, pose) => return self.on_pose(*t, pose),
            Input::SetPose(t, pose) => self.on_set_pose(*t, pose),
            Input::Advance(t) => self.advance(*t),
        }
        None
    }

    fn on_imu(&mut self, time_ns: i64, imu: &Imu) {
        let a = &imu.linear_acceleration;
        let w = &imu.angular_velocity;
        if ![a.x, a.y, a.z, w.x, w.y, w.z].iter().all(|v| v.is_finite()) {
            return;
        }
        for (s, v) in self.accel_sum.iter_mut().zip([a.x, a.y, a.z]) {
            *s += v;
        }
        let [ux, uy, uz] = self.accel_sum;
        let norm = (ux * ux + uy * uy + uz * uz).sqrt();
        // No usable accelerometer (all zero): assume the IMU's z is up.
        let rate = if norm > 1e-6 {
            (w.x * ux + w.y * uy + w.z * uz) / norm
        } else {
            w.z
        };
        self.on_yaw_rate(time_ns, rate);
    }

    fn on_yaw_rate(&mut self, time_ns: i64, rate: f64) {
        if !rate.is_finite() || self.gyro.is_some_and(|(t, _)| time_ns <= t) {
            return;
        }
        // The held rate is integrated from here on: a spike's replacement
        // takes its place first (what a message in between integrated
        // stays).
        if let (Some(spike), Some((t, _))) =
            (self.despike.as_mut().and_then(|d| d.push(rate)), self.gyro)
        {
            self.gyro = Some((t, spike));
        }
        self.advance(time_ns);
        self.gyro = Some((time_ns, rate));
    }

    fn on_odometry(&mut self, time_ns: i64, odom: &Odometry) -> Option<UpdateDiagnostics> {
        // Odometry messages of their own: no scan-carried stall to mend.
        self.stall_origin = None;
        let (vv, ww) = (odom.twist_covariance[0], odom.twist_covariance[35]);
        let (v, w) = (odom.linear_velocity.x, odom.angular_velocity.z);
        let declared = vv > 0.0 && ww > 0.0 && vv.is_finite() && ww.is_finite();
        let twist = (declared && v.is_finite() && w.is_finite()).then_some((v, w));
        if twist.is_some() && !self.odometry_noise_set {
            // Once: the adaptive filter re-estimates it from there.
            if let Estimator::Filter(f) = &mut self.estimator {
                f.set_odometry_std([vv.sqrt(), ww.sqrt()]);
            }
            self.odometry_noise_set = true;
        }
        self.add_odometry_measurement(time_ns, odom.pose2(), twist)
    }

    fn on_odometry_pose(&mut self, time_ns: i64, pose: Pose2) -> Option<UpdateDiagnostics> {
        let reading = Rigid2::from(pose);
        let repeated = self
            .scan_odometry
            .replace(reading)
            .is_some_and(|last| same_pose(&last, &reading));
        if repeated {
            let since_change = self
                .control_odom
                .is_some_and(|(t, _)| self.time_ns == Some(t));
            if self.stall_origin.is_none() && since_change && self.gyro_at(time_ns).is_none() {
                self.stall_origin = Some(self.pose().into());
            }
            return None;
        }
        self.add_odometry_measurement(time_ns, pose, None)
    }

    fn add_odometry_measurement(
        &mut self,
        time_ns: i64,
        pose: Pose2,
        twist: Option<(f64, f64)>,
    ) -> Option<UpdateDiagnostics> {
        if !pose.is_finite() {
            return None;
        }
        let current: Rigid2 = pose.into();
        let gyro = self.gyro_at(time_ns);
        if twist.is_none() && gyro.is_none() && self.filter().is_some() {
            self.add_odometry_control(time_ns, current);
            return None;
        }
        let (dt, dx, dtheta) = self.odometry_interval(time_ns, current)?;
        // A mean velocity over a gap says little.
        if dt > ODOM_GAP_NS as f64 * 1e-9 {
            return None;
        }
        // A twist is the velocity now: predict to now, then update. A
        // differenced pose is the mean velocity over [t0, now]: update the
        // velocity first, so the prediction to now rides on it instead of
        // on the previous interval's (which lags a turn by one interval).
        if twist.is_some() || matches!(self.estimator, Estimator::DeadReckoning { .. }) {
            self.advance(time_ns);
        }
        match &mut self.estimator {
            Estimator::DeadReckoning { x, y, theta } => {
                // The heading halfway through the interval; without a gyro
                // the heading comes from the odometry.
                let mid = match gyro {
                    Some(rate) => *theta - 0.5 * rate * dt,
                    None => *theta + 0.5 * dtheta,
                };
                *x += dx * mid.cos();
                *y += dx * mid.sin();
                if gyro.is_none() {
                    *theta = normalize_angle(*theta + dtheta);
                }
                None
            }
            Estimator::Filter(f) => {
                let (v, w) = twist.unwrap_or((dx / dt, dtheta / dt));
                let d = f.update_odometry(v, w);
                self.advance(time_ns);
                self.rebase_unless_absolute();
                d
            }
        }
    }

    /// No gyro drives the filter's prediction: the odometry does, as the
    /// extrapolator's would. Every reading's increment is applied, however
    /// close to the previous one, so the pose follows the odometry exactly;
    /// the speed and yaw rate the filter extrapolates with are differenced
    /// over at least `ODOM_MIN_INTERVAL_NS`. (A log written in bursts —
    /// intel's after each gap — stamps a turn's readings 0.1 ms apart: a
    /// rate from those would be tens of rad/s.) An increment is exact
    /// whatever the gap (aces has one of 2.95 s in which the robot moved
    /// 0.38 m, beyond the scan matcher's window).
    fn add_odometry_control(&mut self, time_ns: i64, current: Rigid2) {
        let measured = self
            .odometry_interval(time_ns, current)
            .map(|(dt, dx, dtheta)| (dt, [dx / dt, dtheta / dt]));
        let Some((t1, p1)) = self.control_odom.replace((time_ns, current)) else {
            return;
        };
        let dt_ns = time_ns - t1;
        if dt_ns <= 0 {
            return;
        }
        // The part of the interval the filter has already predicted (with
        // the previous rates) is left out.
        let from = self.time_ns.map_or(t1, |t| t.max(t1));
        let dt = dt_ns as f64 * 1e-9;
        let (dt, increment) = match self.stall_origin.take() {
            // After a stall: from where the filter has got to, to where the
            // odometry says the stall's start has got to.
            Some(origin) => {
                let (dx, dy, dtheta) =
                    xyt(&(Rigid2::from(self.pose()).inverse() * origin * (p1.inverse() * current)));
                ((time_ns - from) as f64 * 1e-9, [dx, dy, dtheta])
            }
            None => {
                let left = (time_ns - from) as f64 / dt_ns as f64;
                let (dx, dy, dtheta) = xyt(&(p1.inverse() * current));
                (dt * left, [dx * left, dy * left, dtheta * left])
            }
        };
        if let Estimator::Filter(f) = &mut self.estimator
            && time_ns > from
        {
            f.predict_odometry(dt, increment, measured);
            self.time_ns = Some(time_ns);
        }
        self.rebase_unless_absolute();
    }

    /// The odometry since the differencing baseline: the interval (s), the
    /// forward motion and the turn; the reading becomes the baseline.
    /// `None` for the first reading, and for one closer than
    /// `ODOM_MIN_INTERVAL_NS` to the baseline, which then stays (a CARMEN
    /// log repeats the odometry on its scan lines; a burst-logged one
    /// stamps readings 0.1 ms apart).
    fn odometry_interval(&mut self, time_ns: i64, current: Rigid2) -> Option<(f64, f64, f64)> {
        match self.odom {
            Some((t0, _)) if time_ns - t0 < ODOM_MIN_INTERVAL_NS => None,
            base => {
                self.odom = Some((time_ns, current));
                base.map(|(t0, p0)| {
                    let (dx, _, dtheta) = xyt(&(p0.inverse() * current));
                    ((time_ns - t0) as f64 * 1e-9, dx, dtheta)
                })
            }
        }
    }

    /// Dead reckoning (no absolute pose yet) moves the filter's origin to
    /// its pose after an odometry message once the configured interval has
    /// passed or the heading has become too uncertain; see [`Ukf::rebase`].
    fn rebase_unless_absolute(&mut self) {
        let now = self.time_ns.unwrap_or_default();
        let since = *self.rebased_ns.get_or_insert(now);
        if !self.absolute
            && let Estimator::Filter(f) = &mut self.estimator
            && (now - since >= self.rebase_interval_ns
                || f.covariance()[(2, 2)] >= self.rebase_heading_var)
        {
            self.rebased_ns = Some(now);
            let (x, y, theta) = f.rebase();
            self.anchor *= rigid(x, y, theta);
        }
    }

    fn on_pose(&mut self, time_ns: i64, pose: &Rigid2) -> Option<UpdateDiagnostics> {
        self.advance(time_ns);
        self.absolute = true;
        let (px, py, pt) = xyt(&(self.anchor.inverse() * pose));
        match &mut self.estimator {
            Estimator::DeadReckoning { x, y, theta } => {
                (*x, *y, *theta) = (px, py, pt);
                None
            }
            Estimator::Filter(f) => f.update_pose(px, py, pt),
        }
    }

    fn on_set_pose(&mut self, time_ns: i64, pose: &Rigid2) {
        self.time_ns = Some(self.time_ns.map_or(time_ns, |t| t.max(time_ns)));
        self.anchor = Rigid2::identity();
        self.absolute = true;
        let (px, py, pt) = xyt(pose);
        match &mut self.estimator {
            Estimator::DeadReckoning { x, y, theta } => (*x, *y, *theta) = (px, py, pt),
            Estimator::Filter(f) => f.set_pose(px, py, pt),
        }
    }

    fn gyro_at(&self, time_ns: i64) -> Option<f64> {
        self.gyro
            .filter(|&(t, _)| time_ns - t <= GYRO_STALE_NS)
            .map(|(_, r)| r)
    }

    fn advance(&mut self, time_ns: i64) {
        let Some(t0) = self.time_ns else {
            self.time_ns = Some(time_ns);
            return;
        };
        if time_ns <= t0 {
            return;
        }
        let gyro = self.gyro_at(t0);
        let total = (time_ns - t0) as f64 * 1e-9;
        let steps = (total / MAX_STEP_S).ceil().max(1.0);
        let dt = total / steps;
        match &mut self.estimator {
            Estimator::DeadReckoning { theta, .. } => {
                if let Some(rate) = gyro {
                    *theta = normalize_angle(*theta + rate * total);
                }
            }
            Estimator::Filter(f) => {
                for _ in 0..steps as usize {
                    f.predict(dt, gyro);
                }
            }
        }
        self.time_ns = Some(time_ns);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_kind_follows_clean_odometry_on_a_circle() {
        for kind in FilterKind::ALL {
            let mut f = Fuser::new(kind, &UkfConfig::default());
            // 1 m/s on a circle of radius 5 m: ω = 0.2 rad/s, 31.4 s around.
            for i in 0..=3142 {
                let t = i64::from(i) * 10_000_000;
                f.add_yaw_rate(t, 0.2);
                if i % 5 == 0 {
                    let a = 0.2 * t as f64 * 1e-9;
                    let pose = Pose2 {
                        x: 5.0 * a.sin(),
                        y: 5.0 - 5.0 * a.cos(),
                        theta: a,
                    };
                    f.add_odometry_pose(t, pose);
                }
            }
            let p = f.pose();
            assert!(p.x.hypot(p.y) < 0.1, "{kind:?} {p:?}");
        }
    }
}

#[cfg(test)]
mod rebase {
    use super::*;

    /// Drives straight at 1 m/s for `seconds` with a gyro that reads
    /// 0.02 rad/s too much (wheels: no turn); the heading's final error.
    fn heading_error_with_a_gyro_bias(rebase_interval_s: f64, seconds: i64) -> f64 {
        let config = UkfConfig {
            rebase_interval_s,
            ..UkfConfig::default()
        };
        let mut f = Fuser::new(FilterKind::Ukf, &config);
        for i in 0..=seconds * 100 {
            let t = i * 10_000_000;
            f.add_yaw_rate(t, 0.02);
            if i % 4 == 0 {
                let pose = Pose2 {
                    x: t as f64 * 1e-9,
                    y: 0.0,
                    theta: 0.0,
                };
                f.add_odometry_pose(t, pose);
            }
        }
        f.pose().theta.abs()
    }

    #[test]
    fn a_later_bias_estimate_corrects_the_heading_until_the_next_rebase() {
        // While the bias is being learned the heading drifts; kept
        // correlated with the bias, it is pulled back as the bias settles.
        let every_message = heading_error_with_a_gyro_bias(0.0, 20);
        let correlated = heading_error_with_a_gyro_bias(30.0, 20);
        assert!(
            correlated < 0.5 * every_message,
            "heading error {correlated} rad vs {every_message} rad re-anchored every message"
        );
        // (0.019 vs 0.060 rad.) Past a re-anchoring the first piece's
        // heading is frozen: 20 s on (one re-anchoring at 30 s), the error
        // is no smaller.
        let later = heading_error_with_a_gyro_bias(30.0, 40);
        assert!(later >= 0.9 * correlated, "{later} vs {correlated}");
    }
}

#[cfg(test)]
mod straight {
    use super::*;
    use crate::sensor::{Imu, Odometry, Vector3};

    #[test]
    fn twist_odometry_and_imu_on_a_straight_line_cover_the_true_distance() {
        for kind in FilterKind::ALL {
            let mut f = Fuser::new(kind, &UkfConfig::default());
            for i in 0..=3000 {
                let t = i64::from(i) * 33_333_333; // IMU at 30 Hz
                let imu = Imu {
                    linear_acceleration: Vector3 {
                        x: 0.0,
                        y: 9.8,
                        z: 0.0,
                    },
                    ..Default::default()
                };
                f.add_imu(t, &imu);
                if i % 3 == 0 {
                    let mut odom = Odometry::default();
                    odom.position.x = t as f64 * 1e-9;
                    odom.linear_velocity.x = 1.0;
                    odom.twist_covariance[0] = 1e-3;
                    odom.twist_covariance[35] = 3e-2;
                    f.add_odometry(t, &odom);
                }
            }
            let p = f.pose();
            assert!(
                (p.x - 100.0).abs() < 0.5 && p.y.abs() < 0.5,
                "{kind:?} {p:?}"
            );
        }
    }
}

#[cfg(test)]
mod without_gyro {
    use super::*;

    /// Odometry poses on a circle of radius 5 m at 1 m/s, every 50 ms.
    fn circle(t_ns: i64) -> Pose2 {
        let a = 0.2 * t_ns as f64 * 1e-9;
        Pose2 {
            x: 5.0 * a.sin(),
            y: 5.0 - 5.0 * a.cos(),
            theta: a,
        }
    }

    #[test]
    fn the_odometry_drives_the_filters_and_they_follow_it() {
        for kind in [FilterKind::Ukf, FilterKind::Aukf] {
            let mut f = Fuser::new(kind, &UkfConfig::default());
            for i in 0..=600 {
                let t = i64::from(i) * 50_000_000;
                f.add_odometry_pose(t, circle(t));
                // A prediction in the middle of the next interval (a scan
                // between two odometry messages) must not be counted twice.
                if i % 3 == 0 {
                    f.advance_to(t + 20_000_000);
                }
            }
            let (p, truth) = (f.pose(), circle(30_000_000_000));
            let err = (p.x - truth.x).hypot(p.y - truth.y);
            assert!(err < 0.02, "{kind:?}: {p:?} vs {truth:?}");
            assert!(normalize_angle(p.theta - truth.theta).abs() < 1e-3);
        }
    }

    #[test]
    fn an_odometry_gap_keeps_its_increment() {
        let mut f = Fuser::new(FilterKind::Aukf, &UkfConfig::default());
        f.set_pose(0, &Rigid2::identity());
        f.add_odometry_pose(0, circle(0));
        // 3 s without odometry, then the robot is 3 m further on.
        f.add_odometry_pose(3_000_000_000, circle(3_000_000_000));
        let (p, truth) = (f.pose(), circle(3_000_000_000));
        assert!(
            (p.x - truth.x).hypot(p.y - truth.y) < 0.02,
            "{p:?} vs {truth:?}"
        );
    }

    #[test]
    fn a_matched_pose_anchors_the_odometry_prediction() {
        let mut f = Fuser::new(FilterKind::Aukf, &UkfConfig::default());
        f.add_odometry_pose(0, circle(0));
        f.set_pose(0, &rigid(10.0, 0.0, 0.0));
        for i in 1..=4 {
            let t = i64::from(i) * 50_000_000;
            f.add_odometry_pose(t, circle(t));
        }
        // The odometry's own motion since t = 0, composed onto the anchor.
        let expected = rigid(10.0, 0.0, 0.0) * Rigid2::from(circle(200_000_000));
        let (x, y, theta) = xyt(&expected);
        let p = f.pose();
        assert!((p.x - x).abs() < 1e-4 && (p.y - y).abs() < 1e-4, "{p:?}");
        assert!((p.theta - theta).abs() < 1e-6);
    }

    #[test]
    fn odometry_logged_in_a_burst_is_followed_and_not_extrapolated() {
        // As in intel after each gap: the robot turns 0.5 rad in place
        // while nothing is logged, then the turn's readings arrive stamped
        // 0.1 ms apart. The pose must follow them to the end of the turn,
        // and the prediction 0.1 s on must not ride a rate of 250 rad/s.
        let ms = |m: f64| (m * 1e6) as i64;
        let turn = |a: f64| Pose2 {
            x: 0.0,
            y: 0.0,
            theta: a,
        };
        for kind in [FilterKind::Ukf, FilterKind::Aukf] {
            let mut f = Fuser::new(kind, &UkfConfig::default());
            f.set_pose(0, &Rigid2::identity());
            for i in 0..=20 {
                f.add_odometry_pose(ms(50.0 * f64::from(i)), turn(0.0));
            }
            for i in 1..=20 {
                f.add_odometry_pose(ms(3000.0 + 0.1 * f64::from(i)), turn(0.025 * f64::from(i)));
            }
            let end = f.pose();
            assert!((end.theta - 0.5).abs() < 1e-6, "{kind:?}: {end:?}");
            let ahead = f.pose_at(ms(3100.0));
            assert!((ahead.theta - 0.5).abs() < 0.05, "{kind:?}: {ahead:?}");
        }
    }

    #[test]
    fn a_frozen_odometry_that_catches_up_is_not_counted_twice() {
        for kind in [FilterKind::Ukf, FilterKind::Aukf] {
            let mut f = Fuser::new(kind, &UkfConfig::default());
            let ms = |m: i64| m * 1_000_000;
            f.set_pose(0, &Rigid2::from(circle(0)));
            f.add_odometry_pose(0, circle(0));
            for i in 1..=20 {
                f.add_odometry_pose(ms(50 * i), circle(ms(50 * i)));
            }
            // From 1 s to 2 s the odometry repeats its 1 s pose while the
            // scan matcher follows the robot; at 2.05 s it catches up.
            for i in 21..=40 {
                let t = ms(50 * i);
                f.add_odometry_pose(t, circle(ms(1000)));
                f.add_pose(t, &Rigid2::from(circle(t)));
            }
            f.add_odometry_pose(ms(2050), circle(ms(2050)));
            let (p, truth) = (f.pose(), circle(ms(2050)));
            let err = (p.x - truth.x).hypot(p.y - truth.y);
            // Counting the catch-up again would put it 1 m (and 11°) ahead.
            assert!(err < 0.1, "{kind:?}: {p:?} vs {truth:?}");
            assert!(
                normalize_angle(p.theta - truth.theta).abs() < 0.02,
                "{kind:?}: {p:?}"
            );
        }
    }

    #[test]
    fn a_catch_up_after_a_stall_the_scans_could_not_correct_lands_where_the_odometry_says() {
        // At 0.5 m/s the odometry stands for 0.8 s while the robot speeds
        // up to 1 m/s; the scan matcher (along a corridor) follows the
        // filter's prior. At 2 s the odometry catches up with the robot.
        for kind in [FilterKind::Ukf, FilterKind::Aukf] {
            let mut f = Fuser::new(kind, &UkfConfig::default());
            let ms = |m: i64| m * 1_000_000;
            let at = |x: f64| Pose2 {
                x,
                y: 0.0,
                theta: 0.0,
            };
            let truth = |t: i64| match t {
                ..=1000 => 0.5e-3 * t as f64,
                _ => 0.5 + 1e-3 * (t - 1000) as f64,
            };
            f.set_pose(0, &Rigid2::from(at(0.0)));
            for t in (0..=2000).step_by(200) {
                let stalled = (1200..2000).contains(&t);
                f.add_odometry_pose(ms(t), at(truth(if stalled { 1000 } else { t })));
                let matched = if t > 1000 {
                    f.pose_at(ms(t))
                } else {
                    at(truth(t))
                };
                if t < 2000 {
                    f.add_pose(ms(t), &Rigid2::from(matched));
                }
            }
            let p = f.pose();
            // Spread over the stall on top of the lagging prior, the 1 m
            // catch-up would leave it 0.4 m short.
            assert!(
                (p.x - 1.5).abs() < 0.02 && p.y.abs() < 0.01,
                "{kind:?}: {p:?}"
            );
        }
    }
}
