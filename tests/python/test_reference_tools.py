"""The analysis tools that make and weigh second references
(tests/python/tools/graph_trajectory.py, three_cornered_hat.py), checked on
synthetic paths whose truth is known."""

import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent / "tools"))
import graph_trajectory  # noqa: E402
import three_cornered_hat  # noqa: E402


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
