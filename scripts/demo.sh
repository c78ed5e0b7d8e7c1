#!/usr/bin/env bash
# The main job, for now: start a simulated UTM-30LX and stream its scans through the driver,
# one line per second (rate, sensor stamp, host time of step 0, clock offset, a few ranges,
# counters). Installs missing dependencies first (scripts/setup.sh, idempotent).
#
#   scripts/demo.sh [SECONDS] [--pty] [-- extra r2dscan options]
#
# Builds into build/ if needed, starts build/sim/r2dsim on a free TCP port (or a pty with
# --pty), waits for its "ready" line, runs build/tools/r2dscan for SECONDS (default 10), then
# stops the simulator cleanly.
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
build="${R2D_BUILD_DIR:-$root/build}"
seconds=10
use_pty=0
extra=()
while [ $# -gt 0 ]; do
  case "$1" in
    --pty) use_pty=1 ;;
    --) shift; extra=("$@"); break ;;
    ''|*[!0-9]*) echo "demo: unknown argument '$1' (usage: demo.sh [SECONDS] [--pty] [-- r2dscan options])" >&2; exit 2 ;;
    *) seconds="$1" ;;
  esac
  shift
done

bash "$root/scripts/setup.sh"
if [ ! -f "$build/build.ninja" ]; then
  cmake -S "$root" -B "$build" -G Ninja
fi
cmake --build "$build" -j2 --target r2dsim r2dscan

work="$(mktemp -d "${TMPDIR:-/tmp}/r2d-demo.XXXXXX")"
sim_pid=""
cleanup() {
  if [ -n "$sim_pid" ] && kill -0 "$sim_pid" 2>/dev/null; then
    kill -TERM "$sim_pid" 2>/dev/null || true
    for _ in $(seq 50); do kill -0 "$sim_pid" 2>/dev/null || break; sleep 0.1; done
    kill -KILL "$sim_pid" 2>/dev/null || true
    wait "$sim_pid" 2>/dev/null || true
  fi
  rm -rf "$work"
}
trap cleanup EXIT INT TERM

sim_args=(--config "$root/config/sim/utm30lx-room.toml")
if [ "$use_pty" = 1 ]; then
  sim_args+=(--pty "$work/utm30lx" --no-tcp)
else
  sim_args+=(--tcp 127.0.0.1:0)
fi

"$build/sim/r2dsim" "${sim_args[@]}" > "$work/stdout" 2> "$work/r2dsim.log" &
sim_pid=$!

# The simulator prints one "ready ..." line on stdout once it listens. (A regular file rather
# than a pipe, so that nothing it prints later can hit a closed pipe.)
ready=""
for _ in $(seq 100); do
  ready="$(grep -m1 '^ready ' "$work/stdout" || true)"
  [ -n "$ready" ] && break
  if ! kill -0 "$sim_pid" 2>/dev/null; then break; fi
  sleep 0.1
done
if [ -z "$ready" ]; then
  echo "demo: r2dsim did not report ready within 10 s; its log:" >&2
  cat "$work/r2dsim.log" >&2 || true
  exit 1
fi
echo "demo: $ready"

if [ "$use_pty" = 1 ]; then
  target=(--device "$(sed -n 's/.*pty=\([^ ]*\).*/\1/p' <<<"$ready")")
else
  target=(--tcp "$(sed -n 's/.*tcp=\([^ ]*\).*/\1/p' <<<"$ready")")
fi

status=0
"$build/tools/r2dscan" "${target[@]}" --seconds "$seconds" --intensity "${extra[@]}" || status=$?
exit "$status"
