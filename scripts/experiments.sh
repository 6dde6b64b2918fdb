#!/usr/bin/env bash
# Reproduces every number and figure of EXPERIMENTS.md into docs/results/.
#
#   scripts/experiments.sh            # all (about 15 minutes on 2 cores)
#   scripts/experiments.sh paper      # one part: paper | pf | modes | calibrate | gp
#
# Everything is simulated and seeded: the same commands give the same
# numbers (timings aside).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --quiet
M=target/release/maght
R=docs/results
mkdir -p "$R"
part=${1:-all}

if [[ $part == all || $part == paper ]]; then
    # The paper's tables: corridor and atrium at 12 m, the atrium's window
    # length sweep against the particle filter (Fig. 4), unmapped floors.
    $M campaign --scene corridor --seeds 1,2,3 --lengths 12 --methods maght-plain,maght --out $R/corridor
    $M campaign --scene atrium --seeds 1,2,3 --lengths 3,6,9,12,15,18 --methods maght-plain,maght,pf1600,pf6400 --out $R/atrium
    $M campaign --scene corridor --mode unmapped --seeds 1,2,3 --lengths 12 --methods maght-plain,maght --out $R/corridor-unmapped
fi
if [[ $part == all || $part == pf ]]; then
    # The particle filter on the 3-storey corridor (a 2-D filter at one height).
    $M campaign --scene corridor --seeds 1 --duration 300 --lengths 3,6,9,12,15,18 --methods maght-plain,maght,pf1600,pf6400 --out $R/corridor-pf
fi
if [[ $part == all || $part == modes ]]; then
    # Before / after the refinement and the rejection rule, every scene and mode.
    for scene in corridor atrium offices; do
        for mode in normal unmapped changed; do
            $M campaign --scene $scene --mode $mode --seeds 1,2,3 --lengths 12 --methods maght-plain,maght --out $R/modes/$scene-$mode
        done
    done
    # The robot lab (λ 0.1 follows its map) at the robot recordings' 6 m windows.
    for mode in normal unmapped changed; do
        $M campaign --scene lab --mode $mode --seeds 1,2,3 --lengths 6,12 --stride 0.5 --methods maght-plain,maght --out $R/modes/lab-$mode
    done
fi
if [[ $part == all || $part == calibrate ]]; then
    # The built-in model: buildings and lab fitted on seeds 1-2, checked on
    # seed 3 and on the real walks it never sees (EXPERIMENTS.md section 8).
    K=tests/data/kok2024
    $M calibrate --scene corridor,atrium,offices,lab --lengths 6,12 \
        --check-dirs $K/eight,$K/square,$K/library --out $R/calibration
fi
if [[ $part == all || $part == gp ]]; then
    # MagHT on a map built by the reduced-rank GP from the survey walk, against
    # the map sampled from the true field.
    for scene in corridor atrium; do
        for seed in 1 2; do
            d=$R/gp/$scene-$seed
            $M simulate --scene $scene --seed $seed --out $d/sim -q
            /usr/bin/env time -v $M map build --poses $d/sim/mapping/gt.tum --mag $d/sim/mapping/mag.csv --out $d/gp_map.csv -q 2> $d/build_time.txt || true
            for map in sim/map.csv gp_map.csv; do
                name=$(basename $map .csv)
                $M locate --map $d/$map --odometry $d/sim/odo.tum --mag $d/sim/mag.csv --out $d/results_$name.csv --backend cpu -q
                $M eval --results $d/results_$name.csv --ground-truth $d/sim/gt.tum --odometry $d/sim/odo.tum --map $d/sim/map.csv --json $d/eval_$name.json -q
                $M locate --map $d/$map --odometry $d/sim/odo.tum --mag $d/sim/mag.csv --out $d/results_${name}_plain.csv --backend cpu -q --refine off --min-confidence 0
                $M eval --results $d/results_${name}_plain.csv --ground-truth $d/sim/gt.tum --odometry $d/sim/odo.tum --map $d/sim/map.csv --json $d/eval_${name}_plain.json -q
            done
            # Keep the reports, not the bulky data they came from.
            rm -rf $d/sim $d/gp_map.csv $d/results_*.csv
        done
    done
fi
