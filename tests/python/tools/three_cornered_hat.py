"""Each of three trajectories' own error, from their pairwise differences.

With no ground truth, three estimates of one path whose errors are
independent still tell their errors apart (the "three-cornered hat" of
clock comparison): the pairwise ATEs satisfy d_ab² = a² + b², so
a² = (d_ab² + d_ac² − d_bc²) / 2, and so on. The ATEs here are RMSEs after
an SE(2) alignment (2D Kabsch on positions, as `mapwright eval` does), on
the stamps all three hold, so each pair is scored on the same poses.

Each argument is a TUM file, or `ref:F.tsv` for the reference poses of a
`mapwright eval … --errors F.tsv` (how a corrected CARMEN log, matched to
the raw log by scan content, becomes stamped poses). A fourth and further
trajectories are scored against the first three's estimates; through a
corner whose errors they share (two runs of one engine) that figure means
nothing, and may come out negative.

    python tests/python/tools/three_cornered_hat.py A.tum B.tum ref:C.tsv [D.tum ...]
"""

import sys

import numpy as np


def load(arg):
    """{stamp in µs: (x, y, theta)} of a TUM file, or of the reference
    poses in a `mapwright eval --errors` TSV given as `ref:F.tsv`."""
    tsv = arg.startswith("ref:")
    out = {}
    for line in open(arg[4:] if tsv else arg):
        f = line.split()
        if f and not f[0].startswith("#"):
            if tsv:
                pose = (float(f[5]), float(f[6]), float(f[7]))
            else:
                pose = (float(f[1]), float(f[2]), 2 * np.arctan2(float(f[6]), float(f[7])))
            out[round(float(f[0]) * 1e6)] = pose
    return out


def ate(p, q):
    """RMSE of p against q after the rigid 2D motion that fits p to q best."""
    mp, mq = p.mean(0), q.mean(0)
    u, _, vt = np.linalg.svd((q - mq).T @ (p - mp))
    d = np.diag([1.0, np.sign(np.linalg.det(u @ vt))])
    r = u @ d @ vt
    return float(np.sqrt((((p - mp) @ r.T - (q - mq)) ** 2).sum(1).mean()))


def own_variances(d_ab, d_ac, d_bc):
    """Each of three trajectories' own error variance from their pairwise ATEs."""
    ab, ac, bc = d_ab**2, d_ac**2, d_bc**2
    return (ab + ac - bc) / 2, (ab + bc - ac) / 2, (ac + bc - ab) / 2


def main(args):
    if len(args) < 3:
        sys.exit(__doc__)
    tracks = [load(a) for a in args]
    common = sorted(set.intersection(*(set(t) for t in tracks)))
    if len(common) < 3:
        sys.exit(f"only {len(common)} stamps in common")
    xy = [np.array([t[s][:2] for s in common]) for t in tracks]
    d = {(i, j): ate(xy[i], xy[j]) for i in range(len(xy)) for j in range(len(xy)) if i < j}
    print(f"{len(common)} stamps in common")
    for (i, j), v in d.items():
        print(f"  ATE {args[i]} vs {args[j]}: {v:.4f} m")
    own = own_variances(d[(0, 1)], d[(0, 2)], d[(1, 2)])
    show = lambda v: f"{np.sqrt(v):.4f} m" if v >= 0 else f"none (negative variance {v:.5f} m²)"
    for a, v in zip(args, own):
        print(f"own error of {a}: {show(v)}")
    for k in range(3, len(xy)):
        for i in range(3):
            print(f"own error of {args[k]}, by {args[i]}: {show(d[(i, k)] ** 2 - own[i])}")


if __name__ == "__main__":
    main(sys.argv[1:])
