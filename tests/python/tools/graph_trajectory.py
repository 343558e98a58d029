"""A second reference trajectory for a CARMEN log, from a published pose graph.

Carlone's 2D benchmark graphs were built from some of the logs in
../shared/data: CSAIL_P_toro.graph from mit-csail (1045 vertices; its chain
is 383 m and 168 rad long, the log's odometry 374 m and 156 rad), INTEL from
intel. Their vertices carry no time, so this tool

1. finds, by dynamic programming, the increasing sequence of scans whose
   relative motions best fit the graph's consecutive edges (a motion taken
   from a run's scans.tum, --motion, or from the log's own odometry, a
   poorer clock where it stalls, as mit-csail's does);
2. optimises the graph (posegraph_reference.optimise, vertex 0 fixed);
3. writes the optimised vertex poses as TUM, stamped with their scans'
   ipc_timestamps, for `mapwright eval TRAJ --reference OUT.tum`.

The association uses only relative motions over one edge (a few scans), so
the run given as --motion does not shape the reference's geometry; it does
time it, which favours that run by the little a misplaced stamp costs.
GRAPH is TORO or g2o. Needs numpy and scipy.

    python tests/python/tools/graph_trajectory.py GRAPH LOG OUT.tum [--motion RUN/scans.tum] [--max-gap N]
"""

import argparse
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import carmen_log  # noqa: E402
import posegraph_reference as pg  # noqa: E402
import three_cornered_hat  # noqa: E402


def load_scans(log):
    """Each FLASER line's printed ipc_timestamp and odometry pose."""
    stamps, odometry = [], []
    for stamp, _, odom in carmen_log.flaser(log):
        stamps.append(stamp)
        odometry.append(odom)
    return stamps, np.array(odometry)


def poses_at(stamps, path):
    """A TUM file's pose at each scan stamp (the previous one where it has none)."""
    poses = three_cornered_hat.load(path)
    out, last = [], (0.0, 0.0, 0.0)
    for s in stamps:
        last = poses.get(round(float(s) * 1e6), last)
        out.append(last)
    return np.array(out)


def relative(frm, to):
    """frm⁻¹ · to for arrays of (x, y, theta)."""
    c, s = np.cos(frm[:, 2]), np.sin(frm[:, 2])
    dx, dy = to[:, 0] - frm[:, 0], to[:, 1] - frm[:, 1]
    return np.stack([c * dx + s * dy, -s * dx + c * dy, pg.wrap(to[:, 2] - frm[:, 2])], axis=1)


def edge_cost(rel, edge):
    """Squared misfit of relative motions to one edge, σ 3 cm + 5 % and 0.02 rad + 5 %."""
    st = 0.03 + 0.05 * math.hypot(edge[0], edge[1])
    sr = 0.02 + 0.05 * abs(edge[2])
    return ((rel[:, 0] - edge[0]) ** 2 + (rel[:, 1] - edge[1]) ** 2) / st**2 + pg.wrap(rel[:, 2] - edge[2]) ** 2 / sr**2


def associate(motion, edges, max_gap):
    """The increasing scan indices, one per vertex, that minimise the summed edge cost."""
    scans = len(motion)
    cost = np.zeros(scans)  # best cost of a path whose current vertex is at scan s
    back = np.zeros((len(edges) + 1, scans), dtype=np.int32)
    rel = [relative(motion[:-gap], motion[gap:]) for gap in range(1, max_gap + 1)]
    for i, edge in enumerate(edges, start=1):
        best = np.full(scans, np.inf)
        for gap in range(1, max_gap + 1):
            cand = cost[:-gap] + edge_cost(rel[gap - 1], edge)
            better = cand < best[gap:]
            best[gap:][better] = cand[better]
            back[i, gap:][better] = gap
        cost = best
    s = int(np.argmin(cost))
    total, path = cost[s], [s]
    for i in range(len(edges), 0, -1):
        s -= back[i, s]
        path.append(s)
    return np.array(path[::-1]), total


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("graph")
    ap.add_argument("log")
    ap.add_argument("out")
    ap.add_argument("--motion", help="a run's scans.tum whose relative motions time the vertices")
    ap.add_argument("--max-gap", type=int, default=150, help="most scans between two vertices")
    args = ap.parse_args()

    p, a, b, z, info = pg.load(args.graph)
    chain = np.flatnonzero(b == a + 1)
    edges = z[chain[np.argsort(a[chain])]]
    if len(edges) != len(p) - 1:
        sys.exit(f"{args.graph}: the consecutive edges do not form a chain")
    stamps, odometry = load_scans(args.log)
    motion = poses_at(stamps, args.motion) if args.motion else odometry
    path, total = associate(motion, edges, args.max_gap)
    if np.diff(path).max() == args.max_gap:
        print(f"warning: two vertices are --max-gap ({args.max_gap}) scans apart; a larger one may fit better")
    misfit = relative(motion[path[:-1]], motion[path[1:]]) - edges
    shift = np.hypot(misfit[:, 0], misfit[:, 1])
    turn = np.degrees(np.abs(pg.wrap(misfit[:, 2])))
    q = [50, 90, 99, 100]
    print(f"{len(p)} vertices on {len(stamps)} scans (gaps {np.diff(path).min()}-{np.diff(path).max()}), "
          f"cost {total / len(edges):.2f} per edge; edge misfit p50/p90/p99/max "
          f"{' / '.join(f'{v:.3f}' for v in np.percentile(shift, q))} m, "
          f"{' / '.join(f'{v:.2f}' for v in np.percentile(turn, q))} deg")
    start = pg.chi2(p, a, b, z, info)
    poses, chi2, iterations = pg.optimise(p, a, b, z, info, max_iterations=3000)
    print(f"chi2 {start:.1f} -> {chi2:.6f} in {iterations} iterations")
    with open(args.out, "w") as out:
        for s, (x, y, theta) in zip(path, poses):
            out.write(f"{stamps[s]} {x:.6f} {y:.6f} 0 0 0 {math.sin(theta / 2):.9f} {math.cos(theta / 2):.9f}\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
