#!/usr/bin/env bash
# lensqc watch from the command line: a station started in the background on a folder with one
# file already there; files dropped one by one (written and closed, renamed in, one held open
# half-written for a while), then a burst of 50 renamed in at once, and bad files (garbage, a
# name that is no lens id, no design for the name, not a measurement): every good file is in the
# history exactly once with the right verdict, each bad one moved to DIR/rejected/ with its
# reason; then SIGTERM while lenses wait: the lens in progress is finished, the watch exits 0.
# Small synthetic lenses (180 points) keep it quick on 2 cores.
set -uo pipefail
lensqc="$1"
dir="$(mktemp -d)"
pid=""
trap '[[ -n "$pid" ]] && kill -9 "$pid" 2>/dev/null; rm -rf "$dir"' EXIT
fail() {
  echo "FAIL: $*"
  echo "--- stdout"; cat "$dir/watch.out" 2>/dev/null
  echo "--- stderr"; tail -n 20 "$dir/watch.err" 2>/dev/null
  exit 1
}
rows() {  # rows LENS_ID: history rows of that lens
  python3 -c "import sqlite3,sys; print(sqlite3.connect(sys.argv[1]).execute('select count(*) from checks where lens_id=?', (sys.argv[2],)).fetchone()[0])" "$dir/out/history.sqlite" "$1"
}
verdict() {  # verdict LENS_ID: the verdict of its latest row
  python3 -c "import sqlite3,sys; r=sqlite3.connect(sys.argv[1]).execute('select verdict from checks where lens_id=? order by rowid desc', (sys.argv[2],)).fetchone(); print(r[0] if r else '-')" "$dir/out/history.sqlite" "$1"
}
lines() { wc -l < "$dir/watch.out"; }
phase() { echo "[$SECONDS s] $*"; }
wait_lines() {  # wait_lines N [SECONDS]: until stdout has N lines
  local limit=$((${2:-120} * 10))
  for ((t = 0; t < limit; t++)); do
    (($(lines) >= $1)) && return 0
    kill -0 "$pid" 2>/dev/null || fail "the watch ended early"
    sleep 0.1
  done
  fail "waited for $1 lines, have $(lines)"
}

# Usage errors: exit 2, one line on stderr, nothing written.
usage_error() {  # usage_error MESSAGE_PART ARGS...
  local part=$1
  shift
  "$lensqc" watch "$@" > "$dir/usage.out" 2> "$dir/usage.err"
  local rc=$?
  [[ $rc -eq 2 ]] || fail "watch $*: exit code $rc, expected 2"
  [[ $(wc -l < "$dir/usage.err") -eq 1 ]] || fail "watch $*: $(cat "$dir/usage.err")"
  grep -qF -- "$part" "$dir/usage.err" || fail "watch $*: stderr lacks '$part': $(cat "$dir/usage.err")"
}
mkdir -p "$dir/empty"
usage_error "needs --out" "$dir/empty" --design "$dir/d.step"
usage_error "exactly one of" "$dir/empty" --out "$dir/o" --design "$dir/d.step" --manifest "$dir/m.csv"
usage_error "missing argument DIR" --out "$dir/o" --design "$dir/d.step"
usage_error "or inside it" "$dir/empty" --out "$dir/empty/out" --design "$dir/d.step"
usage_error "not a folder" "$dir/none" --out "$dir/o" --design "$dir/d.step"
[[ ! -e "$dir/o" && ! -e "$dir/empty/out" ]] || fail "a usage error wrote an output folder"

mk() {  # mk KIND NAME [make-sample options]: a small lens into $dir/gen/NAME
  local kind=$1 name=$2
  shift 2
  "$lensqc" make-sample --kind "$kind" --out "$dir/gen/$name" --step-mm 2 --aperture-mm 30 \
    --blank-mm 40 --no-iges --quiet "$@" || fail "make-sample $name"
}
mk toric t1 --seed 1
mk toric t2 --seed 2
mk sphere s1 --seed 3
mk sphere bump --seed 4 --bump 3,-2,15,4
mkdir -p "$dir/designs" "$dir/in" "$dir/stage"
cp "$dir/gen/t1/design.step" "$dir/designs/toric.step"
cp "$dir/gen/s1/design.step" "$dir/designs/sphere.step"
cp "$dir/gen/t1/measured.xyz" "$dir/in/toric-0001.xyz"  # there before the start

