#!/usr/bin/env bash
# Instructions per time step of builds of dustcal, counted by valgrind's callgrind (exact
# and independent of machine load, unlike wall time): the 2,000-grain resting BAM cake of
# scenes/bench-step.toml, one thread, run for 1000 and for 2000 timed steps; the difference
# over 1000 steps is the cost of 1000 steps without the set-up.
#   bash reports/bench/instructions.sh LABEL=BINARY [LABEL=BINARY ...] >> reports/bench/instructions.csv
# (a header line is printed first; drop it when appending). Takes ≈ 2 min per build.
set -euo pipefail
cd "$(dirname "$0")/../.."
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
for steps in 1000 2000; do
  sed "s/particles = 20000/particles = 2000/; s/^steps = .*/steps = $steps/; s/name = \"bench-step\"/name = \"bench-2k\"/" \
    scenes/bench-step.toml > "$work/b$steps.toml"
done
echo "build,binary_fingerprint,grains,threads,instructions_1000_steps,instructions_2000_steps,instructions_per_step"
for spec in "$@"; do
  label=${spec%%=*}; bin=${spec#*=}
  fp=$("$bin" --version | sed -n 's/.*fingerprint \([0-9a-f]*\).*/\1/p')
  counts=()
  for steps in 1000 2000; do
    valgrind --tool=callgrind --callgrind-out-file="$work/cg.out" "$bin" run "$work/b$steps.toml" \
      --out "$work/out" --threads 1 --quiet > /dev/null 2> "$work/cg.log"
    counts+=("$(sed -n 's/.*I *refs: *\([0-9,]*\).*/\1/p' "$work/cg.log" | tr -d ,)")
    rm -rf "$work/out"
  done
  echo "$label,$fp,2000,1,${counts[0]},${counts[1]},$(( (counts[1] - counts[0]) / 1000 ))"
done
