#!/usr/bin/env bash
# Issue 32 on the command line: lensqc verify DIR checks a lens's output folder against the row
# that recorded it (a changed report.png or result.json, a missing file, each named, exit 1), and
# lensqc history verify --db names the first row changed or deleted (exit 1) or says how many
# verified (exit 0). An older history (schema 5) is chained at its migration.
#
# usage: history_verify_test.sh LENSQC
set -uo pipefail
lensqc="$(realpath "$1")"
source "$(dirname "$0")/tiny_lens_setup.sh" verify
# L3's PV tolerance is far below its deviation: a fail, for its disposition below.
printf 'lens_id,design,measured,pv_um\nL1,in/s1/design.step,in/s1/measured.xyz,10\nL2,in/s1/design.step,in/s1/measured.xyz,10\nL3,in/s1/design.step,in/s1/measured.xyz,0.001\n' > m.csv
"$lensqc" batch --manifest m.csv --out out --probe-radius 1 --jobs 1 --quiet > /dev/null 2> batch.err
[[ $? == 1 ]] || fail "batch (L3 fails: exit 1): $(cat batch.err)"
db=out/history.sqlite
expect() {  # expect RC NAME PATTERN command...
  local want=$1 name=$2 pattern=$3; shift 3
  "$@" > "$name.out" 2> "$name.err"; local rc=$?
  [[ $rc == "$want" ]] || fail "$name: exit $rc, not $want: $(cat "$name.out" "$name.err")"
  grep -qE -- "$pattern" "$name.out" "$name.err" || fail "$name: no '$pattern' in: $(cat "$name.out" "$name.err")"
}
expect 0 chain "history.sqlite: 3 rows verified, the chain is intact \(head [0-9a-f]{64}\)" \
  "$lensqc" history verify --db "$db"
expect 0 folder "files as row 1 recorded them \(lens 'L1'" "$lensqc" verify out/lenses/L1
grep -q "report.png" <(sqlite3 "$db" "SELECT outputs_json FROM checks WHERE id = 1") \
  || fail "the row holds no hash of report.png"
# A file changed after the row recorded it, another removed: each named.
printf 'x' >> out/lenses/L1/report.png
expect 1 png "out/lenses/L1/report.png: changed since row 1 recorded it" "$lensqc" verify out/lenses/L1
sed -i 's/"verdict": "pass"/"verdict": "fail"/' out/lenses/L2/result.json
rm out/lenses/L2/deviations.csv
expect 1 json "L2/result.json: changed since row 2" "$lensqc" verify out/lenses/L2 --db "$db"
grep -q "L2/deviations.csv: missing since row 2" json.out || fail "missing file: $(cat json.out)"
# The history changed behind lensqc's back: the row named, exit 1; the folder check says so too.
cp "$db" changed.sqlite
sqlite3 changed.sqlite "UPDATE checks SET verdict = 'pass', reason = 'ok' WHERE id = 2"
expect 1 changed "row 2 was changed after it was recorded .*lens 'L2'" \
  "$lensqc" history verify --db changed.sqlite
cp "$db" deleted.sqlite
sqlite3 deleted.sqlite "DELETE FROM checks WHERE id = 2"
expect 1 deleted "the row before row 3 was deleted" "$lensqc" history verify --db deleted.sqlite
expect 1 folder3 "row 2 was changed" "$lensqc" verify out/lenses/L3 --db changed.sqlite
expect 2 nodb "no such history database" "$lensqc" history verify --db none.sqlite
[[ -e none.sqlite ]] && fail "verify created a database"
# Dispositions: an appended, chained record; the verdict stays; list, trend, the index show both.
[[ $(sqlite3 "$db" "SELECT verdict FROM checks WHERE id = 3") == fail ]] || fail "L3 is no fail"
cp "$db" before-disposition.sqlite
expect 0 accept "disposition 1: lens 'L3' accept by 'Ann Lee' on row 3 \(its verdict, fail, stays\)" \
  "$lensqc" disposition --db "$db" --lens-id L3 --decision accept --reason "edge chip outside the frame" --operator "Ann Lee"
[[ $(sqlite3 "$db" "SELECT verdict FROM checks WHERE id = 3") == fail ]] || fail "the verdict was changed"
expect 0 list "^    disposition 1  .*  accept by 'Ann Lee': edge chip outside the frame" \
  "$lensqc" history list --db "$db" --lens-id L3
grep -q "^row 3  .*  L3  fail  " list.out || fail "history list: $(cat list.out)"
expect 0 chain2 "3 rows verified, the chain is intact .*; 1 dispositions verified" \
  "$lensqc" history verify --db "$db"
expect 0 trend "yield 66.7 % as checked, 100 % after the dispositions of 1 lens" \
  "$lensqc" trend --db "$db" --out trend
grep -q "<th>yield after disposition</th>" trend/trend.html || fail "trend.html has no yield after disposition"
"$lensqc" batch --manifest m.csv --out out --probe-radius 1 --jobs 1 --quiet > /dev/null 2>&1
[[ $? == 1 ]] || fail "batch rerun"
grep -q "disposition: accept by Ann Lee (edge chip outside the frame)" out/index.html \
  || fail "the index shows no disposition"
cp "$db" redecided.sqlite
sqlite3 redecided.sqlite "UPDATE dispositions SET decision = 'reject' WHERE id = 1"
expect 1 redecided "disposition 1 was changed after it was recorded" "$lensqc" history verify --db redecided.sqlite
expect 2 baddecision "--decision: decision 'maybe' is none of accept, reject, recheck" \
  "$lensqc" disposition --db "$db" --lens-id L3 --decision maybe --reason x --operator y
expect 2 nolens "--lens-id L9: no check of that lens" \
  "$lensqc" disposition --db "$db" --lens-id L9 --decision reject --reason x --operator y
expect 2 noreason "disposition needs --reason" \
  "$lensqc" disposition --db "$db" --lens-id L3 --decision reject --operator y
# A schema 5 history (the columns of schema 6 dropped, the version set back) is chained when it
# is migrated: verified after, a new row following the old ones.
cp before-disposition.sqlite old.sqlite
sqlite3 old.sqlite "DROP TABLE dispositions; ALTER TABLE checks DROP COLUMN row_sha256; ALTER TABLE checks DROP COLUMN prev_sha256; ALTER TABLE checks DROP COLUMN chain_schema; ALTER TABLE checks DROP COLUMN outputs_json; PRAGMA user_version=5;" \
  || fail "schema 5 by hand"
expect 2 old "older than this lensqc" "$lensqc" history verify --db old.sqlite
expect 0 migrate "migrated from schema version 5 to 6, 3 rows kept" "$lensqc" history migrate --db old.sqlite
expect 0 oldchain "3 rows verified" "$lensqc" history verify --db old.sqlite
"$lensqc" batch --manifest m.csv --out out --db old.sqlite --probe-radius 1 --jobs 1 --quiet --force > /dev/null 2>&1
[[ $? == 1 ]] || fail "a batch into the migrated history"
expect 0 oldchain2 "6 rows verified" "$lensqc" history verify --db old.sqlite
echo "PASS: verify DIR names a changed or missing output; history verify names a changed or deleted row or disposition; dispositions in list, trend and the index; schema 5 chained at migration"
