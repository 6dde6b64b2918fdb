#!/usr/bin/env bash
# The real-data baseline of docs/results/real/baseline.md: every committed
# Kok & Solin (2024) walk (tests/data/kok2024/{eight,square,library}) located
# against its own kernel map with the current defaults, apart from --lambda
# matching the map, at window lengths 12 (default), 8 and 6 m, with the
# default confidence rejection and with --min-confidence 0, on mag.csv
# (reference hard-iron offset added) and on mag_raw.csv (as published).
#
#   scripts/kok2024_baseline.sh OUT [MAGHT_BINARY]    # prints a markdown table
set -euo pipefail
out=$(realpath -m "$1")
M=$(realpath "${2:-target/release/maght}")
data=$(realpath "$(dirname "$0")/../tests/data/kok2024")
mkdir -p "$out"
echo "| walk | mag | length (m) | --min-confidence | windows | inside map | found | correct | recall | precision | median translation (m) | median yaw (°) |"
echo "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"
for walk in eight square library; do
  d=$data/$walk
  "$M" map build --method kernel --poses "$d/mapping/gt.tum" --mag "$d/mapping/mag_raw.csv" \
    --lambda 0.2 --out "$out/$walk-raw-map.csv" -q
  for mag in mag mag_raw raw+raw; do
    for length in 12 8 6; do
      for conf in default 0; do
        name=$walk-$mag-$length-$conf
        map=$d/map.csv file=$mag
        if [ "$mag" = raw+raw ]; then map=$out/$walk-raw-map.csv file=mag_raw; fi
        extra=(--length "$length")
        [ "$conf" = default ] || extra+=(--min-confidence "$conf")
        "$M" locate --map "$map" --odometry "$d/odo.tum" --mag "$d/$file.csv" \
          --lambda 0.2 "${extra[@]}" --out "$out/$name.csv" -q 2> >(grep -v XDG_RUNTIME >&2)
        "$M" eval --results "$out/$name.csv" --ground-truth "$d/gt.tum" --odometry "$d/odo.tum" \
          --map "$map" --json "$out/$name.json" -q
        python3 - "$out/$name.json" "$walk" "$mag" "$length" "$conf" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
walk, mag, length, conf = sys.argv[2:]
f = lambda v: "–" if v is None or v != v else f"{v:.3f}"
t, y = r["translation"]["median"], r["yaw_deg"]["median"]
print(f"| {walk} | {mag} | {length} | {conf} | {r['windows']} | {r['inside']} | {r['found']} | "
      f"{r['correct']} | {f(r['recall'])} | {f(r['precision'])} | "
      f"{f(t) if r['correct'] else '–'} | {f(y) if r['correct'] else '–'} |")
PY
      done
    done
  done
done
