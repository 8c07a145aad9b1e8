#!/usr/bin/env bash
# make-sample's back surfaces, fixture errors and made addition errors, end to end through
# `lensqc check`: a perfect back lens has ~0 deviation, a fixture error comes back as the
# placement asked for, a made addition error as the check's addition error; bad options are
# one-line errors (exit 2) that write nothing.
set -u
. "$(dirname "$0")/test_lib.sh" "$@"
# near NAME VALUE EXPECTED TOLERANCE
near() {
  if python3 -c "import sys; v, e, t = map(float, sys.argv[1:]); sys.exit(0 if abs(v - e) <= t else 1)" "$2" "$3" "$4"; then
    ok "$1 = $2 (expected $3 +- $4)"
  else
    bad "$1 = $2, expected $3 +- $4"
  fi
}
json() { python3 -c "import json,sys; d=json.load(open(sys.argv[1])); print(eval(sys.argv[2], {}, {'d': d}))" "$1" "$2"; }
check() {  # check DIR [options]: lensqc check of a make-sample folder into DIR/c
  local d=$1
  shift
  "$lensqc" check --quiet --no-cache --design "$d/design.step" --measured "$d/measured.xyz" --out "$d/c" "$@" >"$tmp/out" 2>"$tmp/err"
}

# A perfect back surface (noise 0) of each family: the probe offset is on the measured (+z)
# side and the deviations vanish.
for kind in sphere toric asphere progressive; do
  d="$tmp/back-$kind"
  expect 0 "make-sample --kind $kind --side back" -- "$lensqc" make-sample --quiet --kind "$kind" --side back --noise-um 0 --no-iges --out "$d"
  [ "$(json "$d/truth.json" "d['design']['side']")" = back ] && ok "truth.json says side back" || bad "truth.json side: $(json "$d/truth.json" "d['design']")"
  check "$d"
  rms=$(json "$d/c/result.json" "d['deviation']['rms_um']")
  near "perfect $kind back: deviation RMS (um)" "$rms" 0 0.01
  pv=$(json "$d/c/result.json" "d['deviation']['pv_um']")
  near "perfect $kind back: deviation PV (um)" "$pv" 0 0.05
  grep -q "^# lensqc make-sample --kind $kind --side back " "$d/measured.xyz" && ok "measured.xyz header names --side back" || bad "header: $(sed -n 2p "$d/measured.xyz")"
done
# The back is concave seen from +z: its mean sphere is negative (a toric's -5.6 D at n 1.5).
ms=$(python3 -c "import csv,sys; r=next(csv.DictReader(open(sys.argv[1]))); print(r['design_mean_sphere_dpt'])" "$tmp/back-toric/c/deviations.csv")
python3 -c "import sys; sys.exit(0 if float(sys.argv[1]) < -4 else 1)" "$ms" && ok "toric back's design mean sphere $ms D is negative" || bad "toric back's design mean sphere $ms D"

# --fixture-error on a progressive front (every placement figure determined): the check's E is
# the error given (the PRP at the origin, where the progressive's surface is nearly flat).
d="$tmp/fixture-pal"
expect 0 "make-sample --fixture-error" -- "$lensqc" make-sample --quiet --kind progressive --noise-um 0 --no-iges --out "$d" --fixture-error 1.5,20,0.3,-0.2,0.1 --fixture-tilt-base-deg 30
[ -s "$d/fixture.json" ] && ok "fixture.json written" || bad "no fixture.json"
[ "$(json "$d/fixture.json" "list(d)")" = "['design_from_machine']" ] && ok "fixture.json has design_from_machine only" || bad "fixture.json: $(cat "$d/fixture.json")"
same=$(python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['fixture']['design_from_machine'] == json.load(open(sys.argv[2]))['design_from_machine'])" "$d/truth.json" "$d/fixture.json")
[ "$same" = True ] && ok "truth.json carries fixture.json's design_from_machine" || bad "truth.json's fixture differs from fixture.json"
check "$d" --fixture "$d/fixture.json" --reference-points "$d/reference_points.json" --lens-type progressive
p="d['placement']"
near "axis error (deg)" "$(json "$d/c/result.json" "$p['axis_error_deg']")" 1.5 0.001
near "decentration x (mm)" "$(json "$d/c/result.json" "$p['decentration_mm'][0]")" 0.3 0.001
near "decentration y (mm)" "$(json "$d/c/result.json" "$p['decentration_mm'][1]")" -0.2 0.001
near "thickness error (mm)" "$(json "$d/c/result.json" "$p['thickness_error_mm']")" 0.1 0.002
# The shift moves the PRP on the curved surface (0.36 mm on R 106 mm: about 12 arcmin more
# tilt); without a shift the tilt is the one given.
d="$tmp/fixture-tilt"
"$lensqc" make-sample --quiet --kind progressive --noise-um 0 --no-iges --out "$d" --fixture-error 0,20,0,0,0 --fixture-tilt-base-deg 30
check "$d" --fixture "$d/fixture.json"
near "tilt (arcmin)" "$(json "$d/c/result.json" "$p['tilt_arcmin']")" 20 0.1
near "prism base (deg)" "$(json "$d/c/result.json" "$p['prism_base_deg']")" 30 0.2
# 28.5 arcmin at n 1.53 is 0.44 prism dioptres.
d="$tmp/fixture-prism"
"$lensqc" make-sample --quiet --kind sphere --side back --noise-um 0 --no-iges --out "$d" --fixture-error 0,28.54,0,0,0
check "$d" --fixture "$d/fixture.json" --refractive-index 1.53
near "sphere back: prism (pdpt)" "$(json "$d/c/result.json" "$p['prism_dpt']")" 0.44 0.002
# A toric back surface turned 4 degrees: the axis error (or the same turn plus the toric's own
# 180-degree symmetry, which the fit may choose) is 4 degrees.
d="$tmp/fixture-toric"
"$lensqc" make-sample --quiet --kind toric --side back --noise-um 0 --no-iges --out "$d" --fixture-error 4,0,0,0,0
check "$d" --fixture "$d/fixture.json"
axis=$(json "$d/c/result.json" "(($p['axis_error_deg'] + 90) % 180) - 90")
near "toric back: axis error modulo 180 (deg)" "$axis" 4 0.001

