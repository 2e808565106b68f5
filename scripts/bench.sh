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
for n in "${names[@]}"; do
  echo "### bench_$n"
  "build-release/bin/bench_$n"
done
