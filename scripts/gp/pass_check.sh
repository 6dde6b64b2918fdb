#!/usr/bin/env bash
# Issue R2, EXPERIMENTS.md 5.4: does twice the fitted GP length scale, when
# held-out passes of the survey say it predicts better
# (`examples/gp_pass_check.rs`), localize better? Per simulated building:
# survey -> `maght map build` (defaults: the likelihood's l) and the same
# build with twice l (same field variation and noise) -> locate -> eval,
# beside the true-field map and a union of the two maps (the fitted l's
# nodes, and the 2 l map's where the fitted one has none: does 2 l help
# through its reach or near the survey?). Prints one markdown table.
#
#   scripts/gp/pass_check.sh OUT_DIR [path/to/maght] [scene:seed:lambda ...]
#
# Default cases: those the check was designed on (atrium 1-2, offices 1,
# corridor 1, lab 3), then the seeds it was checked on afterwards.
set -euo pipefail
out=$(realpath -m "$1")
M=$(realpath "${2:-target/release/maght}")
shift $(( $# >= 2 ? 2 : $# ))
cases=("$@")
[ ${#cases[@]} -gt 0 ] || cases=(atrium:1:0.5 atrium:2:0.5 offices:1:0.5 corridor:1:0.5 lab:3:0.1
  atrium:3:0.5 atrium:4:0.5 offices:2:0.5 corridor:2:0.5 lab:1:0.1 lab:2:0.1)
cd "$(dirname "$0")/../.."
cargo build --release --locked --example gp_pass_check -q
check=target/release/examples/gp_pass_check
mkdir -p "$out"
score() { # dir map name -> "recall / precision (nodes)"
  local d=$1 map=$2 name=$3
  "$M" locate --map "$map" --odometry "$d/odo.tum" --mag "$d/mag.csv" --backend cpu \
    --out "$out/$name.csv" -q 2> /dev/null
  "$M" eval --results "$out/$name.csv" --ground-truth "$d/gt.tum" --odometry "$d/odo.tum" \
    --map "$d/map.csv" --json "$out/$name.json" -q
  python3 - "$out/$name.json" "$(grep -c -v '^#' "$map")" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
print(f"{r['recall']:.3f} / {r['precision']:.3f} ({int(sys.argv[2]) - 1})")
PY
}
union() { # fitted-map 2l-map out: the fitted map's nodes, the 2 l map's elsewhere
  python3 - "$@" <<'PY'
import sys
def read(p):
    head, rows = [], {}
    for line in open(p):
        if line.startswith("#") or line.startswith("x,"):
            head.append(line)
        else:
            v = line.split(",")
            rows[tuple(round(float(c), 3) for c in v[:3])] = line
    return head, rows
head, fit = read(sys.argv[1])
_, two = read(sys.argv[2])
merged = {**two, **fit}
with open(sys.argv[3], "w") as f:
    f.writelines(head)
    f.writelines(merged[k] for k in sorted(merged))
PY
}
echo "| scene, seed (λ) | fitted l (m) | held-out passes: RMSE fitted l / 2 l (µT), segments better / worse, verdict | true field | fitted l (the default) | 2 l | union |"
echo "| --- | --- | --- | --- | --- | --- | --- |"
for case in "${cases[@]}"; do
  IFS=: read -r scene seed lambda <<< "$case"
  d=$out/sim-$scene-$seed
  [ -f "$d/map.csv" ] || "$M" simulate --scene "$scene" --seed "$seed" --out "$d" -q 2> /dev/null
  "$check" "$d/mapping" "$lambda" > "$out/$scene-$seed.check.txt" 2> /dev/null
  read -r _ l sse l2 noise verdict < <(grep '^HYPER' "$out/$scene-$seed.check.txt")
  summary=$(python3 - "$out/$scene-$seed.check.txt" <<'PY'
import re, sys
t = open(sys.argv[1]).read()
fit = re.search(r"fitted l ([0-9.]+) m", t).group(1)
r = re.findall(r"l [0-9.]+ m: ([0-9.]+) µT", t)
g = re.search(r"segments Some\(\((\d+), (\d+)\)\)", t)
v = t.strip().split()[-1]
rm = " / ".join(r) if r else "–"
gs = f"{g.group(1)} / {g.group(2)}" if g else "–"
print(f"{fit} | {rm}, {gs}, {v}")
PY
)
  "$M" map build --poses "$d/mapping/gt.tum" --mag "$d/mapping/mag.csv" --lambda "$lambda" \
    --out "$out/$scene-$seed-fit.map.csv" -q 2> /dev/null
  "$M" map build --poses "$d/mapping/gt.tum" --mag "$d/mapping/mag.csv" --lambda "$lambda" \
    --l2 "$l2" --sigma2-se "$sse" --sigma2-noise "$noise" \
    --out "$out/$scene-$seed-2l.map.csv" -q 2> /dev/null
  union "$out/$scene-$seed-fit.map.csv" "$out/$scene-$seed-2l.map.csv" "$out/$scene-$seed-union.map.csv"
  echo "| $scene $seed ($lambda) | $summary | $(score "$d" "$d/map.csv" "$scene-$seed-true") | $(score "$d" "$out/$scene-$seed-fit.map.csv" "$scene-$seed-fit") | $(score "$d" "$out/$scene-$seed-2l.map.csv" "$scene-$seed-2l") | $(score "$d" "$out/$scene-$seed-union.map.csv" "$scene-$seed-union") |"
done
