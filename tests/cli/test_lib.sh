# Sourced by the command-line test scripts: arguments, a scratch folder removed at exit, and the
# ok/bad counters with their summary. Usage, first thing in a script:
#   . "$(dirname "$0")/test_lib.sh" "$@"      (arguments: LENSQC SOURCE_DIR)
#   ...; finish
lensqc=$1
src=$2
tmp=$(mktemp -d)
# Writable again before removal: the permission tests leave read-only files and folders.
trap 'chmod -R u+rwX "$tmp" 2>/dev/null; rm -rf "$tmp"' EXIT
# lensqc's default tessellation cache goes here, not into the user's ~/.cache.
export XDG_CACHE_HOME="$tmp/xdg-cache"
passed=0
failed=0
ok() { echo "ok: $1"; passed=$((passed + 1)); }
bad() { echo "FAILED: $1"; failed=$((failed + 1)); }
# Prints the counts; the script's exit status is whether nothing failed.
finish() {
  echo "$passed passed, $failed failed"
  [ "$failed" = 0 ]
}
# expect CODE DESCRIPTION -- command...: the command's exit code is CODE (stdout and stderr in
# $tmp/out and $tmp/err).
expect() {
  local code=$1 what=$2
  shift 3
  "$@" >"$tmp/out" 2>"$tmp/err"
  local got=$?
  if [ "$got" = "$code" ]; then ok "$what (exit $got)"; else bad "$what: exit $got, expected $code"; cat "$tmp/err"; fi
}
# The error is one line on stderr.
one_line_error() {
  local n
  n=$(grep -c . "$tmp/err")
  if [ "$n" = 1 ] && grep -q "error" "$tmp/err"; then ok "$1: one line on stderr"; else bad "$1: stderr has $n lines"; cat "$tmp/err"; fi
}
