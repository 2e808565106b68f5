#!/usr/bin/env bash
# Checks docker/Dockerfile without a Docker engine: every RUN step calls only scripts that CI itself
# runs (.ci/run and the scripts it calls, followed transitively), each of which exists, or creates
# the image's user (useradd, groupadd, `install -d` of its directories). Also: a non-root USER, a
# HEALTHCHECK by `fdtune healthcheck`, a VOLUME, Debian 12 bases.
#   dockerfile_check.sh REPO_ROOT [DOCKERFILE]     prints "ok" or one "FAIL: ..." line per problem
set -euo pipefail
root="${1:?usage: dockerfile_check.sh REPO_ROOT [DOCKERFILE]}"
cd "$root"
dockerfile="${2:-docker/Dockerfile}"
[[ -f "$dockerfile" ]] || { echo "FAIL: $dockerfile does not exist"; exit 1; }
failures=0
fail() { echo "FAIL: $*"; failures=$((failures + 1)); }

# The scripts CI runs.
declare -A ci=()
queue=(.ci/run)
while ((${#queue[@]})); do
  file=${queue[0]}
  queue=("${queue[@]:1}")
  for s in $(grep -v '^[[:space:]]*#' "$file" | grep -oE 'scripts/[A-Za-z0-9_.-]+\.sh' | sort -u); do
    [[ -n "${ci[$s]:-}" ]] && continue
    [[ -f "$s" ]] || { fail "$file calls $s, which does not exist"; continue; }
    ci[$s]=1
    queue+=("$s")
  done
done
((${#ci[@]} > 0)) || fail ".ci/run calls no scripts/*.sh"

# The Dockerfile's instructions, continuation lines joined, comments dropped.
instructions=()
current=""
while IFS= read -r line || [[ -n "$line" ]]; do
  [[ -z "$current" && "$line" =~ ^[[:space:]]*(#|$) ]] && continue
  if [[ "$line" =~ \\[[:space:]]*$ ]]; then
    current+="${line%\\*} "
    continue
  fi
  instructions+=("$current$line")
  current=""
done <"$dockerfile"
[[ -z "$current" ]] || instructions+=("$current")

runs=0
user=""
health=""
volume=""
for ins in "${instructions[@]}"; do
  keyword=$(awk '{print toupper($1)}' <<<"$ins")
  rest=$(sed -E 's/^[[:space:]]*[A-Za-z]+[[:space:]]*//' <<<"$ins")
  case "$keyword" in
    FROM) [[ "$rest" =~ ^debian:12(-slim)?([[:space:]]|$) ]] || fail "FROM $rest: expected a debian:12 base" ;;
    USER) user="$rest" ;;
    HEALTHCHECK) health="$rest" ;;
    VOLUME) volume="$rest" ;;
    RUN)
      runs=$((runs + 1))
      [[ "$rest" == \[* ]] && { fail "RUN $rest: exec form; use the shell form"; continue; }
      # One command per &&, ||, ;, | or newline-separated part.
      while IFS= read -r cmd; do
        read -r -a words <<<"$cmd"
        i=0
        while ((i < ${#words[@]})) && [[ "${words[i]}" =~ ^[A-Za-z_][A-Za-z0-9_]*= ]]; do i=$((i + 1)); done
        ((i < ${#words[@]})) || continue
        program="${words[i]}"
        if [[ "$program" =~ (^|/)(scripts/[A-Za-z0-9_.-]+\.sh)$ ]]; then
          script="${BASH_REMATCH[2]}"
          [[ -f "$script" ]] || fail "RUN calls $script, which does not exist"
          [[ -n "${ci[$script]:-}" ]] || fail "RUN calls $script, which CI (.ci/run) does not run"
        elif [[ "$program" == useradd || "$program" == groupadd ]]; then
          :
        elif [[ "$program" == install && "${words[i + 1]:-}" == -d ]]; then
          :
        else
          fail "RUN runs '$program' ($cmd): only CI's scripts and user creation are allowed"
        fi
      done < <(sed -E 's/(&&|\|\||;|\|)/\n/g' <<<"$rest")
      ;;
  esac
done
((runs > 0)) || fail "no RUN step"
[[ -n "$user" && "$user" != root && "$user" != 0 && "$user" != 0:* && "$user" != root:* ]] || fail "USER: the final user must not be root (got '${user}')"
[[ "$health" =~ CMD.*fdtune\"?,?[[:space:]]*\"?healthcheck ]] || fail "HEALTHCHECK: expected one that runs 'fdtune healthcheck' (got '${health}')"
[[ -n "$volume" ]] || fail "VOLUME: the workspace must be on a volume"

if ((failures > 0)); then exit 1; fi
echo "ok: $runs RUN steps call only ${!ci[*]} or create the user"
