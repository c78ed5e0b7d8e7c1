#!/usr/bin/env bash
# Builds the libFuzzer targets (fuzz/, clang-16, ASan+UBSan) in build-fuzz and runs each for
# SECONDS (default 60) on a copy of its seeds kept in build-fuzz/corpus/<target>, then prints per
# target: executions, coverage (cov, ft), corpus size and findings. Exits non-zero on a finding;
# the input is kept in build-fuzz/findings/<target>/ (replay it: build-fuzz/fuzz/<target> FILE).
#   scripts/fuzz.sh [SECONDS] [TARGET...]        (default: every target, one after the other)
# R2D_FUZZ_PARALLEL=2 runs two targets at a time; R2D_FUZZ_MAX_LEN overrides libFuzzer's -max_len.
set -euo pipefail
cd "$(dirname "$0")/.."
seconds=${1:-60}
shift || true

bash scripts/setup.sh --tests
build=build-fuzz
cmake -S . -B "$build" -G Ninja -DR2D_BUILD_FUZZ=ON -DCMAKE_CXX_COMPILER=clang++-16 \
  -DCMAKE_BUILD_TYPE=Release -DCMAKE_CXX_FLAGS_RELEASE="-O1 -g0" \
  -DR2D_BUILD_TESTS=OFF -DR2D_BUILD_BENCH=OFF -DR2D_BUILD_INTEROP=OFF >/dev/null
cmake --build "$build" -j2 --target r2d_fuzzers

all=(fuzz_scip_decoder fuzz_ptu_decoder fuzz_control_request fuzz_cloud_decoder fuzz_daemon_config
     fuzz_sim_config fuzz_state_file fuzz_sweep_file fuzz_bytelog fuzz_installation_json)
targets=("$@")
[ ${#targets[@]} -gt 0 ] || targets=("${all[@]}")

# Seeds: the committed ones, the generated ones, the shipped configurations for the TOML readers.
"$build/fuzz/fuzz_seeds" "$build/seeds"
for t in "${targets[@]}"; do
  # The findings of the previous run go to findings-previous/, so the count is this run's.
  if [ -d "$build/findings/$t" ]; then
    mkdir -p "$build/findings-previous"
    rm -rf "$build/findings-previous/$t"
    mv "$build/findings/$t" "$build/findings-previous/$t"
  fi
  mkdir -p "$build/corpus/$t" "$build/findings/$t" "$build/logs"
  for d in "fuzz/corpus/$t" "$build/seeds/$t"; do
    [ -d "$d" ] && cp -n "$d"/* "$build/corpus/$t"/ 2>/dev/null || true
  done
done
for t in fuzz_daemon_config fuzz_sim_config; do
  [ -d "$build/corpus/$t" ] || continue
  for f in config/*.toml config/sim/*.toml; do cp -n "$f" "$build/corpus/$t/$(basename "$f")"; done
done

run_one() {
  local t=$1 dict=()
  [ -f "fuzz/dict/$t.dict" ] && dict=(-dict="fuzz/dict/$t.dict")
  local max_len=()
  [ -n "${R2D_FUZZ_MAX_LEN:-}" ] && max_len=(-max_len="$R2D_FUZZ_MAX_LEN")
  # -rss_limit_mb: the 2 GB default; -timeout: a slow input is a finding too.
  "$build/fuzz/$t" -max_total_time="$seconds" -print_final_stats=1 -timeout=25 -rss_limit_mb=2048 \
    -artifact_prefix="$build/findings/$t/" "${dict[@]}" "${max_len[@]}" "$build/corpus/$t" \
    >"$build/logs/$t.log" 2>&1 || true
}

parallel=${R2D_FUZZ_PARALLEL:-1}
running=0
for t in "${targets[@]}"; do
  echo "fuzz: $t for ${seconds}s"
  run_one "$t" &
  running=$((running + 1))
  if [ "$running" -ge "$parallel" ]; then wait -n || true; running=$((running - 1)); fi
done
wait

status=0
printf '%-24s %12s %8s %8s %8s %9s\n' target executions cov ft corpus findings
for t in "${targets[@]}"; do
  log="$build/logs/$t.log"
  execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -1)
  last=$(grep -E '^#[0-9]+' "$log" | grep -E 'cov: ' | tail -1)
  cov=$(sed -n 's/.* cov: \([0-9]*\).*/\1/p' <<<"$last")
  ft=$(sed -n 's/.* ft: \([0-9]*\).*/\1/p' <<<"$last")
  corpus=$(find "$build/corpus/$t" -type f | wc -l)
  findings=$(find "$build/findings/$t" -type f | wc -l)
  printf '%-24s %12s %8s %8s %8s %9s\n' "$t" "${execs:-?}" "${cov:-?}" "${ft:-?}" "$corpus" "$findings"
  if [ "$findings" -gt 0 ]; then
    status=1
    grep -m1 -E 'property violated|ERROR: (AddressSanitizer|libFuzzer|LeakSanitizer)|runtime error' "$log" | sed "s/^/  $t: /" || true
    find "$build/findings/$t" -type f | sed "s/^/  kept: /"
  fi
done
exit "$status"
