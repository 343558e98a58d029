"""`mapwright compare --sweep`: every value's runs get their config, and the
mean and sample std it reports per variant are those of the per-value runs,
computed here from their own files."""

import json
import statistics
import tomllib

from test_consistency import POSES, room_log, tum

KEY = "local.range_filter.max_range"
VALUES = {"3.0": 3.0, "5": 5.0, "10.0": 10.0}
FIGURES = {
    "points_matched": lambda r: r["run"]["points"]["matched"],
    "realtime_factor": lambda r: r["run"]["realtime_factor"],
    "ate_rmse_m": lambda r: (r["reference"] or {}).get("ate_rmse_m"),
    "map_entropy": lambda r: (r["map_entropy"] or {}).get("mean_entropy"),
}


def test_a_sweep_averages_its_runs(mapwright, tmp_path):
    log = room_log(tmp_path)
    reference = tmp_path / "true.tum"
    reference.write_text(tum(POSES))
    out = tmp_path / "out"
    sweep = f"{KEY}={','.join(VALUES)}"
    args = ["compare", log, "--reference", reference, "--only", "baseline,improved"]
    report = json.loads(mapwright(*args, "--sweep", sweep, "--out", out, "--json").stdout)
    assert report["sweep"] == {"key": KEY, "values": list(VALUES)}
    runs = []
    for value, expected in VALUES.items():
        here = out / f"{KEY}={value}"
        for variant in ("baseline", "improved"):
            config = tomllib.loads((here / variant / "config.toml").read_text())
            assert config["local"]["range_filter"]["max_range"] == expected, (value, variant)
        runs.append({r["variant"]: r for r in json.loads((here / "compare.json").read_text())})
    # The range reaches more of the room's walls: the sweep changed the runs.
    points = [run["baseline"]["run"]["points"]["matched"] for run in runs]
    assert points[0] < points[2], points
    checked = 0
    for spread in report["spreads"]:
        for field, get in FIGURES.items():
            xs = [get(run[spread["variant"]]) for run in runs]
            if None in xs:
                assert spread[field] is None, (field, xs)
                continue
            assert abs(spread[field]["mean"] - statistics.mean(xs)) < 1e-9, (field, spread, xs)
            assert abs(spread[field]["std"] - statistics.stdev(xs)) < 1e-9, (field, spread, xs)
            checked += 1
    assert checked >= 6, report["spreads"]
    assert json.loads((out / "sweep.json").read_text()) == report


def test_a_bad_sweep_value_runs_nothing(mapwright, tmp_path):
    log = room_log(tmp_path)
    out = tmp_path / "out"
    proc = mapwright("compare", log, "--sweep", f"{KEY}=3.0,-1", "--out", out, check=False)
    assert proc.returncode == 1 and KEY in proc.stderr and "max_range" in proc.stderr, proc.stderr
    assert not out.exists()
    proc = mapwright("compare", log, "--sweep", KEY, check=False)
    assert proc.returncode == 2 and "KEY=V1,V2" in proc.stderr, proc.stderr