# --made-add-error-dpt: design.step keeps the add, the measurement is of the lens made with
# add + 0.3 D; reference_points.json is written for the check.
d="$tmp/add"
expect 0 "make-sample --made-add-error-dpt 0.3" -- "$lensqc" make-sample --quiet --kind progressive --noise-um 0 --no-iges --out "$d" --made-add-error-dpt 0.3
[ "$(json "$d/reference_points.json" "d")" = "{'DRP': [0, 8], 'NRP': [0, -16], 'PRP': [0, 0]}" ] && ok "reference_points.json" || bad "reference_points.json: $(cat "$d/reference_points.json")"
near "truth.json made add (D)" "$(json "$d/truth.json" "d['made']['add_dpt']")" 2.3 1e-9
near "truth.json design add (D)" "$(json "$d/truth.json" "d['design']['add_dpt']")" 2.0 1e-9
check "$d" --reference-points "$d/reference_points.json" --lens-type progressive
# The best fit turns and shifts the made surface, so the NRP's error is not exactly 0.30 D.
near "addition error (D)" "$(json "$d/c/result.json" "d['reference_points']['addition_error_dpt']")" 0.33 0.05
[ "$(json "$d/c/result.json" "d['verdict']")" = fail ] && ok "a lens made 0.3 D off in addition fails" || bad "verdict $(json "$d/c/result.json" "d['verdict']")"

# Bad options: one line, exit 2, nothing written.
bad_option() {  # bad_option WHAT ARGS...
  local what=$1
  shift
  rm -rf "$tmp/refused"
  expect 2 "$what" -- "$lensqc" make-sample --quiet --out "$tmp/refused" "$@"
  one_line_error "$what"
  [ ! -e "$tmp/refused" ] && ok "$what: nothing written" || bad "$what: wrote $tmp/refused"
}
bad_option "--side sideways" --kind toric --side sideways
grep -q "option --side: expected front or back, got 'sideways'" "$tmp/err" && ok "--side error names the value" || bad "--side error: $(cat "$tmp/err")"
bad_option "--made-add-error-dpt on a toric" --kind toric --made-add-error-dpt 0.3
grep -q "needs --kind progressive" "$tmp/err" && ok "--made-add-error-dpt error says why" || bad "error: $(cat "$tmp/err")"
bad_option "--made-add-error-dpt beyond 3 D" --kind progressive --add-dpt 2.5 --made-add-error-dpt 0.6
grep -q "got 3.1" "$tmp/err" && ok "the made addition is named" || bad "error: $(cat "$tmp/err")"
bad_option "--fixture-error with 3 numbers" --kind sphere --fixture-error 1,2,3
bad_option "--fixture-error not a number" --kind sphere --fixture-error 1,2,3,4,x
bad_option "--fixture-tilt-base-deg alone" --kind sphere --fixture-tilt-base-deg 30
expect 0 "make-sample --help" -- "$lensqc" make-sample --help
for flag in --side --fixture-error --fixture-tilt-base-deg --made-add-error-dpt; do
  grep -q -- "$flag" "$tmp/out" && ok "--help documents $flag" || bad "--help lacks $flag"
done
finish
