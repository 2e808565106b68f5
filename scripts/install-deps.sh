#!/usr/bin/env bash
# Installs every Debian 12 package fdtune needs to build, run and test.
# Used by the README commands, .ci/run and docker/Dockerfile, so the tested path is the packaged path.
#   scripts/install-deps.sh          build + run dependencies
#   scripts/install-deps.sh --test   also the independent references used by tests (Octave, csdp, sdpa)
#                                    and what the API examples run with (curl, jq, python3)
set -euo pipefail

build_pkgs=(
  build-essential cmake ninja-build ccache pkg-config
  libeigen3-dev libsimbody-dev libboost-dev libboost-system-dev
  nlohmann-json3-dev libmatio-dev libhdf5-dev
  libgtest-dev libgmock-dev
)
test_pkgs=(
  octave octave-control coinor-csdp sdpa
  curl jq python3 wrk
  chromium nodejs
)

want=("${build_pkgs[@]}")
if [[ "${1:-}" == "--test" ]]; then want+=("${test_pkgs[@]}"); fi

missing=()
for p in "${want[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if ((${#missing[@]} == 0)); then
  echo "install-deps: all ${#want[@]} packages present"
  exit 0
fi

SUDO=""
if [[ $(id -u) -ne 0 ]]; then SUDO="sudo"; fi
echo "install-deps: installing ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
