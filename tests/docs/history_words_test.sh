#!/usr/bin/env bash
# Docs, code, tests and benchmark text describe the software, not the history of its making.
# Fails on words that narrate that history: numbered tickets or work sessions, work periods,
# sprints, the virtual machines it was measured on (the patterns below). Git keeps the history;
# BENCHMARKS.md states each table's machine as
# hardware (CPU, cores). A genuine software meaning that matches a pattern goes into ALLOW below.
# Usage: history_words_test.sh [SOURCE_DIR]   (default: the repository holding this script)
set -uo pipefail
src=${1:-"$(cd "$(dirname "$0")/../.." && pwd)"}
cd "$src" || exit 2

# Case-insensitive patterns (extended regular expressions).
patterns_i=(
  '\bissues? ?#?[0-9]+'                          # the word, an optional #, a number
  '\bissue-[a-z]'                                # issue-cleanup (a note's name)
  '(^|[^&[:alnum:]#/_-])#[0-9]+\b'               # #12 (a ticket or pull request); not &#12; or ##
  '\bsessions? ?-?[0-9]+'                        # the word, an optional hyphen, a number
  '\b(this|last|previous|earlier|next) session\b'
  '\bwork periods?\b'
  '\b(sprint|milestone|iteration) ?[0-9]+ of the work\b'
  '\bsprints? ?[0-9]+'
  '\bvirtual machines?\b'
  '\bthis (machine|box|host)\b'
  '\b(sdp-split|srv-app|srv-net)\b'              # the names of the work's branches
)
# Case-sensitive patterns: the upper-case abbreviation as a word (lower case is a variable, e.g. F_vm).
patterns_c=(
  '\bVMs?\b'
)
# Genuine meanings that match a pattern: extended regular expressions over "path:line:text".
ALLOW=(
  '^tests/docs/history_words_test\.sh:'          # this check's own patterns
  '^[^:]+\.(cpp|js|css|html):[0-9]+:.*#[0-9a-fA-F]{3}([0-9a-fA-F]{3})?\\?[";]'  # colours: "#444", #999;
)

if git rev-parse --is-inside-work-tree >/dev/null 2>&1; then
  mapfile -t files < <(git ls-files)
else  # an exported tree without .git
  mapfile -t files < <(find . -path ./.git -prune -o -path './build*' -prune -o -type f -print | sed 's|^\./||')
fi
# Text that is data, not prose: the golden numbers and vendored files.
keep=()
for f in "${files[@]}"; do
  case "$f" in
    tests/golden/*.json | */third_party/* | web/vendor/* | *.mat | *.png | *.ico) ;;
    *) [[ -f "$f" ]] && keep+=("$f") ;;
  esac
done
if ((${#keep[@]} == 0)); then
  echo "history_words_test: no files found under $src" >&2
  exit 2
fi

args_i=() args_c=()
for p in "${patterns_i[@]}"; do args_i+=(-e "$p"); done
for p in "${patterns_c[@]}"; do args_c+=(-e "$p"); done
hits=$({
  printf '%s\0' "${keep[@]}" | xargs -0 grep -nHIiE "${args_i[@]}" --
  printf '%s\0' "${keep[@]}" | xargs -0 grep -nHIE "${args_c[@]}" --
} | sort -u)
for a in "${ALLOW[@]}"; do
  [[ -z "$hits" ]] && break
  hits=$(grep -vE "$a" <<<"$hits" || true)
done

if [[ -n "$hits" ]]; then
  echo "history words found (describe the software instead; git keeps the history):"
  echo "$hits"
  echo "$(wc -l <<<"$hits") line(s)"
  exit 1
fi
echo "history_words_test: ${#keep[@]} files clean"
