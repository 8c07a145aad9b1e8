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
echo "sample outputs: out/pal/report.png, report.pdf, result.json, deviations.csv," \
  "curvature maps in out/pal/curvature/ (check exit code $status: 0 pass, 1 fail/indeterminate)"
# Issue 30: the job's two lenses checked as the job file says (eye, prescription, index, the
# edged lens as the judged area) with their +6 D fronts, then judged as a pair (prism imbalance).
for eye in right left; do
  E=$(echo "$eye" | cut -c1 | tr rl RL)
  $lensqc check --quiet --design samples/job/$eye/design.step --measured samples/job/$eye/measured.xyz \
    --job-file samples/job/job.dcs --eye "$E" --reference-points samples/job/reference-points.json \
    --front-radius-mm 88.333 --centre-thickness-mm 4 --lens-id "job-$eye" --out "out/job/$eye" \
    || status=$?
done
$lensqc pair --quiet --right out/job/right --left out/job/left --out out/job || status=$?
echo "job sample: out/job/right, out/job/left (result.json job section), out/job/pair.json"
exit "$status"
