#!/usr/bin/env bash
# Hostile input: every case gets a clear one-line error naming the file (and line or field), the
# documented exit code, finishes within a time bound, and leaves no half-written output (no
# report or CSV for a lens that could not be checked, no temporary files, a result.json that is
# whole JSON). Inputs are made here from the bundled samples with coreutils and awk only.
#   hostile_input_test.sh LENSQC SOURCE_DIR
set -u
. "$(dirname "$0")/test_lib.sh" "$@"
chmod 755 "$tmp"  # readable by the unprivileged user of the permission cases
design=$src/samples/pal/design.step
measured=$src/samples/pal/measured.xyz
bound_s=120  # no case may take longer (a hang is a failure)

# run NAME CODE PATTERN -- command...: exit code CODE; for CODE 2 exactly one "error:" line on
# stderr, containing PATTERN (grep -F), unless PATTERN is "-"; within bound_s.
run() {
  local name=$1 code=$2 pattern=$3
  shift 4
  local start=$SECONDS
  timeout "$bound_s" "$@" >"$tmp/stdout" 2>"$tmp/stderr"
  local got=$? took=$((SECONDS - start))
  if [ "$got" = 124 ]; then bad "$name: still running after ${bound_s}s"; return; fi
  if [ "$got" != "$code" ]; then
    bad "$name: exit $got, expected $code"
    head -5 "$tmp/stderr"
    return
  fi
  if [ "$code" = 2 ] && [ "$pattern" != - ]; then
    local lines
    lines=$(grep -c "error:" "$tmp/stderr")
    if [ "$lines" != 1 ]; then bad "$name: $lines error lines"; cat "$tmp/stderr"; return; fi
    if ! grep "error:" "$tmp/stderr" | grep -qF -- "$pattern"; then
      bad "$name: error does not say '$pattern'"
      cat "$tmp/stderr"
      return
    fi
  fi
  ok "$name (exit $got, ${took}s)"
}

# no_partial NAME DIR: an uncheckable lens leaves only a whole result.json saying "error".
no_partial() {
  local name=$1 dir=$2
  if ls -A "$dir" 2>/dev/null | grep -q '\.tmp'; then bad "$name: temporary file left in $dir"; return; fi
  for f in report.png report.pdf deviations.csv; do
    if [ -e "$dir/$f" ]; then bad "$name: $f written for a lens that could not be checked"; return; fi
  done
  if [ -e "$dir/result.json" ]; then
    if ! tail -c 2 "$dir/result.json" | grep -q '}'; then bad "$name: result.json cut short"; return; fi
    if ! grep -q '"verdict": "error"' "$dir/result.json"; then bad "$name: result.json lacks the error"; return; fi
  fi
  ok "$name: nothing half-written"
}

# check_case NAME PATTERN MEASURED [options]: a check that must be refused with exit 2.
check_case() {
  local name=$1 pattern=$2 file=$3
  shift 3
  run "$name" 2 "$pattern" -- "$lensqc" check --quiet --design "$design" --measured "$file" \
    --probe-radius 1 --out "$tmp/out-$name" "$@"
  no_partial "$name" "$tmp/out-$name"
}

# Deterministic bytes (awk's generator with a fixed seed): no /dev/urandom, same file every run.
random_bytes() { awk -v n="$1" -v seed="$2" 'BEGIN { srand(seed); for (i = 0; i < n; i++) printf "%c", int(rand() * 255) + 1 }'; }
points() { grep -v '^#' "$measured"; }  # the sample's data lines: x y z

# --- measurement files -------------------------------------------------------------------------
: >"$tmp/empty.xyz"
check_case empty-file "empty.xyz: empty file" "$tmp/empty.xyz"
printf '# probe ball centres\n# none\n\n' >"$tmp/comments.xyz"
check_case comment-only "comments.xyz: no points" "$tmp/comments.xyz"
points | awk 'NR == 7 { $3 = "nan" } { print }' >"$tmp/nan.xyz"
check_case nan "nan.xyz:7: field 3 ('nan') is not a finite number" "$tmp/nan.xyz"
points | awk 'NR == 9 { $1 = "-inf" } { print }' >"$tmp/inf.xyz"
check_case inf "inf.xyz:9: field 1 ('-inf') is not a finite number" "$tmp/inf.xyz"
points | awk 'NR == 3 { $2 = "1e999" } { print }' >"$tmp/overflow.xyz"
check_case overflow "overflow.xyz:3: field 2" "$tmp/overflow.xyz"
points | awk '{ printf "%.6e %.6e %.6e\n", $1 * 1e12, $2 * 1e12, $3 * 1e12 }' >"$tmp/huge.xyz"
check_case 1e12-coordinates "huge.xyz: its extent of" "$tmp/huge.xyz"
awk 'BEGIN { for (i = 0; i < 200; i++) printf "%g %g 3\n", i * 0.3, i * 0.1 }' >"$tmp/line.xyz"
check_case collinear "line.xyz: the points lie along one line" "$tmp/line.xyz"
awk 'BEGIN { for (i = 0; i < 200; i++) print "1.5 -2 3.25" }' >"$tmp/equal.xyz"
check_case all-equal "equal.xyz: only 1 distinct points of 200" "$tmp/equal.xyz"
printf '0 0 0\n1 1 1\n' >"$tmp/two.xyz"
check_case two-points "two.xyz: only 2 points, at least 3 needed" "$tmp/two.xyz"
random_bytes 6000 11 >"$tmp/random.xyz"
check_case random-xyz "random.xyz:1:" "$tmp/random.xyz"
random_bytes 6000 12 >"$tmp/random.csv"
check_case random-csv "random.csv:" "$tmp/random.csv"
{ printf 'ply\n'; random_bytes 6000 13; } >"$tmp/random.ply"
check_case random-ply "random.ply:" "$tmp/random.ply"
printf 'ply\nformat binary_little_endian 1.0\nelement vertex 4000000000\nproperty double x\nproperty double y\nproperty double z\nend_header\n0123456789abcdef01234567' >"$tmp/claims.ply"
check_case ply-claims-4e9-vertices "claims.ply" "$tmp/claims.ply"
awk 'BEGIN { printf "0 0 "; for (i = 0; i < 3000000; i++) printf "7"; print "" }' >"$tmp/longline.xyz"
check_case 3MB-line "longline.xyz:1:" "$tmp/longline.xyz"
# Each point twice: reported, not dropped; the lens is still checked (and passes).
{ points; points; } >"$tmp/dups.xyz"
run duplicates 0 "" -- "$lensqc" check --quiet --design "$design" --measured "$tmp/dups.xyz" \
  --probe-radius 1 --aperture-mm 60 --out "$tmp/out-dups"
