#!/usr/bin/env bash
# Regenerates the committed sample lenses in samples/ (reproducible: fixed seeds).
# Usage: bash scripts/make-samples.sh [path/to/lensqc]
set -euo pipefail
cd "$(dirname "$0")/.."
lensqc=${1:-build/src/cli/lensqc}
# A 1 mm interpolation grid keeps the design files small (the corridor ends y = 4 and -14 mm
# lie on grid nodes); the B-spline is the design, whatever its distance to the formula.
q="--quiet --grid-mm 1"
# Progressive addition lens, 1 mm raster (about 2 800 points), a 2.5 um bump and 3 gross outliers.
$lensqc make-sample $q --kind progressive --add-dpt 2 --seed 11 --shift-mm 3 --tilt-deg 2 \
  --rotate-z-deg 12 --noise-um 0.3 --bump 8,-6,2.5,3 --outliers 3,40 --out samples/pal
# The same design measured densely (about 40 000 points on a 0.265 mm raster).
$lensqc make-sample $q --kind progressive --add-dpt 2 --seed 12 --step-mm 0.265 --shift-mm 3 \
  --tilt-deg 2 --rotate-z-deg -8 --noise-um 0.3 --no-iges --out samples/pal-40k
# Sphero-cylinder Rx = 80 mm, Ry = 100 mm, no defect, 0.5 um noise.
$lensqc make-sample $q --kind toric --rx-mm 80 --ry-mm 100 --seed 13 --noise-um 0.5 --out samples/toric
# Conic asphere on a spiral scan with a 2 um astigmatic form error.
$lensqc make-sample $q --kind asphere --radius-mm 88.33 --conic -0.5 --seed 14 --pattern spiral \
  --noise-um 0.4 --astig 2,30 --out samples/asphere
# Sphere R = 88.33 mm (6.00 D at n = 1.53), noise-free: the curvature known answer.
$lensqc make-sample $q --kind sphere --radius-mm 88.33 --seed 15 --noise-um 0 --out samples/sphere
# A lens with both surfaces (issue 29): a toric back, -4.00 D at 20 deg and -6.00 D at 110 deg at
# n = 1.53 (R 132.5 and 88.333 mm), and its +6.00 D spherical front 4 mm below it (other.sdf).
$lensqc make-sample --quiet --kind toric --side back --rx-mm 132.5 --ry-mm 88.3333333 --axis-deg 20 \
  --refractive-index 1.53 --lens-front-radius-mm 88.3333333 --lens-thickness-mm 4 --seed 16 \
  --step-mm 1.5 --aperture-mm 50 --noise-um 0.3 --no-iges --out samples/lens
# Issue 30: the two lenses of one job (samples/job/job.dcs, written by hand: R -2.00 -0.50 x 90,
# L -1.75 -0.25 x 85 at n = 1.53, an elliptical 40 x 30 mm frame trace). Each is a toric back
# (--side back) that makes the eye's prescription with a +6 D spherical front 4 mm away:
# back meridian power = Rx meridian - 6 / (1 - 0.004 / 1.53 * 6) = Rx - 6.0956 D, radius
# 530 / |power| mm (the sphere's meridian at the axis). Measured over 50 mm of the 70 mm blank,
# 1.5 mm raster (the point file declares aperture_mm=50); with the job the edged lens is judged.
# Each eye's other.sdf is that front, 4 mm below the back in the back's coordinates (issue 29):
# the job's check judges the job's prescription with the lens's power from both surfaces.
j="--kind toric --side back --aperture-mm 50 --step-mm 1.5 --noise-um 0.2 --no-iges"
j="$j --refractive-index 1.53 --lens-front-radius-mm 88.3333333 --lens-thickness-mm 4"
$lensqc make-sample $q $j --rx-mm 65.468 --ry-mm 61.659 --axis-deg 90 --seed 16 --out samples/job/right
$lensqc make-sample $q $j --rx-mm 67.553 --ry-mm 65.468 --axis-deg 85 --seed 17 --out samples/job/left
du -sh samples
