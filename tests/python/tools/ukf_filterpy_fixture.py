"""Writes engine/tests/fixtures/ukf_filterpy.json: a recorded IMU + odometry +
pose sequence and filterpy's UnscentedKalmanFilter output on it, the
independent reference for mapwright's `ukf` (engine/src/fusion/ukf.rs).

Same models, sigma points (MerweScaledSigmaPoints α=1, β=2, κ=0), Q (a rate
times dt, set before each predict) and R as the Rust filter's defaults.
Needs: pip install filterpy==1.4.5 numpy scipy. Run from the repository root:

    python tests/python/tools/ukf_filterpy_fixture.py
"""

import json
import math

import numpy as np
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

# engine/src/fusion/ukf.rs UkfConfig::default()
PROCESS_STD = [0.001, 0.001, 0.001, 0.2, 0.1, 0.0002]
ODOMETRY_STD = [0.05, 0.05]
POSE_STD = [0.02, 0.02, 0.01]
INITIAL_STD = [1e-3, 1e-3, 1e-3, 1.0, 0.5, 0.01]


def wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


def fx(s, dt, gyro=None):
    omega = s[4] if gyro is None else gyro - s[5]
    mid = s[2] + 0.5 * omega * dt
    return np.array([
        s[0] + s[3] * dt * math.cos(mid),
        s[1] + s[3] * dt * math.sin(mid),
        s[2] + omega * dt,
        s[3],
        omega,
        s[5],
    ])


def mean_with_angles(angle_idx):
    def mean(sigmas, wm):
        m = np.dot(wm, sigmas)
        for i in angle_idx:
            m[i] = math.atan2(np.dot(wm, np.sin(sigmas[:, i])), np.dot(wm, np.cos(sigmas[:, i])))
        return m
    return mean


def residual_with_angles(angle_idx):
    def residual(a, b):
        d = np.subtract(a, b)
        for i in angle_idx:
            d[i] = wrap(d[i])
        return d
    return residual


def main():
    rng = np.random.default_rng(20261213)
    points = MerweScaledSigmaPoints(6, alpha=1.0, beta=2.0, kappa=0.0)
    ukf = UnscentedKalmanFilter(
        dim_x=6, dim_z=2, dt=0.01, fx=fx, hx=lambda s: s[3:5], points=points,
        x_mean_fn=mean_with_angles([2]), residual_x=residual_with_angles([2]))
    ukf.x = np.zeros(6)
    ukf.P = np.diag(np.square(INITIAL_STD))
    q_rate = np.square(PROCESS_STD)
    r_odom = np.diag(np.square(ODOMETRY_STD))
    r_pose = np.diag(np.square(POSE_STD))
    pose_mean = mean_with_angles([2])
    pose_residual = residual_with_angles([2])

    steps = []
    truth = np.zeros(3)
    for k in range(600):
        dt = 0.01 if k % 97 else 0.035  # an occasional late sample
        rate = 1.2 + 0.3 * math.sin(0.02 * k)
        gyro = None if 300 <= k < 320 else rate + 0.02 + 0.01 * rng.standard_normal()
        speed = 0.8 + 0.2 * math.cos(0.01 * k)
        truth += [speed * dt * math.cos(truth[2]), speed * dt * math.sin(truth[2]), rate * dt]
        ukf.Q = np.diag(q_rate * dt)
        ukf.predict(dt=dt, gyro=gyro)
        step = {"dt": dt, "gyro": gyro, "odometry": None, "pose": None}
        if k % 4 == 3:
            z = [speed + 0.05 * rng.standard_normal(), rate + 0.05 * rng.standard_normal()]
            ukf.update(np.array(z), R=r_odom)
            step["odometry"] = z
        elif k % 50 == 49:
            z = [truth[0] + 0.02 * rng.standard_normal(), truth[1] + 0.02 * rng.standard_normal(),
                 wrap(truth[2] + 0.01 * rng.standard_normal())]
            ukf.z_mean, ukf.residual_z = pose_mean, pose_residual
            ukf.update(np.array(z), R=r_pose, hx=lambda s: s[0:3])
            ukf.z_mean, ukf.residual_z = None, np.subtract
            step["pose"] = z
        if step["odometry"] is not None or step["pose"] is not None:
            ukf.x[2] = wrap(ukf.x[2])  # the Rust filter wraps θ after an update
        step["x"] = ukf.x.tolist()
        if k % 10 == 0 or step["pose"] is not None:
            step["P"] = ukf.P.flatten().tolist()
        steps.append(step)
    out = {
        "source": "tests/python/tools/ukf_filterpy_fixture.py, filterpy 1.4.5",
        "initial_std": INITIAL_STD, "process_std": PROCESS_STD,
        "odometry_std": ODOMETRY_STD, "pose_std": POSE_STD,
        "steps": steps,
    }
    with open("engine/tests/fixtures/ukf_filterpy.json", "w") as f:
        json.dump(out, f)


if __name__ == "__main__":
    main()
