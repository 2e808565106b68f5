#!/bin/sh
# The per-level objects of the SDP solver (engine/CMakeLists.txt) are isolated: each defines one
# global symbol, its entry table fdtune_isa_<level> (every inline function and template
# instantiation it holds is local, so none stands in for the baseline's at link time), has no
# section groups (which the final link would merge by name with the baseline's) and runs no code
# when the program starts (no initialisers, whose instructions the CPU might lack).
#   isa_objects_test.sh NM READELF OBJECT...
set -eu
nm=$1 readelf=$2
shift 2
[ $# -gt 0 ] || { echo "no per-level objects given"; exit 1; }
status=0
for obj in "$@"; do
  level=$(basename "$obj" .o)
  level=${level#solver_}
  globals=$("$nm" -g --defined-only "$obj" | awk '{print $3}' | sort)
  if [ "$globals" != "fdtune_isa_$level" ]; then
    echo "$obj: global symbols other than fdtune_isa_$level:"
    echo "$globals" | grep -v "^fdtune_isa_$level\$" | head -20
    status=1
  fi
  sections=$("$readelf" -SW "$obj")
  if echo "$sections" | grep -q " GROUP "; then
    echo "$obj: has section groups"
    status=1
  fi
  if echo "$sections" | grep -Eq "\.init_array|\.ctors|\.preinit_array"; then
    echo "$obj: has start-up initialisers"
    status=1
  fi
  [ $status -eq 0 ] && echo "$obj: only fdtune_isa_$level global, no groups, no initialisers"
done
exit $status
