#!/usr/bin/env bash
# Builds lensqc with AddressSanitizer and UndefinedBehaviorSanitizer (gcc) into build-asan/, runs
# the unit-test suite and an end-to-end check and batch on the samples under them.
# Leaks inside Mesa's llvmpipe and OpenCASCADE's static caches are reported by LeakSanitizer but
# are not ours: leak detection is off here (ASan still catches use-after-free and overflows).
# What it leaves out, and why it still checks what it did:
# - the benchmarks (they assert nothing);
# - the tests labelled `renderer` (tests/render/CMakeLists.txt): they check the depths Mesa's
#   software rasteriser draws, code the sanitizers do not instrument; the ordinary build runs
#   them, and every test of our own renderer code (upload, cache, read-back, threads) runs here.
# It compiles at -O1 -g1: ASan's own recommendation, fast to compile, with line numbers in every
# report. LENSQC_ASAN_TARGETS="core_test ..." builds and runs only those test programs (a quick
# proof that the set-up works); the end-to-end part then needs the lensqc target among them.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-deps.sh
flags="-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined"
# Test programs are listed when CTest runs (DISCOVERY_MODE PRE_TEST): set the options before it.
export ASAN_OPTIONS=detect_leaks=0:abort_on_error=1
export UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1
# Warnings are judged by the ordinary build (scripts/build.sh); sanitizer builds can add
# optimiser-dependent ones.
cmake -S . -B build-asan -DCMAKE_BUILD_TYPE=RelWithDebInfo -DLENSQC_BUILD_BENCH=OFF \
  -DCMAKE_CXX_FLAGS_RELWITHDEBINFO="-O1 -g1 -DNDEBUG" \
  -DCMAKE_CXX_FLAGS="$flags" -DCMAKE_EXE_LINKER_FLAGS="-fsanitize=address,undefined"
if [ -z "${LENSQC_ASAN_TARGETS:-}" ]; then
  cmake --build build-asan -j "$(nproc)"
  ctest --test-dir build-asan --output-on-failure -j "$(nproc)" --timeout 1200 -LE renderer
else
  # Each GoogleTest program's tests carry its name as a CTest label (tests/CMakeLists.txt).
  read -r -a targets <<<"$LENSQC_ASAN_TARGETS"
  cmake --build build-asan -j "$(nproc)" --target "${targets[@]}"
  for t in "${targets[@]}"; do
    [ "$t" = lensqc ] && continue
    ctest --test-dir build-asan --output-on-failure -j "$(nproc)" --timeout 1200 -LE renderer \
      -L "^$t\$" --no-tests=error
  done
  case " ${targets[*]} " in
    *" lensqc "*) ;;
    *) echo "sanitize: ${targets[*]} ran clean under ASan and UBSan"; exit 0 ;;
  esac
fi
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
