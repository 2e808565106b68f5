#!/usr/bin/env bash
# The README's run command: installs the Debian packages, builds, and serves fdtune on 127.0.0.1
# with the default workspace (~/.local/share/fdtune; the demo FRF sets and design are created on
# first start). Prints the URL; Ctrl-C stops the server cleanly (running jobs are recorded as
# cancelled). Arguments go to `fdtune serve` (e.g. --port 9000, --workspace DIR).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/install-deps.sh
scripts/build.sh
exec build/bin/fdtune serve "$@"  # binds 127.0.0.1 unless --host says otherwise
