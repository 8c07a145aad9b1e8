#!/usr/bin/env bash
# Issue 17's range-scan target in one run: register_bench and Open3D's point-to-plane ICP
# (icp_open3d.py) on the same nine Stanford pairs from the same 5 deg / 5 mm starts, medians
# printed beside the targets (median time no slower than ICP's in the same run; accuracy no
# worse than 0.10 deg / 0.14 mm, the figures before issue 17). Run from the repository root
# after a Release build:
#   bash bench/register/register_vs_icp.sh [BUILD_DIR] [DATA_DIR]
# Open3D is Debian's python3-open3d, in the system interpreter (/usr/bin/python3).
set -euo pipefail
cd "$(dirname "$0")/../.."
build=${1:-build}
data=${2:-../shared/data}
ours=$("$build/bench/register/register_bench" "$data" 2>/dev/null)
peer=$(/usr/bin/python3 bench/register/icp_open3d.py "$data" 2>/dev/null)
echo "$ours"
echo "$peer"
python3 - "$ours" "$peer" <<'PY'
import statistics, sys

def rows(text, columns):
    out = {}
    for line in text.splitlines():
        f = line.split()
        if len(f) >= columns and "->" in f[0]:
            try:
                out[f[0]] = (float(f[1]), float(f[2]), float(f[3]))
            except ValueError:
                pass
    return out

ours, peer = rows(sys.argv[1], 8), rows(sys.argv[2], 5)
if not ours or set(ours) != set(peer):
    sys.exit("register_vs_icp: the two benches did not report the same pairs")
med = lambda d, k: statistics.median(v[k] for v in d.values())
t, tp = med(ours, 2), med(peer, 2)
rot, disp = med(ours, 0), med(ours, 1)
print("register, %d Stanford pairs from 5 deg / 5 mm: median %.3f s against Open3D ICP %.3f s"
      "   target no slower: %s" % (len(ours), t, tp, "met" if t <= tp else "NOT met"))
print("  accuracy median %.3f deg / %.3f mm (Open3D ICP %.3f deg / %.3f mm)"
      "   target <= 0.10 deg / 0.14 mm: %s"
      % (rot, disp, med(peer, 0), med(peer, 1),
         "met" if rot <= 0.10 and disp <= 0.14 else "NOT met"))
PY
