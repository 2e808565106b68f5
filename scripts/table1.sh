#!/usr/bin/env bash
# The robotic-arm paper's Table 1 on the simulated arm: `fdtune reproduce arm` (calibration and
# compensation, the 15-point FRF, OL, PID, 2DoF robust and 2DoF LPV, the Hilbert runs) into
# ${OUT:-build/table1}; prints the table. Needs build/bin/fdtune (scripts/build.sh). Extra
# arguments go to the command (e.g. --quick, --seed N). See docs/REPRODUCE.md.
set -euo pipefail
cd "$(dirname "$0")/.."
exec build/bin/fdtune reproduce arm --out "${OUT:-build/table1}" "$@"
