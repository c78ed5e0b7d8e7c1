#!/usr/bin/env bash
# The main job on the simulator: r2dlidard calibrating and capturing with the simulated rig.
#   1. r2dsim runs config/sim/rig.toml's rig in real time: a UTM-30LX with the paper's 3.75° bias,
#      a few millimetres of mount offset, an 8 mm range offset and (here) scans stamped 2 ms late,
#      mounted on a PTU-D48E, both on TCP, every ray cast from the pose at its own instant; it
#      writes the rig's truth.
#   2. r2dlidard connects to both devices (the same daemon as on the robot, with a configuration
#      that points it at the simulator).
#   3. r2dctl asks for a calibration: two 360° sweeps, at 20 and at 60°/s ([calibration]
#      pan_speeds_deg_s: two speeds make the timing offset observable), then the joint pipeline;
#      the recovered parameters are printed beside the simulator's truth.
#   4. Capture: the online bias stage re-estimates α after every sweep (tilt mode: the PTU's tilt
#      is set to −α); one whole sweep's corrected cloud is written as a binary PLY file.
# Installs missing dependencies first (scripts/setup.sh, idempotent). About two minutes.
#
#   scripts/demo.sh [--out DIR] [--speed DEG_S]
#   scripts/demo.sh --offline [--seed N]      one synthetic sweep file, r2dcalib's three pipelines
#   scripts/demo.sh --stream [SECONDS] [--pty] [-- extra r2dscan options]   the LIDAR alone
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
build="${R2D_BUILD_DIR:-$root/build}"
out="$build/demo"
speed=20
job=daemon
seconds=10
use_pty=0
seed=1
extra=()
usage="usage: demo.sh [--out DIR] [--speed DEG_S] | demo.sh --offline [--seed N] | demo.sh --stream [SECONDS] [--pty] [-- r2dscan options]"
number() { case "$2" in ''|*[!0-9.]*) echo "demo: $1 needs a number ($usage)" >&2; exit 2 ;; esac; }
while [ $# -gt 0 ]; do
  case "$1" in
    --offline) job=offline ;;
    --stream) job=stream ;;
    --out) shift; out="${1:-}"; [ -n "$out" ] || { echo "demo: --out needs a directory" >&2; exit 2; } ;;
    --speed) shift; speed="${1:-}"; number --speed "$speed" ;;
    --seed) shift; seed="${1:-}"; number --seed "$seed" ;;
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

if [ "$job" = offline ]; then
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

if [ "$job" = stream ]; then
  cmake --build "$build" -j2 --target r2dsim r2dscan
else
  cmake --build "$build" -j2 --target r2dsim r2dlidard r2dctl
fi

work="$(mktemp -d "${TMPDIR:-/tmp}/r2d-demo.XXXXXX")"
pids=()
stop_all() {
  # The daemon first (it halts the pan), then the simulator.
  local pid
  for pid in "${pids[@]}"; do
    kill -0 "$pid" 2>/dev/null || continue
    kill -TERM "$pid" 2>/dev/null || true
    for _ in $(seq 100); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
    kill -KILL "$pid" 2>/dev/null || true
    wait "$pid" 2>/dev/null || true
  done
  pids=()
}
cleanup() {
  stop_all
  rm -rf "$work"
}
trap cleanup EXIT INT TERM

