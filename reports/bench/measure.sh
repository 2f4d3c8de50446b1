#!/usr/bin/env bash
# Time per grain-step of the bench cake at 20 000 and 1 000 000 grains, on one thread,
# the two scenes alternated ROUNDS times (default 3) so that both see the same machine
# state; writes reports/bench/bench.csv (one row per run) and keeps each run's
# summary.json and scene.toml under reports/bench/runs/.
# Usage: bash reports/bench/measure.sh [ROUNDS]     (≈ 3.5 min per round here)
set -euo pipefail
cd "$(dirname "$0")/../.."
rounds=${1:-3}
cargo build --release --quiet
bin=target/release/dustcal
out=reports/bench
rm -rf "$out/runs"
for r in $(seq 1 "$rounds"); do
  for scene in bench-step bench-step-1m; do
    dir="$out/runs/$scene/round-$r"
    "$bin" run "scenes/$scene.toml" --threads 1 --out "$dir" > /dev/null
    rm -f "$dir"/sample.dcs "$dir"/sample.xyz "$dir"/checkpoint.dcc
    echo "$scene round $r done"
  done
done
python3 - "$out" <<'PY'
import csv, json, pathlib, sys
out = pathlib.Path(sys.argv[1])
keys = ["particles", "contacts", "threads", "timed_steps", "grain_steps_per_second",
        "ns_per_grain_step", "cpu_ns_per_grain_step", "peak_rss_bytes", "bytes_per_grain",
        "peak_rss_steps_bytes", "contacts_made", "contacts_broken", "max_speed_m_s",
        "state_finite", "setup_seconds", "wall_seconds"]
rows = []
for f in sorted(out.glob("runs/*/round-*/summary.json")):
    s = json.loads(f.read_text())
    rows.append({"scene": f.parts[-3], "round": int(f.parts[-2].split("-")[1]),
                 **{k: s.get(k) for k in keys}})
with open(out / "bench.csv", "w", newline="") as fh:
    w = csv.DictWriter(fh, fieldnames=["scene", "round"] + keys)
    w.writeheader()
    w.writerows(rows)
by = lambda name: sorted(r["ns_per_grain_step"] for r in rows if r["scene"] == name)
a, b = by("bench-step"), by("bench-step-1m")
print(f"ns per grain-step, 1 thread: 20k {a}, 1M {b}; "
      f"1M/20k of the medians {b[len(b)//2] / a[len(a)//2]:.3f}")
PY
