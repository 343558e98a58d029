#!/usr/bin/env bash
# Sets everything up and runs the main job: builds the release binary and
# maps the bundled sample log (300 s of the ACES benchmark), writing the map
# and trajectory to out/sample. (The server and web app are not built yet;
# when they are, this starts `mapwright serve` on the sample.)
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --locked -p mapwright
sample=assets/sample/aces-first-300s.clf.gz
out=${MAPWRIGHT_OUT:-out/sample}
./target/release/mapwright info "$sample"
./target/release/mapwright run "$sample" --out "$out"
./target/release/mapwright eval "$out/trajectory.tum" --relations ../shared/data/aces/aces.relations 2>/dev/null || true
echo "map: $out/map.png (ROS map_server: $out/map.yaml)"
