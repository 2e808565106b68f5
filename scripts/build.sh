#!/usr/bin/env bash
# Configures and builds fdtune into build/ (Release by default, portable: the SDP solver is
# compiled per instruction-set level and runs at the CPU's, docs/SOLVER.md; BUILD_TYPE overrides).
set -euo pipefail
cd "$(dirname "$0")/.."
build_dir="${BUILD_DIR:-build}"
cmake -S . -B "$build_dir" -G Ninja -DCMAKE_BUILD_TYPE="${BUILD_TYPE:-Release}" "$@"
cmake --build "$build_dir" -j "${JOBS:-2}"
