#!/usr/bin/env bash
# Writes the outputs of a fixed set of commands into OUT, for proving that a
# refactor keeps behaviour: run it with the binary before and after, then
# `diff -r` the two folders (timing lines are stripped).
#
#   scripts/golden.sh OUT [MAGHT_BINARY]     # about 5 minutes on 2 cores
set -euo pipefail
out=$(realpath -m "$1")
M=$(realpath "${2:-target/release/maght}")
mkdir -p "$out"
cd "$out"
export MAGHT_QUIET_TIMING=1
run() { echo "+ $*" >> commands.txt; "$M" "$@" -q 2> >(grep -v XDG_RUNTIME >&2); }
"$M" demo --out demo -q 2> demo.stderr || true
for scene in corridor atrium offices; do
  for mode in normal unmapped changed; do
    d=sim-$scene-$mode
    run simulate --scene $scene --seed 3 --mode $mode --duration 150 --out $d
    run locate --map $d/map.csv --odometry $d/odo.tum --mag $d/mag.csv --out $d/results.csv --tum-out $d/found.tum --backend cpu
    run eval --results $d/results.csv --ground-truth $d/gt.tum --odometry $d/odo.tum --map $d/map.csv --json $d/eval.json --per-window $d/per_window.csv
  done
done
d=sim-corridor-normal
run locate --map $d/map.csv --odometry $d/odo.tum --mag $d/mag.csv --out $d/results-gpu.csv --backend gpu
run locate --map $d/map.csv --odometry $d/odo.tum --mag $d/mag.csv --out $d/results-plain.csv --backend cpu --refine off --min-confidence 0
run locate --map $d/map.csv --odometry $d/odo.tum --mag $d/mag.csv --out $d/results-pf.csv --method pf --particles 400 --length 12
run map build --poses $d/mapping/gt.tum --mag $d/mapping/mag.csv --out $d/gp-map.csv
printf 'name,odometry,mag,ground_truth\na,sim-corridor-normal/odo.tum,sim-corridor-normal/mag.csv,sim-corridor-normal/gt.tum\nb,sim-corridor-unmapped/odo.tum,sim-corridor-unmapped/mag.csv,\n' > runs.csv
run batch --map $d/map.csv --manifest runs.csv --out batch --backend cpu --chunk-windows 50
a=sim-atrium-normal
run align --map $a/map.csv --map-b sim-atrium-changed/map.csv --out align.json
run campaign --scene offices --seeds 1 --lengths 9 --methods maght,maght-plain --duration 100 --out campaign
run calibrate --scene offices --modes normal,unmapped --seeds 1 --test-seeds 2 --duration 100 --out calibrate
# Strip what depends on the clock.
find . -type f \( -name '*.json' -o -name '*.md' -o -name '*.csv' \) -print0 |
  xargs -0 sed -i -E -e '/(_s|_ms|seconds|per_s|ms_per_window|elapsed|runtime)"?[:,]/d' -e "s|$M|maght|g"
sed -i "s|$M|maght|g" commands.txt
rm -f demo.stderr
