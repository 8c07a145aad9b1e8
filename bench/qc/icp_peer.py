#!/usr/bin/python3
"""Issue 31's peer: Open3D point-to-plane ICP of a lens's probe-ball centres against its design.

Run with the SYSTEM python (python3-open3d 0.16 is a Debian package), from the repository root:

    /usr/bin/python3 bench/qc/icp_peer.py [--runs 3] [--lensqc build/src/cli/lensqc] [pal pal-40k]

The peer as issue 31 defines it (a user's ICP, not lensqc's set-up; icp_lens.py is issue 17's):
  - target: the design sampled every 0.25 mm over the aperture (truth.json's
    measurement.aperture_diameter_mm, else the whole face) by `lensqc curvature --grid-mm 0.25`
    (its design_power.csv holds the exact surface's z on the regular x, y grid), each node moved by
    the probe radius along its normal (central differences of the grid): the ball-centre surface;
  - source: the probe-ball centres of measured.xyz as they are (machine frame);
  - start: the source's centroid translated onto the target's;
  - two registration_icp stages, 2.0 mm then 0.2 mm maximum correspondence distance, at most 200
    iterations each, point to plane; the timed span is the two calls, each of which builds the
    target's k-d tree.
lensqc's registration time is the sum of result.json's registration.stages[*].seconds (a warm
`lensqc check`, its tessellation cache filled by an untimed first run). The two run interleaved
(lensqc, ICP, lensqc, ICP, ...) so that both see the same machine.

Accuracy, for both poses and the true one (truth.json design_from_measurement): the rotation angle
to the true pose (urad), the translation difference at the points' centroid (um), and the RMS of
the points' distance to the design without the planted outliers (um). That distance is measured on
a 0.25 mm grid of the whole face: biquadratic interpolation of the grid's z (error ~h^3 z''', far
below a nanometre here) and a foot-point iteration p = f + (r + d) n(f).
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

from pose_points import apply, read_xyz, rotation_urad

GRID_MM = 0.25
ICP_DISTANCES_MM = (2.0, 0.2)
ICP_MAX_ITERATIONS = 200


class DesignGrid:
    """The design's z on a regular x, y grid (lensqc curvature's design_power.csv), its
    biquadratic interpolation and the distance of ball centres to the design."""

    def __init__(self, lensqc, design, out_dir, aperture_mm=0.0):
        subprocess.run([lensqc, "curvature", "--quiet", "--design", design, "--map", "mean",
                        "--grid-mm", str(GRID_MM), "--aperture-mm", str(aperture_mm),
                        "--out", out_dir], check=True, stdout=subprocess.DEVNULL)
        xyz = np.loadtxt(os.path.join(out_dir, "design_power.csv"), delimiter=",", skiprows=1,
                         usecols=(0, 1, 2))
        self.h = GRID_MM
        self.x0, self.y0 = xyz[:, 0].min(), xyz[:, 1].min()
        i = np.rint((xyz[:, 0] - self.x0) / self.h).astype(int)
        j = np.rint((xyz[:, 1] - self.y0) / self.h).astype(int)
        self.z = np.full((j.max() + 1, i.max() + 1), np.nan)
        self.z[j, i] = xyz[:, 2]
        self.nodes = xyz

    def eval(self, u, v):
        """z, dz/dx, dz/dy at (u, v) from the 3x3 nodes around the nearest one (NaN off the grid)."""
        fi, fj = (u - self.x0) / self.h, (v - self.y0) / self.h
        i0 = np.clip(np.rint(fi).astype(int), 1, self.z.shape[1] - 2)
        j0 = np.clip(np.rint(fj).astype(int), 1, self.z.shape[0] - 2)
        s, t = fi - i0, fj - j0
        ls = [s * (s - 1) / 2, 1 - s * s, s * (s + 1) / 2]
        dls = [s - 0.5, -2 * s, s + 0.5]
        lt = [t * (t - 1) / 2, 1 - t * t, t * (t + 1) / 2]
        dlt = [t - 0.5, -2 * t, t + 0.5]
        z = np.zeros_like(u)
        zx = np.zeros_like(u)
        zy = np.zeros_like(u)
        for b in range(3):
            for a in range(3):
                zn = self.z[j0 + b - 1, i0 + a - 1]
                z += lt[b] * ls[a] * zn
                zx += lt[b] * dls[a] * zn
                zy += dlt[b] * ls[a] * zn
        return z, zx / self.h, zy / self.h

    def normals(self, u, v):
        _, zx, zy = self.eval(u, v)
        n = np.stack([-zx, -zy, np.ones_like(zx)], axis=1)
        return n / np.linalg.norm(n, axis=1)[:, None]

    def ball_centre_surface(self, probe_radius_mm, aperture_mm):
        """Nodes within the aperture (whose 3x3 neighbours exist), moved by the probe radius along
        their normals, with those normals."""
        keep = np.hypot(self.nodes[:, 0], self.nodes[:, 1]) <= aperture_mm / 2 + 1e-9
        p = self.nodes[keep]
        n = self.normals(p[:, 0], p[:, 1])
        ok = np.isfinite(n).all(axis=1)
        return p[ok] + probe_radius_mm * n[ok], n[ok]

    def distance_um(self, centres, probe_radius_mm):
        """Signed distance (+ on the +z side) of ball centres (design frame) to the design, less
        the probe radius, um."""
        u, v = centres[:, 0].copy(), centres[:, 1].copy()
        for _ in range(6):
            z, zx, zy = self.eval(u, v)
            n = np.stack([-zx, -zy, np.ones_like(zx)], axis=1)
            n /= np.linalg.norm(n, axis=1)[:, None]
            d = np.einsum("ij,ij->i", centres - np.stack([u, v, z], axis=1), n)
            foot = centres - d[:, None] * n
            u, v = foot[:, 0], foot[:, 1]
        return (d - probe_radius_mm) * 1e3


def accuracy(pose, truth, points, grid, probe_radius_mm, good):
    """Rotation to the true pose urad, translation difference at the points' centroid um, RMS of
    the points' distance to the design without the planted outliers um."""
    c = points.mean(axis=0)[None]
    dt = np.linalg.norm(apply(pose, c)[0] - apply(truth, c)[0])
    d = grid.distance_um(apply(pose, points[good]), probe_radius_mm)
    return {"rotation_urad": rotation_urad(pose, truth), "translation_um": float(dt * 1e3),
            "rms_um": float(np.sqrt(np.nanmean(d * d)))}


