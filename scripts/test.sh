#!/usr/bin/env bash
# The README's test command: installs what the tests need, builds, and runs every test suite.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/install-deps.sh --test
if command -v npm >/dev/null; then npm ci --no-audit --no-fund; fi   # playwright-core for the browser test (tests/web/)
scripts/build.sh
ctest --test-dir build --output-on-failure -j "${JOBS:-2}" --timeout 600
