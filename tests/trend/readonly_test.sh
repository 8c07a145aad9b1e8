#!/usr/bin/env bash
# Issue 27.7: trend reads and never writes its input. An older (version 3) history is refused
# with one line naming 'lensqc history migrate' and left byte for byte as it was, without -wal or
# -shm beside it; `lensqc history migrate --db` migrates it (every row kept); trend then reads
# it, again leaving the file unchanged and nothing beside it.
set -euo pipefail
lensqc="$1"
dir="$(mktemp -d)"
trap 'rm -rf "$dir"' EXIT
db="$dir/h.sqlite"
sqlite3 "$db" "PRAGMA journal_mode=WAL; CREATE TABLE checks (id INTEGER PRIMARY KEY, lens_id TEXT NOT
  NULL, started_utc TEXT NOT NULL, finished_utc TEXT NOT NULL, design_path TEXT NOT NULL,
  design_sha256 TEXT NOT NULL, measured_path TEXT NOT NULL, measured_sha256 TEXT NOT NULL,
  options_json TEXT NOT NULL, options_sha256 TEXT NOT NULL, verdict TEXT NOT NULL, reason TEXT NOT
  NULL, rms_um REAL, pv_um REAL, min_um REAL, max_um REAL, mean_sphere_p95_dpt REAL,
  cylinder_p95_dpt REAL, points_read INTEGER NOT NULL, points_used INTEGER NOT NULL, outliers
  INTEGER NOT NULL, check_seconds REAL NOT NULL, output_dir TEXT NOT NULL, lensqc_version TEXT NOT
  NULL DEFAULT '', figures_json TEXT NOT NULL DEFAULT '{}');
  INSERT INTO checks VALUES (1, 'L1', '2026-12-14T09:00:00Z', '2026-12-14T09:00:01Z', '/d.step',
  'dd', '/m.xyz', 'mm', '{\"pv_um\":8}', 'oo', 'pass', 'ok', 0.3, 2, -1, 1, 0.05, 0.1, 9, 9, 0, 0.5,
  '/out/L1', '0.0.9', '{}'); PRAGMA user_version=3;" > /dev/null
beside() { ls "$dir" | grep -E 'h\.sqlite-(wal|shm|journal)' || true; }
sum=$(sha256sum < "$db")
set +e
"$lensqc" trend --db "$db" --out "$dir/t1" > /dev/null 2> "$dir/err"
rc=$?
set -e
[[ $rc -eq 2 ]] || { echo "FAIL: trend on a version 3 history: exit $rc"; cat "$dir/err"; exit 1; }
[[ $(wc -l < "$dir/err") -eq 1 ]] || { echo "FAIL: not one line:"; cat "$dir/err"; exit 1; }
grep -qF "lensqc history migrate --db $db" "$dir/err" || { echo "FAIL: no migrate named:"; cat "$dir/err"; exit 1; }
[[ $(sha256sum < "$db") == "$sum" ]] || { echo "FAIL: trend changed the history it refused"; exit 1; }
[[ -z $(beside) ]] || { echo "FAIL: trend left $(beside) beside the history"; exit 1; }
[[ ! -e "$dir/t1" ]] || { echo "FAIL: --out made for a refused history"; exit 1; }
echo "  ok: $(cat "$dir/err")"
"$lensqc" history migrate --db "$db" > "$dir/migrate.out"
grep -q "migrated from schema version 3 to 6, 1 rows kept" "$dir/migrate.out" \
  || { echo "FAIL: migrate said: $(cat "$dir/migrate.out")"; exit 1; }
"$lensqc" history migrate --db "$db" | grep -q "nothing to migrate" || { echo "FAIL: second migrate"; exit 1; }
sum=$(sha256sum < "$db")
"$lensqc" trend --db "$db" --out "$dir/t2" > /dev/null
[[ $(sha256sum < "$db") == "$sum" ]] || { echo "FAIL: trend changed the history it read"; exit 1; }
[[ -z $(beside) ]] || { echo "FAIL: trend left $(beside) beside the history"; exit 1; }
[[ -s "$dir/t2/trend.html" ]] || { echo "FAIL: no trend.html"; exit 1; }
set +e
"$lensqc" history migrate --db "$dir/none.sqlite" 2> "$dir/err2"; rc=$?
set -e
[[ $rc -eq 2 && ! -e "$dir/none.sqlite" ]] && grep -qF -- "--db $dir/none.sqlite" "$dir/err2" \
  || { echo "FAIL: migrate of a missing file: exit $rc, $(cat "$dir/err2")"; exit 1; }
echo "PASS: trend only reads (older schema refused, unchanged, nothing beside); history migrate migrates"
