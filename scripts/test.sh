#!/usr/bin/env bash
# The whole test suite from a fresh Debian 12 checkout: install what is missing, build with
# warnings as errors, run CTest; then build again with AddressSanitizer and UndefinedBehavior-
# Sanitizer and run the suite, an end-to-end check and a batch under them (scripts/sanitize.sh).
# LENSQC_SKIP_SANITIZE=1 skips the sanitizer part (it roughly triples the time).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-deps.sh
bash scripts/build.sh
ctest --test-dir build --output-on-failure -j "$(nproc)" --timeout 600
if [ "${LENSQC_SKIP_SANITIZE:-0}" != 1 ]; then
  bash scripts/sanitize.sh
fi
