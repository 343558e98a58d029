"""The analysis tools that make and weigh second references
(tests/python/tools/graph_trajectory.py, three_cornered_hat.py,
wall_orientation.py), checked on synthetic paths whose truth is known."""

import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent / "tools"))
import graph_trajectory  # noqa: E402
import three_cornered_hat  # noqa: E402
import wall_orientation  # noqa: E402


def drive(rng, steps=2000):
    """A planar path at 5 Hz: varying speed and turn rate, two stops."""
    pose, out = np.zeros(3), []
    for k in range(steps):
        stopped = 600 <= k < 720 or 1500 <= k < 1540
        v = 0.0 if stopped else 0.4 + 0.3 * math.sin(k / 70)
        w = 0.0 if stopped else 0.6 * math.sin(k / 45) + 0.2 * rng.standard_normal()
        pose = pose + 0.2 * np.array([v * math.cos(pose[2]), v * math.sin(pose[2]), w])
        out.append(pose.copy())
    return np.array(out)


def test_the_association_finds_the_scans_a_graph_was_built_on():
    rng = np.random.default_rng(7)
    motion = drive(rng)
    # Vertices where the path has moved 0.3 m or turned 0.3 rad, as a
    # front end places them; edges are their relative motions, slightly
    # noisy, as a scan matcher measures them.
    vertices = [0]
    for s in range(1, len(motion)):
        rel = graph_trajectory.relative(motion[vertices[-1]][None], motion[s][None])[0]
        if math.hypot(rel[0], rel[1]) > 0.3 or abs(rel[2]) > 0.3:
            vertices.append(s)
    vertices = np.array(vertices)
    edges = graph_trajectory.relative(motion[vertices[:-1]], motion[vertices[1:]])
    edges += rng.normal(0.0, [0.01, 0.01, 0.003], edges.shape)

    # The first stop holds 120 scans between two vertices.
    path, _ = graph_trajectory.associate(motion, edges, max_gap=150)

    assert len(path) == len(vertices)
    assert np.all(np.diff(path) > 0)
    # Where the robot stood still any scan of the stop is as good: compare
    # where the vertices are, not which scan.
    misplaced = np.hypot(*(motion[path, :2] - motion[vertices, :2]).T)
    assert np.mean(path == vertices) > 0.9
    assert misplaced.max() < 0.05


def test_the_three_cornered_hat_recovers_independent_errors():
    rng = np.random.default_rng(11)
    truth = drive(rng)[:, :2]
    sigmas = [0.05, 0.1, 0.2]
    tracks = []
    for sigma in sigmas:
        # Each estimate in a frame of its own: alignment must undo it.
        a = rng.uniform(-math.pi, math.pi)
        r = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
        noisy = truth + rng.normal(0.0, sigma / math.sqrt(2), truth.shape)
        tracks.append(noisy @ r.T + rng.uniform(-50, 50, 2))

    ate = three_cornered_hat.ate
    own = three_cornered_hat.own_variances(ate(*tracks[:2]), ate(tracks[0], tracks[2]), ate(*tracks[1:]))
    for sigma, v in zip(sigmas, own):
        assert abs(math.sqrt(v) - sigma) < 0.1 * sigma
    # A rigid motion of a track is no error.
    assert three_cornered_hat.ate(tracks[0], tracks[0] @ np.array([[0.0, -1.0], [1.0, 0.0]]).T + 3.0) < 1e-9


def cast(pose, walls, angles):
    """Ranges from a pose to the nearest of some wall segments, per beam."""
    x, y, theta = pose
    d = np.c_[np.cos(theta + angles), np.sin(theta + angles)]
    best = np.full(len(angles), 81.9)
    for (ax, ay), (bx, by) in walls:
        e = np.array([bx - ax, by - ay])
        # Solve origin + t d = a + s e for t > 0, 0 <= s <= 1.
        det = d[:, 0] * -e[1] + d[:, 1] * e[0]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = ((ax - x) * -e[1] + (ay - y) * e[0]) / det
            s = (d[:, 0] * (ay - y) - d[:, 1] * (ax - x)) / det
        hit = (np.abs(det) > 1e-12) & (t > 0) & (s >= 0) & (s <= 1)
        best = np.where(hit & (t < best), t, best)
    return best


def test_the_wall_orientation_sees_a_twist_in_a_rectilinear_room():
    rng = np.random.default_rng(3)
    corners = [(0, 0), (20, 0), (20, 12), (0, 12)]
    walls = [(corners[i], corners[(i + 1) % 4]) for i in range(4)]
    walls += [((8, 5), (12, 5)), ((12, 5), (12, 7)), ((12, 7), (8, 7)), ((8, 7), (8, 5))]
    # A corner cut at 45°: a wall of another family, which must not count.
    walls += [((0, 9), (3, 12))]
    angles = wall_orientation.beam_angles(361)
    # Two laps around the pillar at 2 Hz, heading along the path.
    times = np.arange(0.0, 200.0, 0.5)
    phase = 2 * np.pi * times / 100
    poses = np.c_[10 + 6 * np.cos(phase), 6 + 4 * np.sin(phase), phase + np.pi / 2]
    segments = []
    for pose in poses:
        ranges = cast(pose, walls, angles) + rng.normal(0.0, 0.003, len(angles))
        segments.append(wall_orientation.wall_segments(ranges))
    assert sum(len(a) for a, _ in segments) > 10 * len(poses)

    def windows(headings):
        offsets, support = wall_orientation.scan_offsets(segments, headings)
        return wall_orientation.window_means(times, offsets, support, 20.0)

    true = windows(poses[:, 2])
    assert wall_orientation.weighted_spread(true) < 0.05
    # The whole map turned is no error.
    turned = windows(poses[:, 2] + 0.5)
    assert np.allclose(turned[:, 2], true[:, 2], atol=1e-6)
    # The second lap mapped 1° off the first: its walls show it.
    twisted = windows(poses[:, 2] + np.radians(np.where(times >= 100, 1.0, 0.0)))
    step = np.mean(twisted[5:, 2]) - np.mean(twisted[:5, 2])
    assert abs(step - 1.0) < 0.1
    assert 0.4 < wall_orientation.weighted_spread(twisted) < 0.6