grep -q "2821 duplicate points (first at line 2822)" "$tmp/out-dups/result.json" &&
  ok "duplicates reported in result.json" || bad "duplicates not reported"

# --- design files ------------------------------------------------------------------------------
check_design() {
  local name=$1 pattern=$2 file=$3
  run "$name" 2 "$pattern" -- "$lensqc" check --quiet --design "$file" --measured "$measured" \
    --out "$tmp/out-$name"
  no_partial "$name" "$tmp/out-$name"
}
random_bytes 6000 21 >"$tmp/random.step"
check_design random-step "random.step: not a readable STEP file" "$tmp/random.step"
head -c 150000 "$design" >"$tmp/truncated.step"
check_design truncated-step "truncated.step: not a readable STEP file" "$tmp/truncated.step"
random_bytes 6000 22 >"$tmp/random.igs"
check_design random-iges "random.igs" "$tmp/random.igs"
head -c 100000 "$src/samples/pal/design.iges" >"$tmp/truncated.igs"
check_design truncated-iges "truncated.igs" "$tmp/truncated.igs"
cat >"$tmp/noface.step" <<'EOF'
ISO-10303-21;
HEADER;
FILE_DESCRIPTION((''),'2;1');
FILE_NAME('noface.step','2026-12-14T00:00:00',(''),(''),'','','');
FILE_SCHEMA(('AUTOMOTIVE_DESIGN { 1 0 10303 214 1 1 1 1 }'));
ENDSEC;
DATA;
#1=CARTESIAN_POINT('',(0.,0.,0.));
ENDSEC;
END-ISO-10303-21;
EOF
check_design step-without-faces "noface.step: no shape could be transferred" "$tmp/noface.step"
# 200 000 nested parentheses overflowed OpenCASCADE's recursive STEP parser's stack (found by the
# fuzzer; in a batch the overflow struck inside malloc and the process hung): refused first.
{
  sed -n '1,/^DATA;/p' "$src/samples/sphere/design.step"
  printf "#1=CARTESIAN_POINT('',"
  printf '%*s' 200000 '' | tr ' ' '('
  printf '0.'
  printf '%*s' 200000 '' | tr ' ' ')'
  printf ');\nENDSEC;\nEND-ISO-10303-21;\n'
} >"$tmp/deep.step"
check_design step-nested-200000-deep "deep.step:10: parentheses nested deeper than 1000 levels" \
  "$tmp/deep.step"
cp "$design" "$tmp/design.txt"
check_design unknown-extension "design.txt: unknown extension" "$tmp/design.txt"

# A batch goes on past a broken design and a broken measurement, and reports them.
printf 'lens_id,design,measured\nbad-design,%s,%s\ndeep-design,%s,%s\nbad-measured,%s,%s\ngood,%s,%s\n' \
  "$tmp/random.step" "$measured" "$tmp/deep.step" "$measured" "$design" "$tmp/random.xyz" \
  "$design" "$measured" >"$tmp/mixed.csv"
run batch-goes-on 2 - -- "$lensqc" batch --quiet --manifest "$tmp/mixed.csv" --probe-radius 1 \
  --out "$tmp/batch-mixed"
grep -q "4 lenses: 1 pass, 0 fail, 0 indeterminate, 3 could not be checked" "$tmp/stdout" &&
  ok "batch-goes-on: summary line" || { bad "batch-goes-on: summary line"; cat "$tmp/stdout"; }
grep -q '^good,checked,pass' "$tmp/batch-mixed/summary.csv" && ok "batch-goes-on: the good lens passed" ||
  { bad "batch-goes-on: the good lens"; cat "$tmp/batch-mixed/summary.csv"; }
grep -q 'random.step: not a readable STEP file' "$tmp/batch-mixed/summary.csv" &&
  ok "batch-goes-on: the broken design is named" || bad "batch-goes-on: broken design not named"

# --- a measurement of something else -----------------------------------------------------------
points | awk '{ print $1 * 3, $2 * 3, $3 }' >"$tmp/wider.xyz"
check_case not-overlapping "wider.xyz: only" "$tmp/wider.xyz"
grep -q "does not match this design" "$tmp/stderr" && ok "not-overlapping: says it does not match" ||
  bad "not-overlapping: message"
points | awk '{ print $1 * 1000, $2 * 1000, $3 * 1000 }' >"$tmp/in_um.xyz"
check_case unit-mix-up "suggests a unit mix-up: check --units" "$tmp/in_um.xyz"
run unit-given 0 "" -- "$lensqc" check --quiet --design "$design" --measured "$tmp/in_um.xyz" \
  --units um --probe-radius 1 --aperture-mm 60 --out "$tmp/out-unit-given"

