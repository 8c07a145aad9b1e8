#!/usr/bin/env python3
"""The discrimination set: one line per lens, tab-separated, for discrimination.sh.

    plan.py [--good N] [--noise LIST] [--smoke] [--seed S]

Columns: lens_id, family, side, fixture (fixture|none), noise_um, class (good|bad), what, then
the make-sample arguments (space-separated, no spaces inside one). Deterministic for a seed.

Cells: family (sphere, toric, asphere, progressive) x side (front, back) x fixture (fixture,
none) x noise. Each lens has its own design (radii, axes, base and add drawn a little around the
defaults), seed and machine misplacement (make-sample's default 2 mm / 3 deg, random direction).
- good, with a fixture: N lenses with placement errors inside the tolerances (axis <= 0.7 deg,
  tilt <= 5 arcmin in a random direction, decentration <= 0.2 mm, thickness <= 0.05 mm), no form
  error; a toric also once held turned by 180 deg (a toric is its own image under that turn).
- good, without a fixture: N lenses with no error (placement is not judged).
- bad, with a fixture: prism 0.44 pdpt (limit 0.33), thickness +0.5 mm (0.3), decentration
  1.5 mm (1.0), a 15 um bump (PV limit 10 um); toric: axis 5 deg (limit 3 deg at 1.3 D);
  progressive: turned 30 deg, turned 180 deg (upside down), addition +0.30 D (limit 0.12 D).
- bad, without a fixture: the 15 um bump; progressive: addition +0.30 D.
"""
import argparse
import math
import random

FAMILIES = ["sphere", "toric", "asphere", "progressive"]
SIDES = ["front", "back"]
INDEX = 1.53  # the refractive index of every lens (progressive designs and the check's prism)


def design_args(family, rng):
    if family == "sphere":
        return ["--radius-mm", f"{rng.uniform(80, 110):.2f}"]
    if family == "toric":
        rx = rng.uniform(76, 84)
        return ["--rx-mm", f"{rx:.2f}", "--ry-mm", f"{rx + rng.uniform(17, 23):.2f}",
                "--axis-deg", f"{rng.uniform(0, 180):.1f}"]
    if family == "asphere":
        return ["--radius-mm", f"{rng.uniform(82, 95):.2f}", "--conic", f"{rng.uniform(-0.8, -0.2):.3f}"]
    return ["--base-dpt", f"{rng.uniform(4.5, 5.5):.2f}", "--add-dpt", f"{rng.uniform(1.5, 2.5):.2f}",
            "--refractive-index", f"{INDEX}"]


def fixture_error(rng, axis=None, tilt=None, dec=None, dz=None, base=None):
    """--fixture-error and --fixture-tilt-base-deg: each error given, or a random in-tolerance one."""
    axis = rng.uniform(-0.7, 0.7) if axis is None else axis
    tilt = rng.uniform(0, 5) if tilt is None else tilt
    dec = rng.uniform(0, 0.2) if dec is None else dec
    dz = rng.uniform(-0.05, 0.05) if dz is None else dz
    base = rng.uniform(0, 360) if base is None else base
    a = rng.uniform(0, 2 * math.pi)
    return ["--fixture-error", f"{axis:.4f},{tilt:.4f},{dec * math.cos(a):.4f},{dec * math.sin(a):.4f},{dz:.4f}",
            "--fixture-tilt-base-deg", f"{base:.1f}"]


def bump(rng):
    r, a = rng.uniform(0, 20), rng.uniform(0, 2 * math.pi)
    return ["--bump", f"{r * math.cos(a):.2f},{r * math.sin(a):.2f},15,3"]


def bad_lenses(family, with_fixture, rng):
    """(what, make-sample arguments) of each bad lens of a cell."""
    if not with_fixture:
        out = [("bump 15 um", bump(rng))]
        if family == "progressive":
            out.append(("add +0.30 D", ["--made-add-error-dpt", "0.3"]))
        return out
    prism_arcmin = math.degrees(math.atan(0.44 / (100 * (INDEX - 1)))) * 60
    out = [("prism 0.44", fixture_error(rng, axis=0, tilt=prism_arcmin, dec=0, dz=0)),
           ("thickness +0.5", fixture_error(rng, axis=0, tilt=0, dec=0, dz=0.5)),
           ("decentration 1.5", fixture_error(rng, axis=0, tilt=0, dec=1.5, dz=0)),
           ("bump 15 um", fixture_error(rng) + bump(rng))]
    if family == "toric":
        out.append(("axis 5 deg", fixture_error(rng, axis=5, tilt=0, dec=0, dz=0)))
    if family == "progressive":
        out += [("turned 30 deg", fixture_error(rng, axis=30, tilt=0, dec=0, dz=0)),
                ("turned 180 deg", fixture_error(rng, axis=180, tilt=0, dec=0, dz=0)),
                ("add +0.30 D", fixture_error(rng) + ["--made-add-error-dpt", "0.3"])]
    return out


def good_lenses(family, with_fixture, n, rng):
    if not with_fixture:
        return [("no error", []) for _ in range(n)]
    out = [("in tolerance", fixture_error(rng)) for _ in range(n)]
    if family == "toric":
        out.append(("held turned 180 deg", fixture_error(rng, axis=180 + rng.uniform(-0.7, 0.7))))
    return out


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--good", type=int, default=3, help="good lenses per cell")
    p.add_argument("--noise", default="0.1,0.3,0.5", help="noise sigmas, um")
    p.add_argument("--seed", type=int, default=26)
    p.add_argument("--smoke", action="store_true", help="three lenses only (for CTest)")
    a = p.parse_args()
    rng = random.Random(a.seed)
    lines = []
    if a.smoke:
        a.good = 1
        cells = [("toric", "back", True, 0.3), ("progressive", "front", False, 0.3)]
    else:
        cells = [(f, s, fx, float(nz)) for nz in a.noise.split(",") for f in FAMILIES
                 for s in SIDES for fx in (True, False)]
    for family, side, with_fixture, noise in cells:
        lenses = [("good",) + g for g in good_lenses(family, with_fixture, a.good, rng)]
        lenses += [("bad",) + b for b in bad_lenses(family, with_fixture, rng)]
        if a.smoke:  # a good toric back, a bad one, and a progressive with the wrong addition
            lenses = [l for l in lenses if l[1] in ("in tolerance", "axis 5 deg", "add +0.30 D")][:2]
        for cls, what, extra in lenses:
            lens_id = f"{family[:4]}-{side[0]}-{'fx' if with_fixture else 'nf'}-{noise:g}-{len(lines) + 1:04d}"
            args = ["--kind", family, "--side", side, "--noise-um", f"{noise:g}",
                    "--seed", str(rng.randrange(1, 10**6))] + design_args(family, rng) + extra
            lines.append("\t".join([lens_id, family, side, "fixture" if with_fixture else "none",
                                    f"{noise:g}", cls, what, " ".join(args)]))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
