#!/usr/bin/env bash
# The benchmark tables that bench/qc/targets.sh --write-docs regenerates have their place: each of
# README.md and docs/performance.md holds exactly one <!-- bench:targets:begin --> followed by
# exactly one <!-- bench:targets:end -->.
#   tests/docs/bench_markers_test.sh SOURCE_DIR
set -u
cd "${1:-$(dirname "$0")/../..}" || exit 2
status=0
for f in README.md docs/performance.md; do
  b=$(grep -n -F -x '<!-- bench:targets:begin -->' "$f" | cut -d: -f1)
  e=$(grep -n -F -x '<!-- bench:targets:end -->' "$f" | cut -d: -f1)
  if [ "$(wc -w <<<"$b")" != 1 ] || [ "$(wc -w <<<"$e")" != 1 ] || [ "$b" -ge "$e" ]; then
    echo "FAILED: $f needs one <!-- bench:targets:begin --> line before one <!-- bench:targets:end --> line (begin at: ${b:-none}, end at: ${e:-none})"
    status=1
  else
    echo "ok: $f has the bench:targets table markers (lines $b-$e)"
  fi
done
exit $status