# --- paths -------------------------------------------------------------------------------------
check_case folder-as-file "is a folder, not a file" "$tmp"
check_case missing-file "missing.xyz: no such file" "$tmp/missing.xyz"
run folder-as-design 2 "is a folder" -- "$lensqc" check --quiet --design "$tmp" --measured "$measured" --out "$tmp/out-fd"
points >"$tmp/secret.xyz"
chmod 000 "$tmp/secret.xyz"
as_user=()
if [ "$(id -u)" = 0 ]; then as_user=(setpriv --reuid=65534 --regid=65534 --clear-groups); fi
if [ "$(id -u)" = 0 ] && ! command -v setpriv >/dev/null; then
  bad "unreadable file: running as root without setpriv, cannot drop the privilege"
else
  mkdir -m 777 "$tmp/anyone"
  run unreadable-file 2 "secret.xyz: cannot be opened: Permission denied" -- "${as_user[@]}" \
    "$lensqc" check --quiet --design "$design" --measured "$tmp/secret.xyz" --out "$tmp/anyone/out"
  mkdir -p "$tmp/readonly"
  chmod 555 "$tmp/readonly"
  run unwritable-out-folder 2 "readonly/lens: cannot create folder" -- "${as_user[@]}" "$lensqc" \
    check --quiet --design "$design" --measured "$measured" --out "$tmp/readonly/lens"
fi
printf 'x' >"$tmp/afile"
run out-under-a-file 2 "afile" -- "$lensqc" check --quiet --design "$design" --measured "$measured" \
  --out "$tmp/afile/lens"

# --- full disk ---------------------------------------------------------------------------------
run stdout-to-dev-full 2 "cannot write to standard output: No space left on device" -- \
  sh -c "exec '$lensqc' info '$design' >/dev/full"
"$lensqc" tessellate --quiet --design "$src/samples/sphere/design.step" --chord-mm 0.1 \
  --out "$tmp/lod" >/dev/null
run result-to-dev-full 2 "/dev/full: write failed: No space left on device" -- \
  "$lensqc" register --quiet "$tmp/lod/lod_0.1mm.ply" "$tmp/lod/lod_0.1mm.ply" --out /dev/full
[ -c /dev/full ] && ok "/dev/full is still a device" || bad "/dev/full was replaced"
# A disk that fills during the check: files over 64 KiB cannot be written (RLIMIT_FSIZE, the
# signal ignored so that write() fails with EFBIG as on a full disk). The report PNG is larger.
run disk-fills-during-check 2 "report.png: write failed: File too large" -- \
  bash -c "trap '' XFSZ; ulimit -f 128; exec '$lensqc' check --quiet --design '$design' --measured '$measured' --probe-radius 1 --out '$tmp/out-full'"
no_partial disk-fills-during-check "$tmp/out-full"

# --- lens ids ----------------------------------------------------------------------------------
batch_case() {
  local name=$1 id=$2 pattern=$3
  printf 'lens_id,design,measured\nL1,%s,%s\n"%s",%s,%s\n' "$design" "$measured" "$id" "$design" \
    "$measured" >"$tmp/$name.csv"
  run "lens-id-$name" 2 "$pattern" -- "$lensqc" batch --quiet --manifest "$tmp/$name.csv" \
    --out "$tmp/batch-$name"
  if [ -e "$tmp/batch-$name" ] || [ -e "$tmp/escape" ]; then bad "lens-id-$name: wrote output"; else ok "lens-id-$name: nothing written"; fi
}
batch_case dotdot "../escape" "dotdot.csv:3: lens id '../escape'"
batch_case slash "a/b" "slash.csv:3: lens id 'a/b' contains '/'"
batch_case control "$(printf 'L\001x')" "control.csv:3: lens id 'L\\x01x' contains '\\x01'"
batch_case sql "L2'; DROP TABLE lenses; --" "sql.csv:3: lens id 'L2'; DROP TABLE lenses; --' contains '''"
batch_case dotdot-only ".." "dotdot-only.csv:3: lens id '..'"
# A check's --lens-id goes into the report and result only: SQL and quotes are kept as text.
run lens-id-sql-in-check 0 "" -- "$lensqc" check --quiet --design "$design" --measured "$measured" \
  --probe-radius 1 --lens-id "Robert'); DROP TABLE lenses;--" --out "$tmp/out-sql"
grep -qF '"lens_id": "Robert'"'"'); DROP TABLE lenses;--"' "$tmp/out-sql/result.json" &&
  ok "lens id kept verbatim in result.json" || bad "lens id not kept verbatim"

# --- no false pass (issue 12) ------------------------------------------------------------------
# verdict_case NAME EXIT VERDICT PATTERN check options...: exit code, the verdict in
# result.json, and PATTERN (grep -F) in its reason.
verdict_case() {
  local name=$1 code=$2 verdict=$3 pattern=$4
  shift 4
  run "$name" "$code" - -- "$lensqc" check --quiet --design "$design" --probe-radius 1 \
    --out "$tmp/out-$name" "$@"
  if grep -q "\"verdict\": \"$verdict\"" "$tmp/out-$name/result.json" &&
    grep '"reason"' "$tmp/out-$name/result.json" | grep -qF -- "$pattern"; then
    ok "$name: $verdict, says '$pattern'"
  else
    bad "$name: not $verdict with '$pattern'"
    grep -E '"(verdict|reason)"' "$tmp/out-$name/result.json"
  fi
}
points | awk '$1 * $1 + $2 * $2 < 25' >"$tmp/centre5.xyz"
verdict_case centre-only 1 indeterminate "clear aperture (from the design's face" \
  --measured "$tmp/centre5.xyz"
verdict_case centre-only-wide-aperture 1 indeterminate "of the 60 mm clear aperture (from the aperture option" \
  --measured "$tmp/centre5.xyz" --aperture-mm 60
