#!/usr/bin/env bash
# The speed targets of issue 17, each figure printed beside its target (and the peer where there
# is one). Figures only: nothing here fails on a number, and no test is timed.
#
#   bash bench/qc/speed_bench.sh [--runs N] [--no-1m] [LENSQC]     (default build/src/cli/lensqc)
#
# - `lensqc check` of the 2 821-point PAL sample: process wall time (start to exit, after
#   report.png, result.json and deviations.csv are written), best and median of N runs, with a
#   cold tessellation cache (a fresh --cache-dir each run: a station's first lens of a design) and
#   a warm one (its next lenses). Target <= 0.5 s.
# - the 40 253-point PAL sample the same way. Target <= 1.5 s.
# - a generated PAL of about 1 000 000 points (kept in ${LENSQC_BENCH_DATA:-/tmp/lensqc-memory-bench}
#   with memory_bench.sh's), one warm run: wall and peak RSS. Targets <= 15 s, <= 1 GB.
# - the peer: Open3D point-to-plane ICP on the same 2 821 points (bench/qc/icp_lens.py) where
#   python3-open3d is installed, against lensqc's registration stages.
# The machine is shared: the load average is printed before and after; compare runs only with
# similar load.
set -euo pipefail
cd "$(dirname "$0")/../.."
runs=5
big=1
lensqc=build/src/cli/lensqc
while (($#)); do
  case "$1" in
    --runs) runs="$2"; shift 2 ;;
    --no-1m) big=0; shift ;;
    *) lensqc="$1"; shift ;;
  esac
done
[ -x /usr/bin/time ] || { echo "speed_bench: needs /usr/bin/time (apt-get install time)" >&2; exit 2; }
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
data=${LENSQC_BENCH_DATA:-/tmp/lensqc-memory-bench}

echo "lensqc speed bench: $(nproc) cores, load average before: $(cut -d' ' -f1-3 /proc/loadavg)"
echo "binary: $lensqc ($(ldd "$lensqc" | wc -l) shared libraries)"

# One check; prints "wall_s peak_rss_mb registration_stages_s".
one_check() {  # dir cache_dir
  local dir=$1 cache=$2 out=$work/out
  rm -rf "$out"
  local t0 t1
  t0=$(date +%s.%N)
  /usr/bin/time -f '%M' -o "$work/rss" "$lensqc" check --quiet --design "$dir/design.step" \
    --measured "$dir/measured.xyz" --probe-radius 1 --index 1.53 --out "$out" \
    --cache-dir "$cache" >/dev/null 2>&1 || true
  t1=$(date +%s.%N)
  [ -s "$out/report.png" ] || { echo "nan nan nan"; return; }
  python3 - "$t0" "$t1" "$(cat "$work/rss")" "$out/result.json" <<'PY'
import json, sys
r = json.load(open(sys.argv[4]))
stages = sum(s["seconds"] for s in r["registration"]["stages"])
print("%.3f %.1f %.3f" % (float(sys.argv[2]) - float(sys.argv[1]), int(sys.argv[3]) / 1024, stages))
PY
}

# best and median of `runs` checks: cold (a fresh cache folder each run) or warm (one folder,
# filled by an untimed first run).
series() {  # dir mode target_s label
  local dir=$1 mode=$2 target=$3 label=$4 walls=() rss=() stages=()
  local cache=$work/cache-warm-$(basename "$dir")
  if [ "$mode" = warm ]; then one_check "$dir" "$cache" >/dev/null; fi
  for ((i = 0; i < runs; i++)); do
    [ "$mode" = cold ] && cache=$work/cache-cold-$i && rm -rf "$cache"
    read -r w m s < <(one_check "$dir" "$cache")
    walls+=("$w"); rss+=("$m"); stages+=("$s")
  done
  python3 - "$label" "$mode" "$target" "${walls[*]}" "${rss[*]}" "${stages[*]}" <<'PY'
import statistics, sys
label, mode, target = sys.argv[1], sys.argv[2], float(sys.argv[3])
w = sorted(float(x) for x in sys.argv[4].split()); m = max(float(x) for x in sys.argv[5].split())
s = min(float(x) for x in sys.argv[6].split())
best, med = w[0], statistics.median(w)
print("%-30s %-5s best %6.3f s, median %6.3f s (%d runs), peak RSS %6.1f MB, registration stages %.3f s"
      "   target <= %.1f s: %s" % (label, mode, best, med, len(w), m, s, target,
                                   "met" if med <= target else ("met at best" if best <= target else "NOT met")))
PY
}

series samples/pal cold 0.5 "check, 2 821 points (pal)"
series samples/pal warm 0.5 "check, 2 821 points (pal)"
series samples/pal-40k cold 1.5 "check, 40 253 points"
series samples/pal-40k warm 1.5 "check, 40 253 points"

if ((big)); then
  dir=$data/pal-1M
  if [ ! -s "$dir/measured.xyz" ]; then
    echo "generating $dir (about 1 000 000 points) ..."
    "$lensqc" make-sample --quiet --kind progressive --no-iges --step-mm 0.0531 --out "$dir"
  fi
  cache=$work/cache-1M
  one_check "$dir" "$cache" >/dev/null  # fills the cache; its time is not the figure
  read -r w m s < <(one_check "$dir" "$cache")
  python3 - "$w" "$m" "$(grep -vc '^#' "$dir/measured.xyz")" <<'PY'
import sys
w, m, n = float(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3])
print("%-30s warm  %6.1f s wall   target <= 15 s: %s;   peak RSS %.0f MB   target <= 1024 MB: %s"
      % ("check, %d points" % n, w, "met" if w <= 15 else "NOT met", m, "met" if m <= 1024 else "NOT met"))
PY
fi

# The peer: Open3D's point-to-plane ICP on the same points, where it is installed.
if /usr/bin/python3 -c "import open3d" 2>/dev/null; then
  /usr/bin/python3 bench/qc/icp_lens.py --runs 3 --lensqc "$lensqc" --json "$work/icp.json" pal >/dev/null
  python3 - "$work/icp.json" <<'PY'
import json, sys
for r in json.load(open(sys.argv[1])):
    print("registration vs peer (%s, start: %s): lensqc stages %.3f s, Open3D ICP %.3f s: %s"
          % (r["sample"], r["start"], r["lensqc_seconds"]["stages"], r["icp_seconds"],
             "no slower" if r["lensqc_seconds"]["stages"] <= r["icp_seconds"] else "SLOWER"))
PY
else
  echo "registration vs peer (Open3D point-to-plane ICP, bench/qc/icp_lens.py): peer not available (python3-open3d not installed)"
fi
echo "load average after: $(cut -d' ' -f1-3 /proc/loadavg)"
