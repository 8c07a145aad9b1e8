#!/usr/bin/env bash
# Rewrites the generated blocks of the documentation from the program, so that the lists of
# options, tolerance-file keys and manifest columns in docs/ are the tables lensqc reads:
#   scripts/gen-docs.sh [--check] LENSQC [FILE...]
# A block is the lines between
#   <!-- BEGIN GENERATED: lensqc tables NAME --markdown -->
#   <!-- END GENERATED -->
# and becomes a blank line, the output of that command run with LENSQC, and a blank line. Only
# `lensqc tables ...` may be named (a block never runs a command that writes files). FILEs
# default to README.md and docs/*.md, relative to the repository root. --check rewrites nothing:
# it names each file whose blocks differ from the program's output and exits 1 (CTest
# docs_tables_current).
set -euo pipefail
check=0
if [ "${1:-}" = "--check" ]; then check=1; shift; fi
[ $# -ge 1 ] || { echo "usage: scripts/gen-docs.sh [--check] LENSQC [FILE...]" >&2; exit 2; }
lensqc=$(realpath "$1")
shift
[ -x "$lensqc" ] || { echo "gen-docs: $lensqc is not an executable lensqc" >&2; exit 2; }
root=$(cd "$(dirname "$0")/.." && pwd)
# The binary as the user would type it from the repository root, for the message.
shown=${lensqc#"$root"/}
cd "$root"
files=("$@")
[ ${#files[@]} -gt 0 ] || files=(README.md docs/*.md)

begin_re='^<!-- BEGIN GENERATED: lensqc (.*) -->$'
end_line='<!-- END GENERATED -->'

# Writes FILE with every block regenerated to stdout; exits 2 naming the file and line on a
# malformed block or a failed command.
regenerate() {
  local file=$1 line n=0 open_line=0 words
  while IFS= read -r line || [ -n "$line" ]; do
    n=$((n + 1))
    if [ "$open_line" -gt 0 ]; then
      [ "$line" = "$end_line" ] || continue
      printf '%s\n' "$line"
      open_line=0
      continue
    fi
    printf '%s\n' "$line"
    [[ $line =~ $begin_re ]] || continue
    read -r -a words <<<"${BASH_REMATCH[1]}"
    if [ "${words[0]:-}" != "tables" ]; then
      echo "$file:$n: a generated block may only run 'lensqc tables ...', not 'lensqc ${BASH_REMATCH[1]}'" >&2
      exit 2
    fi
    printf '\n'
    if ! "$lensqc" "${words[@]}"; then
      echo "$file:$n: 'lensqc ${BASH_REMATCH[1]}' failed" >&2
      exit 2
    fi
    printf '\n'
    open_line=$n
  done <"$file"
  if [ "$open_line" -gt 0 ]; then
    echo "$file:$open_line: BEGIN GENERATED without a following '$end_line'" >&2
    exit 2
  fi
}

stale=0
tmp=""
trap 'rm -f "$tmp"' EXIT
for f in "${files[@]}"; do
  [ -f "$f" ] || { echo "gen-docs: $f: no such file" >&2; exit 2; }
  grep -q -- '<!-- BEGIN GENERATED: ' "$f" || continue
  tmp=$(mktemp "$f.gen-XXXXXX")
  if ! (regenerate "$f") >"$tmp"; then rm -f "$tmp"; exit 2; fi
  if cmp -s "$f" "$tmp"; then
    rm -f "$tmp"
  elif [ $check = 1 ]; then
    rm -f "$tmp"
    echo "$f is stale: run scripts/gen-docs.sh $shown" >&2
    stale=1
  else
    chmod --reference="$f" "$tmp"
    mv "$tmp" "$f"
    echo "gen-docs: rewrote $f"
  fi
done
exit $stale
