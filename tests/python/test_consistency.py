"""`mapwright eval --log`: the mean map entropy (Razlaws et al. 2016) of a
log's scans at a trajectory's poses, against a brute-force implementation
written here from the definition; and the wall-heading spread, against the
analysis tool tools/wall_orientation.py."""

import json
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent / "tools"))
import carmen_log  # noqa: E402
import three_cornered_hat  # noqa: E402
import wall_orientation  # noqa: E402

SAMPLE = Path(__file__).resolve().parents[2] / "assets" / "sample" / "aces-first-300s.clf.gz"


def room_ranges(x, y, th, w=6.0, h=4.0, n=180):
    """Ranges of n beams over 180° (CARMEN's FLASER layout) from (x, y, th) in a w × h room."""
    out = []
    for i in range(n):
        a = th - math.pi / 2 + i * math.pi / n
        c, s = math.cos(a), math.sin(a)
        hits = []
        if c > 1e-9:
            hits.append((w - x) / c)
        if c < -1e-9:
            hits.append(-x / c)
        if s > 1e-9:
            hits.append((h - y) / s)
        if s < -1e-9:
            hits.append(-y / s)
        # A few millimetres of range noise, deterministic.
        out.append(min(hits) + 0.004 * math.sin(7.3 * i + 3.1 * x))
    return out


def mean_map_entropy(points, radius):
    """Brute force: every point, its neighbours within radius, their covariance."""
    total, scored = 0.0, 0
    for px, py in points:
        nb = [(qx - px, qy - py) for qx, qy in points if (qx - px) ** 2 + (qy - py) ** 2 <= radius * radius]
        if len(nb) < 5:
            continue
        k = len(nb)
        mx = sum(d[0] for d in nb) / k
        my = sum(d[1] for d in nb) / k
        sxx = sum(d[0] * d[0] for d in nb) / k - mx * mx
        syy = sum(d[1] * d[1] for d in nb) / k - my * my
        sxy = sum(d[0] * d[1] for d in nb) / k - mx * my
        det = sxx * syy - sxy * sxy
        if det > 1e-18:
            total += math.log(2 * math.pi * math.e) + 0.5 * math.log(det)
            scored += 1
    return total / scored, scored


POSES = [(1.0 + 0.5 * k, 1.0 + 0.25 * k, 0.3 * k) for k in range(6)]


def room_log(tmp_path):
    """A CARMEN log of six FLASER scans of the room, at POSES, one a second from t = 100 s."""
    lines = []
    for k, (x, y, th) in enumerate(POSES):
        r = room_ranges(x, y, th)
        t = 100.0 + k
        lines.append(
            f"FLASER {len(r)} {' '.join(f'{v:.4f}' for v in r)} {x} {y} {th} {x} {y} {th} {t:.6f} nohost {t:.6f}"
        )
    log = tmp_path / "room.clf"
    log.write_text("\n".join(lines) + "\n")
    return log


def tum(rows):
    return "".join(
        f"{100.0 + k:.6f} {x:.9f} {y:.9f} 0 0 0 {math.sin(a / 2):.12f} {math.cos(a / 2):.12f}\n"
        for k, (x, y, a) in enumerate(rows)
    )


def placed(rows, max_range=math.inf):
    """The room scans' returns up to max_range, each scan placed at its row's pose."""
    points = []
    for (x, y, a), (sx, sy, sth) in zip(rows, POSES):
        for i, r in enumerate(room_ranges(sx, sy, sth)):
            if r > max_range:
                continue
            b = -math.pi / 2 + i * math.pi / 180
            lx, ly = r * math.cos(b), r * math.sin(b)
            points.append((x + math.cos(a) * lx - math.sin(a) * ly, y + math.sin(a) * lx + math.cos(a) * ly))
    return points


def test_eval_scores_map_entropy_like_the_definition(mapwright, tmp_path):
    poses = POSES
    log = room_log(tmp_path)

    # The true poses, and the same with every other scan 2° and 4 cm off.
    true_traj, off_traj = tmp_path / "true.tum", tmp_path / "off.tum"
    true_traj.write_text(tum(poses))
    off = [(x + (0.04 if k % 2 else 0.0), y, a + (math.radians(2) if k % 2 else 0.0)) for k, (x, y, a) in enumerate(poses)]
    off_traj.write_text(tum(off))

    figures = {}
    for name, traj, rows in (("true", true_traj, poses), ("off", off_traj, off)):
        out = json.loads(mapwright("eval", traj, "--log", log, "--entropy-radius", "0.3", "--json").stdout)
        mme = out["map_entropy"]
        assert mme["scans"] == 6
        points = placed(rows)
        expected, scored = mean_map_entropy(points, 0.3)
        e = mme["estimate"]
        assert e["points"] == len(points) == 1080
        assert e["scored"] == scored, (e, scored)
        # Ranges and beam angles travel as f32 inside mapwright.
        assert abs(e["mean_entropy"] - expected) < 1e-3, (e, expected)
        figures[name] = e["mean_entropy"]
    assert figures["off"] > figures["true"] + 0.1, figures


def test_eval_log_alone_and_bad_radius(mapwright, tmp_path):
    traj = tmp_path / "t.tum"
    traj.write_text("1.0 0 0 0 0 0 0 1\n2.0 1 0 0 0 0 0 1\n")
    proc = mapwright("eval", traj, check=False)
    assert proc.returncode != 0 and "--log LOG" in proc.stderr, proc.stderr
    log = tmp_path / "empty.clf"
    log.write_text("# no scans\n")
    proc = mapwright("eval", traj, "--log", log)
    assert "map entropy over 0 scans" in proc.stdout and "nothing to score" in proc.stdout, proc.stdout
    proc = mapwright("eval", traj, "--log", log, "--entropy-radius", "nan", check=False)
    assert proc.returncode != 0 and "--entropy-radius" in proc.stderr, proc.stderr


