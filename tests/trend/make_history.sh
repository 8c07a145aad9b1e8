#!/usr/bin/env bash
# The trend tests' fixture: a 60-lens history from a real batch. Synthetic lenses of three
# designs (30 toric, 25 spherical, 4 aspheric) with noise, astigmatism and bump defects that vary
# from lens to lens (a few exceed --pv-um 8 and fail), and one unreadable measurement (an error,
# counted in the yield only). --jobs 1 so that the history's order is summary.csv's order (the
# moving range, and so Cp and Cpk, depend on it).
set -euo pipefail
lensqc="$1"
dir="$2"
rm -rf "$dir"
mkdir -p "$dir/in"
sample() {  # name kind seed noise [extra options]
  local name="$1" kind="$2" seed="$3" noise="$4"
  shift 4
  "$lensqc" make-sample --kind "$kind" --out "$dir/in/$name" --seed "$seed" --noise-um "$noise" \
    --step-mm 2 --aperture-mm 30 --blank-mm 40 --no-iges --quiet "$@"
}
{
  for i in $(seq 1 30); do
    extra=""
    (( i % 3 == 0 )) && extra="--astig 0.$(( i % 7 + 1 )),$(( i * 11 % 180 ))"
    (( i == 7 || i == 19 || i == 26 )) && extra="--bump 2,2,$(( 14 + i % 5 )),3"
    echo "t$i toric $i 0.$(( 2 + i % 6 )) $extra"
  done
  for i in $(seq 1 25); do
    extra=""
    (( i % 4 == 1 )) && extra="--astig 0.$(( i % 5 + 2 )),$(( i * 7 % 180 ))"
    echo "s$i sphere $(( 100 + i )) 0.$(( 2 + i % 5 )) $extra"
  done
  for i in 1 2 3 4; do echo "a$i asphere $(( 200 + i )) 0.3"; done
} > "$dir/lenses.txt"
# Two at a time: make-sample is mostly start-up.
n=0
while read -r name kind seed noise extra; do
  # shellcheck disable=SC2086  # $extra is a list of options
  sample "$name" "$kind" "$seed" "$noise" $extra &
  (( ++n % 2 == 0 )) && wait
done < "$dir/lenses.txt"
wait
printf 'not a point\n' > "$dir/in/broken.xyz"
{
  echo "lens_id,design,measured"
  while read -r name kind rest; do
    design="t1"
    [[ $kind == sphere ]] && design="s1"
    [[ $kind == asphere ]] && design="a1"
    echo "$name,in/$design/design.step,in/$name/measured.xyz"
  done < "$dir/lenses.txt"
  echo "x1,in/t1/design.step,in/broken.xyz"
} > "$dir/manifest.csv"
set +e
"$lensqc" batch --manifest "$dir/manifest.csv" --out "$dir/batch" --jobs 1 --probe-radius-mm 1 --pv-um 8 --rms-um 2 \
  --mean-sphere-dpt 0.25 --cylinder-dpt 0.3 --quiet > "$dir/batch.out"
rc=$?
set -e
[[ $rc -eq 2 ]] || { echo "FAIL: batch exit code $rc, expected 2 (one lens not checkable)"; cat "$dir/batch.out"; exit 1; }
rows=$(( $(wc -l < "$dir/batch/summary.csv") - 1 ))
[[ $rows -eq 60 ]] || { echo "FAIL: $rows lenses in summary.csv, expected 60"; exit 1; }
echo "history of 60 lenses in $dir/batch/history.sqlite"
cat "$dir/batch.out"
