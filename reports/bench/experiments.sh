#!/bin/bash
# Times the experiment bench scenes (scenes/bench-{tensile,shear,compression}.toml) and the
# resting bench on the same cake, at each cake size and thread count, and writes one row per
# run to reports/bench/experiments.csv: grains, timed steps, grain-steps/s of the timed
# steps (phase clock), the share of every step phase, rebuilds and contacts made and broken
# per step. A quiet machine matters: stop other work first (the numbers are wall time).
# Usage: bash reports/bench/experiments.sh [BINARY]   (default target/release/dustcal)
#   SIZES="small medium large" THREADS="1 2" to choose (default: small medium, 1 2).
set -euo pipefail
cd "$(dirname "$0")/../.."
BIN=${1:-target/release/dustcal}
SIZES=${SIZES:-small medium}
THREADS=${THREADS:-1 2}
OUT=${OUT:-reports/bench/experiments.csv}
TMP=$(mktemp -d)
trap 'rm -rf "$TMP"' EXIT

# Cake-size overrides per scene (the keys each scene's header lists).
size_args() { # scene size
  case "$1:$2" in
    compression:small) echo "" ;;
    compression:medium) echo "--set sample.particles=3000 --set sample.footprint_x_um=27.0 --set sample.footprint_z_um=27.0" ;;
    compression:large) echo "--set sample.particles=20000 --set sample.footprint_x_um=70.0 --set sample.footprint_z_um=70.0" ;;
    *:small) echo "" ;;
    *:medium) echo "--set sample.slice_um=[20.0,20.0,20.0] --set sample.particles=24000" ;;
    *:large) echo "--set sample.slice_um=[41.0,41.0,41.0] --set sample.particles=200000" ;;
  esac
}
# The resting bench on the cake of a scene: the same sample, no walls, no glue.
REST="--set experiment={kind=\"bench\",steps=20000,warmup_steps=50} --set effects.glue.kappa_max=1.0"

PHASES="predictor neighbor_rebuild pair_kernel wall_kernel gather_corrector team_step step_rest experiment"
{
  printf "run,scene,size,threads,grains,timed_steps,grain_steps_per_second"
  for p in $PHASES; do printf ",%s_share" "$p"; done
  printf ",rebuilds_per_step,contacts_made_per_step,contacts_broken_per_step,revision\n"
} > "$TMP/rows.csv"
REV=$(git rev-parse --short=10 HEAD)
for size in $SIZES; do
  for th in $THREADS; do
    for sc in tensile shear compression rest; do
      file=scenes/bench-$sc.toml; extra=""
      if [ "$sc" = rest ]; then file=scenes/bench-tensile.toml; extra=$REST; fi
      base=$sc; [ "$sc" = rest ] && base=tensile
      d="$TMP/$sc-$size-$th"
      # shellcheck disable=SC2046
      "$BIN" run "$file" --out "$d" --threads "$th" --quiet $(size_args "$base" "$size") $extra > "$d.log" 2>&1
      python3 - "$d/summary.json" "$sc" "$size" "$th" "$REV" "$PHASES" >> "$TMP/rows.csv" <<'PY'
import json, sys
s = json.load(open(sys.argv[1]))
sc, size, th, rev, phases = sys.argv[2:7]
run = "resting bench (same cake)" if sc == "rest" else "experiment"
scene = "bench-tensile" if sc == "rest" else "bench-" + sc
# The resting bench's own timer counts the step alone; the phase clock adds its per-step
# instrumentation as "experiment" time, so the step-only rate is the comparable one there.
gs = s["grain_steps_per_second"] if sc == "rest" else s["phase_grain_steps_per_second"]
row = [run, scene, size, th, s["particles"], s["phase_timed_steps"], "%.4g" % gs]
row += ["%.4f" % s["phase_%s_share" % p] for p in phases.split()]
row += ["%.5f" % s[k] for k in ("rebuilds_per_step", "contacts_made_per_step", "contacts_broken_per_step")]
row.append(rev)
print(",".join(str(x) for x in row))
PY
      echo "$(date -u +%FT%TZ) $sc $size $th threads: $(tail -n 1 "$TMP/rows.csv" | cut -d, -f5,7)" >&2
    done
  done
done
mv "$TMP/rows.csv" "$OUT"
echo "wrote $OUT" >&2
