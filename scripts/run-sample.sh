#!/usr/bin/env bash
# From a fresh Debian 12 checkout: install what is missing, build, and run the main job, the full
# QC check, on the bundled progressive sample lens. Output goes to out/pal/.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-deps.sh
bash scripts/build.sh
lensqc=build/src/cli/lensqc
mkdir -p out
status=0
$lensqc check --design samples/pal/design.step --measured samples/pal/measured.xyz \
  --probe-radius 1 --index 1.53 --lens-id PAL-sample --out out/pal || status=$?
$lensqc curvature --quiet --design samples/pal/design.step --measured samples/pal/measured.xyz \
  --probe-radius 1 --index 1.53 --aperture-mm 60 --out out/pal/curvature
# The lens with both surfaces (issue 29): the measured toric back, its front from other.sdf (the
# design files' coordinates), the lens's power judged against the prescription.
lens_status=0
$lensqc check --quiet --design samples/lens/design.step --measured samples/lens/measured.xyz \
  --probe-radius 1 --index 1.53 --reference-points samples/lens/reference_points.json \
  --other-design samples/lens/other.sdf --rx "+2.10 -2.00 20" --lens-id lens-sample \
  --out out/lens || lens_status=$?
echo "lens sample (exit code $lens_status), result.json lens_power:"
sed -n '/^  "lens_power": {/,/^  },\?$/p' out/lens/result.json | grep -E \
  '"(DRP|NRP|PRP|grid|(sphere|cylinder)_(dpt|error_dpt)|axis_(deg|error_deg)|prism_dpt|prescription)":|"(thickness_mm|thickness_source|design_gives_prescription|max_abs_(sphere|cylinder)_error_dpt)":' \
  | grep -v '\[$' || true
echo "sample outputs: out/pal/report.png, report.pdf, result.json, deviations.csv," \
  "curvature maps in out/pal/curvature/ (check exit code $status: 0 pass, 1 fail/indeterminate)"
# Issue 30: the job's two lenses checked as the job file says (eye, prescription, index, the
# edged lens as the judged area) with their +6 D fronts (other.sdf: the job's prescription is judged
# with the lens's power), then judged as a pair (prism imbalance).
for eye in right left; do
  E=$(echo "$eye" | cut -c1 | tr rl RL)
  $lensqc check --quiet --design samples/job/$eye/design.step --measured samples/job/$eye/measured.xyz \
    --job-file samples/job/job.dcs --eye "$E" --reference-points samples/job/reference-points.json \
    --other-design samples/job/$eye/other.sdf --lens-id "job-$eye" --out "out/job/$eye" \
    || status=$?
  echo "job $eye: result.json lens_power (the job's prescription judged with the lens's power):"
  sed -n '/^  "lens_power": {/,/^  },\?$/p' "out/job/$eye/result.json" | grep -E \
    '"(judged_against|prescription|design_gives_prescription|thickness_source)":' || true
done
$lensqc pair --quiet --right out/job/right --left out/job/left --out out/job || status=$?
echo "job sample: out/job/right, out/job/left (result.json job section), out/job/pair.json"
exit "$status"
