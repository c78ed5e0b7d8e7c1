#!/usr/bin/env bash
# Installs the dependencies (when missing), builds everything with warnings as errors, and runs the
# whole test suite with ctest, then the in-process tests again under ASan+UBSan and TSan
# (scripts/sanitize.sh). This is exactly what CI runs (.ci/run).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh --tests
cmake -S . -B build -G Ninja -DR2D_WERROR=ON
cmake --build build -j2
ctest --test-dir build --output-on-failure -j2 --timeout 600
bash scripts/sanitize.sh
# A short fuzz run of every parser (scripts/fuzz.sh, clang-16 + libFuzzer, build-fuzz): a
# regression guard over the seeds, which include the inputs of past findings, not a campaign.
R2D_FUZZ_PARALLEL=2 bash scripts/fuzz.sh "${R2D_CI_FUZZ_SECONDS:-20}"
