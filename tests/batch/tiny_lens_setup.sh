# Sourced by the issue 32 scripts (sqlite_two_stations_test.sh, history_verify_test.sh) with
# $lensqc set and the scratch folder's name as $1: fail(), the sqlite3 command required, a scratch
# folder (the current folder, removed at exit) and in/s1, the smallest lens lensqc checks (a 20 mm
# sphere on a 3 mm raster, 37 points): what is tested is the history, whatever the lens.
fail() { echo "FAIL: $*"; exit 1; }
command -v sqlite3 > /dev/null || fail "the sqlite3 command is needed (Debian sqlite3)"
dir="$(mktemp -d "/tmp/lensqc-$1.XXXXXX")"
trap 'rm -rf "$dir"' EXIT
cd "$dir" || fail "cd"
"$lensqc" make-sample --kind sphere --out in/s1 --step-mm 3 --aperture-mm 20 --blank-mm 30 \
  --no-iges --quiet || fail "make-sample"
