#!/usr/bin/env bash
# Issue 32 fault: two `lensqc watch` stations on one hot folder, each with its own output folder,
# one SQLite history. 6 files are there when both start (both list them, in the same order: the
# closest race), 6 more are renamed in while they run. Before the start, S01's claim file is left
# as a dead station leaves it (no lock on it), and a process holding S02's claim (flock, as a
# station checking it) is killed -9 after the stations started: both files are checked anyway.
# Every file must be checked exactly once: one row each in the history, one lens folder in one of
# the two output folders, every file in done/, the chain verifying.
#
# usage: watch_two_stations_test.sh LENSQC
set -uo pipefail
lensqc="$(realpath "$1")"
here="$(realpath "$(dirname "$0")")"
source "$here/tiny_lens_setup.sh" watch2
command -v python3 > /dev/null || fail "python3 is needed"
pids=()
trap 'for p in "${pids[@]}"; do kill -9 "$p" 2> /dev/null; done; rm -rf "$dir"' EXIT
mkdir -p hot/.lensqc-claims
for i in 01 02 03 04 05 06; do cp in/s1/measured.xyz "hot/S$i.xyz"; done
touch -d '1 minute ago' hot/S*.xyz
: > hot/.lensqc-claims/S01.xyz  # a stale claim: its station is gone, nothing holds its lock
python3 -c '
import fcntl, os, sys, time
fd = os.open(sys.argv[1], os.O_RDWR | os.O_CREAT, 0o644)
fcntl.flock(fd, fcntl.LOCK_EX)
print("held", flush=True)
time.sleep(600)' hot/.lensqc-claims/S02.xyz > holder.out &
holder=$!
pids+=("$holder")
for t in $(seq 1 100); do [[ -s holder.out ]] && break; sleep 0.05; done
[[ -s holder.out ]] || fail "the claim holder did not start"
db="$dir/h.sqlite"
for s in A B; do
  "$lensqc" watch hot --design in/s1/design.step --out "out$s" --db "$db" --probe-radius 1 \
    --settle-s 0 > "$s.out" 2> "$s.err" &
  pids+=("$!")
done
sleep 1
{ kill -9 "$holder"; wait "$holder"; } 2> /dev/null  # the station checking S02 dies: its claim is free
for i in 07 08 09 10 11 12; do
  cp in/s1/measured.xyz "tmp$i" && mv "tmp$i" "hot/S$i.xyz"
done
n=12
for t in $(seq 1 600); do
  (( $(ls hot/done 2> /dev/null | wc -l) >= n )) && break
  sleep 0.1
done
for p in "${pids[@]:1}"; do kill -TERM "$p"; wait "$p" || fail "a watch ended with $?: $(tail -3 A.err B.err)"; done
pids=()
(( $(ls hot/done | wc -l) == n )) || fail "done/ holds $(ls hot/done | wc -l) of $n: $(ls hot hot/done)"
ls hot/*.xyz > /dev/null 2>&1 && fail "left in the folder: $(ls hot)"
[[ -d hot/rejected ]] && fail "rejected: $(ls hot/rejected)"
ls hot/.lensqc-claims | grep -q . && fail "claims left: $(ls hot/.lensqc-claims)"
rows=$(sqlite3 "$db" "SELECT count(*) FROM checks")
lenses=$(sqlite3 "$db" "SELECT count(DISTINCT lens_id) FROM checks")
lost=$(( n - lenses )) doubled=$(( rows - lenses ))
folders=$(( $(ls outA/lenses | wc -l) + $(ls outB/lenses | wc -l) ))
[[ $lost == 0 && $doubled == 0 && $folders == "$n" ]] \
  || fail "rows lost $lost, doubled $doubled, lens folders $folders of $n"
"$lensqc" history verify --db "$db" > v.out || fail "chain: $(cat v.out)"
a=$(wc -l < A.out) b=$(wc -l < B.out)
(( a + b == n )) || fail "result lines: A $a, B $b (of $n)"
echo "PASS: two watch stations on one folder: $n files (6 there at the start, 6 renamed in), A checked $a," \
  "B $b; faults injected 2 (a stale claim left, a claim holder killed -9), rows lost $lost, rows" \
  "doubled $doubled, chains verified 1, ${SECONDS} s"
