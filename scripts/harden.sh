#!/usr/bin/env bash
# CI's hardening stage, after the test command (.ci/run): the in-process tests under ASan+UBSan
# and TSan (scripts/sanitize.sh, build-asan and build-tsan) and a short fuzz run of every parser
# over its seeds, which include the inputs of past findings (scripts/fuzz.sh, build-fuzz): a
# regression guard, not a campaign. Installs clang-16 and the sanitizer runtimes (setup.sh --tests).
#   bash scripts/harden.sh        R2D_CI_FUZZ_SECONDS per fuzz target (default 20)
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh --tests
t0=$(date +%s)
bash scripts/sanitize.sh
t1=$(date +%s)
R2D_FUZZ_PARALLEL=2 bash scripts/fuzz.sh "${R2D_CI_FUZZ_SECONDS:-20}"
t2=$(date +%s)
echo "hardening: sanitizers $((t1 - t0)) s, fuzz smoke $((t2 - t1)) s"
