"""Each trajectory's heading against a rectilinear building's walls.

A reference that no trajectory made: where a building's walls meet at right
angles, every straight wall a scan sees, turned into the map by the scan's
heading, should lie along one of two perpendicular directions. A scan whose
heading is off by δ shows its walls turned by δ. So, per scan, the
length-weighted mean of its wall segments' deviations from the map's main
wall direction (mod 90°, segments within ±3° of it) estimates that
scan's heading error, plus whatever the building itself departs from right
angles there. That departure is the same for every trajectory scored on the
same scans, so comparing trajectories by it is fair; where a map is twisted
(its regions turned against each other), its per-window figures spread more.

Segments: windows of 11 consecutive beams, each a return under 12 m, whose
points lie within 1 cm of a line at least 0.3 m long. `mapwright eval`
and a run's summary window the scan's returns instead (a beam with no
return, or beyond 30 m, leaves the scan, so a window may span it; see
test_consistency.wall_figure): on mit-csail, whose near walls have
no-return beams, its first 20 s window holds 1066 m of wall against 1008
m here, and the baseline's spread reads 0.199° against 0.196°; on the
aces sample's run, 0.443° against 0.432°. Only the scans every trajectory
holds are scored, each trajectory in its own frame (its own main wall
direction); walls of a wing built at another angle are not scored. Beam angles as the engine's CARMEN reader reads FLASER lines: an
odd count spans 180° end to end, an even one from −90° in steps of 180°/n.

Each trajectory is a TUM file, or `ref:F.tsv` for the reference poses of a
`mapwright eval … --errors F.tsv` (see three_cornered_hat.load). Prints,
per window, the wall length scored (at the first trajectory's poses) and
each trajectory's mean offset in degrees, then each one's spread.

    python tests/python/tools/wall_orientation.py LOG TRAJ [TRAJ ...] [--window SECONDS]
"""

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import carmen_log  # noqa: E402
import three_cornered_hat  # noqa: E402

SEGMENT_BEAMS = 11
MAX_RANGE_M = 12.0
MIN_LENGTH_M = 0.3
MAX_THICKNESS_M = 0.01
MAX_GAP_M = 0.2
BAND_DEG = 3.0


def load_scans(log):
    """{printed ipc_timestamp in µs: ranges} of each FLASER line."""
    return {round(float(stamp) * 1e6): ranges for stamp, ranges, _ in carmen_log.flaser(log)}


def beam_angles(n):
    """The engine's beam angles for an n-beam FLASER line (a 180° field)."""
    step = np.pi / (n - 1) if n > 1 and n % 2 == 1 else np.pi / max(n, 1)
    return -np.pi / 2 + step * np.arange(n)


def wall_segments(ranges):
    """Directions (rad, scan frame) and lengths (m) of a scan's straight wall pieces."""
    angles = beam_angles(len(ranges))
    ok = (ranges > 0.1) & (ranges < MAX_RANGE_M)
    return point_segments(np.c_[ranges * np.cos(angles), ranges * np.sin(angles)], ok)


def point_segments(points, ok):
    """The straight wall pieces among consecutive points: windows of
    SEGMENT_BEAMS of them, every second one, all `ok`."""
    directions, lengths = [], []
    for i in range(0, len(points) - SEGMENT_BEAMS + 1, 2):
        window = slice(i, i + SEGMENT_BEAMS)
        if not ok[window].all():
            continue
        p = points[window]
        if np.hypot(*np.diff(p, axis=0).T).max() > MAX_GAP_M:
            continue
        values, vectors = np.linalg.eigh(np.cov(p.T))
        length = np.sqrt(12 * values[1])  # a uniform spread's extent
        if length < MIN_LENGTH_M or np.sqrt(max(values[0], 0)) > MAX_THICKNESS_M:
            continue
        directions.append(np.arctan2(vectors[1, 1], vectors[0, 1]))
        lengths.append(length)
    return np.array(directions), np.array(lengths)


