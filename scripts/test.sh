#!/usr/bin/env bash
# The whole test suite from a fresh Debian 12 checkout (what CI runs): install what is missing,
# then one build checked three ways at once -- every target (benchmarks included) compiled with
# warnings as errors at -O2, and all of lensqc's own code with AddressSanitizer and
# UndefinedBehaviorSanitizer (test and benchmark drivers link the sanitizer runtime but are not
# instrumented themselves: cmake/LensqcTarget.cmake) -- and the whole CTest suite run under the
# sanitizers, the renderer's tests included. Ninja, unity-built test programs and precompiled
# third-party headers keep it near 30 minutes on CI's 2 cores (docs/measurements.md).
# scripts/build.sh is the plain build the other commands use; scripts/sanitize.sh builds a
# separate -O1 sanitizer tree for a developer's quick look.
# LENSQC_SANITIZE=0 makes it a plain build (faster tests, no sanitizers).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-deps.sh
sanitize=${LENSQC_SANITIZE:-1}
if [ "$sanitize" = 1 ]; then
  # Leaks inside Mesa's llvmpipe and OpenCASCADE's static caches are reported by LeakSanitizer
  # but are not ours: leak detection is off (ASan still catches use-after-free and overflows).
  # Test programs are listed when CTest runs them (DISCOVERY_MODE PRE_TEST): set before it.
  export ASAN_OPTIONS=detect_leaks=0:abort_on_error=1
  export UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1
  build=build-ci
  on=ON
else
  build=build-ci-plain
  on=OFF
fi
# -O2, not Release's -O3: less inlining to compile under the sanitizers' instrumentation, and
# the same arithmetic (ISO C++ mode contracts no floating-point expressions at either level).
# Ninja starts a target's compiles before the libraries it links are built, which keeps both cores
# of a CI machine busy (Make waits for each library); a tree configured earlier keeps its generator.
generator=()
[ -e "$build/CMakeCache.txt" ] || generator=(-G Ninja)
cmake "${generator[@]}" -S . -B "$build" -DCMAKE_BUILD_TYPE=Release -DCMAKE_CXX_FLAGS_RELEASE="-O2 -DNDEBUG" \
  -DLENSQC_WERROR=ON -DLENSQC_SANITIZE=$on
cmake --build "$build" -j "$(nproc)"
ctest --test-dir "$build" --output-on-failure -j "$(nproc)" --timeout 1200
