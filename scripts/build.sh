#!/usr/bin/env bash
# Configures and builds lensqc into build/ (Release). Warnings are shown but do not stop this
# build (a newer compiler may warn where ours did not); CI's build (scripts/test.sh) treats them
# as errors. LENSQC_WERROR=ON makes them errors here too.
set -euo pipefail
cd "$(dirname "$0")/.."
jobs=$(nproc)
# Ninja keeps every core busy (Make waits for each library); a tree configured earlier keeps its
# generator.
generator=()
[ -e build/CMakeCache.txt ] || generator=(-G Ninja)
cmake "${generator[@]}" -S . -B build -DCMAKE_BUILD_TYPE=Release -DLENSQC_WERROR="${LENSQC_WERROR:-OFF}"
cmake --build build -j "$jobs"
