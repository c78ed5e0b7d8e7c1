#!/usr/bin/env bash
# The main job on the simulator, for now (the daemon comes with issue 5): calibrate the simulated
# rig. r2dsim synthesises one 360° sweep of config/sim/rig.toml's rig — a UTM-30LX with the
# paper's 3.75° bias and a few millimetres of mount offset on a PTU-D48E panning at 20°/s, every
# ray cast at its own instant, the pan angle as the PTU's encoder reports it — and writes it as a
# sweep file; r2dcalib then runs the three pipelines (uncalibrated, paper, joint) on it and prints
# each one's parameters with standard deviations beside the simulator's truth, and the ceiling's
# quality metrics. Installs missing dependencies first (scripts/setup.sh, idempotent).
#
#   scripts/demo.sh [--seed N]
#   scripts/demo.sh --stream [SECONDS] [--pty] [-- extra r2dscan options]
#
# --stream is the earlier demo: a simulated UTM-30LX streamed through the driver for SECONDS
# (default 10), one line per second (rate, sensor stamp, host time of step 0, clock offset, a few
# ranges, counters), over TCP or (--pty) a pseudo-terminal.
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
build="${R2D_BUILD_DIR:-$root/build}"
seconds=10
use_pty=0
stream=0
seed=1
extra=()
usage="usage: demo.sh [--seed N] | demo.sh --stream [SECONDS] [--pty] [-- r2dscan options]"
while [ $# -gt 0 ]; do
  case "$1" in
    --stream) stream=1 ;;
    --seed) shift; seed="${1:-}"; case "$seed" in ''|*[!0-9]*) echo "demo: --seed needs a number ($usage)" >&2; exit 2 ;; esac ;;
    --pty) use_pty=1 ;;
    --) shift; extra=("$@"); break ;;
    ''|*[!0-9]*) echo "demo: unknown argument '$1' ($usage)" >&2; exit 2 ;;
    *) seconds="$1" ;;
  esac
  shift
done

bash "$root/scripts/setup.sh"
if [ ! -f "$build/build.ninja" ]; then
  cmake -S "$root" -B "$build" -G Ninja
fi

if [ "$stream" = 0 ]; then
  cmake --build "$build" -j2 --target r2dsim r2dcalib
  work="$(mktemp -d "${TMPDIR:-/tmp}/r2d-demo.XXXXXX")"
  trap 'rm -rf "$work"' EXIT INT TERM
  "$build/sim/r2dsim" sweep --config "$root/config/sim/rig.toml" --seed "$seed" --out "$work/sweep.r2dsweep"
  status=0
  for pipeline in uncalibrated paper joint; do
    echo
    "$build/tools/r2dcalib" "$work/sweep.r2dsweep" --pipeline "$pipeline" --json "$work/$pipeline.json" || status=$?
  done
  exit "$status"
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
