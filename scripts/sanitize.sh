#!/usr/bin/env bash
# Builds the in-process tests under sanitizers and runs them with ctest (CI runs this after the
# normal suite, from scripts/test.sh):
#   asan  ASan + UBSan (leaks included) over every test labelled inproc or threads, in build-asan
#   tsan  TSan over the tests labelled threads (the daemon's worker, its USB hotplug thread, the
#         control server with clients on other threads), in build-tsan
# The labels and the targets that build each group are defined in tests/CMakeLists.txt. Tests that
# run project programs as children (label process) stay with the normal build: they are real time,
# and their programs would all have to be rebuilt here.
#
#   bash scripts/sanitize.sh [asan|tsan|all]      (default all)
#
# Environment: R2D_SANITIZE_CXX picks the compiler (default clang++-16: its UBSan compiles in
# about two thirds of GCC 12's time at -O1, and its UBSan checks more); CMAKE_CXX_COMPILER_LAUNCHER=ccache
# is honoured by CMake itself; extra ctest arguments go in R2D_SANITIZE_CTEST_ARGS (e.g. "-R worker").
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)
what=${1:-all}
case "$what" in asan | tsan | all) ;; *)
  echo "usage: $0 [asan|tsan|all]" >&2
  exit 2
  ;;
esac
cxx=${R2D_SANITIZE_CXX:-clang++-16}
supp="$root/scripts/sanitize"
# clang's runtimes print bare addresses without llvm-symbolizer (GCC's symbolize themselves).
symbolizer=$(command -v llvm-symbolizer-16 || command -v llvm-symbolizer || true)
sym=${symbolizer:+:external_symbolizer_path=$symbolizer}

# Reports stop the test at the first error with a stack; leaks are errors. The suppression files
# hold only third-party false positives, each entry with its reason.
export ASAN_OPTIONS="halt_on_error=1:abort_on_error=0:detect_leaks=1:print_stacktrace=1:detect_stack_use_after_return=1:check_initialization_order=1:strict_init_order=1:strict_string_checks=1$sym"
export UBSAN_OPTIONS="halt_on_error=1:print_stacktrace=1:report_error_type=1:suppressions=$supp/ubsan.supp$sym"
export LSAN_OPTIONS="suppressions=$supp/lsan.supp:print_suppressions=0"
export TSAN_OPTIONS="halt_on_error=1:second_deadlock_stack=1:suppressions=$supp/tsan.supp$sym"

# One sanitized tree: -O1 keeps the tests fast enough at a fraction of -O2's compile time, -g1 is
# enough for file:line in stacks, asserts stay on. Warnings are the normal build's business (GCC's
# flow warnings are unreliable under instrumentation), and nothing but the tests is built.
run_stage() {
  local name=$1 sanitizers=$2 target=$3 labels=$4
  local dir="$root/build-$name"
  local t0 t1 t2
  t0=$(date +%s)
  cmake -S "$root" -B "$dir" -G Ninja -DCMAKE_CXX_COMPILER="$cxx" \
    -DCMAKE_BUILD_TYPE=Sanitize -DCMAKE_CXX_FLAGS_SANITIZE="-O1 -g1" \
    -DR2D_SANITIZE="$sanitizers" -DR2D_WERROR=OFF -DR2D_BUILD_BENCH=OFF -DR2D_BUILD_INTEROP=OFF >/dev/null
  cmake --build "$dir" -j2 --target "$target"
  t1=$(date +%s)
  # shellcheck disable=SC2086 # word splitting of the extra arguments is wanted
  ctest --test-dir "$dir" --output-on-failure -j2 --timeout 600 -L "$labels" ${R2D_SANITIZE_CTEST_ARGS:-}
  t2=$(date +%s)
  echo "sanitize $name ($sanitizers, $cxx): build $((t1 - t0)) s, tests $((t2 - t1)) s"
}

if [ "$what" = asan ] || [ "$what" = all ]; then
  run_stage asan address,undefined r2d_inproc_tests '^(inproc|threads)$'
fi
if [ "$what" = tsan ] || [ "$what" = all ]; then
  run_stage tsan thread r2d_thread_tests '^threads$'
fi
