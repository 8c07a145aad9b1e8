#!/usr/bin/env bash
# The README stays a front door (at most 300 lines; the reference lives in docs/), and every
# relative link in README.md and docs/*.md reaches an existing file and, where it names one, a
# heading of that file (GitHub's anchors: lower case, punctuation dropped, spaces as '-').
#   tests/docs/front_door_test.sh SOURCE_DIR
set -u
src=${1:-$(dirname "$0")/../..}
cd "$src" || exit 2
max_lines=300
lines=$(wc -l <README.md)
status=0
if [ "$lines" -gt "$max_lines" ]; then
  echo "FAILED: README.md has $lines lines, more than $max_lines: move reference into docs/"
  status=1
else
  echo "ok: README.md has $lines lines (at most $max_lines)"
fi
python3 - README.md docs/*.md <<'PY' || status=1
import os, re, sys

def anchors(path):
    """The anchors GitHub makes for a Markdown file's headings (fenced code skipped)."""
    seen, out, fenced = {}, set(), False
    for line in open(path, encoding="utf-8"):
        if line.startswith("```"):
            fenced = not fenced
            continue
        m = None if fenced else re.match(r"#{1,6} +(.*?) *#* *$", line)
        if not m:
            continue
        slug = re.sub(r"[^\w\- ]", "", m.group(1).lower()).replace(" ", "-")
        n = seen.get(slug, 0)
        seen[slug] = n + 1
        out.add(slug if n == 0 else f"{slug}-{n}")
    return out

bad = 0
for path in sys.argv[1:]:
    text = open(path, encoding="utf-8").read()
    text = re.sub(r"```.*?```", "", text, flags=re.S)
    for target in re.findall(r"\]\(([^)\s]+)\)", text):
        if re.match(r"[a-z]+:", target):
            continue  # http:, https:, mailto:
        file, _, anchor = target.partition("#")
        dest = os.path.normpath(os.path.join(os.path.dirname(path), file)) if file else path
        if not os.path.exists(dest):
            print(f"FAILED: {path}: link {target}: {dest} does not exist")
            bad += 1
        elif anchor and dest.endswith(".md") and anchor not in anchors(dest):
            print(f"FAILED: {path}: link {target}: {dest} has no heading #{anchor}")
            bad += 1
print(f"{'ok' if bad == 0 else 'FAILED'}: links of {len(sys.argv) - 1} files, {bad} broken")
sys.exit(1 if bad else 0)
PY
exit $status
