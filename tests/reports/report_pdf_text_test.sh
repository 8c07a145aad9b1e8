#!/usr/bin/env bash
# report.pdf has a text layer (issue 33.8): a lab's archive finds a report by its lens id and
# verdict, and a figure can be copied from it. A small lens is checked; pdftotext (poppler-utils)
# reads back the lens id, the verdict, a criterion's figure as result.json has it, and the "µm"
# of its unit; pdfinfo reads the file without a complaint. Exit 77 (skipped) without pdftotext.
# Usage: report_pdf_text_test.sh LENSQC
set -u
lensqc=$1
command -v pdftotext > /dev/null 2>&1 || { echo "pdftotext absent (poppler-utils): skipped"; exit 77; }
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
export XDG_CACHE_HOME="$tmp/xdg-cache"
fail() { echo "FAILED: $*"; exit 1; }
"$lensqc" make-sample --kind toric --out "$tmp/gen" --step-mm 2 --aperture-mm 30 --blank-mm 40 \
  --no-iges --quiet --seed 1 || fail "make-sample"
"$lensqc" check --quiet --design "$tmp/gen/design.step" --measured "$tmp/gen/measured.xyz" \
  --probe-radius 1 --lens-id JOB-7731-R --out "$tmp/c"
rc=$?
((rc == 0 || rc == 1)) || fail "check: exit $rc"
[[ -s "$tmp/c/report.pdf" ]] || fail "no report.pdf"
pdftotext -enc UTF-8 "$tmp/c/report.pdf" "$tmp/text.txt" || fail "pdftotext"
verdict=$(python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["verdict"])' "$tmp/c/result.json")
grep -q "JOB-7731-R" "$tmp/text.txt" || fail "lens id not in the text: $(head -c 600 "$tmp/text.txt")"
grep -qw "$verdict" "$tmp/text.txt" || fail "verdict $verdict not in the text"
grep -q "µm" "$tmp/text.txt" || fail "no µm in the text (encoding)"
# A criterion's figure: the PV (µm) as the page writes it, to the decimals it shows.
pv=$(python3 - "$tmp/c/result.json" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
def find(o):
    if isinstance(o, dict):
        for k, v in o.items():
            if k in ("pv_um",) and isinstance(v, (int, float)): return v
            f = find(v)
            if f is not None: return f
    if isinstance(o, list):
        for v in o:
            f = find(v)
            if f is not None: return f
print(find(r))
PY
)
[[ $pv != None ]] || fail "no pv_um in result.json"
found=0
for d in 1 2 3; do
  grep -qF "$(printf "%.${d}f" "$pv")" "$tmp/text.txt" && found=1
done
((found)) || fail "PV $pv not in the text: $(grep -i pv "$tmp/text.txt" | head -5)"
complaints=$(pdfinfo "$tmp/c/report.pdf" 2>&1 > /dev/null)
[[ -z $complaints ]] || fail "pdfinfo: $complaints"
# Issue 33.5: the header's reason is in the index's words (criterion names and units), not the
# snake_case keys of result.json: a lens with a large form error fails on PV and RMS.
"$lensqc" make-sample --kind toric --out "$tmp/bad" --step-mm 2 --aperture-mm 30 --blank-mm 40 \
  --no-iges --quiet --seed 2 --astig 30,30 || fail "make-sample (form error)"
"$lensqc" check --quiet --design "$tmp/bad/design.step" --measured "$tmp/bad/measured.xyz" \
  --probe-radius 1 --lens-id JOB-7732-R --out "$tmp/bad-c"
(($? == 1)) || fail "check of the form error: expected exit 1"
pdftotext -enc UTF-8 "$tmp/bad-c/report.pdf" "$tmp/bad.txt" || fail "pdftotext (form error)"
grep -q "RMS .* µm over 2 µm" "$tmp/bad.txt" || fail "no reason in words: $(head -c 800 "$tmp/bad.txt")"
if grep -q "exceeds its limit\|rms_um\|pv_um" "$tmp/bad.txt"; then
  fail "snake_case reason keys on the page: $(grep "exceeds its limit\|rms_um\|pv_um" "$tmp/bad.txt" | head -3)"
fi
# Issue 33.7: the page says where default limits come from, that the reference points were not
# given, and that the pose without a fixture is how the lens lay.
for phrase in "lensqc's default limits" "#default-limits" "DRP, NRP and PRP are not" "how the lens lay"; do
  grep -qF "$phrase" "$tmp/text.txt" || fail "'$phrase' not on the page"
done
# Limits the user set are not called defaults.
"$lensqc" check --quiet --design "$tmp/gen/design.step" --measured "$tmp/gen/measured.xyz" \
  --probe-radius 1 --lens-id JOB-7733-R --pv-um 12 --rms-um 3 --mean-sphere-dpt 0.3 \
  --cylinder-dpt 0.3 --out "$tmp/set" > /dev/null
pdftotext -enc UTF-8 "$tmp/set/report.pdf" "$tmp/set.txt" || fail "pdftotext (limits set)"
! grep -qF "default limits" "$tmp/set.txt" || fail "limits given on the command line called defaults"
echo "PASS: report.pdf text layer (lens id, verdict $verdict, PV $pv; a failing lens's reason in words)"
