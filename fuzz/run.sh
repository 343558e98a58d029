#!/usr/bin/env bash
# Runs each log-reader fuzz target for a bounded time and prints its
# executions and findings. Usage: fuzz/run.sh [SECONDS_PER_TARGET]  (default 60)
#
# cargo fuzz needs nightly flags; RUSTC_BOOTSTRAP lets the stable toolchain
# on these machines accept them. Seeds come from the real logs in
# ../shared/data (copied into fuzz/corpus, which git ignores).
set -euo pipefail
cd "$(dirname "$0")"
secs=${1:-60}
command -v cargo-fuzz >/dev/null || cargo install cargo-fuzz --locked
export RUSTC_BOOTSTRAP=1
data=../../shared/data
mkdir -p corpus/mcap corpus/ros1_bag corpus/carmen corpus/ingest
for f in $data/ros2-mcap-ccny-demo/demo.mcap; do head -c 65536 "$f" > corpus/mcap/demo.head; done
for f in $data/ros1-ccny-laser-scan-matcher-demo/demo.bag $data/ros1-robot-localization-husky/test1.bag; do
  head -c 65536 "$f" > "corpus/ros1_bag/$(basename "$(dirname "$f")").head"; done
# (zcat dies of SIGPIPE when head has enough: not an error here.)
(zcat $data/aces/aces.clf.gz || true) | head -c 32768 > corpus/carmen/aces.head
(zcat $data/mit-csail/mit-csail.clf.gz || true) | head -c 32768 > corpus/carmen/csail.head
# ingest starts from nothing: its CDR decoding is the MCAP seeds' (the same
# decoder), what it adds is the framing, which the fuzzer finds by itself.
for target in mcap ros1_bag carmen ingest; do
  log=$(mktemp)
  status=ok
  cargo fuzz run "$target" "corpus/$target" -- -max_total_time="$secs" -rss_limit_mb=2048 -max_len=262144 -print_final_stats=1 \
    >"$log" 2>&1 || status="FOUND A CRASH (see fuzz/artifacts/$target)"
  execs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$' || echo "?")
  cov=$(grep -o 'cov: [0-9]*' "$log" | tail -1 || true)
  echo "$target: ${execs} executions in ${secs}s, ${cov:-cov: ?}, result: $status"
  [ "$status" = ok ] || tail -40 "$log"
  rm -f "$log"
done