def test_eval_reads_the_scans_as_the_runs_config_says(mapwright, tmp_path):
    log = room_log(tmp_path)
    traj = tmp_path / "true.tum"
    traj.write_text(tum(POSES))
    # The run's range filter: returns beyond 3 m are not in its map.
    config = tmp_path / "config.toml"
    config.write_text("[local.range_filter]\nmax_range = 3.0\n")
    out = json.loads(mapwright("eval", traj, "--log", log, "--config", config, "--json").stdout)
    e = out["map_entropy"]["estimate"]
    points = placed(POSES, max_range=3.0)
    expected, scored = mean_map_entropy(points, 0.3)
    assert 0 < e["points"] == len(points) < 1080, (e, len(points))
    assert e["scored"] == scored and abs(e["mean_entropy"] - expected) < 1e-3, (e, expected, scored)
    # The scan stream: named, and an error naming it when the log has none.
    ok = json.loads(mapwright("eval", traj, "--log", log, "--scan-topic", "FLASER", "--json").stdout)
    assert ok["map_entropy"]["estimate"]["points"] == 1080
    proc = mapwright("eval", traj, "--log", log, "--scan-topic", "/scan", check=False)
    assert proc.returncode == 1 and "'/scan'" in proc.stderr and "FLASER" in proc.stderr, proc.stderr


def wall_figure(rows, headings):
    """wall_orientation's figure over FLASER rows, reading the scans as a run
    does: readings beyond 30 m (the range filter's, and the 81.91 m
    no-returns) leave the scan, so a segment may span one; the rest count
    within 12 m."""
    segments = []
    for _, ranges, _ in rows:
        keep = ranges <= 30.0
        r, a = ranges[keep], wall_orientation.beam_angles(len(ranges))[keep]
        points = np.c_[r * np.cos(a), r * np.sin(a)]
        segments.append(wall_orientation.point_segments(points, r < wall_orientation.MAX_RANGE_M))
    stamps = np.array([float(s) for s, _, _ in rows])
    offsets, support = wall_orientation.scan_offsets(segments, headings)
    means = wall_orientation.window_means(stamps - stamps[0], offsets, support, 20.0)
    return (
        wall_orientation.weighted_spread(means),
        sum(w.sum() for _, w in segments),
        means[means[:, 1] > 0],
    )


def test_eval_scores_wall_headings_like_the_analysis_tool(mapwright, tmp_path):
    rows = list(carmen_log.flaser(SAMPLE))
    mapwright("run", SAMPLE, "--out", tmp_path / "run")
    odometry = tmp_path / "odometry.tum"
    odometry.write_text(
        "".join(f"{s} {x} {y} 0 0 0 {math.sin(a / 2)} {math.cos(a / 2)}\n" for s, _, (x, y, a) in rows)
    )
    spreads = {}
    # The run's pose of every scan, so both place the scans alike.
    for name, traj in (("slam", tmp_path / "run" / "scans.tum"), ("odometry", odometry)):
        tsv = tmp_path / f"{name}-walls.tsv"
        out = mapwright("eval", traj, "--log", SAMPLE, "--walls", tsv, "--json").stdout
        out = json.loads(out)["wall_heading"]
        w = out["estimate"]
        headings = {t: pose[2] for t, pose in three_cornered_hat.load(str(traj)).items()}
        placed = [r for r in rows if round(float(r[0]) * 1e6) in headings]
        assert out["scans"] == w["scans"] == len(placed) > 1800, (out, len(placed))
        spread, wall_m, means = wall_figure(placed, [headings[round(float(r[0]) * 1e6)] for r in placed])
        # Ranges and beam angles travel as f32 inside mapwright.
        assert abs(w["spread_deg"] - spread) < 1e-4, (name, w, spread)
        assert abs(w["wall_m"] - wall_m) < 1e-3 * wall_m and w["windows"] == len(means), (name, w, wall_m)
        # The windows behind the figure: start, wall in the band, mean
        # offset; no reference given, so its columns are empty.
        windows = np.loadtxt(tsv, ndmin=2)
        assert windows.shape == (len(means), 5), windows.shape
        assert np.array_equal(windows[:, 0], means[:, 0])
        assert np.allclose(windows[:, 1], means[:, 1], rtol=1e-3, atol=0.01)
        assert np.abs(windows[:, 2] - means[:, 2]).max() < 1e-3, (name, windows, means)
        assert (windows[:, 3] == 0).all() and np.isnan(windows[:, 4]).all()
        spreads[name] = spread
    # Scan matching straightens what the odometry's heading drift bends.
    assert spreads["slam"] < 0.5 * spreads["odometry"], spreads
    # With the odometry as the reference, each keeps its own windows.
    both = tmp_path / "both-walls.tsv"
    mapwright("eval", tmp_path / "run" / "scans.tum", "--reference", odometry, "--log", SAMPLE, "--walls", both)
    both = np.loadtxt(both, ndmin=2)
    # (A window where one has no wall in its band is a row of the other's.)
    for name, cols in (("slam", [1, 2]), ("odometry", [3, 4])):
        alone = np.loadtxt(tmp_path / f"{name}-walls.tsv", ndmin=2)
        mine = both[both[:, cols[0]] > 0]
        assert np.array_equal(mine[:, [0, *cols]], alone[:, :3]), (name, mine, alone)
