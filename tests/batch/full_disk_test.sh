#!/usr/bin/env bash
# Issue 32 fault: the disk full while a batch writes its lenses' outputs. Simulated without root
# or a mount: the batch runs with a file size limit (setrlimit RLIMIT_FSIZE through `ulimit -f`)
# and SIGXFSZ ignored, so a write past the limit fails with EFBIG as a write to a full disk fails
# with ENOSPC (same path in lensqc: the write's error). The limit is above the history's size and
# below a report's, so every lens's report is cut off in the middle of its write. Then: no half
# file (no temporary, no output that its row does not hash as it is), no row naming an output that
# does not exist, each lens's row a verdict "error" saying why; the batch run again without the
# limit checks every lens again (one passing row each), and the chain verifies.
#
# usage: full_disk_test.sh LENSQC
set -uo pipefail
lensqc="$(realpath "$1")"
here="$(realpath "$(dirname "$0")")"
source "$here/tiny_lens_setup.sh" fulldisk
n=4
{ echo "lens_id,design,measured"
  for i in $(seq 1 $n); do echo "F$i,in/s1/design.step,in/s1/measured.xyz"; done; } > f.csv
db="$dir/h.sqlite"
batch=("$lensqc" batch --manifest f.csv --out out --db "$db" --probe-radius 1 --jobs 1 --quiet)
# The history and a lens's small files fit; a report does not (measured on a run without limit).
"$lensqc" check --design in/s1/design.step --measured in/s1/measured.xyz --out probe \
  --probe-radius 1 --quiet > /dev/null 2>&1 || fail "a check without limit"
report_kb=$(( $(stat -c %s probe/report.png) / 1024 ))
limit_kb=$(( report_kb / 2 ))
(( limit_kb >= 64 )) || fail "report.png is $report_kb KiB: too small to cut off above the history's size"
( trap '' XFSZ; ulimit -f "$limit_kb"; exec "${batch[@]}" ) > full.out 2>&1
rc=$?
(( rc != 0 )) || fail "the batch with a full disk ended with exit 0"
faults=$(grep -c 'File too large' <(sqlite3 "$db" "SELECT reason FROM checks"))
(( faults == n )) || fail "$faults of $n rows name the failed write: $(sqlite3 "$db" "SELECT lens_id, verdict, reason FROM checks")"
[[ $(sqlite3 "$db" "SELECT count(*) FROM checks WHERE verdict <> 'error'") == 0 ]] \
  || fail "a lens with its outputs cut off has a verdict"
hidden=$(find out -name '.*' | wc -l)
(( hidden == 0 )) || fail "temporaries left: $(find out -name '.*')"
for i in $(seq 1 $n); do
  # Every output the row hashes is there as hashed, and nothing else of the lens's outputs is.
  "$lensqc" verify "out/lenses/F$i" --db "$db" > "v$i.out" 2>&1 || fail "F$i: $(cat "v$i.out")"
  listed=$(sqlite3 "$db" "SELECT outputs_json FROM checks WHERE lens_id = 'F$i'")
  for f in report.png report.pdf deviations.csv result.json; do
    [[ -e out/lenses/F$i/$f && $listed != *"\"$f\""* ]] && fail "F$i: $f there, not in its row"
  done
done
"${batch[@]}" > again.out 2>&1 || fail "the batch again without the limit: $(tail -3 again.out)"
good=$(sqlite3 "$db" "SELECT count(DISTINCT lens_id) FROM checks WHERE verdict <> 'error'")
doubled=$(sqlite3 "$db" "SELECT count(*) FROM (SELECT lens_id FROM checks WHERE verdict <> 'error' GROUP BY lens_id HAVING count(*) > 1)")
lost=$(( n - good ))
[[ $lost == 0 && $doubled == 0 ]] || fail "rows lost $lost, doubled $doubled"
"$lensqc" history verify --db "$db" > hv.out || fail "chain: $(cat hv.out)"
echo "PASS: a full disk during the outputs (RLIMIT_FSIZE $limit_kb KiB, report.png $report_kb KiB):" \
  "faults injected $faults (each lens's report cut off), half files 0, rows naming a missing output 0;" \
  "checked again: rows lost $lost, rows doubled $doubled, chains verified 1, ${SECONDS} s"
