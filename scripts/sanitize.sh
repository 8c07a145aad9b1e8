#!/usr/bin/env bash
# Builds lensqc with AddressSanitizer and UndefinedBehaviorSanitizer (gcc) into build-asan/, runs
# the whole unit-test suite and an end-to-end check and batch on the samples under them.
# Leaks inside Mesa's llvmpipe and OpenCASCADE's static caches are reported by LeakSanitizer but
# are not ours: leak detection is off here (ASan still catches use-after-free and overflows).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-deps.sh
flags="-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined"
# Set before the build: CTest's test discovery runs the test programs at build time.
export ASAN_OPTIONS=detect_leaks=0:abort_on_error=1
export UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1
# Warnings are judged by the ordinary build (scripts/build.sh); sanitizer builds can add
# optimiser-dependent ones.
cmake -S . -B build-asan -DCMAKE_BUILD_TYPE=RelWithDebInfo -DLENSQC_BUILD_BENCH=OFF \
  -DCMAKE_CXX_FLAGS="$flags" -DCMAKE_EXE_LINKER_FLAGS="-fsanitize=address,undefined"
cmake --build build-asan -j "$(nproc)"
ctest --test-dir build-asan --output-on-failure -j "$(nproc)" --timeout 1200
lensqc=build-asan/src/cli/lensqc
out=$(mktemp -d)
status=0
$lensqc check --quiet --design samples/pal/design.step --measured samples/pal/measured.xyz \
  --probe-radius 1 --index 1.53 --out "$out/check" || status=$?
[ "$status" -le 1 ] || { echo "sanitize: check failed with exit $status" >&2; exit 1; }
printf 'lens_id,design,measured\n' > "$out/manifest.csv"
for s in pal toric asphere sphere; do
  printf '%s,%s,%s\n' "$s" "$PWD/samples/$s/design.step" "$PWD/samples/$s/measured.xyz" >> "$out/manifest.csv"
done
status=0
$lensqc batch --quiet --manifest "$out/manifest.csv" --probe-radius 1 --index 1.53 \
  --out "$out/batch" || status=$?
[ "$status" -le 1 ] || { echo "sanitize: batch failed with exit $status" >&2; exit 1; }
rm -rf "$out"
echo "sanitize: unit tests, check and batch ran clean under ASan and UBSan"
