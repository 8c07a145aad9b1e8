#!/usr/bin/env bash
# Configures and builds lensqc into build/ (Release, warnings as errors).
set -euo pipefail
cd "$(dirname "$0")/.."
jobs=$(nproc)
cmake -S . -B build -DCMAKE_BUILD_TYPE=Release -DLENSQC_WERROR=ON
cmake --build build -j "$jobs"
