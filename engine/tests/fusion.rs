//! The fusion filters against independent truth: filterpy's UKF on a
//! recorded sequence, the plain UKF against the adaptive one with its
//! adaptive terms off, covariance health over a long run, the gyro spike
//! screen against the integral of the true rate, and the simulator.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use mapwright_engine::fusion::fuser::{FilterKind, Fuser};
use mapwright_engine::fusion::ukf::{AdaptiveConfig, Ukf, UkfConfig};
use mapwright_engine::sim::{self, Scenario};
use serde_json::Value;

fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

fn array<const K: usize>(v: &Value) -> [f64; K] {
    floats(v).try_into().unwrap()
}

/// filterpy 1.4.5's UnscentedKalmanFilter with MerweScaledSigmaPoints, same
/// models and noise, made by tests/python/tools/ukf_filterpy_fixture.py.
#[test]
fn ukf_matches_filterpy() {
    let text = std::fs::read_to_string("tests/fixtures/ukf_filterpy.json").unwrap();
    let fixture: Value = serde_json::from_str(&text).unwrap();
    let config = UkfConfig {
        initial_std: array(&fixture["initial_std"]),
        process_std: array(&fixture["process_std"]),
        odometry_std: array(&fixture["odometry_std"]),
        pose_std: array(&fixture["pose_std"]),
        ..UkfConfig::default()
    };
    let mut f = Ukf::new(config);
    let steps = fixture["steps"].as_array().unwrap();
    assert!(steps.len() >= 500);
    let mut worst: f64 = 0.0;
    for (k, step) in steps.iter().enumerate() {
        f.predict(step["dt"].as_f64().unwrap(), step["gyro"].as_f64());
        if let Some(z) = step["odometry"].as_array() {
            f.update_odometry(z[0].as_f64().unwrap(), z[1].as_f64().unwrap())
                .unwrap();
        }
        if step["pose"].is_array() {
            let z = floats(&step["pose"]);
            f.update_pose(z[0], z[1], z[2]).unwrap();
        }
        let x = floats(&step["x"]);
        for (i, (a, b)) in f.state().iter().zip(&x).enumerate() {
            let d = if i == 2 {
                mapwright_engine::geometry::normalize_angle(a - b)
            } else {
                a - b
            };
            worst = worst.max(d.abs());
            assert!(d.abs() < 1e-9, "step {k}, x[{i}]: {a} vs filterpy {b}");
        }
        if step["P"].is_array() {
            for (i, (a, b)) in f.covariance().iter().zip(floats(&step["P"])).enumerate() {
                assert!(
                    (a - b).abs() < 1e-9,
                    "step {k}, P[{i}]: {a} vs filterpy {b}"
                );
            }
        }
    }
    println!("largest state difference from filterpy: {worst:.3e}");
}

/// Drives a filter through a noisy 100 Hz IMU / 25 Hz odometry / 1 Hz pose
/// sequence with slips, returning every state and covariance.
fn drive(config: UkfConfig, adaptive: bool, seconds: usize) -> (Vec<[f64; 6]>, Ukf) {
    let mut f = if adaptive {
        Ukf::adaptive(config)
    } else {
        Ukf::new(config)
    };
    let mut states = Vec::new();
    let mut seed: u64 = 12345;
    let mut noise = move || {
        // A small LCG: deterministic, independent of the filter.
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((seed >> 11) as f64 / (1u64 << 53) as f64) - 0.5
    };
    for k in 0..seconds * 100 {
        f.predict(0.01, Some(0.3 + 0.02 * noise()));
        if k % 4 == 0 {
            let slip = if k % 1000 < 50 { 1.5 } else { 0.0 };
            f.update_odometry(1.0 + slip + 0.1 * noise(), 0.3 + 0.1 * noise());
        }
        if k % 100 == 0 {
            let s = *f.state();
            f.update_pose(s[0] + 0.04 * noise(), s[1] + 0.04 * noise(), s[2]);
        }
        states.push((*f.state()).into());
    }
    (states, f)
}

#[test]
fn aukf_with_its_adaptive_terms_off_is_the_ukf_bit_for_bit() {
    let (plain, _) = drive(UkfConfig::default(), false, 60);
    let off = UkfConfig {
        adaptive: AdaptiveConfig {
            forgetting: 0.0,
            process_forgetting: 0.0,
            gate_probability: None,
            ..AdaptiveConfig::default()
        },
        ..UkfConfig::default()
    };
    let (adaptive_off, _) = drive(off, true, 60);
    assert!(plain == adaptive_off, "the states differ");
    // And the adaptive terms do change something on the same data.
    let (adaptive, _) = drive(UkfConfig::default(), true, 60);
    assert!(plain != adaptive);
}

#[test]
fn covariance_stays_symmetric_positive_definite_for_an_hour() {
    // The defaults adapt both the measurement and the process noise.
    let config = UkfConfig::default();
    assert!(config.adaptive.forgetting > 0.0 && config.adaptive.process_forgetting > 0.0);
    let (states, f) = drive(config, true, 3600);
    assert_eq!(states.len(), 360_000);
    assert!(states.iter().flatten().all(|v| v.is_finite()));
    let p = f.covariance();
    assert!((p - p.transpose()).abs().max() <= 1e-12 * p.abs().max());
    let eig = p.symmetric_eigen().eigenvalues;
    assert!(eig.min() > 0.0, "eigenvalues {eig}");
    assert!(states.iter().all(|s| s[2].abs() <= std::f64::consts::PI));
}

