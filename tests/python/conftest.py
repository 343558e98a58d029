"""Shared fixtures: where the binary and the shared data live."""

import json
import os
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
DATA = REPO.parent / "shared" / "data"


@pytest.fixture(scope="session")
def mapwright():
    """Runs the mapwright binary (built by scripts/test.sh) and returns stdout."""
    binary = os.environ.get("MAPWRIGHT_BIN", str(REPO / "target" / "debug" / "mapwright"))
    if not Path(binary).exists():
        pytest.fail(f"{binary} not built; run scripts/test.sh or set MAPWRIGHT_BIN")

    def run(*args, check=True):
        proc = subprocess.run([binary, *map(str, args)], capture_output=True, text=True)
        if check and proc.returncode != 0:
            raise AssertionError(f"mapwright {' '.join(map(str, args))} failed:\n{proc.stderr}")
        return proc

    return run


@pytest.fixture(scope="session")
def info(mapwright):
    """`mapwright info --json` as a dict, with streams keyed by topic."""

    def get(path):
        out = json.loads(mapwright("info", path, "--json").stdout)
        out["by_topic"] = {s["topic"]: s for s in out["streams"]}
        return out

    return get


@pytest.fixture
def data():
    return DATA
