#!/usr/bin/env bash
# Builds the libFuzzer harnesses of tests/fuzz with Debian's clang (libFuzzer + AddressSanitizer +
# UndefinedBehaviorSanitizer) into build-fuzz/ and runs each one for a fixed time, two at a time.
#
#   bash scripts/fuzz.sh [--seconds N] [--parallel N] [HARNESS...]
#
# --seconds: run time per harness (default 600); --parallel: harnesses at once (default: cores);
# HARNESS: names from tests/fuzz/CMakeLists.txt (default: all). Each harness starts from its
# committed seeds (tests/fuzz/corpus/NAME) and grows a working corpus in build-fuzz/corpus/NAME;
# findings go to build-fuzz/artifacts/NAME/, logs to build-fuzz/logs/NAME.log. Prints executions
# per harness; exits 1 if any harness found a crash, leak, timeout or memory blow-up.
set -euo pipefail
cd "$(dirname "$0")/.."
seconds=600
parallel=$(nproc)
names=()
while [ $# -gt 0 ]; do
  case "$1" in
    --seconds) seconds=$2; shift 2 ;;
    --parallel) parallel=$2; shift 2 ;;
    -h|--help) sed -n '2,12p' "$0"; exit 0 ;;
    *) names+=("$1"); shift ;;
  esac
done
all=$(sed -n 's/^lensqc_add_fuzzer(\([a-z_]*\) .*/\1/p' tests/fuzz/CMakeLists.txt)
[ ${#names[@]} -gt 0 ] || mapfile -t names <<<"$all"
for n in "${names[@]}"; do
  grep -qx "$n" <<<"$all" || { echo "fuzz: unknown harness '$n' (have: $(echo $all))" >&2; exit 2; }
done

bash scripts/install-deps.sh
command -v clang++-14 >/dev/null || { echo "fuzz: clang++-14 is missing" >&2; exit 2; }
flags="-fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer"
cmake -S . -B build-fuzz -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_CXX_COMPILER=clang++-14 \
  -DLENSQC_BUILD_FUZZERS=ON -DLENSQC_BUILD_BENCH=OFF -DCMAKE_CXX_FLAGS="$flags" \
  -DCMAKE_EXE_LINKER_FLAGS="-fsanitize=address,undefined" >/dev/null
cmake --build build-fuzz -j "$(nproc)" --target $(printf '%s_fuzzer ' "${names[@]}")

export UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1
run_one() {
  local n=$1 dir=build-fuzz
  mkdir -p "$dir/corpus/$n" "$dir/artifacts/$n" "$dir/logs"
  # OpenCASCADE keeps static caches and leaks what a contained crash abandoned: leak detection
  # only for lensqc's own parsers.
  local leaks=1
  case "$n" in design_*) leaks=0 ;; esac
  local rc=0
  ASAN_OPTIONS=detect_leaks=$leaks "$dir/tests/fuzz/${n}_fuzzer" "$dir/corpus/$n" \
    "tests/fuzz/corpus/$n" -max_total_time="$seconds" -timeout=10 -rss_limit_mb=2048 \
    -detect_leaks=$leaks -print_final_stats=1 -artifact_prefix="$dir/artifacts/$n/" \
    >"$dir/logs/$n.log" 2>&1 || rc=$?
  echo "$rc" >"$dir/logs/$n.rc"
}
running=0
for n in "${names[@]}"; do
  run_one "$n" &
  running=$((running + 1))
  if [ "$running" -ge "$parallel" ]; then wait -n || true; running=$((running - 1)); fi
done
wait || true

status=0
printf '%-16s %12s %10s %8s %s\n' harness executions exec/s corpus result
for n in "${names[@]}"; do
  log=build-fuzz/logs/$n.log
  runs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -1)
  speed=$(sed -n 's/^stat::average_exec_per_sec: *//p' "$log" | tail -1)
  corpus=$(find "build-fuzz/corpus/$n" -type f | wc -l)
  rc=$(cat "build-fuzz/logs/$n.rc")
  result=clean
  if [ "$rc" != 0 ]; then result="FOUND (exit $rc, see $log)"; status=1; fi
  printf '%-16s %12s %10s %8s %s\n' "$n" "${runs:-?}" "${speed:-?}" "$corpus" "$result"
done
exit $status