fail() {
  echo "demo: $1; the logs:" >&2
  for log in "$work"/*.log; do [ -f "$log" ] && { echo "--- $log" >&2; tail -n 40 "$log" >&2; }; done
  exit 1
}

# Starts r2dsim and waits for its "ready ..." line on stdout (a regular file rather than a pipe,
# so that nothing it prints later can hit a closed pipe).
start_sim() {
  "$build/sim/r2dsim" "$@" > "$work/r2dsim.stdout" 2> "$work/r2dsim.log" &
  pids=("$!" "${pids[@]}")
  ready=""
  for _ in $(seq 100); do
    ready="$(grep -m1 '^ready ' "$work/r2dsim.stdout" || true)"
    [ -n "$ready" ] && break
    kill -0 "${pids[0]}" 2>/dev/null || break
    sleep 0.1
  done
  [ -n "$ready" ] || fail "r2dsim did not report ready within 10 s"
  echo "demo: r2dsim $ready"
}
field() { sed -n "s/.* $1=\([^ ]*\).*/\1/p" <<<" $ready"; }

if [ "$job" = stream ]; then
  if [ "$use_pty" = 1 ]; then
    start_sim --config "$root/config/sim/utm30lx-room.toml" --pty "$work/utm30lx" --no-tcp
    target=(--device "$(field pty)")
  else
    start_sim --config "$root/config/sim/utm30lx-room.toml" --tcp 127.0.0.1:0
    target=(--tcp "$(field tcp)")
  fi
  status=0
  "$build/tools/r2dscan" "${target[@]}" --seconds "$seconds" --intensity "${extra[@]}" || status=$?
  exit "$status"
fi

# ---- the daemon on the simulated rig ------------------------------------------------------------
# The rig with its scans stamped late, for the calibration to find.
sed -e 's/^stamp_latency_ms = 0.0 /stamp_latency_ms = 2.0 /' "$root/config/sim/rig.toml" > "$work/rig.toml"
grep -q '^stamp_latency_ms = 2.0 ' "$work/rig.toml" || fail "config/sim/rig.toml has no stamp_latency_ms = 0.0 line"
start_sim --config "$work/rig.toml" --tcp 127.0.0.1:0 --ptu-tcp 127.0.0.1:0 \
  --rig-truth "$work/rig-truth.json" --log-level warn
lidar="$(field tcp)"
ptu="$(field ptu_tcp)"
[ -n "$lidar" ] && [ -n "$ptu" ] || fail "r2dsim's ready line has no tcp= or ptu_tcp="

# config/sim/r2dlidard-sim.toml with the ports this simulator got and a private socket and state.
socket="$work/r2dlidard.sock"
sed -e "s#tcp://127.0.0.1:10940#tcp://$lidar#" -e "s#tcp://127.0.0.1:4000#tcp://$ptu#" \
    -e "s#^socket = .*#socket = \"$socket\"#" -e "s#^directory = \"/tmp/r2dlidard-sim\".*#directory = \"$work/state\"#" \
    "$root/config/sim/r2dlidard-sim.toml" > "$work/r2dlidard.toml"
sed -i -e 's/^run_at_start = .*/run_at_start = "never"/' "$work/r2dlidard.toml"
# The demo asks for the calibration itself (config/sim/r2dlidard-sim.toml has no [scan] section).
printf '\n[scan]\nstart_mode = "idle"\nspeed_deg_s = %s\n' "$speed" >> "$work/r2dlidard.toml"
"$build/daemon/r2dlidard" --config "$work/r2dlidard.toml" --check-config > /dev/null 2> "$work/check.log" ||
  fail "the generated configuration is not valid"

"$build/daemon/r2dlidard" --config "$work/r2dlidard.toml" 2> "$work/r2dlidard.log" &
pids=("$!" "${pids[@]}")
ctl=("$build/tools/r2dctl" --socket "$socket")
for _ in $(seq 100); do
  "${ctl[@]}" --timeout 1 status > /dev/null 2>&1 && break
  kill -0 "${pids[0]}" 2>/dev/null || fail "r2dlidard ended"
  sleep 0.1
done
"${ctl[@]}" --timeout 1 status > /dev/null 2>&1 || fail "r2dlidard's control socket did not answer within 10 s"
echo "demo: r2dlidard is up (control socket $socket); calibrating: two 360° sweeps, at 20 and 60°/s, then the joint pipeline"

echo
"${ctl[@]}" calibrate --sweeps 2 --wait --truth "$work/rig-truth.json" || fail "the calibration failed"

echo
echo "demo: capture; recording one whole 360° sweep (both halves) of corrected points"
"${ctl[@]}" mode capture > /dev/null
mkdir -p "$out"
"${ctl[@]}" record --sweeps 1 -o "$out/sweep.ply" || fail "recording failed"
echo "demo: wrote $out/sweep.ply ($(du -h "$out/sweep.ply" | cut -f1)): x, y, z in the pan frame (m), intensity, t, scan, beam"
# The recorded sweep's own online bias decision follows it within a moment.
for _ in $(seq 50); do grep -q ' bias: ' "$work/r2dlidard.log" && break; sleep 0.1; done
grep ' bias: ' "$work/r2dlidard.log" | sed -e 's/^.*\] /demo: online /' || echo "demo: no online bias decision yet"
stop_all
echo "demo: r2dlidard stopped cleanly (its log: the last lines)"
tail -n 3 "$work/r2dlidard.log" | sed 's/^/  /'
