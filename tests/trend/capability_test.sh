#!/usr/bin/env bash
# Done-when proof of issue 19's trend: on the fixture's 60-lens history, capability.csv of
# `lensqc trend --by design` equals a computation from the batch's summary.csv by an independent
# implementation (python3 below, no lensqc code): per design and for all lenses, the checked
# lenses' finite values in summary.csv order; n, mean, s (n - 1); sigma within = mean moving
# range / 1.128; the tolerances upper-only (the batch's --pv-um 8 --rms-um 2 --mean-sphere-dpt 0.25
# --cylinder-dpt 0.3), so Cp and Pp empty and Cpk = (USL - mean) / (3 sigma within),
# Ppk = (USL - mean) / (3 s); figures without a tolerance have no indices; fewer than 25 lenses:
# n alone.
set -euo pipefail
lensqc="$1"
fixture="$2"
out="$(mktemp -d)"
trap 'rm -rf "$out"' EXIT
"$lensqc" trend --db "$fixture/batch/history.sqlite" --out "$out/trend" --by design --quiet \
  > "$out/trend.stdout"
python3 - "$fixture/batch/summary.csv" "$out/trend/capability.csv" <<'PY'
import csv, math, sys

summary_path, capability_path = sys.argv[1], sys.argv[2]
with open(summary_path, newline="") as f:
    lenses = list(csv.DictReader(f))
assert len(lenses) == 60, f"{len(lenses)} lenses in summary.csv"
tolerance = {"pv_um": 8.0, "rms_um": 2.0, "mean_sphere_p95_dpt": 0.25, "cylinder_p95_dpt": 0.3}
header = list(lenses[0].keys())
# The lens-level figures follow the fixed columns (the last of them lensqc_version).
fixed_end = header.index("lensqc_version") if "lensqc_version" in header else header.index("folder")
figures = header[fixed_end + 1:]
criteria = ["pv_um", "rms_um", "mean_sphere_p95_dpt", "cylinder_p95_dpt"] + figures
checked = [l for l in lenses if l["verdict"] in ("pass", "fail", "indeterminate")]
designs = sorted({l["design"] for l in lenses})

def expected(rows, criterion):
    x = [float(r[criterion]) for r in rows if r[criterion] not in ("", None)]
    x = [v for v in x if math.isfinite(v)]
    if not x:
        return None
    n = len(x)
    mean = sum(x) / n
    s = math.sqrt(sum((v - mean) ** 2 for v in x) / (n - 1)) if n > 1 else None
    if n < 25:
        return {"n": n, "mean": mean, "s": s}  # no index below 25 lenses (issue 33.3)
    mr = [abs(x[i] - x[i - 1]) for i in range(1, n)]
    sigma_within = (sum(mr) / len(mr)) / 1.128
    e = {"n": n, "mean": mean, "s": s}
    if criterion in tolerance:
        usl = tolerance[criterion]
        e["cpk"] = (usl - mean) / (3 * sigma_within)
        e["ppk"] = (usl - mean) / (3 * s)
    return e

with open(capability_path, newline="") as f:
    reader = csv.reader(f)
    columns = next(reader)
    rows = list(reader)
assert columns == ["group", "criterion", "n", "mean", "s", "cp", "cpk", "pp", "ppk"], columns
got = {(r[0], r[1]): dict(zip(columns, r)) for r in rows}
assert len(got) == len(rows), "a (group, criterion) twice in capability.csv"

def group_name(design):
    # The trend names a design by its path without the folders every design shares.
    matches = sorted({g for g, _ in got if g != "all" and design.endswith("/" + g)})
    assert len(matches) == 1, f"design {design}: groups {matches}"
    return matches[0]

groups = [("all", checked)] + [(group_name(d), [l for l in checked if l["design"] == d]) for d in designs]
compared = indices = 0
for name, members in groups:
    for criterion in criteria:
        e = expected(members, criterion)
        key = (name, criterion)
        if e is None:
            assert key not in got, f"{key}: a row without values"
            continue
        assert key in got, f"{key}: missing from capability.csv"
        g = got.pop(key)
        assert int(g["n"]) == e["n"], f"{key}: n {g['n']} != {e['n']}"
        for column in ("mean", "s", "cp", "cpk", "pp", "ppk"):
            want = e.get(column)
            if want is None:
                assert g[column] == "", f"{key}: {column} is {g[column]!r}, expected empty"
                continue
            have = float(g[column])
            assert math.isclose(have, want, rel_tol=1e-6, abs_tol=1e-9), \
                f"{key}: {column} {have} != {want}"
            compared += 1
            indices += column in ("cpk", "ppk")
assert not got, f"rows capability.csv has beyond the expected: {sorted(got)}"
# all, toric (29 checked) and spherical (25): Cpk and Ppk of the four criteria each.
assert indices == 3 * 4 * 2, f"{indices} capability indices compared, expected 24"
print(f"PASS: capability.csv equals the independent computation ({compared} figures, "
      f"{indices} Cpk/Ppk, {len(groups)} groups incl. 'all')")
PY
