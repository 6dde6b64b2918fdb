#!/usr/bin/env bash
# Reproduces the measurements of BENCHMARKS.md into docs/bench/.
#
#   scripts/benchmarks.sh            # all (about 20 minutes on 2 cores)
#   scripts/benchmarks.sh criterion  # one part: criterion | sweep | length | stages | batch
#
# Run it on a quiet machine: every number is a wall-clock time. Accuracy is
# not measured here (EXPERIMENTS.md, scripts/experiments.sh).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --quiet --examples --bin maght
M=target/release/maght
B=docs/bench
mkdir -p "$B"
part=${1:-all}
{ lscpu | grep -E 'Model name|^CPU\(s\)|Thread|L1d|L2|L3'; echo "nproc: $(nproc)"; uptime; } > $B/machine.txt

if [[ $part == all || $part == criterion ]]; then
    # One 12 m window against a 10 563-node map, one thread and all cores,
    # and the feature k-d tree build (the paper's 4.6 ms and 1.7 ms).
    cargo bench --bench localize -- --noplot 2>&1 | grep -v XDG_RUNTIME | tee $B/criterion_localize.txt
fi
if [[ $part == all || $part == sweep ]]; then
    # Map sizes x batch sizes x backends (CPU one thread, CPU all cores, GPU),
    # per-stage times in the JSON.
    $M bench --backend all --nodes 1000,11000,100000,1000000 --windows 1,100,10000,1000000 \
        --budget 60 --json $B/bench.json --plot $B/bench.png 2>&1 | grep -v XDG_RUNTIME | tee $B/bench.md
fi
if [[ $part == all || $part == length ]]; then
    # Window length at the paper's map size.
    for length in 3 6 12 18 24; do
        $M bench --backend cpu --nodes 11000 --windows 2000 --length $length \
            --json $B/bench_length_$length.json 2>&1 | grep -v XDG_RUNTIME | tail -2
    done | tee $B/length.md
fi
if [[ $part == all || $part == stages ]]; then
    # Per-stage CPU time on one thread on the simulated corridor (11 805
    # nodes) and the DBSCAN stage alone (best of 7).
    target/release/examples/profile_window corridor | tee $B/profile_corridor.txt
    target/release/examples/dbscan_probe | tee $B/dbscan_corridor.txt
fi
if [[ $part == all || $part == batch ]]; then
    # Bulk relocalization: 10^6 windows of one 2.3-hour recording (stride
    # 1 cm), peak memory and throughput, all cores.
    d=$(mktemp -d)
    target/release/examples/long_recording $d 8400
    /usr/bin/env time -v $M batch --map $d/map.csv --manifest $d/runs.csv --out $d/out \
        --backend cpu --stride 0.01 -q 2> $B/batch_1e6_time.txt || true
    cp $d/out/summary.csv $B/batch_1e6_summary.csv
    rm -rf "$d"
    grep -E 'Elapsed|Maximum resident|User time' $B/batch_1e6_time.txt
fi