"$lensqc" watch "$dir/in" --design "$dir/designs/toric.step" --design "$dir/designs/sphere.step" \
  --out "$dir/out" --probe-radius 1 --settle-s 0 > "$dir/watch.out" 2> "$dir/watch.err" &
pid=$!
wait_lines 1
grep -q "^toric-0001 pass .*file=toric-0001.xyz .*latency_s=" "$dir/watch.out" || fail "file there at the start"
# The figures by the names of summary.csv and the history (one name per quantity).
# In the figures table's order (qc/check/figures.cc), the order of summary.csv.
grep -q "^toric-0001 pass rms_um=[0-9.]* pv_um=[0-9.]* mean_sphere_p95_dpt=[0-9.]* cylinder_p95_dpt=[0-9.]* " \
  "$dir/watch.out" || fail "the line's figures by their names: $(head -1 "$dir/watch.out")"

phase "started, the file there at the start checked"
# One by one: written and closed in place, renamed in, and one held open half-written.
cp "$dir/gen/t2/measured.xyz" "$dir/in/toric-0002.xyz"
wait_lines 2
cp "$dir/gen/bump/measured.xyz" "$dir/stage/sphere-0003.xyz"
mv "$dir/stage/sphere-0003.xyz" "$dir/in/"
wait_lines 3
half=$(($(wc -l < "$dir/gen/s1/measured.xyz") / 2))
exec 3> "$dir/in/sphere-0004.xyz"
head -n "$half" "$dir/gen/s1/measured.xyz" >&3
sleep 1.5
(($(lines) == 3)) || fail "a file still being written was read"
tail -n +"$((half + 1))" "$dir/gen/s1/measured.xyz" >&3
exec 3>&-
wait_lines 4
for id in toric-0002 sphere-0004; do
  [[ $(verdict "$id") == pass ]] || fail "$id: verdict $(verdict "$id"), expected pass"
done
[[ $(verdict sphere-0003) == fail ]] || fail "sphere-0003 (15 um bump): verdict $(verdict sphere-0003)"
# A non-pass says why and where its outputs are (issue 33.4); a pass gives no reason.
grep -q '^sphere-0003 fail .* out=.*/lenses/sphere-0003 reason="pv_um' "$dir/watch.out" ||
  fail "the failed lens's reason and folder: $(grep '^sphere-0003' "$dir/watch.out")"
grep '^toric-0002 pass' "$dir/watch.out" | grep -q 'reason=' && fail "a pass with a reason"

phase "one by one checked"
# Bad files: each reported, moved aside with its reason, never retried.
printf '1 2 3\nnot a point\n' > "$dir/in/toric-bad.xyz"
cp "$dir/gen/t1/measured.xyz" "$dir/in/toric-00 05.xyz"
cp "$dir/gen/t1/measured.xyz" "$dir/in/asphere-0006.xyz"
echo "notes" > "$dir/in/notes.txt"
wait_lines 8
for bad in toric-bad.xyz "toric-00 05.xyz" asphere-0006.xyz notes.txt; do
  [[ -f "$dir/in/rejected/$bad" ]] || fail "$bad not moved to rejected/"
  [[ -s "$dir/in/rejected/$bad.reason.txt" ]] || fail "$bad has no reason file"
  [[ ! -e "$dir/in/$bad" ]] || fail "$bad still in the folder"
  grep -qF "watch: $bad: rejected:" "$dir/watch.err" || fail "no stderr line for $bad"
done
grep -q "reason: .*lens id" "$dir/in/rejected/toric-00 05.xyz.reason.txt" || fail "reason of an unsafe name"
grep -q "no design" "$dir/in/rejected/asphere-0006.xyz.reason.txt" || fail "reason of an unmapped name"
[[ $(verdict toric-bad) == error ]] || fail "toric-bad: a row with verdict error expected"
[[ $(wc -l < "$dir/out/rejects.csv") -eq 5 ]] || fail "rejects.csv: $(cat "$dir/out/rejects.csv")"

phase "bad files moved aside"
# A burst of 50 renamed in at once.
for ((i = 1; i <= 50; i++)); do
  src=t1
  ((i % 2 == 0)) && src=t2
  cp "$dir/gen/$src/measured.xyz" "$dir/stage/$(printf 'toric-b%03d.xyz' "$i")"
