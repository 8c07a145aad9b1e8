#!/usr/bin/env python3
"""The discrimination table of a checked set: table.py PLAN.tsv BATCH_OUT

Per cell (family x side x fixture x noise): good lenses, false rejects (good not passed) and
why (each one's verdict and the criteria that did not pass, or the gate's reason), bad lenses,
false accepts (bad passed) and what they were; then per family and noise, and the totals per
noise beside the targets (false accept 0 everywhere; false reject <= 2 % at 0.1 and 0.3 um).
A lens that could not be checked (verdict error) is not passed: a false reject if good.
"""
import collections
import json
import os
import sys

TARGET_FR = {"0.1": 2.0, "0.3": 2.0}  # percent; at 0.5 um the rate is reported only


def why(out_dir, lens_id, verdict, reason):
    """The criteria that did not pass (name:verdict), or the first line of the reason."""
    path = os.path.join(out_dir, "lenses", lens_id, "result.json")
    failed = []
    try:
        with open(path) as f:
            r = json.load(f)
        failed = [f"{c['name']}:{c['verdict'][:5]}" for c in r.get("criteria", []) if c.get("verdict") != "pass"]
    except (OSError, ValueError):
        pass
    first = (reason or "").splitlines()[0] if reason else ""
    if not failed or verdict == "error":
        return f"{verdict}: {first[:110]}"
    return f"{verdict}: {' '.join(failed)}"


def rate(k, n):
    return f"{100.0 * k / n:5.1f} %" if n else "    -  "


def main():
    plan_path, out_dir = sys.argv[1], sys.argv[2]
    with open(os.path.join(out_dir, "summary.json")) as f:
        summary = json.load(f)
    lenses = {l["lens_id"]: l for l in summary["lenses"]}
    cells = collections.OrderedDict()
    for line in open(plan_path):
        lens_id, family, side, fixture, noise, cls, what = line.rstrip("\n").split("\t")[:7]
        l = lenses.get(lens_id, {"verdict": "not run", "reason": "missing from summary.json"})
        cells.setdefault((family, side, fixture, noise), []).append((lens_id, cls, what, l["verdict"], l.get("reason", "")))

    print(f"{'family':12} {'side':5} {'fixture':7} {'noise':>5} | {'good':>4} {'FR':>3} {'FR rate':>7} | {'bad':>3} {'FA':>3} {'FA rate':>7}")
    notes = []
    by_family = collections.OrderedDict()
    totals = collections.OrderedDict()
    for (family, side, fixture, noise), rows in cells.items():
        good = [r for r in rows if r[1] == "good"]
        bad = [r for r in rows if r[1] == "bad"]
        fr = [r for r in good if r[3] != "pass"]
        fa = [r for r in bad if r[3] == "pass"]
        print(f"{family:12} {side:5} {fixture:7} {noise:>5} | {len(good):4} {len(fr):3} {rate(len(fr), len(good))} | "
              f"{len(bad):3} {len(fa):3} {rate(len(fa), len(bad))}")
        for r in fr:
            notes.append(f"  false reject {r[0]} ({r[2]}): {why(out_dir, r[0], r[3], r[4])}")
        for r in fa:
            notes.append(f"  FALSE ACCEPT {r[0]} ({r[2]}): passed")
        for key in ((family, noise), noise):
            agg = (by_family if isinstance(key, tuple) else totals).setdefault(key, [0, 0, 0, 0])
            agg[0] += len(good); agg[1] += len(fr); agg[2] += len(bad); agg[3] += len(fa)
    print("\nwhy (each false reject's verdict and the criteria that did not pass; each false accept):")
    print("\n".join(notes) if notes else "  none")
    print("\nper family and noise:")
    print(f"{'family':12} {'noise':>5} | {'good':>4} {'FR rate':>7} | {'bad':>3} {'FA rate':>7}")
    for (family, noise), (g, fr, b, fa) in by_family.items():
        print(f"{family:12} {noise:>5} | {g:4} {rate(fr, g)} | {b:3} {rate(fa, b)}")
    print("\ntotals against the targets (false accept 0 everywhere; false reject <= 2 % at 0.1 and 0.3 um):")
    all_met = True
    for noise, (g, fr, b, fa) in totals.items():
        fr_target = TARGET_FR.get(noise)
        fr_ok = fr_target is None or (g and 100.0 * fr / g <= fr_target)
        met = fa == 0 and fr_ok
        all_met &= met
        fr_text = f"target <= {fr_target:g} %" if fr_target is not None else "reported"
        print(f"  noise {noise} um: false reject {fr}/{g} = {rate(fr, g).strip()} ({fr_text}), "
              f"false accept {fa}/{b} = {rate(fa, b).strip()} (target 0): {'met' if met else 'NOT met'}")
    print(f"targets {'met' if all_met else 'NOT met'}")


if __name__ == "__main__":
    main()
