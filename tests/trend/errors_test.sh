#!/usr/bin/env bash
# lensqc trend on bad input: an unknown --by, bad or crossed dates, a missing, empty or corrupt
# database, a selection without checks. Each: exit code 2, one line on stderr naming the option
# or file, and nothing written into --out (the folder is not even made; an earlier trend there
# stays whole). The corrupt database is left as it was.
set -euo pipefail
lensqc="$1"
fixture="$2"
db="$fixture/batch/history.sqlite"
dir="$(mktemp -d)"
trap 'rm -rf "$dir"' EXIT
fails=0
expect_error() {  # what-the-message-must-name, then the trend arguments
  local name="$1"
  shift
  local out="$dir/out-$RANDOM"
  set +e
  "$lensqc" trend --out "$out" "$@" > "$dir/stdout" 2> "$dir/stderr"
  local rc=$?
  set -e
  local lines
  lines=$(wc -l < "$dir/stderr")
  if [[ $rc -ne 2 ]]; then echo "FAIL ($*): exit code $rc, expected 2"; fails=$((fails + 1)); fi
  if [[ $lines -ne 1 ]]; then echo "FAIL ($*): $lines lines on stderr"; cat "$dir/stderr"; fails=$((fails + 1)); fi
  if ! grep -qF -- "$name" "$dir/stderr"; then
    echo "FAIL ($*): the message does not name '$name':"; cat "$dir/stderr"; fails=$((fails + 1))
  fi
  if [[ -e "$out" ]]; then echo "FAIL ($*): $out was made"; fails=$((fails + 1)); fi
  echo "  ok: $(cat "$dir/stderr")"
}
"$lensqc" trend --help > "$dir/help" || { echo "FAIL: trend --help exit code $?"; fails=$((fails + 1)); }
grep -q "usage: lensqc trend" "$dir/help" || { echo "FAIL: no trend help text"; fails=$((fails + 1)); }
"$lensqc" --help | grep -q "^  trend" || { echo "FAIL: trend not in lensqc --help"; fails=$((fails + 1)); }
expect_error "--by" --db "$db" --by shift
expect_error "--since" --db "$db" --since 2026-13-01
expect_error "--until" --db "$db" --until 2026-02-30
expect_error "--since" --db "$db" --since yesterday
expect_error "--since 2026-12-20 is after --until 2026-12-01" --db "$db" --since 2026-12-20 --until 2026-12-01
expect_error "--db" --by day
expect_error "$dir/none.sqlite" --db "$dir/none.sqlite"
[[ ! -e "$dir/none.sqlite" ]] || { echo "FAIL: a missing --db was created"; fails=$((fails + 1)); }
: > "$dir/empty.sqlite"
expect_error "$dir/empty.sqlite" --db "$dir/empty.sqlite"
[[ ! -s "$dir/empty.sqlite" ]] || { echo "FAIL: the empty --db was written to"; fails=$((fails + 1)); }
head -c 5000 /dev/urandom > "$dir/corrupt.sqlite"
cp "$dir/corrupt.sqlite" "$dir/corrupt.copy"
expect_error "$dir/corrupt.sqlite" --db "$dir/corrupt.sqlite"
cmp -s "$dir/corrupt.sqlite" "$dir/corrupt.copy" || { echo "FAIL: the corrupt --db was changed"; fails=$((fails + 1)); }
expect_error "--since 2999-01-01" --db "$db" --since 2999-01-01
# Another scheme is no history, and its user information is not printed (issue 27.6).
expect_error "--db mysql://***@db.lab/x: not a history" --db "mysql://qc:Secr3t@db.lab/x"
grep -q "Secr3t" "$dir/stderr" && { echo "FAIL: the password shows"; fails=$((fails + 1)); }
# A failing run over an earlier trend leaves it whole.
"$lensqc" trend --db "$db" --out "$dir/kept" --quiet > /dev/null
sum_before=$(cd "$dir/kept" && find . -type f | sort | xargs sha256sum | sha256sum)
set +e
"$lensqc" trend --db "$db" --out "$dir/kept" --since 2999-01-01 2> /dev/null
rc=$?
set -e
sum_after=$(cd "$dir/kept" && find . -type f | sort | xargs sha256sum | sha256sum)
[[ $rc -eq 2 && "$sum_before" == "$sum_after" ]] || { echo "FAIL: a failed run changed an earlier trend"; fails=$((fails + 1)); }
if find "$dir/kept" -name '.lensqc.tmp-*' | grep -q .; then echo "FAIL: temporaries left"; fails=$((fails + 1)); fi
[[ $fails -eq 0 ]] || { echo "FAIL: $fails checks failed"; exit 1; }
echo "PASS: bad input to lensqc trend: exit 2, one line naming the option or file, nothing written"
