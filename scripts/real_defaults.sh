#!/usr/bin/env bash
# The real-data table of EXPERIMENTS.md section 8: every committed Kok &
# Solin (2024) walk (tests/data/kok2024/{eight,square,library}) located
# against its own kernel map with **no flag but the window length** (the
# lattice step follows the map), with the default confidence rejection and
# with --min-confidence 0, at 12 m (the default) and 6 m windows.
#
#   scripts/real_defaults.sh OUT [MAGHT_BINARY]    # prints a markdown table
set -euo pipefail
out=$(realpath -m "$1")
M=$(realpath "${2:-target/release/maght}")
data=$(realpath "$(dirname "$0")/../tests/data/kok2024")
mkdir -p "$out"
echo "| walk | length (m) | --min-confidence | windows | inside map | found | correct | recall | precision | median translation (m) | median yaw (°) |"
echo "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"
for walk in eight square library; do
  d=$data/$walk
  for length in 12 6; do
    for conf in default 0; do
      name=$walk-$length-$conf
      extra=(--length "$length")
      [ "$conf" = default ] || extra+=(--min-confidence "$conf")
      "$M" locate --map "$d/map.csv" --odometry "$d/odo.tum" --mag "$d/mag.csv" \
        "${extra[@]}" --out "$out/$name.csv" -q 2> >(grep -v XDG_RUNTIME >&2)
      "$M" eval --results "$out/$name.csv" --ground-truth "$d/gt.tum" --odometry "$d/odo.tum" \
        --map "$d/map.csv" --json "$out/$name.json" -q
      python3 - "$out/$name.json" "$walk" "$length" "$conf" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
walk, length, conf = sys.argv[2:]
f = lambda v: "–" if v is None or v != v else f"{v:.3f}"
t, y = r["translation"]["median"], r["yaw_deg"]["median"]
print(f"| {walk} | {length} | {conf} | {r['windows']} | {r['inside']} | {r['found']} | "
      f"{r['correct']} | {f(r['recall'])} | {f(r['precision'])} | "
      f"{f(t) if r['correct'] else '–'} | {f(y) if r['correct'] else '–'} |")
PY
    done
  done
done
