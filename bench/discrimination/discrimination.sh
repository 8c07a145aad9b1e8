#!/usr/bin/env bash
# The discrimination bench (issue 26): does lensqc pass good lenses and fail bad ones?
#
#   discrimination.sh LENSQC WORKDIR [--quick] [--smoke] [--good N] [--noise LIST] [--jobs N]
#
# Builds a set of synthetic lenses with `lensqc make-sample` in WORKDIR (emptied first; the set
# is described in plan.py: every family front and back, with and without a fixture, noise 0.1 /
# 0.3 / 0.5 um, good lenses with in-tolerance errors and bad ones just outside each limit), checks
# them all with one `lensqc batch --jobs N` (default 2) as the issue's lab does (1 mm probe,
# 60 mm aperture, refractive index 1.53, --fixture where the cell has one, the reference points
# DRP 0,8 NRP 0,-16 PRP 0,0 and --lens-type progressive for the progressives), and prints per
# cell the false-reject rate (good lenses not passed, with each one's verdict and why) and the
# false-accept rate (bad lenses passed), then the totals beside the targets: false accept 0
# everywhere, false reject <= 2 % at 0.1 and 0.3 um (reported at 0.5 um).
#
# --good N: good lenses per cell (default 3; 300 lenses in about 5 minutes on the project's
# 2-core machine); --noise LIST (default 0.1,0.3,0.5); --quick: --good 1 --noise 0.3 (68 lenses);
# --smoke: three lenses only (CTest's discrimination_smoke: the bench still runs end to end).
# Figures only, never timed assertions: exit 0 whatever the rates, 2 on a usage error or when a
# step fails.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
if (($# < 2)); then
  sed -n '2,20p' "$0" >&2
  exit 2
fi
lensqc="$1"
work="$2"
shift 2
plan_args=()
jobs=2
while (($#)); do
  case "$1" in
    --quick) plan_args+=(--good 1 --noise 0.3) ;;
    --smoke) plan_args+=(--smoke) ;;
    --good | --noise) plan_args+=("$1" "$2"); shift ;;
    --jobs) jobs="$2"; shift ;;
    *) echo "discrimination.sh: unknown option '$1'" >&2; exit 2 ;;
  esac
  shift
done

rm -rf "$work"
mkdir -p "$work/lenses"
work="$(cd "$work" && pwd)"
python3 "$here/plan.py" "${plan_args[@]}" > "$work/plan.tsv"
n=$(wc -l < "$work/plan.tsv")
echo "discrimination bench: $n lenses in $work ($(nproc) cores, --jobs $jobs, $("$lensqc" --version 2>/dev/null || echo lensqc))"

start=$(date +%s)
# make-sample, N at a time: one lens id and its arguments a line.
cut -f1,8 "$work/plan.tsv" | tr '\t' ' ' |
  xargs -P "$jobs" -L 1 bash -c 'id="$1"; shift; exec "$0" make-sample --out "'"$work"'/lenses/$id" --no-iges --quiet "$@"' "$lensqc"
made=$(date +%s)
echo "made $n lenses in $((made - start)) s"

manifest="$work/manifest.csv"
echo "lens_id,design,measured,fixture,reference_points,lens_type,refractive_index,probe_radius_mm,aperture_mm" > "$manifest"
# Absolute paths: batch resolves design and measured against the manifest's folder, but today
# (dd6d222) not the fixture and reference_points cells.
while IFS=$'\t' read -r id family side fixture rest; do
  dir="$work/lenses/$id"
  fx=""; rp=""; type="single-vision"
  if [[ "$fixture" == fixture ]]; then fx="$dir/fixture.json"; fi
  if [[ "$family" == progressive ]]; then rp="$dir/reference_points.json"; type=progressive; fi
  echo "$id,$dir/design.step,$dir/measured.xyz,$fx,$rp,$type,1.53,1,60" >> "$manifest"
done < "$work/plan.tsv"

# Exit 1 (some fail) or 2 (some not checkable) is the bench's data, not its failure.
rc=0
"$lensqc" batch --manifest "$manifest" --out "$work/out" --jobs "$jobs" --no-cache --quiet \
  > "$work/batch.log" 2>&1 || rc=$?
if ((rc > 2)); then
  echo "discrimination.sh: lensqc batch failed (exit $rc)" >&2
  exit 2
fi
checked=$(date +%s)
echo "checked $n lenses in $((checked - made)) s (batch exit $rc; its log: $work/batch.log)"
echo
python3 "$here/table.py" "$work/plan.tsv" "$work/out"
