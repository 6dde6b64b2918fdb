#!/usr/bin/env bash
# [R3] --mag-bias none vs auto on simulated buildings (maght simulate, seed
# 3, 150 s): normal (query inside the map) and unmapped (query outside it:
# every found window is a false positive). Prints a markdown table.
#
#   scripts/mag_bias/measure_sim.sh OUT [MAGHT_BINARY]
set -euo pipefail
out=$(realpath -m "$1")
M=$(realpath "${2:-target/release/maght}")
mkdir -p "$out"
echo "| scene | mode | --mag-bias | offset subtracted (µT) | windows | inside map | found | correct | false positives | found outside map | recall | precision |"
echo "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"
for scene in corridor atrium offices; do
  for mode in normal unmapped; do
    d=$out/sim-$scene-$mode
    "$M" simulate --scene $scene --seed 3 --mode $mode --duration 150 --out "$d" -q
    for bias in none auto; do
      "$M" locate --map "$d/map.csv" --odometry "$d/odo.tum" --mag "$d/mag.csv" --backend cpu \
        --mag-bias $bias --out "$d/results-$bias.csv" 2> "$d/$bias.log"
      "$M" eval --results "$d/results-$bias.csv" --ground-truth "$d/gt.tum" --odometry "$d/odo.tum" \
        --map "$d/map.csv" --json "$d/eval-$bias.json" -q
      python3 - "$d/eval-$bias.json" "$d/$bias.log" $scene $mode $bias <<'PY'
import json, re, sys
r = json.load(open(sys.argv[1])); log = open(sys.argv[2]).read()
scene, mode, bias = sys.argv[3:]
m = re.search(r"estimated offset \(µT, 1σ\) (.*?); subtracted", log)
est = m.group(1) if m else ("insufficient: none" if "does not determine" in log else "–")
f = lambda v: "–" if v is None or v != v else f"{v:.3f}"
print(f"| {scene} | {mode} | {bias} | {est} | {r['windows']} | {r['inside']} | {r['found']} | {r['correct']} | "
      f"{r['false_positives']} | {r['found_outside']} | {f(r['recall'])} | {f(r['precision'])} |")
PY
    done
  done
done
