#!/usr/bin/env bash
# Runs every test of the project: formatting and lints, the Rust unit and
# integration tests, and the Python cross-checks against independent
# implementations, then builds the web bundle and drives it end to end in
# headless Chromium. Installs what it needs (a Python venv with pinned
# packages, the WASM target and wasm-bindgen CLI, Debian's chromium, npm's
# playwright-core) and skips what is already there. Needs ../shared/data beside the
# repository.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$PWD

step() { printf '\n== %s (%ss)\n' "$1" "$SECONDS"; }

# Lean builds for tests: no incremental state, little debug info.
export CARGO_INCREMENTAL=0
export CARGO_TERM_COLOR=${CARGO_TERM_COLOR:-never}

step "python venv"
if ! .venv/bin/python -c "import mcap, mcap_ros2, rosbags, pytest, websockets" 2>/dev/null; then
  python3 -m venv .venv
  .venv/bin/pip install --quiet --disable-pip-version-check -r tests/python/requirements.txt
fi

step "cargo fmt --check"
cargo fmt --all --check

step "cargo clippy"
cargo clippy --workspace --all-targets --locked -- -D warnings

step "cargo doc"
# Broken intra-doc links and stray HTML in doc comments fail the build.
RUSTDOCFLAGS="-D warnings" cargo doc --workspace --no-deps --locked

step "cargo test"
cargo test --workspace --locked

step "python cross-checks"
cargo build --locked -p mapwright
MAPWRIGHT_BIN="$root/target/debug/mapwright" .venv/bin/python -m pytest -q tests/python

step "web bundle"
bash scripts/build_web.sh

step "browser end-to-end (headless Chromium)"
if ! command -v chromium >/dev/null; then
  apt-get install -y chromium >/dev/null || { apt-get update >/dev/null && apt-get install -y chromium >/dev/null; }
fi
if [ ! -d tests/browser/node_modules/playwright-core ]; then
  (cd tests/browser && npm ci --no-audit --no-fund)
fi
MAPWRIGHT_BIN="$root/target/debug/mapwright" node tests/browser/e2e.mjs

step "done"
