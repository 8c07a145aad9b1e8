#!/usr/bin/env bash
# Every command that `lensqc --help` lists, and every option of its `--help` (old names
# included), appears somewhere in docs/: a cheap guard that moving the reference out of the
# README, or adding a flag, lost nothing. A command whose help names a subcommand (history
# migrate) is read through that subcommand's help.
#   tests/docs/flags_documented_test.sh LENSQC SOURCE_DIR
set -u
lensqc=$(realpath "$1")
src=$2
cd "$src" || exit 2
missing=0
checked=0
documented() { grep -q -E -e "(^|[^a-z0-9-])$1([^a-z0-9-]|\$)" docs/*.md; }
# The command names: the indented lines of the "commands:" list.
mapfile -t commands < <("$lensqc" --help | sed -n '/^commands:/,/^$/p' | sed -n 's/^  \([a-z][a-z-]*\)$/\1/p')
[ ${#commands[@]} -gt 0 ] || { echo "FAILED: no commands in lensqc --help"; exit 1; }
for c in "${commands[@]}"; do
  help=$("$lensqc" $c --help) || { echo "FAILED: lensqc $c --help"; missing=$((missing + 1)); continue; }
  # "usage: lensqc history migrate --db PATH": the options are in the subcommand's help.
  words=$(printf '%s\n' "$help" | sed -n '1s/^usage: lensqc \(\([a-z][a-z-]* \)*\).*/\1/p')
  if [ "$words" != "$c " ] && ! printf '%s\n' "$help" | grep -q '^options:'; then
    help=$("$lensqc" $words--help) || { echo "FAILED: lensqc $words--help"; missing=$((missing + 1)); continue; }
  fi
  if ! documented "lensqc $c"; then
    echo "FAILED: command 'lensqc $c' is not in docs/"
    missing=$((missing + 1))
  fi
  # Option lines: "  --name VALUE, --alias" (Args::Help).
  for flag in $(printf '%s\n' "$help" | grep -E '^  --' | grep -o -E -e '--[a-z0-9][a-z0-9-]*'); do
    checked=$((checked + 1))
    if ! documented "$flag"; then
      echo "FAILED: lensqc $c $flag is not in docs/"
      missing=$((missing + 1))
    fi
  done
done
echo "${#commands[@]} commands, $checked options checked, $missing missing from docs/"
[ "$missing" = 0 ]
