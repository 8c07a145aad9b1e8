#!/usr/bin/env bash
# lensqc batch bench: throughput in lenses per minute with --jobs 1 and --jobs 2, then the
# factory acceptance run: N lenses (default 200; mixed good and defective, two broken files)
# end to end, killed (SIGKILL) halfway and started again, then run a third time (all skipped).
#
#   batch_bench.sh LENSQC WORKDIR [N] [THROUGHPUT_LENSES]
#
# Lenses: progressive (PAL, 70 mm blank, 1 mm raster over 60 mm, 1 mm probe, 0.3 um noise, the
# default make-sample misplacement) from two designs (add 2 D and add 1.5 D); every 7th lens has a
# 12 um bump (a PV failure), every 11th an astigmatic form error of 3 um; lens 50 has an
# unreadable measurement file and lens 150 a design file that is not STEP. Each design file is
# shared by all its lenses (the batch reads and tessellates it once).
set -euo pipefail
lensqc="$1"
work="$2"
n="${3:-200}"
m="${4:-60}"
mkdir -p "$work"
in="$work/in"

count_rows() { python3 -c "import sqlite3,sys; print(sqlite3.connect(sys.argv[1]).execute('select count(*) from checks').fetchone()[0])" "$1" 2>/dev/null || echo 0; }
json() { python3 -c "import json,sys; d=json.load(open(sys.argv[1])); print(eval(sys.argv[2], {}, {'d': d}))" "$1" "$2"; }

if [[ ! -f "$in/manifest-$n.csv" ]]; then
  echo "generating $n lenses in $in ..."
  rm -rf "$in"
  mkdir -p "$in/designs"
  "$lensqc" make-sample --kind progressive --add-dpt 2 --out "$in/designs/a" --no-iges --quiet
  "$lensqc" make-sample --kind progressive --add-dpt 1.5 --out "$in/designs/b" --no-iges --quiet
  printf 'ISO-10303-21;\nthis is not a STEP file\n' > "$in/designs/broken.step"
  echo "lens_id,design,measured,probe_radius_mm,index" > "$in/manifest-$n.csv"
  for ((i = 1; i <= n; i++)); do
    id=$(printf 'L%04d' "$i")
    design=a; add=2
    if ((i % 2 == 0)); then design=b; add=1.5; fi
    extra=()
    if ((i % 7 == 0)); then extra+=(--bump "5,-8,12,4"); fi
    if ((i % 11 == 0)); then extra+=(--astig "3,30"); fi
    "$lensqc" make-sample --kind progressive --add-dpt "$add" --seed "$i" --out "$in/lenses/$id" \
      --no-iges --quiet "${extra[@]}"
    rm "$in/lenses/$id/design.step"
    path="designs/$design/design.step"
    if ((i == 50)); then printf 'garbage\n' > "$in/lenses/$id/measured.xyz"; fi
    if ((i == 150)); then path="designs/broken.step"; fi
    echo "$id,$path,lenses/$id/measured.xyz,1,1.53" >> "$in/manifest-$n.csv"
  done
fi
# Throughput (issue 17's target: >= 400 lenses per minute on 2 cores, 2 800-point lenses of one
# design): the first M lenses of design a (add 2 D), none broken. The tessellation cache folder
# is the bench's own and is filled by the first run (a station's steady state).
{ head -n 1 "$in/manifest-$n.csv"; grep ',designs/a/' "$in/manifest-$n.csv" | grep -v '^L0050,' | head -n "$m"; } \
  > "$in/manifest-one-design-$m.csv"
m_one=$(($(wc -l < "$in/manifest-one-design-$m.csv") - 1))

echo "== throughput on $m_one lenses of one design ($(nproc) cores; load average before: $(cut -d" " -f1-3 /proc/loadavg))"
for jobs in 1 2; do
  out="$work/throughput-j$jobs"
  rm -rf "$out"
  start=$(date +%s.%N)
  "$lensqc" batch --manifest "$in/manifest-one-design-$m.csv" --out "$out" --jobs "$jobs" --quiet \
    --cache-dir "$work/tessellation-cache" > "$out.log" || true
  end=$(date +%s.%N)
  lpm=$(json "$out/summary.json" "round(d['lenses_per_minute'], 1)")
  wall=$(python3 -c "print(round($end - $start, 1))")
  wall_lpm=$(python3 -c "print(round(60 * $m_one / ($end - $start), 1))")
  verdict=$(python3 -c "print('met' if $wall_lpm >= 400 else 'NOT met')")
  echo "jobs $jobs: $lpm lenses/min checking, $wall_lpm lenses/min wall ($wall s for $m_one lenses incl. thumbnails and index)   target >= 400/min: $verdict"
done
echo "load average after the throughput runs: $(cut -d" " -f1-3 /proc/loadavg)"

echo "== factory run: $n lenses, --jobs 2, killed halfway, resumed, run again"
out="$work/factory"
rm -rf "$out"
"$lensqc" batch --manifest "$in/manifest-$n.csv" --out "$out" --jobs 2 --quiet > "$work/run1.log" 2>&1 &
pid=$!
while (($(count_rows "$out/history.sqlite") < n / 2)); do
  if ! kill -0 "$pid" 2>/dev/null; then echo "the first run ended before it was killed"; break; fi
  sleep 0.5
done
kill -9 "$pid" 2>/dev/null || true
wait "$pid" 2>/dev/null || true
rows_killed=$(count_rows "$out/history.sqlite")
echo "killed (SIGKILL) with $rows_killed rows in the history"
start=$(date +%s.%N)
set +e
"$lensqc" batch --manifest "$in/manifest-$n.csv" --out "$out" --jobs 2 --quiet > "$work/run2.log"
rc2=$?
set -e
end=$(date +%s.%N)
echo "resumed run: exit code $rc2, $(json "$out/summary.json" "d['counts']") in $(python3 -c "print(round($end - $start, 1))") s"
echo "  checked now $(json "$out/summary.json" "d['counts']['checked']") = $n - $rows_killed? $([[ $(json "$out/summary.json" "d['counts']['checked']") -eq $((n - rows_killed)) ]] && echo yes || echo NO)"
echo "  history rows $(count_rows "$out/history.sqlite") (expected $n)"
set +e
"$lensqc" batch --manifest "$in/manifest-$n.csv" --out "$out" --jobs 2 --quiet > "$work/run3.log"
rc3=$?
set -e
echo "third run: exit code $rc3, skipped $(json "$out/summary.json" "d['counts']['skipped']") of $n, history rows $(count_rows "$out/history.sqlite")"
grep "could not be checked:" "$work/run3.log" || true
echo "index: $out/index.html"
