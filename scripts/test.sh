#!/usr/bin/env bash
# The README's test command: installs what is missing (scripts/setup.sh), configures build/ with
# warnings as errors and without debug information (a third of the compile time; reconfigure
# with -DR2D_DEBUG_INFO=ON for a debugger), builds everything (the benchmarks too, so that every
# program keeps compiling warning-free), runs the whole suite with ctest, and prints how long each
# step took and the slowest compiles. For a quicker loop, `cmake --build build --target r2d_tests`
# builds only what the suite runs.
# ctest runs up to 6 tests per core: a test that computes takes a core, a real-time one (waiting on
# r2dsim and r2dlidard children) one of four slots per core, a real-time one that asserts timing
# half a core as well; the executables with the longest cases start first (tests/CMakeLists.txt,
# "Scheduling").
# CI (.ci/run) runs this, then the hardening stage (scripts/harden.sh).
#   bash scripts/test.sh [ctest arguments…]     e.g. -R scip, -L inproc
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
cores=$(nproc)
now() { date +%s.%N; }
t0=$(now)
cmake -S . -B build -G Ninja -DR2D_WERROR=ON -DR2D_DEBUG_INFO=OFF
t1=$(now)
cmake --build build -j"$cores"
t2=$(now)
status=0
ctest --test-dir build --output-on-failure -j$((6 * cores)) --timeout 600 \
  --resource-spec-file "$PWD/build/tests/ctest-resources.json" "$@" || status=$?
t3=$(now)
bash scripts/build_figures.sh build "$t0" "$t1" "$t2" "$t3"
exit "$status"
