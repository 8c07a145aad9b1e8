#!/usr/bin/env bash
# The whole test suite from a fresh Debian 12 checkout: install what is missing, build, run CTest.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-deps.sh
bash scripts/build.sh
ctest --test-dir build --output-on-failure -j "$(nproc)" --timeout 600
