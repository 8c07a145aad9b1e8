#!/usr/bin/env bash
# The discrimination bench (bench/discrimination/discrimination.sh) on three lenses, so that it
# keeps running: it exits 0, every lens was checked (none an error), and the table and the
# totals are printed. The rates themselves are the bench's figures, not asserted here.
set -u
. "$(dirname "$0")/test_lib.sh" "$@"
bash "$src/bench/discrimination/discrimination.sh" "$lensqc" "$tmp/bench" --smoke >"$tmp/out" 2>"$tmp/err"
rc=$?
[ "$rc" = 0 ] && ok "discrimination.sh --smoke (exit 0)" || { bad "discrimination.sh --smoke: exit $rc"; cat "$tmp/err"; }
errors=$(python3 -c "import json,sys; print(sum(l['verdict'] in ('error', 'not run') for l in json.load(open(sys.argv[1]))['lenses']))" "$tmp/bench/out/summary.json" 2>/dev/null || echo missing)
[ "$errors" = 0 ] && ok "all three lenses checked" || { bad "lenses not checked: $errors"; cat "$tmp/out"; }
for line in "family       side  fixture noise" "toric        back  fixture   0.3 |    1" \
    "progressive  front none      0.3 |    0" "noise 0.3 um: false reject" "targets "; do
  grep -qF "$line" "$tmp/out" && ok "prints '$line'" || { bad "no '$line' in the output"; cat "$tmp/out"; }
done
finish
