#!/usr/bin/env bash
# Live-view benchmark: one session streamed in real time (the sample at 5×)
# with N viewers (default 100) on loopback. Prints the fan-out delay
# percentiles and the server's CPU time over the run.
set -euo pipefail
cd "$(dirname "$0")/.."
n=${1:-100}
cargo build --release --locked -p mapwright --example viewers >/dev/null
bin=$PWD/target/release/mapwright
tmp=$(mktemp -d)
trap 'kill $server 2>/dev/null || true; rm -rf "$tmp"' EXIT
"$bin" serve --addr 127.0.0.1:0 --data "$tmp/data" > "$tmp/serve.out" 2>&1 &
server=$!
until grep -q "serving on" "$tmp/serve.out"; do sleep 0.1; done
url=$(sed -n 's/.*serving on http:\/\/\([^ ]*\)\//\1/p' "$tmp/serve.out")
cpu() { awk '{print $14 + $15}' "/proc/$server/stat"; }
id=$(curl -s -X POST "http://$url/api/sessions" -H 'content-type: application/json' -d '{"name":"viewers"}' | sed 's/.*"id":"\([0-9a-f]*\)".*/\1/')
before=$(cpu)
./target/release/examples/viewers "ws://$url/api/sessions/$id/live" "$n" &
viewers=$!
sleep 1
# Stream into the same session id's ingest: create it via the CLI would make a
# new session, so upload instead, paced by curl's rate limit (≈5× real time).
curl -s --limit-rate 5K -T assets/sample/aces-first-300s.clf.gz "http://$url/api/sessions/$id/log" >/dev/null
wait $viewers
after=$(cpu)
ticks=$(getconf CLK_TCK)
echo "server CPU over the run: $(echo "($after - $before) / $ticks" | bc -l | xargs printf '%.1f') s"
