#!/usr/bin/env bash
# Issue 32: two stations on one SQLite history. Two batches (4 lenses each, --jobs 1, stations A
# and B) started together into one new --db file, TRIES times (each try a new file: creating and
# converting it to WAL is where a second opener used to get "database is locked" at once). Every
# run must exit 0 having checked its 4 lenses, one row each, and the history's chain must verify
# with 8 rows. The lenses are tiny (a 20 mm sphere on a 3 mm raster) so that the race, not the
# metrology, is what is tested; the lock is the history's, whatever the lens.
#
# usage: sqlite_two_stations_test.sh LENSQC [TRIES]
set -uo pipefail
lensqc="$(realpath "$1")"
tries="${2:-20}"
source "$(dirname "$0")/tiny_lens_setup.sh" two-stations
for s in A B; do
  { echo "lens_id,design,measured"
    for i in 1 2 3 4; do echo "$s$i,in/s1/design.step,in/s1/measured.xyz"; done; } > "$s.csv"
done
t0=$(date +%s%N)
for t in $(seq 1 "$tries"); do
  db="db/$t.sqlite"
  for s in A B; do
    "$lensqc" batch --manifest "$s.csv" --out "out/$t-$s" --db "$db" --jobs 1 --probe-radius 1 \
      --station "$s" > "$t-$s.out" 2> "$t-$s.err" &
    eval "p$s=\$!"
  done
  wait "$pA"; ra=$?
  wait "$pB"; rb=$?
  [[ $ra == 0 && $rb == 0 ]] || fail "try $t: exit codes $ra $rb: $(cat "$t-A.err" "$t-B.err" | tail -4)"
  for s in A B; do
    grep -q "4 checked, 0 skipped" "$t-$s.out" || fail "try $t, station $s: $(cat "$t-$s.out")"
    got="$(sqlite3 "$db" "SELECT group_concat(lens_id || ':' || n, ' ') FROM (SELECT lens_id, count(*) n FROM checks WHERE station = '$s' GROUP BY lens_id ORDER BY lens_id)")"
    [[ $got == "${s}1:1 ${s}2:1 ${s}3:1 ${s}4:1" ]] || fail "try $t, station $s: rows $got"
  done
  "$lensqc" history verify --db "$db" > "$t-verify.out" || fail "try $t: chain: $(cat "$t-verify.out")"
  grep -q ": 8 rows verified" "$t-verify.out" || fail "try $t: $(cat "$t-verify.out")"
done
t1=$(date +%s%N)
echo "PASS: $tries tries of two stations started together on one new SQLite history: every run" \
  "checked its 4 lenses, one row each, 8-row chain verified ($(( (t1 - t0) / 1000000 )) ms)"
