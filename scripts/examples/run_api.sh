#!/usr/bin/env bash
# measure -> design -> simulate -> download through the fdtune REST API (docs/API.md), with curl
# and jq. Usage: scripts/examples/run_api.sh [BASE_URL] [OUT_DIR]
#   BASE_URL  default http://127.0.0.1:8080 (a running `fdtune serve`)
#   OUT_DIR   default ./fdtune-api-run (the downloads)
# FDTUNE_TOKEN: the access token, if the server needs one.
set -euo pipefail

base=${1:-http://127.0.0.1:8080}
out=${2:-fdtune-api-run}
api=$base/api/v1
here=$(cd "$(dirname "$0")" && pwd)
spec_file=$here/../../models/examples/arm_design_spec_robust.json
mkdir -p "$out"

headers=(-H "Content-Type: application/json")
[ -n "${FDTUNE_TOKEN:-}" ] && headers+=(-H "Authorization: Bearer $FDTUNE_TOKEN")

# One request; on an HTTP error print the problem document and stop.
call() {
  local method=$1 url=$2 body=${3:-}
  local response status args=(-sS -w '\n%{http_code}' "${headers[@]}" -X "$method" "$url")
  [ -n "$body" ] && args+=(--data-binary "$body")
  if ! response=$(curl "${args[@]}"); then
    echo "$method $url: no answer (is \`fdtune serve\` running at $base?)" >&2
    exit 1
  fi
  status=${response##*$'\n'}
  response=${response%$'\n'*}
  if [ "$status" -ge 400 ]; then
    echo "$method $url: HTTP $status: $response" >&2
    exit 1
  fi
  printf '%s' "$response"
}

# Polls a job until it has finished; prints its progress; fails unless it succeeded.
wait_job() {
  local id=$1 job state
  while :; do
    job=$(call GET "$api/jobs/$id") || exit 1
    state=$(jq -r .state <<<"$job")
    printf '\r  %-9s %3.0f%%  %-60s' "$state" "$(jq -r '.progress * 100' <<<"$job")" "$(jq -r .stage <<<"$job" | cut -c1-60)" >&2
    [ "$(jq -r .finished <<<"$job")" != null ] && break
    sleep 0.5
  done
  echo >&2
  if [ "$state" != succeeded ]; then
    echo "job $id $state: $(jq -r .error <<<"$job")" >&2
    exit 1
  fi
  printf '%s' "$job"
}

echo "measure: two points on the simulated cylindrical arm" >&2
job=$(call POST "$api/jobs" '{
  "kind": "measure", "name": "example: two points", "model": "cylindrical", "compensation": false,
  "grid": [{"name": "near", "r_m": 0.30, "h_m": 0.3}, {"name": "far", "r_m": 0.45, "h_m": 0.3}]}')
job=$(wait_job "$(jq -r .id <<<"$job")")
frf=$(jq -r .result.frf <<<"$job")
echo "  FRF set $frf" >&2

echo "design: the robust arm spec on the measured set" >&2
spec=$(jq --arg frf "$frf" '.frf = {id: $frf}' "$spec_file")
call PUT "$api/specs/example-spec" "$spec" >/dev/null
job=$(call POST "$api/jobs" '{"kind": "design", "name": "example design", "spec": "example-spec"}')
job=$(wait_job "$(jq -r .id <<<"$job")")
design=$(jq -r .result.design <<<"$job")
echo "  design $design: $(call GET "$api/designs/$design" | jq -r .status)" >&2

echo "simulate: the design along the Hilbert curve" >&2
job=$(call POST "$api/jobs" "{\"kind\": \"simulate\", \"design\": \"$design\", \"hilbert_order\": 1, \"compensation\": false}")
job=$(wait_job "$(jq -r .id <<<"$job")")
run=$(jq -r .result.run <<<"$job")
echo "  run $run" >&2

echo "download to $out/" >&2
curl -sSf "${headers[@]}" -o "$out/frf.json" "$api/frfs/$frf"
curl -sSf "${headers[@]}" -o "$out/frf.csv" "$api/frfs/$frf?format=csv"
curl -sSf "${headers[@]}" -o "$out/frf.mat" "$api/frfs/$frf?format=mat"
curl -sSf "${headers[@]}" -o "$out/design.json" "$api/designs/$design"
curl -sSf "${headers[@]}" -o "$out/fdtune_controller.h" "$api/designs/$design/header"
curl -sSf "${headers[@]}" -o "$out/run.json" "$api/runs/$run"
curl -sSf "${headers[@]}" -o "$out/trace.json" "$api/runs/$run/trace?max_points=1000"
ls -l "$out" >&2
