#!/usr/bin/env bash
# trend.html of the fixture's history opened in headless Chromium (Debian's chromium package):
# the page renders, has the yield and capability tables and one chart per (group, criterion),
# every link and image is relative and its file exists (the page works offline), and it carries
# no script. Skips (exit 77) only when chromium is not installed.
set -euo pipefail
lensqc="$1"
fixture="$2"
browser=""
for b in chromium chromium-browser; do command -v "$b" >/dev/null && browser="$b" && break; done
if [[ -z "$browser" ]]; then
  echo "SKIP: chromium is not installed (apt-get install chromium; scripts/install-deps.sh)"
  exit 77
fi
dir="$(mktemp -d)"
trap 'rm -rf "$dir"' EXIT
"$lensqc" trend --db "$fixture/batch/history.sqlite" --out "$dir/trend" --quiet > /dev/null
page="$dir/trend/trend.html"
if grep -qi '<script' "$page"; then echo "FAIL: trend.html has a script"; exit 1; fi
run_browser() {
  timeout 120 "$browser" --headless --no-sandbox --disable-gpu --disable-dev-shm-usage \
    --user-data-dir="$dir/profile" --allow-file-access-from-files "$@" 2>>"$dir/chromium.log"
}
run_browser --dump-dom "file://$page" > "$dir/dom.html" || {
  echo "FAIL: chromium failed"; cat "$dir/chromium.log"; exit 1; }
for id in days reasons capability-table; do
  grep -q "<table id=\"$id\">" "$dir/dom.html" || { echo "FAIL: no table '$id' in the DOM"; exit 1; }
done
charts=$(grep -o '<img src="charts/[^"]*\.png"' "$dir/dom.html" | wc -l)
capability_rows=$(( $(wc -l < "$dir/trend/capability.csv") - 1 ))
[[ $charts -eq $capability_rows ]] || {
  echo "FAIL: $charts charts in the page, $capability_rows rows in capability.csv"; exit 1; }
# Every src and href: relative, no scheme, and the file is there.
missing=0
while read -r ref; do
  case "$ref" in
    \#*) continue ;;
    *://*|/*) echo "FAIL: not a relative link: $ref"; exit 1 ;;
  esac
  [[ -s "$dir/trend/$ref" ]] || { echo "missing: $ref"; missing=$((missing + 1)); }
done < <(grep -oE '(src|href)="[^"]*"' "$dir/dom.html" | sed -E 's/^(src|href)="(.*)"$/\2/')
[[ $missing -eq 0 ]] || { echo "FAIL: $missing linked files missing"; exit 1; }
run_browser --screenshot="$dir/shot.png" --window-size=1200,1600 "file://$page" > /dev/null || {
  echo "FAIL: chromium could not take a screenshot"; cat "$dir/chromium.log"; exit 1; }
[[ $(stat -c %s "$dir/shot.png") -gt 20000 ]] || { echo "FAIL: the screenshot is (nearly) blank"; exit 1; }
echo "PASS: trend.html renders in headless $browser with $charts charts, the yield and capability tables, every link relative and present"
