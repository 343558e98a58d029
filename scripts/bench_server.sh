#!/usr/bin/env bash
# Server overhead benchmark: upload-to-finished through `mapwright serve`
# against `mapwright run` on the same log (release build), and the live
# stream's time at 1000× (as fast as pacing allows). Prints the figures.
# Usage: scripts/bench_server.sh [LOG]   (default: ../shared/data/aces/aces.clf.gz)
set -euo pipefail
cd "$(dirname "$0")/.."
log=${1:-../shared/data/aces/aces.clf.gz}
cargo build --release --locked -p mapwright >/dev/null
bin=$PWD/target/release/mapwright
tmp=$(mktemp -d)
trap 'kill $server 2>/dev/null || true; rm -rf "$tmp"' EXIT

start=$(date +%s.%N)
"$bin" run "$log" --out "$tmp/cli" --quiet >/dev/null
cli=$(echo "$(date +%s.%N) - $start" | bc)

"$bin" serve --addr 127.0.0.1:0 --data "$tmp/data" > "$tmp/serve.out" 2>&1 &
server=$!
until grep -q "serving on" "$tmp/serve.out"; do sleep 0.1; done
url=$(sed -n 's/.*serving on \(http:[^ ]*\)\//\1/p' "$tmp/serve.out")

wait_finished() {
  until curl -s "$url/api/sessions/$1" | grep -q '"state":"\(finished\|failed\)"'; do sleep 0.2; done
}
id=$(curl -s -X POST "$url/api/sessions" -H 'content-type: application/json' -d '{"name":"bench"}' | sed 's/.*"id":"\([0-9a-f]*\)".*/\1/')
start=$(date +%s.%N)
curl -s -T "$log" "$url/api/sessions/$id/log" >/dev/null
wait_finished "$id"
served=$(echo "$(date +%s.%N) - $start" | bc)

start=$(date +%s.%N)
out=$("$bin" stream "$log" --to "$url" --rate 1000)
sid=$(echo "$out" | sed -n 's/.*into session \([0-9a-f]*\).*/\1/p')
wait_finished "$sid"
streamed=$(echo "$(date +%s.%N) - $start" | bc)

printf 'log: %s\n' "$log"
printf 'mapwright run:                %8.1f s\n' "$cli"
printf 'serve, upload to finished:    %8.1f s  (overhead %+.1f%%)\n' "$served" "$(echo "100 * ($served - $cli) / $cli" | bc -l)"
printf 'serve, stream at 1000x:       %8.1f s\n' "$streamed"
curl -s "$url/api/sessions/$id" | python3 -c 'import sys, json; s = json.load(sys.stdin)["summary"]; print("upload session: %d nodes, %d loop closures, %.1f x real time" % (s["nodes"], s["loop_closures"], s["realtime_factor"]))'
