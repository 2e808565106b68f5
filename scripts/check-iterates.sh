#!/usr/bin/env bash
# Checks that two revisions' solvers take the same iterates, bit for bit: builds bench_sdp at each
# revision into its own build directory, runs `bench_sdp iterates iterates_paths` (every iterate
# of the paper-size step, its warm start, the block-by-block path, the SISO shapes and the min-γ
# phase I at %.17g, and digests of the SDPA exports) and diffs the two outputs.
#
#   scripts/check-iterates.sh [REV_A [REV_B]]     (default: main HEAD)
#
# A revision is anything git accepts, or `.` for the working tree as it is (uncommitted changes
# included). CMAKE_ARGS adds configure options (e.g. CMAKE_ARGS=-DFDTUNE_NATIVE=ON compares the
# -march=native builds, where inlining across files can change which multiply-adds fuse);
# FDTUNE_ISA in the environment reaches both runs: FDTUNE_ISA=generic holds a revision with
# run-time instruction-set dispatch to the baseline level, which a revision without it runs
# (docs/SOLVER.md, "Instruction-set dispatch"). CHECK_DIR (default build-check/) holds the
# sources, builds and outputs. Exit status 0 when the outputs are identical, 1 when they differ
# (the diff is printed), 2 on a build error.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)
rev_a=${1:-main}
rev_b=${2:-HEAD}
check_dir=${CHECK_DIR:-build-check}
mkdir -p "$check_dir"
check_dir=$(cd "$check_dir" && pwd)

# Builds bench_sdp at revision $1 and writes its iterates to $2.
run_rev() {
  local rev=$1 out=$2 src name
  if [[ $rev == . ]]; then
    src=$root
    name=worktree
  else
    local sha
    sha=$(git rev-parse --verify "$rev^{commit}")
    name=${sha:0:12}
    src=$check_dir/$name/src
    if [[ ! -d $src ]]; then
      mkdir -p "$src"
      git archive "$sha" | tar -x -C "$src"
    fi
  fi
  local build=$check_dir/$name/build
  # shellcheck disable=SC2086  # CMAKE_ARGS is a list of options
  cmake -S "$src" -B "$build" -G Ninja -DCMAKE_BUILD_TYPE=Release -DFDTUNE_BUILD_TESTS=OFF ${CMAKE_ARGS:-} >/dev/null
  cmake --build "$build" -j "${JOBS:-2}" --target bench_sdp >/dev/null || { echo "build of $rev failed" >&2; exit 2; }
  echo "running bench_sdp of $rev ($name)${FDTUNE_ISA:+ with FDTUNE_ISA=$FDTUNE_ISA}" >&2
  "$build/bin/bench_sdp" iterates iterates_paths >"$out"
  if ! grep -q '^it 1 ' "$out"; then
    echo "bench_sdp of $rev printed no iterates (no iterates mode at that revision?)" >&2
    exit 2
  fi
}

run_rev "$rev_a" "$check_dir/a.txt"
run_rev "$rev_b" "$check_dir/b.txt"
if diff -u "$check_dir/a.txt" "$check_dir/b.txt"; then
  echo "identical iterates: $rev_a and $rev_b ($(grep -c '^it ' "$check_dir/a.txt") iterations compared)"
else
  echo "the iterates of $rev_a and $rev_b differ" >&2
  exit 1
fi
