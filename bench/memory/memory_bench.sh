#!/usr/bin/env bash
# Peak resident memory and wall time of one `lensqc check` against the number of measured points:
# the committed 2 821- and 40 253-point PAL samples, then generated PAL measurements of about
# 100 000, 300 000 and 1 000 000 points (same design family, 60 mm aperture, finer rasters).
# Prints a table, a least-squares line RSS = a + b * points with each size's departure from it,
# and the 40k target (< 300 MB). Figures only: nothing here fails on a number.
#
#   bash bench/memory/memory_bench.sh [LENSQC]     (default build/src/cli/lensqc)
#
# Generated samples are kept in ${LENSQC_BENCH_DATA:-/tmp/lensqc-memory-bench} for reruns.
set -euo pipefail
cd "$(dirname "$0")/../.."
lensqc=${1:-build/src/cli/lensqc}
data=${LENSQC_BENCH_DATA:-/tmp/lensqc-memory-bench}
[ -x /usr/bin/time ] || { echo "memory_bench: needs /usr/bin/time (apt-get install time)" >&2; exit 2; }
mkdir -p "$data"

cases=("samples/pal" "samples/pal-40k")
# Raster steps giving about 1e5, 3e5 and 1e6 points over the 60 mm aperture.
for spec in 100k:0.168 300k:0.097 1M:0.0531; do
  name=${spec%%:*} step=${spec#*:}
  dir=$data/pal-$name
  if [ ! -s "$dir/measured.xyz" ]; then
    "$lensqc" make-sample --quiet --kind progressive --no-iges --step-mm "$step" --out "$dir"
  fi
  cases+=("$dir")
done

printf '%-28s %10s %12s %10s %s\n' sample points "peak RSS MB" "wall s" verdict
rows=()
for dir in "${cases[@]}"; do
  out=$(mktemp -d)
  points=$(grep -vc '^#' "$dir/measured.xyz")
  /usr/bin/time -f '%M %e' -o "$out/time" "$lensqc" check --quiet --design "$dir/design.step" \
    --measured "$dir/measured.xyz" --probe-radius 1 --index 1.53 --out "$out/check" >/dev/null 2>&1 || true
  read -r kb wall <"$out/time"
  verdict=$(sed -n 's/^  "verdict": "\(.*\)",$/\1/p' "$out/check/result.json" | head -1)
  mb=$(awk -v k="$kb" 'BEGIN { printf "%.1f", k / 1024 }')
  printf '%-28s %10s %12s %10s %s\n' "$(basename "$dir")" "$points" "$mb" "$wall" "${verdict:-?}"
  rows+=("$points $mb")
  [ "$(basename "$dir")" = pal-40k ] && rss40k=$mb
  rm -rf "$out"
done

printf '%s\n' "${rows[@]}" | awk '
  { n[NR] = $1; m[NR] = $2; sx += $1; sy += $2; sxx += $1 * $1; sxy += $1 * $2 }
  END {
    b = (NR * sxy - sx * sy) / (NR * sxx - sx * sx); a = (sy - b * sx) / NR
    printf "least squares: RSS = %.1f MB + %.0f bytes/point * points\n", a, b * 1048576
    for (i = 1; i <= NR; i++)
      printf "  %8d points: %7.1f MB measured, %7.1f MB on the line (%+.1f %%)\n", n[i], m[i],
             a + b * n[i], 100 * (m[i] - a - b * n[i]) / (a + b * n[i])
  }'
awk -v m="$rss40k" 'BEGIN { printf "40k-point check: %.1f MB peak RSS (target < 300 MB: %s)\n", m, m < 300 ? "met" : "NOT met" }'