points | awk '$2 > 0' >"$tmp/half.xyz"
verdict_case half-lens 1 indeterminate "clear aperture" --measured "$tmp/half.xyz" --aperture-mm 60
verdict_case all-tolerances-off 1 indeterminate "no criterion enabled" --measured "$measured" \
  --pv-um off --rms-um off --sphere-dpt off --cylinder-dpt off
printf '{"pv_um": null, "rms_um": null, "mean_sphere_dpt": null, "cylinder_dpt": null}' >"$tmp/off.json"
verdict_case tolerance-file-nulls 1 indeterminate "no criterion enabled" --measured "$measured" \
  --tolerances "$tmp/off.json"
check_case mm-read-as-um "check --units" "$measured" --units um
grep -q '"pv_um": null' "$tmp/out-mm-read-as-um/result.json" && ok "mm-read-as-um: pv_um is null" ||
  bad "mm-read-as-um: pv_um not null"
verdict_case small-aperture 0 pass "all criteria met" --measured "$measured" --aperture-mm 20
grep -q "does not match" "$tmp/out-small-aperture/result.json" && bad "small-aperture: called a mismatch" ||
  ok "small-aperture: not called a mismatch"
# The central 20 mm of a lens with a 30 um bump outside them: whole, it fails; the centre alone
# never passes for the whole lens.
points | awk '{ x = $1 - 18; y = $2 + 4; b = 30 * exp(-(x * x + y * y) / 18); print $1, $2, $3 + b / 1000 }' \
  >"$tmp/bumped.xyz"
verdict_case bumped-whole 1 fail "pv_um" --measured "$tmp/bumped.xyz" --aperture-mm 60
awk '$1 * $1 + $2 * $2 < 100' "$tmp/bumped.xyz" >"$tmp/bumped-centre.xyz"
verdict_case bumped-centre 1 indeterminate "clear aperture" --measured "$tmp/bumped-centre.xyz" \
  --aperture-mm 60
# --- data safety (issue 12) ---------------------------------------------------------------------
# No output replaces an input: a measurement named deviations.csv inside --out is refused before
# the check (exit 2, both paths named) and left byte for byte; so is a hard link to one.
mkdir -p "$tmp/safe-out"
cp "$measured" "$tmp/safe-out/deviations.csv"
cp "$measured" "$tmp/safe-copy.xyz"
run input-is-deviations-csv 2 "deviations.csv would replace the input --measured $tmp/safe-out/deviations.csv" -- \
  "$lensqc" check --quiet --design "$design" --measured "$tmp/safe-out/deviations.csv" \
  --probe-radius 1 --out "$tmp/safe-out"
cmp -s "$tmp/safe-out/deviations.csv" "$tmp/safe-copy.xyz" && [ ! -e "$tmp/safe-out/result.json" ] &&
  ok "input-is-deviations-csv: the measurement is untouched, nothing written" ||
  bad "input-is-deviations-csv: the measurement was changed or outputs written"
mkdir -p "$tmp/safe-link"
ln "$tmp/safe-copy.xyz" "$tmp/safe-link/result.json"
run input-hard-linked-as-result-json 2 "result.json would replace the input --measured $tmp/safe-copy.xyz" -- \
  "$lensqc" check --quiet --design "$design" --measured "$tmp/safe-copy.xyz" --probe-radius 1 \
  --out "$tmp/safe-link"
cmp -s "$tmp/safe-copy.xyz" "$measured" && ok "hard link: the measurement is untouched" ||
  bad "hard link: the measurement was changed"
# In a batch: a lens's measurement as the summary, the manifest as the history database.
mkdir -p "$tmp/safe-batch"
cp "$measured" "$tmp/safe-batch/summary.csv"
printf 'lens_id,design,measured\nL1,%s,%s\n' "$design" "$tmp/safe-batch/summary.csv" >"$tmp/safe.csv"
run batch-input-is-summary-csv 2 "summary.csv would replace the input measurement of lens 'L1' (manifest line 2)" -- \
  "$lensqc" batch --quiet --manifest "$tmp/safe.csv" --out "$tmp/safe-batch"
cmp -s "$tmp/safe-batch/summary.csv" "$measured" && [ ! -e "$tmp/safe-batch/history.sqlite" ] &&
  ok "batch-input-is-summary-csv: untouched, nothing written" || bad "batch-input-is-summary-csv: written"
run batch-manifest-is-history 2 "would replace the input --manifest $tmp/safe.csv" -- \
  "$lensqc" batch --quiet --manifest "$tmp/safe.csv" --out "$tmp/safe-batch2" --db "$tmp/safe.csv"
grep -q '^lens_id,design,measured$' "$tmp/safe.csv" && ok "the manifest is untouched" ||
  bad "the manifest was changed"

# Stale reports: an error after a pass in the same folder leaves only the error's result.json.
run stale-first-pass 0 "" -- "$lensqc" check --quiet --design "$design" --measured "$measured" \
  --probe-radius 1 --out "$tmp/stale"
[ -e "$tmp/stale/report.png" ] && [ -e "$tmp/stale/deviations.csv" ] && ok "stale-first-pass: report written" ||
  bad "stale-first-pass: no report"
printf '1 2 3\nbroken\n' >"$tmp/stale-broken.xyz"
run stale-then-error 2 "stale-broken.xyz:2:" -- "$lensqc" check --quiet --design "$design" \
  --measured "$tmp/stale-broken.xyz" --probe-radius 1 --out "$tmp/stale"
no_partial stale-then-error "$tmp/stale"
[ "$(ls -A "$tmp/stale")" = result.json ] && ok "stale-then-error: only result.json in the folder" ||
  bad "stale-then-error: left $(ls -A "$tmp/stale" | tr '\n' ' ')"

