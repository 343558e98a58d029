"""The FLASER lines of a CARMEN log (plain or gzipped), for the analysis tools.

`FLASER n r1..rn x y theta odom_x odom_y odom_theta ipc_timestamp host
logger_timestamp`: each line's ranges, odometry pose and ipc_timestamp as
printed (the stamp that `mapwright` writes into its TUM files).
"""

import gzip
from pathlib import Path

import numpy as np


def flaser(log):
    """Yields (ipc_timestamp as printed, ranges, odometry (x, y, theta)) per FLASER line."""
    opener = gzip.open if Path(log).suffix == ".gz" else open
    for line in opener(log, "rt"):
        f = line.split()
        if f and f[0] == "FLASER":
            n = int(f[1])
            yield f[8 + n], np.array(f[2:2 + n], float), [float(v) for v in f[5 + n:8 + n]]