/// The AUKF's heading after 60 s of gyro readings at 100 Hz, `rate(k)` at
/// reading k, with its spike screen at `k` (0: off); and the readings it
/// replaced.
fn gyro_heading(rate: impl Fn(i64) -> f64, spike_k: f64) -> (f64, u64) {
    let mut config = UkfConfig::default();
    config.adaptive.gyro_spike_k = spike_k;
    let mut f = Fuser::new(FilterKind::Aukf, &config);
    let mut heading = 0.0;
    let mut last = 0.0;
    for k in 0..6000 {
        f.add_yaw_rate(k * 10_000_000, rate(k));
        // Unwrapped: the filter's heading is wrapped to (−π, π].
        let theta = f.pose().theta;
        heading += mapwright_engine::geometry::normalize_angle(theta - last);
        last = theta;
    }
    (heading, f.gyro_spikes())
}

#[test]
fn the_gyro_spike_screen_removes_spikes_and_passes_turns() {
    // A gyro's small noise on a slow turn: ±0.005 rad/s.
    let noise = |k: i64| 0.005 * (((k * 7919) % 11) as f64 / 5.0 - 1.0);
    let truth = |k: i64| {
        if k < 3000 {
            0.1
        } else {
            -0.3 + 0.0002 * (k - 3000) as f64
        }
    };
    // Each rate holds until the next reading, so the heading integrates
    // readings 0 … 5998: the truth's own integral over them.
    let true_heading: f64 = (0..5999).map(|k| truth(k) * 0.01).sum();
    let noise_heading: f64 = (0..5999).map(|k| noise(k) * 0.01).sum();

    // Every 3 s an isolated spike of 2 rad/s: each adds 0.02 rad unscreened.
    let spiky = |k: i64| truth(k) + noise(k) + if k % 300 == 150 { 2.0 } else { 0.0 };
    let (unscreened, none) = gyro_heading(spiky, 0.0);
    assert_eq!(none, 0);
    assert!((unscreened - true_heading - noise_heading - 20.0 * 0.02).abs() < 1e-6);
    let (screened, replaced) = gyro_heading(spiky, 4.0);
    assert_eq!(replaced, 20);
    assert!(
        (screened - true_heading).abs() < 0.002,
        "{screened} vs {true_heading}"
    );

    // A turn that reverses in one reading and a ramp are no spikes.
    let clean = |k: i64| truth(k) + noise(k);
    let (passed, replaced) = gyro_heading(clean, 4.0);
    assert_eq!(replaced, 0);
    assert_eq!(passed, gyro_heading(clean, 0.0).0);
}

/// The UKF's and the AUKF's position RMSE summed over four fixed seeds of
/// a simulator scenario (the full table is `mapwright simulate`).
fn simulated_rmse(scenario: Scenario) -> (f64, f64) {
    let config = UkfConfig::default();
    let i = |k| FilterKind::ALL.iter().position(|&x| x == k).unwrap();
    (0..4)
        .map(|seed| sim::run(scenario, seed, &config))
        .fold((0.0, 0.0), |(ukf, aukf), e| {
            (
                ukf + e[i(FilterKind::Ukf)].pos_rmse_m,
                aukf + e[i(FilterKind::Aukf)].pos_rmse_m,
            )
        })
}

#[test]
fn the_adaptive_filter_beats_the_plain_one_under_wheel_slip() {
    let (ukf, aukf) = simulated_rmse(Scenario::Slip);
    assert!(aukf < 0.8 * ukf, "aukf {aukf:.2} m vs ukf {ukf:.2} m");
}

#[test]
fn the_adaptive_filter_learns_a_drifting_gyro_bias() {
    // The plain filter's gyro-bias drift density is the configured one, a
    // tenth of the `bias` scenario's; the AUKF's process-noise estimate
    // must find the difference (with it off the two are within 1 %).
    let (ukf, aukf) = simulated_rmse(Scenario::Bias);
    assert!(aukf < 0.7 * ukf, "aukf {aukf:.2} m vs ukf {ukf:.2} m");
}

/// The Husky bag: IMU + skid-steer wheel odometry against its GPS track.
/// Both filters must beat the raw wheel odometry (whose heading comes from
/// skidding wheels); the full table is `mapwright fuse --gps-reference`.
#[test]
fn husky_filters_beat_raw_wheel_odometry_against_gps() {
    use mapwright_engine::eval::{ate_rpe, gps};
    use mapwright_engine::fusion::replay::replay;
    use mapwright_engine::logs::select::SelectOptions;

    let mut raw_ate = None;
    for kind in [FilterKind::Ukf, FilterKind::Aukf] {
        let reader = common::open("ros1-robot-localization-husky/test1.bag");
        let mut updates = 0;
        let r = replay(
            reader,
            SelectOptions::default(),
            kind,
            &UkfConfig::default(),
            |_, d| {
                assert!(d.nis.is_finite());
                updates += 1;
            },
        )
        .unwrap();
        assert_eq!(r.trajectory.len(), 3952);
        assert_eq!(updates, 3951);
        assert_eq!(r.imu_messages, 11865);
        let reference = gps::local_track(&r.fixes);
        assert_eq!(reference.len(), 989);
        let raw = *raw_ate
            .get_or_insert_with(|| ate_rpe(&r.raw_odometry, &reference).unwrap().ate_rmse_m);
        let ours = ate_rpe(&r.trajectory, &reference).unwrap().ate_rmse_m;
        assert!(
            ours < 0.8 * raw,
            "{kind:?}: ATE {ours:.2} m vs raw odometry {raw:.2} m"
        );
    }
}