done
mv "$dir/stage/"toric-b*.xyz "$dir/in/"
wait_lines 58 300
phase "burst of 50 checked"
# Each of the 50 once in the history with a pass and its outputs, once on stdout.
python3 - "$dir" <<'PY' || fail "burst"
import os, sqlite3, sys
d = sys.argv[1]
rows = sqlite3.connect(d + "/out/history.sqlite").execute(
    "select lens_id, count(*), max(verdict) from checks where lens_id glob 'toric-b[0-9]*' group by lens_id").fetchall()
out = open(d + "/watch.out").read().splitlines()
ok = len(rows) == 50
for lens, n, verdict in rows:
    printed = sum(1 for l in out if l.startswith(lens + " "))
    if n != 1 or verdict != "pass" or printed != 1 or not os.path.getsize(f"{d}/out/lenses/{lens}/result.json"):
        print(f"{lens}: {n} rows, verdict {verdict}, {printed} lines"); ok = False
print(f"{len(rows)} burst lenses in the history")
sys.exit(0 if ok else 1)
PY
for id in toric-0001 toric-0002 sphere-0003 sphere-0004; do
  [[ $(rows "$id") -eq 1 ]] || fail "$id: $(rows "$id") history rows"
done

# The checked files are in DIR/done, the hot folder holds none of them; OUT/summary.csv and
# OUT/index.html are current after each lens, as batch writes them (issue 33.4).
for id in toric-0001 toric-0002 sphere-0003 sphere-0004 toric-b001 toric-b050; do
  [[ -f "$dir/in/done/$id.xyz" && ! -e "$dir/in/$id.xyz" ]] || fail "$id.xyz not moved to done/"
  grep -q "^$id," "$dir/out/summary.csv" || fail "$id not in summary.csv"
  grep -q ">$id<" "$dir/out/index.html" || grep -q "$id" "$dir/out/index.html" || fail "$id not in index.html"
done
[[ ! -e "$dir/in/done/toric-bad.xyz" ]] || fail "a rejected file went to done/"

phase "burst verified"
# SIGTERM while lenses wait: the one in progress is finished, the rest are left for later.
before=$(lines)
for i in 1 2 3; do cp "$dir/gen/t1/measured.xyz" "$dir/stage/toric-s$i.xyz"; done
mv "$dir/stage/"toric-s*.xyz "$dir/in/"
wait_lines $((before + 1))
kill -TERM "$pid"
wait "$pid"
rc=$?
pid=""
[[ $rc -eq 0 ]] || fail "exit code $rc after SIGTERM, expected 0"
done_after=$(($(lines) - before))
((done_after >= 2)) || fail "the lens in progress at SIGTERM was not finished ($done_after of 3 done)"
for i in 1 2 3; do
  printed=$(grep -c "^toric-s$i " "$dir/watch.out")
  [[ $(rows "toric-s$i") -eq $printed ]] || fail "toric-s$i: $(rows "toric-s$i") rows, $printed lines"
  ((printed == 0)) || [[ -s "$dir/out/lenses/toric-s$i/result.json" ]] || fail "toric-s$i: outputs missing"
done
grep -q "watch stopped" "$dir/watch.err" || fail "no closing line"
[[ -z $(find "$dir" -name '.lensqc.tmp-*') ]] || fail "temporary files left: $(find "$dir" -name '.lensqc.tmp-*')"

phase "stopped by SIGTERM"
# Started again: what is in the history is skipped, the lenses left at SIGTERM are checked.
"$lensqc" watch "$dir/in" --design "$dir/designs/toric.step" --design "$dir/designs/sphere.step" \
  --out "$dir/out" --probe-radius 1 --settle-s 0 > "$dir/watch2.out" 2> "$dir/watch2.err" &
pid=$!
all=$(find "$dir/in" -maxdepth 1 -type f | wc -l)
for ((t = 0; t < 1200 && $(wc -l < "$dir/watch2.out") < all; t++)); do sleep 0.1; done
kill -TERM "$pid"
wait "$pid"
pid=""
[[ $(wc -l < "$dir/watch2.out") -eq $all ]] || fail "restart: $(wc -l < "$dir/watch2.out") of $all files"
[[ $(grep -vc " skipped " "$dir/watch2.out") -eq $((3 - done_after)) ]] || fail "restart: $(cat "$dir/watch2.out")"
for i in 1 2 3; do [[ $(rows "toric-s$i") -eq 1 ]] || fail "toric-s$i: $(rows "toric-s$i") rows after restart"; done
echo "PASS: watch command line"
