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
exit "$status"
