"""`graph.g2o`, the final pose graph `mapwright run` writes, read here as
g2o defines the format: its χ² recomputed from the edges equals the χ² the
run's final optimisation reports, its node vertices are trajectory.tum's
poses, its robust edges are the run's loop closures."""

import json
import math
from pathlib import Path

SAMPLE = Path(__file__).resolve().parents[2] / "assets" / "sample" / "aces-first-300s.clf.gz"


def wrap(a):
    return math.atan2(math.sin(a), math.cos(a))


def edge_chi2(pa, pb, z, info):
    """eᵀΩe of g2o's EdgeSE2: e = t2v(Z⁻¹ · Xa⁻¹ · Xb)."""
    (xa, ya, ta), (xb, yb, tb), (zx, zy, zt) = pa, pb, z
    # Xa⁻¹ · Xb
    c, s = math.cos(ta), math.sin(ta)
    dx, dy = xb - xa, yb - ya
    rx, ry, rt = c * dx + s * dy, -s * dx + c * dy, tb - ta
    # Z⁻¹ · (Xa⁻¹ · Xb)
    c, s = math.cos(zt), math.sin(zt)
    e = (c * (rx - zx) + s * (ry - zy), -s * (rx - zx) + c * (ry - zy), wrap(rt - zt))
    return sum(e[i] * info[i][j] * e[j] for i in range(3) for j in range(3))


def read_g2o(path):
    vertices, edges, fixed, robust = {}, [], [], False
    for line in path.read_text().splitlines():
        f = line.split()
        if line.startswith("# robust"):
            robust = True
        elif f[0] == "VERTEX_SE2":
            vertices[int(f[1])] = tuple(map(float, f[2:5]))
        elif f[0] == "FIX":
            fixed.append(int(f[1]))
        elif f[0] == "EDGE_SE2":
            i11, i12, i13, i22, i23, i33 = map(float, f[6:12])
            info = ((i11, i12, i13), (i12, i22, i23), (i13, i23, i33))
            edges.append((int(f[1]), int(f[2]), tuple(map(float, f[3:6])), info, robust))
        else:
            raise AssertionError(f"unexpected line {line!r}")
    return vertices, edges, fixed


def test_run_writes_its_final_pose_graph_as_g2o(mapwright, tmp_path):
    out = tmp_path / "run"
    mapwright("run", SAMPLE, "--out", out, "--quiet")
    summary = json.loads((out / "summary.json").read_text())
    vertices, edges, fixed = read_g2o(out / "graph.g2o")

    assert len(vertices) == summary["submaps"] + summary["nodes"]
    assert sorted(vertices) == list(range(len(vertices)))
    assert fixed == [0]
    assert sum(robust for *_, robust in edges) == summary["loop_closures"] > 0
    assert all(a in vertices and b in vertices for a, b, *_ in edges)

    # Vertices S … S+N−1 are the nodes, in trajectory.tum's order.
    tum = [list(map(float, l.split())) for l in (out / "trajectory.tum").read_text().splitlines()]
    nodes = [vertices[summary["submaps"] + i] for i in range(summary["nodes"])]
    assert len(tum) == len(nodes)
    for (_, x, y, _, _, _, qz, qw), (vx, vy, vt) in zip(tum, nodes):
        # trajectory.tum prints 6 decimals.
        assert abs(x - vx) < 1e-6 and abs(y - vy) < 1e-6, (x, y, vx, vy)
        assert abs(wrap(2 * math.atan2(qz, qw) - vt)) < 1e-5

    chi2 = sum(edge_chi2(vertices[a], vertices[b], z, info) for a, b, z, info, _ in edges)
    assert summary["final_chi2"] > 0
    assert abs(chi2 - summary["final_chi2"]) <= 1e-9 * summary["final_chi2"], (chi2, summary["final_chi2"])
