#!/usr/bin/env bash
# Issue R2: survey -> `maght map build` (GP, defaults + --lambda) -> `maght locate`
# -> `maght eval`, against the kernel-regression map of the same survey and,
# on simulated scenes, the true-field map. Prints one markdown table.
#
#   scripts/gp/measure.sh OUT_DIR [path/to/maght]
#
# Real walks: tests/data/kok2024/{eight,square,library} (survey = mapping/,
# the first loop; query = the rest), λ 0.2. Simulated: lab seed 3 (λ 0.1),
# atrium seeds 1-2 (λ 0.5). Every `eval` scores "inside the map" against one
# reference map per walk (the kernel map for real walks, the true-field map
# for simulated ones) so that the columns compare the same windows.
set -euo pipefail
out=$(realpath -m "$1")
M=$(realpath "${2:-target/release/maght}")
data=$(realpath "$(dirname "$0")/../../tests/data/kok2024")
mkdir -p "$out"
row() { # name dir map reference-map extra-locate-flags...
  local name=$1 d=$2 map=$3 ref=$4; shift 4
  "$M" locate --map "$map" --odometry "$d/odo.tum" --mag "$d/mag.csv" --backend cpu \
    --out "$out/$name.csv" "$@" 2> "$out/$name.locate.log"
  "$M" eval --results "$out/$name.csv" --ground-truth "$d/gt.tum" --odometry "$d/odo.tum" \
    --map "$ref" --json "$out/$name.json" -q
  python3 - "$out/$name.json" "$name" "$(grep -c -v '^#' "$map")" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
f = lambda v: "–" if v is None or v != v else f"{v:.3f}"
t = r["translation"]["median"] if r["correct"] else None
print(f"| {sys.argv[2]} | {int(sys.argv[3]) - 1} | {r['windows']} | {r['inside']} | {r['found']} | {r['correct']} | "
      f"{f(r['recall'])} | {f(r['precision'])} | {f(t)} |")
PY
}
build() { # name mapping-dir out-map flags...
  local name=$1 mapping=$2 map=$3; shift 3
  /usr/bin/env time -f "%e s wall, %M kB" "$M" map build --poses "$mapping/gt.tum" \
    --mag "$mapping/mag.csv" --out "$map" "$@" 2> "$out/$name.build.log"
}
echo "| walk, map | nodes | windows | inside | found | correct | recall | precision | median error (m) |"
echo "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"
for walk in eight square library; do
  d=$data/$walk
  build "$walk-kernel" "$d/mapping" "$out/$walk-kernel.map.csv" --method kernel --lambda 0.2
  build "$walk-gp" "$d/mapping" "$out/$walk-gp.map.csv" --lambda 0.2
  build "$walk-gp-default-lambda" "$d/mapping" "$out/$walk-gp05.map.csv"
  row "$walk, kernel λ 0.2" "$d" "$out/$walk-kernel.map.csv" "$d/map.csv"
  row "$walk, GP λ 0.2" "$d" "$out/$walk-gp.map.csv" "$d/map.csv"
  row "$walk, GP λ 0.5 (no --lambda)" "$d" "$out/$walk-gp05.map.csv" "$d/map.csv"
done
for case in lab:3:0.1 atrium:1:0.5 atrium:2:0.5; do
  IFS=: read -r scene seed lambda <<< "$case"
  d=$out/sim-$scene-$seed
  "$M" simulate --scene "$scene" --seed "$seed" --out "$d" -q
  build "$scene-$seed-kernel" "$d/mapping" "$out/$scene-$seed-kernel.map.csv" --method kernel --lambda "$lambda"
  build "$scene-$seed-gp" "$d/mapping" "$out/$scene-$seed-gp.map.csv" --lambda "$lambda"
  row "$scene $seed, true field" "$d" "$d/map.csv" "$d/map.csv"
  row "$scene $seed, kernel λ $lambda" "$d" "$out/$scene-$seed-kernel.map.csv" "$d/map.csv"
  row "$scene $seed, GP λ $lambda" "$d" "$out/$scene-$seed-gp.map.csv" "$d/map.csv"
done
