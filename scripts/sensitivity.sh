#!/usr/bin/env bash
# How much a benchmark figure owes to one parameter value: runs `mapwright
# bench` on one dataset once per value of one config key and prints each
# variant's figures per value, with their mean and median.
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
cargo build --release --locked -p mapwright >/dev/null
out=out/sensitivity/$dataset-$key
mkdir -p "$out"
for value in "$@"; do
  printf '[%s]\n%s = %s\n' "$section" "$key" "$value" > "$out/$value.toml"
  echo "$key = $value …" >&2
  ./target/release/mapwright bench --only "$dataset" --config "$out/$value.toml" \
    --out "$out/$value" --json > "$out/$value.json"
done
python3 - "$out" "$key" "$@" <<'EOF'
import json, statistics, sys
out, key, values = sys.argv[1], sys.argv[2], sys.argv[3:]
figures = {
    "ATE (m)": lambda r: (r.get("reference") or {}).get("ate_rmse_m"),
    "trans abs (m)": lambda r: (r.get("relations") or {}).get("trans_abs_mean_m"),
    "rot abs (°)": lambda r: (r.get("relations") or {}).get("rot_abs_mean_deg"),
    "map entropy (nats, lower is crisper)": lambda r: (r.get("map_entropy") or {}).get("mean_entropy"),
}
runs = {v: json.load(open(f"{out}/{v}.json"))[0]["rows"] for v in values}
variants = [r["variant"] for r in runs[values[0]]]
for name, get in figures.items():
    table = {v: [get(r) for r in runs[v]] for v in values}
    if all(x is None for col in table.values() for x in col):
        continue
    print(f"\n{name} by {key}")
    print("| variant | " + " | ".join(values) + " | mean | median |")
    print("|---|" + "---|" * (len(values) + 2))
    for i, variant in enumerate(variants):
        xs = [table[v][i] for v in values]
        cells = [f"{x:.4f}" for x in xs]
        print(f"| {variant} | " + " | ".join(cells)
              + f" | {statistics.mean(xs):.4f} | {statistics.median(xs):.4f} |")
EOF