# A signal during the output writes: the writer pauses (a test hook) while its temporaries exist;
# SIGTERM (and SIGINT with its default action restored) removes them and ends the check by the
# signal; nothing half-written is left.
signal_case() {
  local sig=$1 out=$tmp/signal-$1 pid i
  LENSQC_TEST_PAUSE_BEFORE_RENAME_MS=20000 env --default-signal=INT "$lensqc" check --quiet \
    --design "$design" --measured "$measured" --probe-radius 1 --out "$out" >/dev/null 2>&1 &
  pid=$!
  for ((i = 0; i < 1200; i++)); do  # up to 120 s for the check to reach its writes
    # Every output's temporary is written before the pause (result.json's on a second thread,
    # before the page is drawn).
    [ -e "$out/result.json" ] && break
    ls -A "$out" 2>/dev/null | grep -q '^\.lensqc.tmp-.*result\.json$' &&
      ls -A "$out" 2>/dev/null | grep -q '^\.lensqc.tmp-.*report\.pdf$' && break
    kill -0 "$pid" 2>/dev/null || break
    sleep 0.1
  done
  ls -A "$out" 2>/dev/null | grep -q '^\.lensqc.tmp-.*report\.png$' &&
    ok "signal-$sig: temporaries exist before the signal" || bad "signal-$sig: no temporaries seen"
  kill -s "$sig" "$pid"
  wait "$pid"
  local got=$? want=$((128 + $(kill -l "$sig")))
  [ "$got" = "$want" ] && ok "signal-$sig: ended by the signal (exit $got)" ||
    bad "signal-$sig: exit $got, expected $want"
  [ -z "$(ls -A "$out" 2>/dev/null)" ] && ok "signal-$sig: no temporary or partial file left" ||
    bad "signal-$sig: left $(ls -A "$out" | tr '\n' ' ')"
}
signal_case TERM
signal_case INT
# Temporaries of an ended run (this version's names and the earlier ones) are removed by the next
# check and batch in the folders they own; another process's live temporary and other files stay.
dead=$(sh -c 'echo $$')
mkdir -p "$tmp/stale-tmp/lenses/L1"
for f in ".lensqc.tmp-$dead-0-report.png" ".tmp-$dead-report.png" "..tmp-$dead-deviations.csv.tmp-$dead-1"; do
  printf 'half' >"$tmp/stale/$f"
  printf 'half' >"$tmp/stale-tmp/$f"
  printf 'half' >"$tmp/stale-tmp/lenses/L1/$f"
done
printf 'keep' >"$tmp/stale/.lensqc.tmp-$$-0-report.png"  # this script is running
printf 'keep' >"$tmp/stale/notes.tmp-1-2"
run stale-temporaries-check 0 "" -- "$lensqc" check --quiet --design "$design" --measured "$measured" \
  --probe-radius 1 --out "$tmp/stale"
[ "$(ls -A "$tmp/stale" | LC_ALL=C sort | tr '\n' ' ')" = ".lensqc.tmp-$$-0-report.png deviations.csv notes.tmp-1-2 report.pdf report.png result.json " ] &&
  ok "stale-temporaries-check: removed, the rest kept" || bad "stale-temporaries-check: $(ls -A "$tmp/stale" | tr '\n' ' ')"
printf 'lens_id,design,measured\nL1,%s,%s\n' "$design" "$measured" >"$tmp/stale-tmp.csv"
run stale-temporaries-batch 0 "" -- "$lensqc" batch --quiet --manifest "$tmp/stale-tmp.csv" \
  --probe-radius 1 --out "$tmp/stale-tmp"
if ls -A "$tmp/stale-tmp" "$tmp/stale-tmp/lenses/L1" | grep -q 'tmp-'; then
  bad "stale-temporaries-batch: $(ls -A "$tmp/stale-tmp" "$tmp/stale-tmp/lenses/L1" | tr '\n' ' ')"
else ok "stale-temporaries-batch: removed from the output and lens folders"; fi

# --jobs beyond the cores is capped with one info line; --out equal to or inside --folder is
# refused (a second run would read OUT/lenses as a lens), nothing written there.
run jobs-100000 0 "" -- "$lensqc" batch --manifest "$tmp/stale-tmp.csv" --probe-radius 1 \
  --out "$tmp/jobs" --jobs 100000
[ "$(grep -c "info: --jobs 100000 is more than the [0-9]* cores of this machine: using [0-9]*$" "$tmp/stderr")" = 1 ] &&
  ok "jobs-100000: capped, said in one info line" || { bad "jobs-100000: no info line"; cat "$tmp/stderr"; }
mkdir -p "$tmp/layout"
"$lensqc" make-sample --kind toric --out "$tmp/layout/P1" --step-mm 2 --aperture-mm 30 \
  --blank-mm 40 --no-iges --quiet >/dev/null
run batch-out-is-folder 2 "the output folder $tmp/layout is the lens folder $tmp/layout or inside it" -- \
  "$lensqc" batch --quiet --folder "$tmp/layout" --out "$tmp/layout" --probe-radius 1
run batch-out-inside-folder 2 "the output folder $tmp/layout/qc is the lens folder $tmp/layout or inside it" -- \
  "$lensqc" batch --quiet --folder "$tmp/layout" --out "$tmp/layout/qc" --probe-radius 1
[ "$(ls -A "$tmp/layout")" = P1 ] && ok "batch-out-in-folder: nothing written" ||
  bad "batch-out-in-folder: wrote $(ls -A "$tmp/layout" | tr '\n' ' ')"
