#!/usr/bin/env bash
# Runs every test of the project: formatting and lints, the Rust unit and
# integration tests, and the Python cross-checks against independent
# implementations. Installs what it needs (a Python venv with pinned
# packages) and skips what is already there. Needs ../shared/data beside the
# repository.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$PWD

step() { printf '\n== %s (%ss)\n' "$1" "$SECONDS"; }

# Lean builds for tests: no incremental state, little debug info.
export CARGO_INCREMENTAL=0
export CARGO_TERM_COLOR=${CARGO_TERM_COLOR:-never}

step "python venv"
if ! .venv/bin/python -c "import mcap, mcap_ros2, rosbags, pytest" 2>/dev/null; then
  python3 -m venv .venv
  .venv/bin/pip install --quiet --disable-pip-version-check -r tests/python/requirements.txt
fi

step "cargo fmt --check"
cargo fmt --all --check

step "cargo clippy"
cargo clippy --workspace --all-targets --locked -- -D warnings

step "cargo test"
cargo test --workspace --locked

step "python cross-checks"
cargo build --locked -p mapwright
MAPWRIGHT_BIN="$root/target/debug/mapwright" .venv/bin/python -m pytest -q tests/python

step "done"
