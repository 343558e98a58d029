"""The AUKF's slip detector fits the wheel odometry's lag behind the gyro;
checked here against an offline cross-fit of the Husky bag's yaw rates,
read with rosbags."""

import bisect
import json
import math

from rosbags.highlevel import AnyReader

HUSKY = "ros1-robot-localization-husky/test1.bag"


def yaw_rates(path):
    """(time, gyro yaw rate) and (time, wheel yaw rate) by header stamp, the
    gyro projected on the mean accelerometer direction (the bag's IMU is
    mounted on its side)."""
    imu, wheels = [], []
    with AnyReader([path]) as reader:
        topics = ("/imu/data", "/husky_velocity_controller/odom")
        connections = [c for c in reader.connections if c.topic in topics]
        for c, _, raw in reader.messages(connections=connections):
            m = reader.deserialize(raw, c.msgtype)
            t = m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
            if c.topic == topics[0]:
                a, w = m.linear_acceleration, m.angular_velocity
                imu.append((t, (a.x, a.y, a.z), (w.x, w.y, w.z)))
            else:
                wheels.append((t, m.twist.twist.angular.z))
    up = [sum(a[i] for _, a, _ in imu) for i in range(3)]
    norm = math.sqrt(sum(u * u for u in up))
    gyro = [(t, sum(wi * ui / norm for wi, ui in zip(w, up))) for t, _, w in imu]
    return gyro, wheels


def best_lag(gyro, wheels, step=0.05, max_lag=1.0):
    """The lag of the wheels behind the gyro with the least mean squared
    difference, the gyro linearly interpolated."""
    times = [t for t, _ in gyro]

    def gyro_at(t):
        i = min(max(bisect.bisect_left(times, t), 1), len(times) - 1)
        (t0, g0), (t1, g1) = gyro[i - 1], gyro[i]
        return g0 + (g1 - g0) * (t - t0) / (t1 - t0)

    lags = [k * step for k in range(round(max_lag / step) + 1)]
    cost = [sum((w - gyro_at(t - lag)) ** 2 for t, w in wheels) for lag in lags]
    return lags[cost.index(min(cost))]


def test_the_aukf_finds_the_husky_wheels_lag(data, mapwright):
    gyro, wheels = yaw_rates(data / HUSKY)
    reference = best_lag(gyro, wheels)
    # The bag's wheels are late; at lag 0 the detector would see every turn
    # as a slip.
    assert reference >= 0.2, reference
    out = json.loads(mapwright("fuse", data / HUSKY, "--gps-reference", "--json").stdout)
    assert abs(out["aukf_odometry_lag_s"] - reference) <= 0.051, (out, reference)
    # And the AUKF is no worse than the UKF against the GPS track.
    assert out["aukf"]["ate_rmse_m"] <= out["ukf"]["ate_rmse_m"]
