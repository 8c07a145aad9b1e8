#!/usr/bin/env bash
# Lists the functions of lensqc's own sources (src/ nurbs/ metrology/ reports/) longer than a
# limit (default 150 lines, from the line that names the function to its closing brace) and exits
# 1 if there is any that is not allowed. Long functions are split into named steps instead.
#   scripts/long_functions.sh [--max N] [--allow Name1,Name2] [DIR...]
# A plain brace matcher in awk: string, character and raw-string literals and comments are
# skipped; braces after namespace/class/struct/enum headers are containers, other braces at
# container level open a function body.
set -euo pipefail
cd "$(dirname "$0")/.."
max=150
allow=""
dirs=()
while [ $# -gt 0 ]; do
  case "$1" in
    --max) max=$2; shift 2 ;;
    --allow) allow=$2; shift 2 ;;
    *) dirs+=("$1"); shift ;;
  esac
done
[ ${#dirs[@]} -gt 0 ] || dirs=(src nurbs metrology reports)
mapfile -t files < <(find "${dirs[@]}" -type f \( -name '*.cc' -o -name '*.h' \) | sort)
[ ${#files[@]} -gt 0 ] || { echo "long_functions: no sources under ${dirs[*]}" >&2; exit 2; }
awk -v max="$max" -v allow="$allow" '
BEGIN { n_allow = split(allow, allowed, ","); found = 0; bad = 0 }
FNR == 1 { depth = 0; infn = 0; header = ""; hline = 0; raw = 0; block = 0 }
{
  line = $0
  # Inside a raw string literal R"(...)": skip to its end.
  if (raw) { p = index(line, ")\""); if (!p) next; line = substr(line, p + 2); raw = 0 }
  if (block) { p = index(line, "*/"); if (!p) next; line = substr(line, p + 2); block = 0 }
  gsub(/\\./, "", line)                  # escaped characters
  gsub(/"[^"]*"/, "\"\"", line)          # string literals (a raw one starts as R"( ...)
  gsub(/\047[^\047]*\047/, "\047\047", line)  # character literals
  if (match(line, /R""\(/)) { raw = 1; line = substr(line, 1, RSTART - 1) }
  sub(/\/\/.*/, "", line)
  while (match(line, /\/\*/)) {
    rest = substr(line, RSTART + 2); q = index(rest, "*/")
    if (q) line = substr(line, 1, RSTART - 1) " " substr(rest, q + 2)
    else { line = substr(line, 1, RSTART - 1); block = 1 }
  }
  if (line ~ /^[ \t]*#/) next
  for (i = 1; i <= length(line); i++) {
    c = substr(line, i, 1)
    if (infn) {
      if (c == "{") depth++
      else if (c == "}" && --depth == 0) {
        infn = 0
        len = FNR - start + 1
        if (report && len > max) {
          ok = 0
          for (k = 1; k <= n_allow; k++) if (allowed[k] == name) ok = 1
          printf "%s:%d: %s is %d lines%s\n", FILENAME, start, name, len, ok ? " (allowed for now)" : ""
          found++; if (!ok) bad++
        }
        header = ""; hline = 0
      }
      continue
    }
    if (c == "{") {
      if (header ~ /(^|[^A-Za-z_0-9])(namespace|class|struct|union|enum)([^A-Za-z_0-9]|$)/ && header !~ /\(/) {
        # a container: its members are scanned like the namespace level
      } else {
        infn = 1; depth = 1; start = hline ? hline : FNR
        report = (header ~ /\)/)
        name = "?"
        if (match(header, /[A-Za-z_~][A-Za-z_0-9:~<>]*[ \t]*\(/)) {
          name = substr(header, RSTART, RLENGTH - 1); gsub(/[ \t]/, "", name)
        }
      }
      header = ""; hline = 0
    } else if (c == "}" || c == ";") {
      header = ""; hline = 0
    } else {
      if (!hline && c !~ /[ \t]/) hline = FNR
      header = header c
    }
  }
  if (!infn && header != "") header = header " "
}
END {
  if (found == 0) print "long_functions: no function over " max " lines"
  exit bad > 0 ? 1 : 0
}' "${files[@]}"
