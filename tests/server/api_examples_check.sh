#!/usr/bin/env bash
# Runs scripts/examples/run_api.sh (curl, jq) and scripts/examples/run_api.py (Python standard
# library) against a live `fdtune serve` on a free loopback port with a token, and checks their
# downloads. Usage: api_examples_check.sh FDTUNE_BINARY SOURCE_DIR
set -euo pipefail
fdtune=$1
src=$2
work=$(mktemp -d)
token=examples-$$
pid=""
cleanup() {
  if [ -n "$pid" ] && kill -0 "$pid" 2>/dev/null; then kill -INT "$pid"; wait "$pid" || true; fi
  rm -rf "$work"
}
trap cleanup EXIT

"$fdtune" serve --port 0 --workspace "$work/workspace" --no-demo --token "$token" --web-root "$src/web" >"$work/log" 2>&1 &
pid=$!
url=""
for _ in $(seq 100); do
  url=$(grep -o 'http://127\.0\.0\.1:[0-9]*' "$work/log" | head -1 || true)
  [ -n "$url" ] && break
  sleep 0.1
done
[ -n "$url" ] || { echo "FAIL: the server printed no URL"; cat "$work/log"; exit 1; }

FDTUNE_TOKEN=$token bash "$src/scripts/examples/run_api.sh" "$url" "$work/sh" 2>"$work/sh.log" ||
  { echo "FAIL: run_api.sh"; tr '\r' '\n' <"$work/sh.log" | tail -5; exit 1; }
FDTUNE_TOKEN=$token python3 "$src/scripts/examples/run_api.py" "$url" "$work/py" 2>"$work/py.log" ||
  { echo "FAIL: run_api.py"; tr '\r' '\n' <"$work/py.log" | tail -5; exit 1; }

for dir in sh py; do
  for f in frf.json frf.csv frf.mat design.json fdtune_controller.h run.json trace.json; do
    [ -s "$work/$dir/$f" ] || { echo "FAIL: $dir: $f missing or empty"; exit 1; }
  done
  python3 - "$work/$dir" <<'PY'
import json, sys, pathlib
d = pathlib.Path(sys.argv[1])
assert json.loads((d / "frf.json").read_text())["schema"] == "fdtune.frf/1"
assert json.loads((d / "design.json").read_text())["schema"] == "fdtune.design/1"
assert "fdtune_ctrl_step(" in (d / "fdtune_controller.h").read_text()
assert (d / "frf.mat").read_bytes()[:6] == b"MATLAB"
assert json.loads((d / "trace.json").read_text())["kind"] == "trace"
PY
done
kill -INT "$pid"
wait "$pid"
pid=""
echo "ok: both examples ran measure -> design -> simulate -> download against $url"
