#!/usr/bin/env bash
# index.html at a 1 400 x 900 px window in headless Chromium (issue 33.5): no sideways scrolling
# (the page's scroll width is the window's) and a lens that passes takes one compact row (at most
# 64 px high: thumbnail 52 px; 13 rows a 900 px screen), with a failing lens's long reason in the
# table. A small script appended to a copy of the page measures the layout and
# writes it into the DOM that --dump-dom prints. Exit 77 (skipped) without chromium.
# Usage: index_layout_chromium_test.sh LENSQC
set -euo pipefail
lensqc="$1"
browser=""
for b in chromium chromium-browser; do command -v "$b" >/dev/null && browser="$b" && break; done
[[ -n "$browser" ]] || { echo "SKIP: chromium is not installed"; exit 77; }
dir="$(mktemp -d)"
trap 'rm -rf "$dir"' EXIT
echo "lens_id,design,measured,probe_radius_mm" > "$dir/manifest.csv"
for i in 1 2 3 4 5 6 7 8 9; do
  astig=()
  [[ $i == 4 ]] && astig=(--astig 30,30)  # a form error: a fail with several reasons
  "$lensqc" make-sample --kind toric --out "$dir/in/s$i" --seed "$i" --step-mm 2 \
    --aperture-mm 30 --blank-mm 40 --no-iges --quiet "${astig[@]}"
  echo "LENS-00$i,in/s$i/design.step,in/s$i/measured.xyz,1" >> "$dir/manifest.csv"
done
set +e
"$lensqc" batch --manifest "$dir/manifest.csv" --out "$dir/out" --jobs 2 --quiet > "$dir/batch.out"
rc=$?
set -e
[[ $rc -le 1 ]] || { echo "FAIL: batch exit code $rc"; cat "$dir/batch.out"; exit 1; }
grep -q '<tr class="fail"' "$dir/out/index.html" || { echo "FAIL: no failing lens in the index"; exit 1; }
measure='<script>
(function () {
  var rows = document.getElementById("lenses").tBodies[0].rows, tallest = 0;
  for (var i = 0; i < rows.length; ++i) {
    var box = rows[i].getBoundingClientRect();
    if (rows[i].className === "pass") tallest = Math.max(tallest, box.height);
  }
  document.body.setAttribute("data-layout", document.documentElement.scrollWidth + " " +
      window.innerWidth + " " + Math.round(tallest));
})();
</script>'
python3 - "$dir/out/index.html" "$dir/out/measured.html" "$measure" <<'PY'
import sys
page = open(sys.argv[1]).read()
open(sys.argv[2], "w").write(page.replace("</body>", sys.argv[3] + "</body>"))
PY
timeout 120 "$browser" --headless --no-sandbox --disable-gpu --disable-dev-shm-usage \
  --user-data-dir="$dir/profile" --allow-file-access-from-files --window-size=1400,900 \
  --dump-dom "file://$dir/out/measured.html" > "$dir/dom.html" 2>"$dir/chromium.log" || {
  echo "FAIL: chromium failed"; cat "$dir/chromium.log"; exit 1; }
layout=$(grep -o 'data-layout="[0-9 ]*"' "$dir/dom.html" | sed 's/data-layout="\(.*\)"/\1/')
[[ -n "$layout" ]] || { echo "FAIL: the layout was not measured"; exit 1; }
read -r scroll_w window_w row_h <<< "$layout"
echo "at 1400 x 900: scroll width $scroll_w px (window $window_w), a passing lens's row $row_h px"
(( scroll_w <= window_w )) || { echo "FAIL: the page scrolls sideways ($scroll_w > $window_w px)"; exit 1; }
(( row_h <= 64 )) || { echo "FAIL: a passing lens's row is $row_h px high (at most 64)"; exit 1; }
echo "PASS: index.html fits 1400 px without sideways scrolling, rows $row_h px (about $(( 900 / (row_h + 1) )) a screen)"
