#!/usr/bin/env bash
# Determinism: the same inputs give the same figures and verdict, from run to run and for any
# number of batch workers. Compared: result.json (timestamps and durations dropped),
# deviations.csv (byte for byte) and the batch's summary.json (timestamps and durations dropped).
#   determinism_test.sh LENSQC SOURCE_DIR
set -u
. "$(dirname "$0")/test_lib.sh" "$@"
# Timestamps and durations are the only fields allowed to differ.
normalise() {
  sed -e '/"timing_seconds": {/,/}/d' -e '/"checked_at":/d' -e '/"seconds":/d' \
    -e '/"check_seconds":/d' -e '/"started_utc":/d' -e '/"finished_utc":/d' "$1"
}
# A batch summary also names its own folder, worker count and throughput.
normalise_summary() {
  normalise "$1" | sed -e '/"history":/d' -e '/"jobs":/d' -e '/"lenses_per_minute":/d' \
    -e '/"written_utc":/d'
}
same() {  # same WHAT FILE_A FILE_B
  if cmp -s "$2" "$3"; then ok "$1"; else bad "$1"; diff "$2" "$3" | head -20; fi
}

check() {  # check OUT DESIGN MEASURED [prefix command...]
  local out=$1 design=$2 measured=$3
  shift 3
  "$@" "$lensqc" check --quiet --design "$design" --measured "$measured" --probe-radius 1 \
    --index 1.53 --out "$out" >/dev/null 2>&1
  normalise "$out/result.json" >"$out/result.normalised"
}
pal=$src/samples/pal
check "$tmp/a" "$pal/design.step" "$pal/measured.xyz"
check "$tmp/b" "$pal/design.step" "$pal/measured.xyz"
# One CPU for the third run: thread splits must not change a figure.
if command -v taskset >/dev/null; then
  check "$tmp/c" "$pal/design.step" "$pal/measured.xyz" taskset -c 0
else
  check "$tmp/c" "$pal/design.step" "$pal/measured.xyz"
fi
grep -q '"verdict": "pass"' "$tmp/a/result.json" && ok "pal passes" || bad "pal verdict"
for run in b c; do
  same "pal result.json, run a and $run" "$tmp/a/result.normalised" "$tmp/$run/result.normalised"
  same "pal deviations.csv, run a and $run" "$tmp/a/deviations.csv" "$tmp/$run/deviations.csv"
done
check "$tmp/t1" "$src/samples/toric/design.iges" "$src/samples/toric/measured.xyz"
check "$tmp/t2" "$src/samples/toric/design.iges" "$src/samples/toric/measured.xyz"
same "toric (IGES) result.json twice" "$tmp/t1/result.normalised" "$tmp/t2/result.normalised"

printf 'lens_id,design,measured\n' >"$tmp/manifest.csv"
for s in pal toric asphere sphere pal-40k; do
  printf '%s,%s,%s\n' "$s" "$src/samples/$s/design.step" "$src/samples/$s/measured.xyz" >>"$tmp/manifest.csv"
done
# One worker against two: a batch never runs more workers than the machine has cores (a 2-core CI
# machine would run --jobs 3 as 2), so two workers is the split every machine can show.
for jobs in 1 2; do
  "$lensqc" batch --quiet --manifest "$tmp/manifest.csv" --probe-radius 1 --index 1.53 \
    --jobs "$jobs" --out "$tmp/batch$jobs" >/dev/null 2>&1
  normalise_summary "$tmp/batch$jobs/summary.json" >"$tmp/summary$jobs"
done
grep -q '"verdict": "pass"' "$tmp/summary1" && ok "batch ran" || bad "batch did not run"
for jobs in 2; do
  same "batch summary, --jobs 1 and $jobs" "$tmp/summary1" "$tmp/summary$jobs"
  for s in pal toric asphere sphere pal-40k; do
    a=$(find "$tmp/batch1" -path "*$s/result.json" | head -1)
    b=$(find "$tmp/batch$jobs" -path "*$s/result.json" | head -1)
    normalise "$a" >"$tmp/r1"
    normalise "$b" >"$tmp/r2"
    same "batch $s result.json, --jobs 1 and $jobs" "$tmp/r1" "$tmp/r2"
  done
done

finish
