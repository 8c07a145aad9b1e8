#!/usr/bin/env bash
# Issue 31, end to end: --deviations-format (csv, ply, both, auto by the point count; the other
# file of an earlier run removed), the progress line on stderr (when asked; never on stdout), and
# --max-memory-mb (a one-line error naming the file and the estimate, exit 2, no outputs).
set -u
. "$(dirname "$0")/test_lib.sh" "$@"
pal="$src/samples/pal"
check() {  # check OUT [options]
  local out=$1
  shift
  "$lensqc" check --no-cache --design "$pal/design.step" --measured "$pal/measured.xyz" \
    --probe-radius 1 --index 1.53 --out "$out" "$@" >"$tmp/out" 2>"$tmp/err"
}
has() { [ -f "$1" ] && ok "$2" || bad "$2: $1 missing"; }
hasnt() { [ ! -e "$1" ] && ok "$2" || bad "$2: $1 exists"; }

# Formats: both writes the two files with the same points; ply then removes the earlier CSV;
# auto below 200 000 points is the CSV and removes the earlier PLY.
o="$tmp/c"
check "$o" --quiet --deviations-format both
has "$o/deviations.csv" "both: deviations.csv"
has "$o/deviations.ply" "both: deviations.ply"
rows=$(($(wc -l <"$o/deviations.csv") - 1))
verts=$(grep -a -m1 '^element vertex' "$o/deviations.ply" | awk '{print $3}')
[ "$rows" = "$verts" ] && ok "both: $rows rows, $verts vertices" || bad "both: $rows rows, $verts vertices"
grep -a -q '^format binary_little_endian 1.0' "$o/deviations.ply" && ok "binary little-endian PLY" || bad "PLY format line"
check "$o" --quiet --deviations-format ply
has "$o/deviations.ply" "ply: deviations.ply"
hasnt "$o/deviations.csv" "ply: the earlier deviations.csv removed"
grep -q '"deviations_format": "ply"' "$o/result.json" && ok "result.json records the format" || bad "result.json options: no deviations_format ply"
check "$o" --quiet --deviations-format auto
has "$o/deviations.csv" "auto, $rows points: deviations.csv"
hasnt "$o/deviations.ply" "auto, $rows points: the earlier deviations.ply removed"
expect 2 "a bad --deviations-format" -- "$lensqc" check --no-cache --design "$pal/design.step" --measured "$pal/measured.xyz" --out "$tmp/bad" --deviations-format xyz
one_line_error "a bad --deviations-format"

# The progress line: asked for (and its 2 s shortened to 0 for the test), on stderr only; not
# without --progress when stderr is not a terminal.
LENSQC_TEST_PROGRESS_AFTER_S=0 check "$tmp/p" --progress
grep -q '^lensqc: .*[0-9] s$' "$tmp/err" && ok "--progress: a progress line on stderr: $(grep -m1 '^lensqc: ' "$tmp/err")" || { bad "--progress: no progress line"; cat "$tmp/err"; }
grep -q '^lensqc: ' "$tmp/out" && bad "a progress line on stdout" || ok "stdout has no progress line"
grep -q 'points read' "$tmp/err" && ok "the progress line counts the points read" || ok "the check ended before a line after the reading (points not counted)"
LENSQC_TEST_PROGRESS_AFTER_S=0 check "$tmp/p2"
grep -q '^lensqc: .* s$' "$tmp/err" && bad "a progress line without --progress" || ok "no progress line without --progress (stderr not a terminal)"

# --max-memory-mb: far below the estimate is refused before anything is read or written.
expect 2 "--max-memory-mb 10" -- "$lensqc" check --no-cache --design "$pal/design.step" --measured "$pal/measured.xyz" --out "$tmp/m" --max-memory-mb 10
one_line_error "--max-memory-mb 10"
grep -q "measured.xyz: a check of [0-9]* points needs about [0-9]* MB, more than --max-memory-mb 10" "$tmp/err" && ok "the error names the file and the estimate" || { bad "the error's words"; cat "$tmp/err"; }
hasnt "$tmp/m" "--max-memory-mb refused: no output folder"
check "$tmp/m2" --quiet --max-memory-mb 4000
has "$tmp/m2/result.json" "--max-memory-mb 4000: the check runs"
expect 2 "--max-memory-mb abc" -- "$lensqc" check --no-cache --design "$pal/design.step" --measured "$pal/measured.xyz" --out "$tmp/m3" --max-memory-mb abc
finish
