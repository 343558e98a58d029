"""Independent reference for Mapwright's pose-graph optimiser.

Solves the g2o 2D benchmark graphs in ../shared/data/posegraph-g2o with a
Levenberg-Marquardt written here in NumPy, on SciPy's sparse LU
(scipy.sparse.linalg.spsolve), with analytic Jacobians of g2o's EDGE_SE2
error e = t2v(Z^-1 (Xa^-1 Xb)) and the first vertex fixed; writes the
optimised chi^2 per graph to tests/fixtures/posegraph_reference.json.
(SciPy's least_squares 'trf' was tried first and had not converged after
5000 evaluations on M3500.) graph_trajectory.py uses its loader, which
reads TORO graphs too, and its optimiser.

    .venv/bin/python tests/python/tools/posegraph_reference.py [NAME ...]
"""

import json
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[3]
DATA = REPO.parent / "shared" / "data" / "posegraph-g2o"


def load(path):
    """A 2D pose graph, g2o (VERTEX_SE2 / EDGE_SE2 with the information's
    upper triangle) or TORO (VERTEX2 / EDGE2 with Ixx Ixy Iyy Itt Ixt Iyt):
    poses, edge ends a and b, measurements z, information matrices."""
    ids, poses, a, b, z, info = {}, [], [], [], [], []
    for line in open(path):
        f = line.split()
        if not f:
            continue
        if f[0] in ("VERTEX_SE2", "VERTEX2"):
            ids[int(f[1])] = len(poses)
            poses.append([float(v) for v in f[2:5]])
        elif f[0] in ("EDGE_SE2", "EDGE2"):
            a.append(ids[int(f[1])])
            b.append(ids[int(f[2])])
            z.append([float(v) for v in f[3:6]])
            if f[0] == "EDGE_SE2":
                xx, xy, xt, yy, yt, tt = (float(v) for v in f[6:12])
            else:
                xx, xy, yy, tt, xt, yt = (float(v) for v in f[6:12])
            info.append([[xx, xy, xt], [xy, yy, yt], [xt, yt, tt]])
    return np.array(poses), np.array(a), np.array(b), np.array(z), np.array(info)


def wrap(x):
    return (x + np.pi) % (2 * np.pi) - np.pi


def errors(p, a, b, z):
    """Per-edge error (k x 3) and Jacobians wrt a and b (k x 3 x 3)."""
    ca, sa = np.cos(p[a, 2]), np.sin(p[a, 2])
    cz, sz = np.cos(z[:, 2]), np.sin(z[:, 2])
    dx, dy = p[b, 0] - p[a, 0], p[b, 1] - p[a, 1]
    lx, ly = ca * dx + sa * dy - z[:, 0], -sa * dx + ca * dy - z[:, 1]
    e = np.stack([cz * lx + sz * ly, -sz * lx + cz * ly, wrap(p[b, 2] - p[a, 2] - z[:, 2])], axis=1)
    k = len(a)
    la = np.zeros((k, 3, 3))
    la[:, 0] = np.stack([-ca, -sa, -sa * dx + ca * dy], axis=1)
    la[:, 1] = np.stack([sa, -ca, -ca * dx - sa * dy], axis=1)
    la[:, 2, 2] = -1.0
    lb = np.zeros((k, 3, 3))
    lb[:, 0] = np.stack([ca, sa, np.zeros(k)], axis=1)
    lb[:, 1] = np.stack([-sa, ca, np.zeros(k)], axis=1)
    lb[:, 2, 2] = 1.0
    rz = np.zeros((k, 3, 3))
    rz[:, 0, 0], rz[:, 0, 1], rz[:, 1, 0], rz[:, 1, 1], rz[:, 2, 2] = cz, sz, -sz, cz, 1.0
    return e, rz @ la, rz @ lb


def chi2(p, a, b, z, info):
    e, _, _ = errors(p, a, b, z)
    return float(np.einsum("ki,kij,kj->", e, info, e))


def optimise(p, a, b, z, info, max_iterations=500):
    """Levenberg-Marquardt from the poses p, vertex 0 fixed: (poses, chi2, iterations)."""
    # Imported here so that the loaders and error terms need numpy alone.
    import scipy.sparse as sp
    from scipy.sparse.linalg import spsolve

    n = len(p)
    cost, lam = chi2(p, a, b, z, info), 1e-4
    for it in range(max_iterations):
        e, ja, jb = errors(p, a, b, z)
        rows, cols, vals = [], [], []
        g = np.zeros(3 * n)
        for (vi, ji) in ((a, ja), (b, jb)):
            gi = np.einsum("kji,kjl,kl->ki", ji, info, e)
            np.add.at(g, (3 * vi[:, None] + np.arange(3)).ravel(), gi.ravel())
            for (vj, jj) in ((a, ja), (b, jb)):
                blk = np.einsum("kji,kjl,klm->kim", ji, info, jj)
                r = (3 * vi[:, None, None] + np.arange(3)[None, :, None]).repeat(3, axis=2)
                c = (3 * vj[:, None, None] + np.arange(3)[None, None, :]).repeat(3, axis=1)
                rows.append(r.ravel()); cols.append(c.ravel()); vals.append(blk.ravel())
        h = sp.csc_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(3 * n, 3 * n))
        h, g = h[3:, 3:], g[3:]  # vertex 0 fixed
        while True:
            d = h.diagonal()
            step = spsolve(h + sp.diags(lam * np.maximum(np.abs(d), 1e-6)), -g)
            cand = p.copy()
            cand[1:] += step.reshape(n - 1, 3)
            cand[:, 2] = wrap(cand[:, 2])
            new = chi2(cand, a, b, z, info)
            if np.isfinite(new) and new < cost:
                done = (cost - new) / cost < 1e-14
                p, cost, lam = cand, new, max(lam / 3, 1e-12)
                break
            lam *= 4
            if lam > 1e12:
                done = True
                break
        if done:
            break
    return p, cost, it + 1


def solve(name, max_iterations=500):
    p, a, b, z, info = load(DATA / f"input_{name}_g2o.g2o")
    start = chi2(p, a, b, z, info)
    _, cost, iterations = optimise(p, a, b, z, info, max_iterations)
    print(f"{name}: {len(p)} poses, {len(a)} edges, chi2 {start:.6f} -> {cost:.9f} in {iterations} iterations")
    return {"vertices": len(p), "edges": len(a), "initial_chi2": start, "chi2": cost, "iterations": iterations}


if __name__ == "__main__":
    names = sys.argv[1:] or ["M3500"]
    dest = REPO / "tests" / "fixtures" / "posegraph_reference.json"
    out = json.loads(dest.read_text()) if dest.exists() else {}
    out.update({name: solve(name) for name in names})
    dest.write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {dest}")
