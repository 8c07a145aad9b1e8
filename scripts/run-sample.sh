#!/usr/bin/env bash
# From a fresh Debian 12 checkout: install what is missing, build, and run the main job on the
# bundled progressive sample lens. Output goes to out/pal/.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-deps.sh
bash scripts/build.sh
lensqc=build/src/cli/lensqc
mkdir -p out
$lensqc info samples/pal/design.step
$lensqc curvature --design samples/pal/design.step --measured samples/pal/measured.xyz \
  --probe-radius 1 --index 1.53 --aperture-mm 60 --out out/pal/curvature
echo "sample outputs are in out/pal/"
