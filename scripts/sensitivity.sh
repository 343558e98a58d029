#!/usr/bin/env bash
# How much a benchmark figure owes to one parameter value: `mapwright bench
# --sweep` on one dataset, each variant's figures as mean ± std over the
# values of one config key (every run's figures in OUT/sweep.json).
#
#   scripts/sensitivity.sh DATASET SECTION KEY VALUE...
#   scripts/sensitivity.sh mit-csail local.least_squares translation_weight 2.8 2.9 3.0 3.1 3.2
#
# Release build; each value costs one `bench --only DATASET` (mit-csail:
# about 1 min for its four variants, aces 2 min, intel 18 min at c7eef73).
set -euo pipefail
cd "$(dirname "$0")/.."
if [ $# -lt 4 ]; then
  sed -n '2,10s/^# \{0,1\}//p' "$0"
  exit 2
fi
dataset=$1 section=$2 key=$3
shift 3
values=$(IFS=,; echo "$*")
cargo build --release --locked -p mapwright >/dev/null
exec ./target/release/mapwright bench --only "$dataset" --sweep "$section.$key=$values" \
  --out "out/sensitivity/$dataset-$key"
