#!/usr/bin/env bash
# Issue 26.4, the first day of a plant: a history of one lens checked three times with the same
# files (three rows, one lens once de-duplicated), and of three lens ids measured from the same
# file (three equal values, which made `lensqc trend` end in std::bad_alloc). Each gives exit 0,
# a control chart per criterion and a page that says why the limits are missing or coincide.
set -euo pipefail
lensqc="$1"
dir="$(mktemp -d)"
trap 'rm -rf "$dir"' EXIT
cd "$dir"
"$lensqc" make-sample --kind toric --out in/s1 --seed 1 --noise-um 0.3 --step-mm 2 --aperture-mm 30 \
  --blank-mm 40 --no-iges --quiet
printf 'lens_id,design,measured\nL1,in/s1/design.step,in/s1/measured.xyz\n' > one.csv
for i in 1 2 3; do
  "$lensqc" batch --manifest one.csv --out one --force --probe-radius-mm 1 --quiet > /dev/null
done
{ echo "lens_id,design,measured"
  for i in 1 2 3; do echo "L$i,in/s1/design.step,in/s1/measured.xyz"; done; } > three.csv
"$lensqc" batch --manifest three.csv --out three --probe-radius-mm 1 --quiet > /dev/null
fails=0
for case in one three; do
  rows=$(sqlite3 "$case/history.sqlite" "SELECT count(*) FROM checks")
  [[ $rows == 3 ]] || { echo "FAIL ($case): $rows history rows, expected 3"; exit 1; }
  set +e
  timeout 120 "$lensqc" trend --db "$case/history.sqlite" --out "trend-$case" > "$case.out" 2> "$case.err"
  rc=$?
  set -e
  if [[ $rc -ne 0 ]]; then
    echo "FAIL ($case): trend exit code $rc: $(cat "$case.err")"; fails=$((fails + 1)); continue
  fi
  charts=$(find "trend-$case/charts" -name '*.png' | wc -l)
  [[ $charts -ge 8 ]] || { echo "FAIL ($case): $charts charts"; fails=$((fails + 1)); }
  note="every value equal: moving range 0"
  [[ $case == one ]] && note="one lens: no moving range and no control limits"
  grep -qF "$note" "trend-$case/trend.html" || { echo "FAIL ($case): trend.html lacks '$note'"; fails=$((fails + 1)); }
  echo "  ok ($case): $(head -1 "$case.out"); $charts charts"
done
[[ $fails -eq 0 ]] || exit 1
echo "PASS: a first day's history (one lens thrice, three equal lenses) gives charts that say why"
