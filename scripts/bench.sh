#!/usr/bin/env bash
# Builds the named benchmarks in Release with -march=native (build-release/) and runs them: scripts/bench.sh [name ...]
# (default: every bench/*_bench.cpp program). The printed tables go into BENCHMARKS.md.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/install-deps.sh --test >/dev/null
cmake -S . -B build-release -G Ninja -DCMAKE_BUILD_TYPE=Release -DFDTUNE_BUILD_TESTS=OFF -DFDTUNE_NATIVE=ON >/dev/null
names=("$@")
if ((${#names[@]} == 0)); then
  for f in bench/*_bench.cpp; do b=$(basename "$f" _bench.cpp); names+=("$b"); done
fi
cmake --build build-release -j "${JOBS:-2}" --target "${names[@]/#/bench_}"
# The facts each table in BENCHMARKS.md states: commit, date, CPU and cores.
cpu=$(grep -m1 '^model name' /proc/cpuinfo 2>/dev/null | cut -d: -f2- | sed 's/^ *//')
echo "commit $(git rev-parse --short HEAD 2>/dev/null || echo unknown), $(date -u '+%Y-%m-%d %H:%M UTC'), ${cpu:-unknown CPU}, $(nproc) cores"
for n in "${names[@]}"; do
  echo "### bench_$n"
  "build-release/bin/bench_$n"
done
