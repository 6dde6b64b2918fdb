#!/usr/bin/env bash
# [R3] goals on the committed Kok & Solin walks (tests/data/kok2024/{eight,
# square,library}): each query located against its own kernel map (built
# from the survey with the reference offset applied) with default flags,
# on the magnetometer as published (mag_raw.csv) and with the data README's
# reference offset applied (mag.csv), each with --mag-bias none and auto;
# scored by maght eval. Prints a markdown table; the estimates are in
# OUT/<walk>-<variant>.log.
#
#   scripts/mag_bias/measure.sh OUT [MAGHT_BINARY]
set -euo pipefail
out=$(realpath -m "$1")
M=$(realpath "${2:-target/release/maght}")
data=$(realpath "$(dirname "$0")/../../tests/data/kok2024")
mkdir -p "$out"
echo "| walk | magnetometer | --mag-bias | offset subtracted (µT, x y z; ± σ) | windows | inside map | found | correct | false positives | found outside map | recall | precision | median translation (m) |"
echo "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"
for walk in eight square library; do
  d=$data/$walk
  for file in mag_raw mag; do
    for bias in none auto-map-free auto; do
      name=$walk-$file-$bias
      "$M" locate --map "$d/map.csv" --odometry "$d/odo.tum" --mag "$d/$file.csv" \
        --mag-bias "$bias" --backend cpu --out "$out/$name.csv" 2> "$out/$name.log"
      "$M" eval --results "$out/$name.csv" --ground-truth "$d/gt.tum" --odometry "$d/odo.tum" \
        --map "$d/map.csv" --json "$out/$name.json" -q
      python3 - "$out/$name.json" "$out/$name.log" "$walk" "$file" "$bias" <<'PY'
import json, re, sys
r = json.load(open(sys.argv[1]))
log = open(sys.argv[2]).read()
walk, file, bias = sys.argv[3:]
label = {"mag_raw": "as published (raw)", "mag": "reference offset applied"}[file]
m = re.search(r"estimated offset \(µT, 1σ\) (.*?); subtracted", log)
if m:
    est = m.group(1)
elif "does not determine" in log:
    est = "insufficient: none"
else:
    est = "–"
f = lambda v: "–" if v is None or v != v else f"{v:.3f}"
t = r["translation"]["median"]
print(f"| {walk} | {label} | {bias} | {est} | {r['windows']} | {r['inside']} | {r['found']} | "
      f"{r['correct']} | {r['false_positives']} | {r['found_outside']} | {f(r['recall'])} | {f(r['precision'])} | {f(t) if r['correct'] else '–'} |")
PY
    done
  done
done
