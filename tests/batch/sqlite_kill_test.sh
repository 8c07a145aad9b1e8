#!/usr/bin/env bash
# Issue 32 fault: kill -9 of a batch at the moment a lens's outputs are complete and its history
# row is being written (a python3 watcher polls every 0.2 ms for the lens's result.json, the last
# output renamed into place before the row, and sends SIGKILL at once). FAULTS times on one SQLite
# history, each time on the resumed batch: the file passes PRAGMA integrity_check, the chain
# verifies, and the lens killed before its row (its outputs there, no row) is checked again on
# resume. At the end every lens has exactly one row: none lost, none doubled. Then once for
# lensqc watch (killed at a row's write, restarted: the file still in its folder checked).
#
# usage: sqlite_kill_test.sh LENSQC [FAULTS]
set -uo pipefail
lensqc="$(realpath "$1")"
faults="${2:-6}"
here="$(realpath "$(dirname "$0")")"
source "$here/tiny_lens_setup.sh" kill
command -v python3 > /dev/null || fail "python3 is needed"
n=$(( 2 * faults + 2 ))
{ echo "lens_id,design,measured"
  for i in $(seq -w 1 "$n"); do echo "K$i,in/s1/design.step,in/s1/measured.xyz"; done; } > k.csv
db="$dir/h.sqlite"
rows() { sqlite3 "$db" "SELECT count(*) FROM checks"; }
between=0 verified=0
for k in $(seq 1 "$faults"); do
  lens=$(printf "K%0${#n}d" $(( 2 * k )))
  got=$(python3 "$here/kill_when_file.py" "out/lenses/$lens/result.json" "$lensqc" batch --manifest k.csv \
    --out out --db "$db" --probe-radius 1 --jobs 1 --quiet)
  [[ $got == killed ]] || fail "fault $k: the batch was not killed ($got)"
  [[ $(sqlite3 "$db" "PRAGMA integrity_check") == ok ]] || fail "fault $k: integrity_check"
  "$lensqc" history verify --db "$db" > "v$k.out" || fail "fault $k: chain: $(cat "v$k.out")"
  verified=$(( verified + 1 ))
  if [[ $(sqlite3 "$db" "SELECT count(*) FROM checks WHERE lens_id = '$lens'") == 0 ]]; then
    between=$(( between + 1 ))  # outputs complete, row not written: checked again below
    echo "$lens $(sqlite3 "$db" "SELECT coalesce(max(id), 0) FROM checks")" >> unrecorded.txt
  fi
done
"$lensqc" batch --manifest k.csv --out out --db "$db" --probe-radius 1 --jobs 1 > last.out 2>&1 \
  || fail "the resumed batch: $(tail -3 last.out)"
# A lens killed before its row was checked again by the next run: its one row came after the kill.
while read -r lens last_id; do
  id=$(sqlite3 "$db" "SELECT min(id) FROM checks WHERE lens_id = '$lens'")
  [[ -n $id ]] && (( id > last_id )) || fail "$lens, killed before its row, was not checked again"
done < <(cat unrecorded.txt 2> /dev/null)
lost=$(( n - $(sqlite3 "$db" "SELECT count(DISTINCT lens_id) FROM checks") ))
doubled=$(sqlite3 "$db" "SELECT count(*) FROM (SELECT lens_id FROM checks GROUP BY lens_id HAVING count(*) > 1)")
"$lensqc" history verify --db "$db" > v.out || fail "final chain: $(cat v.out)"
verified=$(( verified + 1 ))
[[ $lost == 0 && $doubled == 0 ]] || fail "rows lost $lost, doubled $doubled"

# The same for lensqc watch: killed as W2's row is written; restarted, it finds W2.xyz still in
# its folder (a file is moved to done/ only after its row) and checks it; every lens once.
mkdir -p hot
for i in 1 2 3; do cp in/s1/measured.xyz "hot/W$i.xyz"; done
watch=("$lensqc" watch hot --design in/s1/design.step --out outw --probe-radius 1 --settle-s 0 --quiet)
got=$(python3 "$here/kill_when_file.py" outw/lenses/W2/result.json "${watch[@]}")
[[ $got == killed ]] || fail "watch: not killed ($got)"
wdb=outw/history.sqlite
[[ $(sqlite3 "$wdb" "PRAGMA integrity_check") == ok ]] || fail "watch: integrity_check"
"$lensqc" history verify --db "$wdb" > wv.out || fail "watch: chain after the kill: $(cat wv.out)"
w_between=$(sqlite3 "$wdb" "SELECT count(*) = 0 FROM checks WHERE lens_id = 'W2'")
"${watch[@]}" > watch2.out 2>&1 &
wpid=$!
for t in $(seq 1 600); do
  [[ $(sqlite3 "$wdb" "SELECT count(DISTINCT lens_id) FROM checks" 2> /dev/null) == 3 ]] && break
  sleep 0.1
done
kill -TERM "$wpid"; wait "$wpid"
[[ $(sqlite3 "$wdb" "SELECT group_concat(lens_id || ':' || n, ' ') FROM (SELECT lens_id, count(*) n FROM checks GROUP BY lens_id ORDER BY lens_id)") == "W1:1 W2:1 W3:1" ]] \
  || fail "watch: rows $(sqlite3 "$wdb" "SELECT lens_id FROM checks")"
"$lensqc" history verify --db "$wdb" > wv2.out || fail "watch: chain: $(cat wv2.out)"
verified=$(( verified + 2 ))
faults=$(( faults + 1 )) between=$(( between + w_between ))
echo "PASS: kill -9 at a lens's history write (batch, and watch once): faults injected $faults ($between between the" \
  "outputs and the row), rows lost $lost, rows doubled $doubled, chains verified $verified," \
  "integrity_check ok each time ($n batch lenses and 3 watch lenses, one row each)"
