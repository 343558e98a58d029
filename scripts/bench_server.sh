#!/usr/bin/env bash
# Server overhead benchmark: upload-to-finished through `mapwright serve`
# against `mapwright run` on the same log (release build), and the live
# stream's time at 1000× (as fast as pacing allows). Prints the figures.
# Usage: scripts/bench_server.sh [LOG] [RUNS]
#        (default: ../shared/data/aces/aces.clf.gz, 3 runs)
#
# One run of aces scatters by ±20 % on a 2-core machine, as much as the
# overhead measured, so the CLI and the server take turns RUNS times and
# the medians are compared; each run's engine time (summary.json's wall_s,
# the engine alone) is printed beside its wall-clock time.
set -euo pipefail
cd "$(dirname "$0")/.."
log=${1:-../shared/data/aces/aces.clf.gz}
runs=${2:-3}
cargo build --release --locked -p mapwright >/dev/null
bin=$PWD/target/release/mapwright
tmp=$(mktemp -d)
trap 'kill $server 2>/dev/null || true; rm -rf "$tmp"' EXIT

"$bin" serve --addr 127.0.0.1:0 --data "$tmp/data" > "$tmp/serve.out" 2>&1 &
server=$!
until grep -q "serving on" "$tmp/serve.out"; do sleep 0.1; done
url=$(sed -n 's/.*serving on \(http:[^ ]*\)\//\1/p' "$tmp/serve.out")

now() { date +%s.%N; }
since() { echo "$(now) - $1" | bc; }
wall_s() { python3 -c 'import sys, json; d = json.load(sys.stdin); print("%.1f" % d.get("summary", d)["wall_s"])'; }
wait_finished() {
  until curl -s "$url/api/sessions/$1" | grep -q '"state":"\(finished\|failed\)"'; do sleep 0.2; done
}
median() { sort -n | awk '{a[NR] = $1} END {print (NR % 2) ? a[(NR + 1) / 2] : (a[NR / 2] + a[NR / 2 + 1]) / 2}'; }

: > "$tmp/cli"; : > "$tmp/served"
printf 'log: %s, %d runs each, in turn\n' "$log" "$runs"
for i in $(seq "$runs"); do
  start=$(now)
  "$bin" run "$log" --out "$tmp/cli-run" --quiet >/dev/null
  cli=$(since "$start")
  echo "$cli" >> "$tmp/cli"
  id=$(curl -s -X POST "$url/api/sessions" -H 'content-type: application/json' -d '{"name":"bench"}' | sed 's/.*"id":"\([0-9a-f]*\)".*/\1/')
  start=$(now)
  curl -s -T "$log" "$url/api/sessions/$id/log" >/dev/null
  wait_finished "$id"
  served=$(since "$start")
  echo "$served" >> "$tmp/served"
  printf 'run %d: mapwright run %5.1f s (engine %s s), serve %5.1f s (engine %s s)\n' "$i" "$cli" \
    "$(wall_s < "$tmp/cli-run/summary.json")" "$served" "$(curl -s "$url/api/sessions/$id" | wall_s)"
done
cli=$(median < "$tmp/cli")
served=$(median < "$tmp/served")

start=$(now)
out=$("$bin" stream "$log" --to "$url" --rate 1000)
sid=$(echo "$out" | sed -n 's/.*into session \([0-9a-f]*\).*/\1/p')
wait_finished "$sid"
streamed=$(since "$start")

printf 'mapwright run, median:             %8.1f s\n' "$cli"
printf 'serve, upload to finished, median: %8.1f s  (overhead %+.1f%%)\n' "$served" "$(echo "100 * ($served - $cli) / $cli" | bc -l)"
printf 'serve, stream at 1000x:            %8.1f s\n' "$streamed"
curl -s "$url/api/sessions/$id" | python3 -c 'import sys, json; s = json.load(sys.stdin)["summary"]; print("last upload session: %d nodes, %d loop closures, %.1f x real time" % (s["nodes"], s["loop_closures"], s["realtime_factor"]))'
