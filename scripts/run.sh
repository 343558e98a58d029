#!/usr/bin/env bash
# Sets everything up and runs the main job on the bundled sample log.
# (Until the server lands, the main job is reading the sample log and
# converting it to a ROS 2 MCAP; see README.)
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --locked -p mapwright
sample=assets/sample/aces-first-300s.clf.gz
out=${MAPWRIGHT_OUT:-out/sample}
mkdir -p "$out"
./target/release/mapwright info "$sample"
./target/release/mapwright convert "$sample" "$out/sample.mcap"
echo "open $out/sample.mcap in Foxglove or any ROS 2 tool"