run batch-out-beside-folder 0 "" -- "$lensqc" batch --quiet --folder "$tmp/layout" \
  --out "$tmp/layout-qc" --probe-radius 1
# --- input and options (issue 12) ---
# Numbers are decimal only; a value with junk, inf or nan is refused naming the option as typed.
check_case hex-number "--pv-um: '0x10' is not a decimal number" "$measured" --pv-um 0x10
check_case hex-float "--pv-um: '0x1p-2' is not a decimal number" "$measured" --pv-um 0x1p-2
check_case inf-option "--rms-um: 'inf' is not a decimal number" "$measured" --rms-um inf
check_case nan-option "--aperture-mm: 'nan' is not a decimal number" "$measured" --aperture-mm nan
check_case trailing-junk "--outlier-sigmas: '5x' is not a decimal number" "$measured" --outlier-sigmas 5x
check_case alias-out-of-range "--index must be in (1, 3) or 'auto', got 5" "$measured" --index 5
run batch-hex-int 2 "--jobs: '0x4' is not an integer" -- "$lensqc" batch --quiet \
  --manifest "$tmp/none.csv" --out "$tmp/out-hexjobs" --jobs 0x4
run batch-option-name 2 "--thumbnail-px must be in [16, 1024], got 5" -- "$lensqc" batch --quiet \
  --manifest "$tmp/none.csv" --out "$tmp/out-thumb" --thumbnail-px 5
grep -q "BatchOptions" "$tmp/stderr" && bad "internal name in a message" || ok "no internal name in the message"
# A repeated option, also under its old name, is an error, not "last one wins".
check_case repeated-option "option --pv-um given twice" "$measured" --pv-um 5 --pv-um 6
check_case repeated-alias "options --index and --refractive-index are the same option, given twice" \
  "$measured" --index 1.5 --refractive-index 1.53
# A JSON key given twice (tolerance file, register --init) is an error naming the key.
printf '{"pv_um": 5, "pv_um": 50}\n' >"$tmp/twice.json"
check_case tolerance-key-twice "twice.json: key 'pv_um' appears twice" "$measured" --tolerances "$tmp/twice.json"
printf '{"fixed_from_moving": [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]], "fixed_from_moving": []}\n' >"$tmp/init.json"
{ printf 'ply\nformat ascii 1.0\nelement vertex %s\nproperty double x\nproperty double y\nproperty double z\nend_header\n' \
  "$(points | wc -l)"; points; } >"$tmp/cloud.ply"
run init-key-twice 2 "init.json: key 'fixed_from_moving' appears twice" -- "$lensqc" register --quiet \
  "$tmp/cloud.ply" "$tmp/cloud.ply" --init "$tmp/init.json" --out "$tmp/out-init.json"
# A UTF-8 byte-order mark (spreadsheet CSV, some editors' JSON) is skipped everywhere.
printf '\357\273\277{"pv_um": 50, "rms_um": 20}\n' >"$tmp/bom.json"
run tolerance-bom 0 "" -- "$lensqc" check --quiet --design "$design" --measured "$measured" \
  --probe-radius 1 --tolerances "$tmp/bom.json" --out "$tmp/out-tolbom"
grep -q '"pv_um": 50.0' "$tmp/out-tolbom/result.json" && ok "tolerance file with a BOM read" || bad "tolerance file with a BOM not read"
# --options repeats a check from its result.json (inputs and every option), the command line on top.
run options-from-result 0 "" -- "$lensqc" check --quiet --options "$tmp/out-tolbom/result.json" \
  --rms-um 19 --out "$tmp/out-again"
grep -q '"pv_um": 50.0' "$tmp/out-again/result.json" && grep -q '"rms_um": 19.0' "$tmp/out-again/result.json" &&
  ok "options read back from result.json" || bad "options not read back from result.json"
{ printf '\357\273\277x,y,z\n'; points | awk '{ print $1 "," $2 "," $3 }'; } >"$tmp/bom.csv"
run point-csv-bom 0 "" -- "$lensqc" check --quiet --design "$design" --measured "$tmp/bom.csv" \
  --probe-radius 1 --aperture-mm 60 --out "$tmp/out-csvbom"
{ printf '\357\273\2771 2 x\n'; } >"$tmp/bomfield.xyz"
check_case bom-then-bad-field "bomfield.xyz:1: field 3 ('x') is not a number" "$tmp/bomfield.xyz"
# A column named twice in a point CSV.
{ printf 'x,y,z,x\n'; points | awk '{ print $1 "," $2 "," $3 "," $1 }'; } >"$tmp/twice.csv"
check_case csv-column-twice "twice.csv:1: CSV column 'x' appears twice" "$tmp/twice.csv"
# CR-only line ends (old Mac, some instrument exports) are line ends, not "only 1 points".
points | awk '{ printf "%s\r", $0 }' >"$tmp/cr.xyz"
run cr-only-lines 0 "" -- "$lensqc" check --quiet --design "$design" --measured "$tmp/cr.xyz" \
  --probe-radius 1 --aperture-mm 60 --out "$tmp/out-cr"
grep -q '"points_read": 2821' "$tmp/out-cr/result.json" && ok "CR-only file: every point read" || bad "CR-only file: points lost"
# The unknown-extension hint names what works (there is no option to choose a format).
points >"$tmp/points.dat"
check_case unknown-extension "(name it .xyz, .txt, .asc, .csv or .ply)" "$tmp/points.dat"
# Manifests: a value error names the file, line and column; BOM and CR-only lines are read;
# repeated columns (also an old and a new name) are errors.
printf 'lens_id,design,measured,pv_um\nL1,%s,%s,5\nL2,%s,%s,0x10\n' "$design" "$measured" "$design" "$measured" >"$tmp/hex.csv"
run manifest-hex 2 "hex.csv:3: column pv_um: '0x10' is not a decimal number" -- "$lensqc" batch \
  --quiet --manifest "$tmp/hex.csv" --out "$tmp/out-mhex"