class Peer:
    """Open3D's ICP of one sample's measured points, set up once, timed per run."""

    def __init__(self, lensqc, sample_dir, work):
        import open3d as o3d
        self.o3d = o3d
        o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
        with open(os.path.join(sample_dir, "truth.json")) as f:
            truth = json.load(f)
        m = truth.get("measurement", {})
        self.truth = np.array(truth["design_from_measurement"])
        self.probe_radius_mm = float(m.get("probe_radius_mm", 1.0))
        aperture = float(m.get("aperture_diameter_mm", 0.0))
        design = os.path.join(sample_dir, "design.step")
        self.grid = DesignGrid(lensqc, design, os.path.join(work, "grid"), 0.0)
        if aperture <= 0:
            aperture = 2 * np.hypot(self.grid.nodes[:, 0], self.grid.nodes[:, 1]).max()
        tp, tn = self.grid.ball_centre_surface(self.probe_radius_mm, aperture)
        self.target = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(tp))
        self.target.normals = o3d.utility.Vector3dVector(tn)
        self.target_points = len(tp)
        self.points = read_xyz(os.path.join(sample_dir, "measured.xyz"))
        self.source = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(self.points))
        self.start = np.eye(4)
        self.start[:3, 3] = tp.mean(axis=0) - self.points.mean(axis=0)
        self.good = np.ones(len(self.points), dtype=bool)
        self.good[m.get("outliers", {}).get("indices", [])] = False

    def run(self):
        """One two-stage ICP from the centroids' alignment: (seconds, pose, fitness)."""
        reg = self.o3d.pipelines.registration
        t0 = time.perf_counter()
        t = self.start
        for dist in ICP_DISTANCES_MM:
            res = reg.registration_icp(
                self.source, self.target, dist, t, reg.TransformationEstimationPointToPlane(),
                reg.ICPConvergenceCriteria(max_iteration=ICP_MAX_ITERATIONS))
            t = res.transformation
        return time.perf_counter() - t0, np.array(t), res.fitness

    def accuracy(self, pose):
        return accuracy(pose, self.truth, self.points, self.grid, self.probe_radius_mm, self.good)


def lensqc_check(lensqc, sample_dir, out, cache):
    """One warm `lensqc check`: (wall seconds, result.json)."""
    t0 = time.perf_counter()
    proc = subprocess.run([lensqc, "check", "--quiet", "--design",
                           os.path.join(sample_dir, "design.step"), "--measured",
                           os.path.join(sample_dir, "measured.xyz"), "--probe-radius", "1",
                           "--index", "1.53", "--out", out, "--cache-dir", cache],
                          stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    if proc.returncode == 2:
        raise RuntimeError("lensqc check could not check %s" % sample_dir)
    with open(os.path.join(out, "result.json")) as f:
        return wall, json.load(f)


def compare(lensqc, sample_dir, runs, work, on_check=None):
    """lensqc's registration and the peer's, interleaved `runs` times. on_check(wall, result) sees
    every timed lensqc check (the warm series of the check's own target)."""
    peer = Peer(lensqc, sample_dir, work)
    cache = os.path.join(work, "cache")
    lensqc_check(lensqc, sample_dir, os.path.join(work, "fill"), cache)  # fills the cache
    lq_s, icp_s, result, icp = [], [], None, None
    for k in range(runs):
        wall, result = lensqc_check(lensqc, sample_dir, os.path.join(work, "check%d" % k), cache)
        lq_s.append(sum(s["seconds"] for s in result["registration"]["stages"]))
        if on_check:
            on_check(wall, result)
        icp = peer.run()
        icp_s.append(icp[0])
    lq_pose = np.array(result["registration"]["design_from_measurement"])
    return {
        "sample": os.path.basename(sample_dir.rstrip("/")), "points": len(peer.points),
        "target_points": peer.target_points, "runs": runs,
        "lensqc_seconds": {"best": min(lq_s), "median": statistics.median(lq_s)},
        "icp_seconds": {"best": min(icp_s), "median": statistics.median(icp_s)},
        "icp_fitness": icp[2],
        "accuracy": {"lensqc": peer.accuracy(lq_pose), "icp": peer.accuracy(icp[1]),
                     "truth": peer.accuracy(peer.truth)},
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("samples", nargs="*", default=["pal", "pal-40k"])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--lensqc", default="build/src/cli/lensqc")
    args = ap.parse_args()
    rows = []
    for name in args.samples:
        sdir = name if os.path.isdir(name) else os.path.join("samples", name)
        with tempfile.TemporaryDirectory(prefix="icp_peer_") as work:
            rows.append(compare(args.lensqc, sdir, args.runs, work))
    json.dump(rows, sys.stdout, indent=1)
    print()


if __name__ == "__main__":
    main()
