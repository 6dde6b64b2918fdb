#!/usr/bin/env bash
# GPU-vs-CPU comparison of the batch backends, for a machine with a real GPU.
#
#   scripts/device-bench.sh [--windows N] [other gpu_bench flags]
#
# Builds examples/gpu_bench.rs in release (unless MAGHT_BENCH_BIN names a
# prebuilt one), runs the GPU parity tests with MAGHT_REQUIRE_GPU=1 when
# MAGHT_BENCH_TESTS=1, then localizes the same windows (100 000 by default, on
# a map of about 11 000 nodes) with the CPU path and the GPU backend, and
# prints one JSON line: windows/s of each backend, GPU stage times and a
# parity summary. Exit code 1 when the backends disagree or there is no GPU.
#
# No network is needed or used: the build runs with --offline, so the crates
# must already be in Cargo's cache (`cargo fetch` on a connected machine) or
# vendored (`cargo vendor` plus the [source] replacement it prints). A machine
# without the crates can instead be given the binary built elsewhere:
#   cargo build --release --example gpu_bench          # here
#   MAGHT_BENCH_BIN=target/release/examples/gpu_bench scripts/device-bench.sh
# The binary loads the Vulkan loader (libvulkan.so.1) at run time.
#
# Budget: the build takes 2-3 minutes on 16 cores from a cold cache; the
# default benchmark takes well under a minute on a datacentre GPU, and the CPU
# half about 30-60 s on 16 cores. Lower --windows (or cap the CPU half with
# --cpu-windows) on smaller machines. The whole run is cut at 280 s.
set -euo pipefail
cd "$(dirname "$0")/.."

if [[ -n "${MAGHT_BENCH_BIN:-}" ]]; then
    bin=$MAGHT_BENCH_BIN
else
    cargo build --release --offline --example gpu_bench
    bin=target/release/examples/gpu_bench
fi
export MAGHT_REQUIRE_GPU=1
if [[ "${MAGHT_BENCH_TESTS:-0}" == 1 ]]; then
    cargo test --release --offline --test gpu_stages --test gpu_exactness --test backends --test gpu_chunking
fi
if [[ $# -eq 0 ]]; then
    set -- --windows 100000
fi
exec timeout 280 "$bin" "$@"
