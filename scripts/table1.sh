#!/usr/bin/env bash
# The robotic-arm paper's Table 1 on the simulated arm: measure the 15-point FRF, design the robust
# and the LPV 2DoF controllers, and track the Hilbert curve with OL, PID, robust and LPV; prints
# delta's L2 norm per controller and its ratio to the LPV one. Needs build/bin/fdtune
# (scripts/build.sh). Work files go to ${OUT:-build/table1}. About 4 minutes on 2 cores.
set -euo pipefail
cd "$(dirname "$0")/.."
fdtune=build/bin/fdtune
out="${OUT:-build/table1}"
mkdir -p "$out"
model=models/cylindrical_arm.json
"$fdtune" measure --model "$model" --grid default --out "$out/arm_frf.json" --quiet
cp models/examples/arm_design_spec_lpv.json models/examples/arm_design_spec_robust.json "$out/"
"$fdtune" design --spec "$out/arm_design_spec_lpv.json" --out "$out/design_lpv.json" 2>/dev/null | head -4
"$fdtune" design --spec "$out/arm_design_spec_robust.json" --out "$out/design_robust.json" 2>/dev/null | head -4
declare -A l2
run() {  # name, controller args...
  local name=$1; shift
  local line
  line=$("$fdtune" simulate --model "$model" --reference hilbert --out "$out/run_$name.json" --quiet "$@" 2>/dev/null | head -1)
  echo "$name: $line"
  l2[$name]=$(sed -E 's/.*delta L2 ([0-9.eE+-]+) m.*/\1/' <<<"$line")
}
run OL --controller open-loop
run PID --controller pid --frf "$out/arm_frf.json" --bandwidth 3
run robust --controller "$out/design_robust.json"
run LPV --controller "$out/design_lpv.json"
echo
echo "| method | OL | PID | 2DoF robust | 2DoF LPV |"
echo "|---|---|---|---|---|"
awk -v ol="${l2[OL]}" -v pid="${l2[PID]}" -v rob="${l2[robust]}" -v lpv="${l2[LPV]}" \
  'BEGIN { printf "| delta L2 / LPV | %.3f | %.3f | %.3f | 1 |\n", ol / lpv, pid / lpv, rob / lpv }'
