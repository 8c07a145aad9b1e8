#!/usr/bin/env bash
# lensqc batch on three generated lenses (two good, one unreadable), then index.html opened in
# headless Chromium: the sortable table with one row and one thumbnail per checked lens, the
# thumbnails' colour bar, and the filter of the address's fragment applied by the page's script
# (by verdict, by lens id text, both).
set -euo pipefail
lensqc="$1"
browser=""
for b in chromium chromium-browser; do command -v "$b" >/dev/null && browser="$b" && break; done
if [[ -z "$browser" ]]; then
  echo "SKIP: chromium is not installed (apt-get install chromium)"
  exit 77
fi
dir="$(mktemp -d)"
trap 'rm -rf "$dir"' EXIT
for i in 1 2; do
  "$lensqc" make-sample --kind toric --out "$dir/in/s$i" --seed "$i" --step-mm 2 \
    --aperture-mm 30 --blank-mm 40 --no-iges --quiet
done
printf 'not a point\n' > "$dir/in/broken.xyz"
cat > "$dir/manifest.csv" <<CSV
lens_id,design,measured,probe_radius_mm
A1,in/s1/design.step,in/s1/measured.xyz,1
B2,in/s2/design.step,in/s2/measured.xyz,1
C3,in/s1/design.step,in/broken.xyz,1
CSV
set +e
"$lensqc" batch --manifest "$dir/manifest.csv" --out "$dir/out" --jobs 2 --quiet > "$dir/batch.out"
rc=$?
set -e
[[ $rc -eq 2 ]] || { echo "FAIL: exit code $rc, expected 2 (one lens not checkable)"; exit 1; }
dom="$dir/dom.html"
timeout 120 "$browser" --headless --no-sandbox --disable-gpu --disable-dev-shm-usage \
  --user-data-dir="$dir/profile" --allow-file-access-from-files \
  --dump-dom "file://$dir/out/index.html" > "$dom" 2>"$dir/chromium.log" || {
  echo "FAIL: chromium failed"; cat "$dir/chromium.log"; exit 1; }
grep -q '<table id="lenses">' "$dom" || { echo "FAIL: no table in the DOM"; head -c 2000 "$dom"; exit 1; }
rows=$(grep -o '<tr class="[a-z-]*" data-id="[A-Z0-9]*">' "$dom" | wc -l)
[[ $rows -eq 3 ]] || { echo "FAIL: $rows table rows, expected 3"; exit 1; }
thumbs=$(grep -o '<img class="thumb" src="lenses/[A-Z0-9]*/thumb.png"' "$dom" | wc -l)
[[ $thumbs -eq 2 ]] || { echo "FAIL: $thumbs thumbnails, expected 2"; exit 1; }
grep -q '<tr class="error" data-id="C3">' "$dom" || { echo "FAIL: the unreadable lens is not listed as error"; exit 1; }
grep -q '<div class="scale"><div class="bar"' "$dom" || { echo "FAIL: no colour bar of the batch scale"; exit 1; }
grep -q '<span id="shown">3 of 3 lenses shown</span>' "$dom" || { echo "FAIL: unfiltered: $(grep -o '<span id="shown">[^<]*' "$dom")"; exit 1; }

# expect_filtered FRAGMENT VISIBLE_IDS: the rows left visible by the filter in the fragment.
expect_filtered() {
  timeout 120 "$browser" --headless --no-sandbox --disable-gpu --disable-dev-shm-usage \
    --user-data-dir="$dir/profile" --allow-file-access-from-files \
    --dump-dom "file://$dir/out/index.html#$1" > "$dom" 2>"$dir/chromium.log" || {
    echo "FAIL: chromium failed"; cat "$dir/chromium.log"; exit 1; }
  local visible
  # Hidden rows carry hidden="" after data-id; none visible is no match (not an error).
  visible=$( (grep -o '<tr class="[a-z-]*" data-id="[A-Z0-9]*">' "$dom" || true) |
    sed 's/.*data-id="\([A-Z0-9]*\)".*/\1/' | tr '\n' ' ')
  [[ "$visible" == "$2" ]] || { echo "FAIL: #$1 leaves '$visible' visible, expected '$2'"; exit 1; }
  local n
  n=$(echo "$2" | wc -w)
  grep -q "<span id=\"shown\">$n of 3 lenses shown</span>" "$dom" || {
    echo "FAIL: #$1: $(grep -o '<span id="shown">[^<]*' "$dom")"; exit 1; }
}
expect_filtered "verdict=error" "C3 "
expect_filtered "id=b2" "B2 "
expect_filtered "verdict=pass,indeterminate&id=1" "A1 "
expect_filtered "verdict=" ""
for f in A1 B2; do [[ -s "$dir/out/lenses/$f/thumb.png" ]] || { echo "FAIL: no thumbnail for $f"; exit 1; }; done
echo "PASS: index.html has the table with $rows rows, $thumbs thumbnails, the colour bar and a working filter in headless $browser"