printf 'lens_id,design,measured,rms_um\nL1,%s,%s,0x1p-2\n' "$design" "$measured" >"$tmp/hexf.csv"
run manifest-hex-float 2 "hexf.csv:2: column rms_um: '0x1p-2' is not a decimal number" -- \
  "$lensqc" batch --quiet --manifest "$tmp/hexf.csv" --out "$tmp/out-mhexf"
printf 'lens_id,design,measured,aperture_mm\nL1,%s,%s,-4\n' "$design" "$measured" >"$tmp/range.csv"
run manifest-range 2 "range.csv:2: column aperture_mm must be >= 0 mm, got -4" -- "$lensqc" batch \
  --quiet --manifest "$tmp/range.csv" --out "$tmp/out-mrange"
printf 'lens_id,design,measured,pv_um,pv_um\nL1,%s,%s,5,6\n' "$design" "$measured" >"$tmp/col2.csv"
run manifest-column-twice 2 "col2.csv:1: column 'pv_um' appears twice" -- "$lensqc" batch --quiet \
  --manifest "$tmp/col2.csv" --out "$tmp/out-mcol2"
printf 'lens_id,design,measured,index,refractive_index\nL1,%s,%s,1.5,1.53\n' "$design" "$measured" >"$tmp/alias.csv"
run manifest-alias-twice 2 "alias.csv:1: columns 'index' and 'refractive_index' both set refractive_index" \
  -- "$lensqc" batch --quiet --manifest "$tmp/alias.csv" --out "$tmp/out-malias"
printf '\357\273\277lens_id,design,measured,probe_radius_mm\rL1,%s,%s,1\r' "$design" "$measured" >"$tmp/bomcr.csv"
run manifest-bom-cr 0 "" -- "$lensqc" batch --quiet --manifest "$tmp/bomcr.csv" --out "$tmp/out-mbomcr"
[ -s "$tmp/out-mbomcr/lenses/L1/result.json" ] && ok "manifest with a BOM and CR lines checked its lens" || bad "manifest with a BOM and CR lines: no lens checked"

# --- the check's inputs and outputs (issue 27) -------------------------------------------------
# Every output is a file of its own: --correction-out over the run's own result.json (or a link
# to its deviations.csv) is refused before the check, the earlier outputs untouched.
run own-first-pass 0 "" -- "$lensqc" check --quiet --design "$design" --measured "$measured" \
  --probe-radius 1 --out "$tmp/own"
cp "$tmp/own/result.json" "$tmp/own-result.json"
run correction-over-result-json 2 "--correction-out $tmp/own/result.json is --out's result.json" -- \
  "$lensqc" check --quiet --design "$design" --measured "$measured" --probe-radius 1 \
  --out "$tmp/own" --correction-out "$tmp/own/result.json"
cmp -s "$tmp/own/result.json" "$tmp/own-result.json" && ok "correction-over-result-json: result.json untouched" ||
  bad "correction-over-result-json: result.json replaced"
ln -s "$tmp/own/deviations.csv" "$tmp/own-link.sdf"
run correction-over-deviations-link 2 "is --out's deviations.csv" -- "$lensqc" check --quiet \
  --design "$design" --measured "$measured" --probe-radius 1 --out "$tmp/own" \
  --correction-out "$tmp/own-link.sdf"
# Every output target is tried before the work: a folder, /proc/version, a missing folder. The
# run fails with one story: nothing written, not even the --out folder.
for target in "$tmp" /proc/version "$tmp/no-such-folder/corr.sdf"; do
  rm -rf "$tmp/out-target"
  run "correction-out-$(basename "$target")" 2 "--correction-out $target" -- "$lensqc" check --quiet \
    --design "$design" --measured "$measured" --probe-radius 1 --out "$tmp/out-target" \
    --correction-out "$target"
  [ ! -e "$tmp/out-target" ] && ok "correction-out-$(basename "$target"): nothing written" ||
    bad "correction-out-$(basename "$target"): wrote $(ls -A "$tmp/out-target" | tr '\n' ' ')"
done
# A correction only for a verdict on a covered lens: a pass writes one (result.json says so); an
# error into the same folder removes it; half a lens (indeterminate) writes none.
run correction-pass 0 "" -- "$lensqc" check --quiet --design "$design" --measured "$measured" \
  --probe-radius 1 --out "$tmp/corr" --correction-out "$tmp/corr/corr.sdf"
[ -s "$tmp/corr/corr.sdf" ] && grep -q '"written": true' "$tmp/corr/result.json" &&
  ok "correction-pass: corr.sdf written and recorded" || bad "correction-pass: no corr.sdf"
run correction-then-error 2 "stale-broken.xyz:2:" -- "$lensqc" check --quiet --design "$design" \
  --measured "$tmp/stale-broken.xyz" --probe-radius 1 --out "$tmp/corr" \
  --correction-out "$tmp/corr/corr.sdf"
[ "$(ls -A "$tmp/corr")" = result.json ] && grep -q '"written": false' "$tmp/corr/result.json" &&
  ok "correction-then-error: the earlier corr.sdf is gone" || bad "correction-then-error: left $(ls -A "$tmp/corr" | tr '\n' ' ')"
run correction-half-lens 1 - -- "$lensqc" check --quiet --design "$design" --measured "$tmp/half.xyz" \
  --probe-radius 1 --aperture-mm 60 --out "$tmp/corr-half" --correction-out "$tmp/corr-half/corr.sdf"
