#!/usr/bin/env bash
# The README's run command: installs, builds and runs the demo.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/install-deps.sh
scripts/build.sh
echo "== fdtune frf info (demo FRF: two-mass arm model at three operating points)"
build/bin/fdtune frf info models/examples/demo_frf.json
echo "== fdtune analyze (demo PID controller on that FRF)"
build/bin/fdtune analyze --frf models/examples/demo_frf.json --controller models/examples/demo_pid.json