def deviation_deg(angles, reference):
    """Angles' offsets from a direction, modulo 90°, in (−45°, 45°]."""
    return np.degrees(np.angle(np.exp(4j * (angles - reference))) / 4)


def refine(angles, weights, g):
    """Re-centre a direction on the segments within the band until it settles."""
    for _ in range(20):
        d = deviation_deg(angles, g)
        near = np.abs(d) < BAND_DEG
        if not near.any():
            break
        step = np.sum(d[near] * weights[near]) / np.sum(weights[near])
        g += np.radians(step)
        if abs(step) < 1e-6:
            break
    return g


def wall_direction(angles, weights):
    """The map's main wall direction modulo 90°: the mode of a length-weighted
    histogram summed over the band (a circular mean would land between two
    families of walls 45° apart), re-centred on the walls within the band."""
    step = 0.25
    grid = np.radians(np.arange(-45.0, 45.0, step))
    bins = np.floor((deviation_deg(angles, 0.0) + 45.0) / step).astype(int) % len(grid)
    histogram = np.bincount(bins, weights, len(grid))
    half = int(BAND_DEG / step)
    mass = sum(np.roll(histogram, k) for k in range(-half, half + 1))
    return refine(angles, weights, grid[np.argmax(mass)])


def scan_offsets(segments, headings):
    """Per scan: its walls' mean deviation (deg) from the map's main wall
    direction, and the wall length that mean rests on (0: none)."""
    world = [(a + h, w) for (a, w), h in zip(segments, headings)]
    g = wall_direction(np.concatenate([a for a, _ in world]), np.concatenate([w for _, w in world]))
    offsets, support = [], []
    for a, w in world:
        d = deviation_deg(a, g)
        near = np.abs(d) < BAND_DEG
        support.append(w[near].sum())
        offsets.append(np.sum(d[near] * w[near]) / w[near].sum() if near.any() else 0.0)
    return np.array(offsets), np.array(support)


def window_means(times, offsets, support, window):
    """Support-weighted mean offset per time window: rows of (start, support,
    mean), the mean NaN where no wall counts."""
    out = []
    for start in np.arange(times.min(), times.max() + 1e-9, window):
        m = (times >= start) & (times < start + window)
        w = support[m].sum()
        out.append((start, w, np.sum(offsets[m] * support[m]) / w if w > 0 else np.nan))
    return np.array(out)


def weighted_spread(means):
    """Support-weighted standard deviation of per-window means."""
    means = means[means[:, 1] > 0]
    w, x = means[:, 1], means[:, 2]
    mu = np.sum(w * x) / w.sum()
    return float(np.sqrt(np.sum(w * (x - mu) ** 2) / w.sum()))


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("log")
    parser.add_argument("trajectories", nargs="+")
    parser.add_argument("--window", type=float, default=20.0, help="seconds per window (default 20)")
    args = parser.parse_args()
    scans = load_scans(args.log)
    tracks = [three_cornered_hat.load(t) for t in args.trajectories]
    stamps = sorted(set(scans).intersection(*(set(t) for t in tracks)))
    if not stamps:
        sys.exit("no scan stamp is common to the log and every trajectory")
    segments = [wall_segments(scans[s]) for s in stamps]
    times = (np.array(stamps) - stamps[0]) / 1e6
    print(f"{len(stamps)} scans, {sum(len(a) for a, _ in segments)} wall segments")
    columns = []
    for track in tracks:
        offsets, support = scan_offsets(segments, [track[s][2] for s in stamps])
        columns.append(window_means(times, offsets, support, args.window))
    names = [Path(t.removeprefix("ref:")).name for t in args.trajectories]
    print("window_s  wall_m  " + "  ".join(f"{n[:12]:>12}" for n in names))
    for i, row in enumerate(columns[0]):
        print(f"{row[0]:8.0f}  {row[1]:6.0f}  " + "  ".join(f"{c[i, 2]:12.3f}" for c in columns))
    print("spread   " + " " * 8 + "  ".join(f"{weighted_spread(c):12.3f}" for c in columns))


if __name__ == "__main__":
    main()
