#!/bin/bash
# One run on two threads against two runs side by side on one thread each, on the tensile
# experiment bench (scenes/bench-tensile.toml) at two cake sizes, alternated REPEAT times
# in one window. Writes reports/bench/side-by-side.csv: per window, the total grain-steps/s
# over the machine (one run: its own rate; two runs: the sum of both rates).
# Usage: bash reports/bench/side-by-side.sh [BINARY]   (REPEAT=2 by default)
set -euo pipefail
cd "$(dirname "$0")/../.."
BIN=${1:-target/release/dustcal}
REPEAT=${REPEAT:-2}
OUT=${OUT:-reports/bench/side-by-side.csv}
TMP=$(mktemp -d)
trap 'rm -rf "$TMP"' EXIT
rate() { python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['phase_grain_steps_per_second'])" "$1"; }
grains() { python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['particles'])" "$1"; }
echo "size,grains,repeat,layout,total_grain_steps_per_second,revision" > "$TMP/rows.csv"
REV=$(git rev-parse --short=10 HEAD)
for size in small medium; do
  args=""
  [ "$size" = medium ] && args="--set sample.slice_um=[20.0,20.0,20.0] --set sample.particles=24000"
  for k in $(seq 1 "$REPEAT"); do
    # shellcheck disable=SC2086
    "$BIN" run scenes/bench-tensile.toml --out "$TMP/one1" --threads 1 --quiet $args > /dev/null 2>&1
    # shellcheck disable=SC2086
    "$BIN" run scenes/bench-tensile.toml --out "$TMP/one2" --threads 2 --quiet $args > /dev/null 2>&1
    # shellcheck disable=SC2086
    { "$BIN" run scenes/bench-tensile.toml --out "$TMP/a" --threads 1 --quiet $args > /dev/null 2>&1 &
      "$BIN" run scenes/bench-tensile.toml --out "$TMP/b" --threads 1 --quiet $args > /dev/null 2>&1 &
      wait; }
    n=$(grains "$TMP/one1/summary.json")
    pair=$(python3 -c "print($(rate "$TMP/a/summary.json") + $(rate "$TMP/b/summary.json"))")
    {
      echo "$size,$n,$k,one run on 1 thread,$(rate "$TMP/one1/summary.json"),$REV"
      echo "$size,$n,$k,one run on 2 threads,$(rate "$TMP/one2/summary.json"),$REV"
      echo "$size,$n,$k,two runs on 1 thread each,$pair,$REV"
    } >> "$TMP/rows.csv"
    tail -n 3 "$TMP/rows.csv" >&2
  done
done
mv "$TMP/rows.csv" "$OUT"
echo "wrote $OUT" >&2