[ ! -e "$tmp/corr-half/corr.sdf" ] && grep -q '"note": "the measurement covers' "$tmp/corr-half/result.json" &&
  grep -q "no correction surface written: the measurement covers" "$tmp/stderr" &&
  ok "correction-half-lens: no grid, the reason said" || bad "correction-half-lens: a grid or no reason"
# 3 million copies of one point: refused in seconds (the duplicate search was quadratic).
awk 'BEGIN { for (i = 0; i < 3000000; i++) print "1.5 -2 3.25" }' >"$tmp/same3m.xyz"
start=$SECONDS
check_case 3M-identical-points "same3m.xyz:1: 3000000 of the 3000000 points lie at this line's position" \
  "$tmp/same3m.xyz"
[ $((SECONDS - start)) -le 30 ] && ok "3M-identical-points: within 30 s" || bad "3M-identical-points: $((SECONDS - start)) s"
rm -f "$tmp/same3m.xyz"
# A named pipe blocked the check forever; /dev/zero as a fixture ended in std::bad_alloc.
mkfifo "$tmp/pipe"
for option in --fixture --tolerances --reference-points; do
  run "fifo$option" 2 "$tmp/pipe: is not a regular file" -- "$lensqc" check --quiet --design "$design" \
    --measured "$measured" --probe-radius 1 --out "$tmp/out-fifo" "$option" "$tmp/pipe"
done
check_case fifo-measured "$tmp/pipe: is not a regular file" "$tmp/pipe"
run dev-zero-fixture 2 "--fixture /dev/zero: is not a regular file" -- "$lensqc" check --quiet \
  --design "$design" --measured "$measured" --probe-radius 1 --out "$tmp/out-zero" --fixture /dev/zero
# Long numbers: refused by size before they are read, or quoted to 40 bytes.
big_number() { printf '1'; head -c "$1" /dev/zero | tr '\0' 1; }
{ printf '{"design_from_machine": [['; big_number 20000000; printf ', 0, 0, 0]]}'; } >"$tmp/big-fixture.json"
run fixture-20MB-number 2 "big-fixture.json: 20000039 bytes, more than the 1 MiB a fixture file may be" -- \
  "$lensqc" check --quiet --design "$design" --measured "$measured" --probe-radius 1 \
  --out "$tmp/out-bignum" --fixture "$tmp/big-fixture.json"
{ printf '{"pv_um": '; big_number 5000000; printf '}'; } >"$tmp/tol-5MB.json"
run tolerance-5MB-number 2 "tol-5MB.json: 5000012 bytes, more than the 1 MiB a tolerance file may be" -- \
  "$lensqc" check --quiet --design "$design" --measured "$measured" --out "$tmp/out-bignum" \
  --tolerances "$tmp/tol-5MB.json"
{ printf '{"DRP": ['; big_number 5000000; printf ', 0]}'; } >"$tmp/ref-5MB.json"
run reference-points-5MB-number 2 "ref-5MB.json: 5000015 bytes, more than the 1 MiB a reference-point file may be" -- \
  "$lensqc" check --quiet --design "$design" --measured "$measured" --out "$tmp/out-bignum" \
  --reference-points "$tmp/ref-5MB.json"
{ printf '{"pv_um": '; big_number 500000; printf '}'; } >"$tmp/tol-500k.json"
run tolerance-500k-number 2 "number overflow parsing '1111111111111111111111111111111111111111...'" -- \
  "$lensqc" check --quiet --design "$design" --measured "$measured" --out "$tmp/out-bignum" \
  --tolerances "$tmp/tol-500k.json"
[ "$(wc -c <"$tmp/stderr")" -lt 400 ] && ok "tolerance-500k-number: one short line" || bad "tolerance-500k-number: $(wc -c <"$tmp/stderr") bytes"
{ printf '{"DRP": ['; big_number 500000; printf 'x, 0]}'; } >"$tmp/ref-500k.json"
run reference-points-500k-token 2 "not valid JSON" -- \
  "$lensqc" check --quiet --design "$design" --measured "$measured" --out "$tmp/out-bignum" \
  --reference-points "$tmp/ref-500k.json"
[ "$(wc -c <"$tmp/stderr")" -lt 400 ] && ok "reference-points-500k-token: one short line" || bad "reference-points-500k-token: $(wc -c <"$tmp/stderr") bytes"
rm -f "$tmp/big-fixture.json" "$tmp/tol-5MB.json" "$tmp/ref-5MB.json" "$tmp/tol-500k.json" "$tmp/ref-500k.json"
# Messages that pointed the wrong way: a sag grid in micrometres, a design that only --options
# names, the tolerance file's unset value (null, not 'off').
printf 'SURFMT=1;R;F;3;3;72000;72000\r\nZZ=1;2;3\r\nZZ=1;2;3\r\nZZ=1;2;3\r\n' >"$tmp/in-um.sdf"
check_design sag-grid-in-um "in-um.sdf:1: SURFMT grid 72000 x 72000 mm, more than the 1000 mm a lens blank can be" \
  "$tmp/in-um.sdf"
sed "s|\"path\": \"$design\"|\"path\": \"$tmp/moved.step\"|; s|\"design\": \"$design\"|\"design\": \"$tmp/moved.step\"|" \
  "$tmp/own/result.json" >"$tmp/moved-result.json"
run options-names-missing-design 2 "moved.step: no such file (the design that --options $tmp/moved-result.json names; give --design to override it)" -- \
  "$lensqc" check --quiet --options "$tmp/moved-result.json" --out "$tmp/out-moved"
printf '{"pv_um": -1}\n' >"$tmp/negative.json"
check_case tolerance-file-null-not-off "negative.json: pv_um must be > 0 um or null (off), got -1" "$measured" \
  --tolerances "$tmp/negative.json"

finish
