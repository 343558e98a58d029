#!/usr/bin/env bash
# Sets everything up and runs the main job: builds the release binary and
# the web app (WASM), maps the bundled sample log (300 s of the ACES
# benchmark) once from the command line, then starts `mapwright serve` with
# the sample as its first session and prints the URL of the web app.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --locked -p mapwright
bash scripts/build_web.sh
bin=./target/release/mapwright
sample=assets/sample/aces-first-300s.clf.gz
out=${MAPWRIGHT_OUT:-out/sample}
"$bin" run "$sample" --out "$out"
"$bin" eval "$out/scans.tum" --relations ../shared/data/aces/aces.relations 2>/dev/null || true
echo "map: $out/map.png (ROS map_server: $out/map.yaml)"
exec "$bin" serve --addr "${MAPWRIGHT_ADDR:-127.0.0.1:8080}" --data "${MAPWRIGHT_DATA:-mapwright-data}" --sample "$sample" --web web/dist
