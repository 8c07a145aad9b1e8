#!/usr/bin/env bash
# lensqc batch from the command line: manifest errors stop it before any lens (exit 2, the
# manifest's line in the message, no output folder), a folder layout runs, a rerun skips.
set -uo pipefail
lensqc="$1"
dir="$(mktemp -d)"
trap 'rm -rf "$dir"' EXIT
fail() { echo "FAIL: $*"; exit 1; }

expect_error() {  # expect_error NAME MANIFEST_TEXT MESSAGE_PART
  printf '%b' "$2" > "$dir/$1.csv"
  "$lensqc" batch --manifest "$dir/$1.csv" --out "$dir/out-$1" > "$dir/$1.out" 2> "$dir/$1.err"
  local rc=$?
  [[ $rc -eq 2 ]] || fail "$1: exit code $rc, expected 2"
  grep -qF -- "$3" "$dir/$1.err" || fail "$1: stderr lacks '$3': $(cat "$dir/$1.err")"
  [[ ! -e "$dir/out-$1" ]] || fail "$1: an output folder was made before the manifest was valid"
}
expect_error unsafe 'lens_id,design,measured\nL1,d.step,m.xyz\n../escape,d.step,m.xyz\n' "$dir/unsafe.csv:3: lens id '../escape'"
expect_error duplicate 'lens_id,design,measured\nL1,d.step,m.xyz\nL1,d.step,m2.xyz\n' "duplicate.csv:3: duplicate lens id 'L1'"
expect_error unknown 'lens_id,design,measured,colour\n' "unknown.csv:1: unknown column 'colour'"
expect_error missing 'lens_id,measured\nL1,m.xyz\n' "missing.csv:1: missing required column 'design'"

"$lensqc" batch --manifest a.csv --folder b --out "$dir/x" 2> "$dir/both.err"
[[ $? -eq 2 ]] || fail "--manifest with --folder: expected exit 2"
grep -q "exactly one of" "$dir/both.err" || fail "--manifest with --folder: $(cat "$dir/both.err")"

for id in P1 P2; do
  "$lensqc" make-sample --kind toric --out "$dir/layout/$id" --seed "${id:1}" --step-mm 2 \
    --aperture-mm 30 --blank-mm 40 --no-iges --quiet || fail "make-sample"
done
"$lensqc" batch --folder "$dir/layout" --out "$dir/out" --probe-radius 1 --jobs 2 > "$dir/run1.out" 2> "$dir/run1.err"
rc=$?
[[ $rc -eq 0 ]] || fail "folder layout: exit code $rc, expected 0 (both pass): $(cat "$dir/run1.out" "$dir/run1.err")"
grep -q "2 lenses: 2 pass" "$dir/run1.out" || fail "folder layout: $(cat "$dir/run1.out")"
grep -q "\[2/2\]" "$dir/run1.err" || fail "no per-lens progress lines off a terminal: $(cat "$dir/run1.err")"
"$lensqc" batch --folder "$dir/layout" --out "$dir/out" --probe-radius 1 > "$dir/run2.out" 2>&1
grep -q "0 checked, 2 skipped" "$dir/run2.out" || fail "rerun did not skip: $(cat "$dir/run2.out")"
"$lensqc" batch --folder "$dir/layout" --out "$dir/out" --probe-radius 1 --force --quiet > "$dir/run3.out" 2> "$dir/run3.err"
grep -q "2 checked, 0 skipped" "$dir/run3.out" || fail "--force did not re-check: $(cat "$dir/run3.out")"
[[ ! -s "$dir/run3.err" ]] || fail "--quiet still wrote: $(cat "$dir/run3.err")"
for f in summary.csv summary.json index.html history.sqlite lenses/P1/report.png lenses/P1/thumb.png; do
  [[ -s "$dir/out/$f" ]] || fail "missing $f"
done
# One thumbnail scale for the batch by default, drawn above the table; --per-lens-scale draws
# each under its thumbnail; asking for both is an error.
grep -q '<div class="scale"><div class="bar"' "$dir/out/index.html" || fail "no batch colour bar in index.html"
"$lensqc" batch --folder "$dir/layout" --out "$dir/out" --probe-radius 1 --per-lens-scale --quiet > /dev/null
[[ $(grep -o '<div class="bar small"' "$dir/out/index.html" | wc -l) -eq 2 ]] || fail "--per-lens-scale: not one bar per thumbnail"
grep -q '<div class="scale">' "$dir/out/index.html" && fail "--per-lens-scale still draws the batch bar"
"$lensqc" batch --folder "$dir/layout" --out "$dir/out" --per-lens-scale --common-scale 2> "$dir/both-scales.err"
[[ $? -eq 2 ]] && grep -q "contradict" "$dir/both-scales.err" || fail "--per-lens-scale --common-scale: $(cat "$dir/both-scales.err")"
echo "PASS: batch command line"
