#!/usr/bin/python3
"""Compares lensqc's lens registration with Open3D's point-to-plane ICP.

Run from the repository root after a build, with the SYSTEM python (python3-open3d is a Debian
package):

    /usr/bin/python3 bench/qc/icp_lens.py [--runs 3] [pal toric asphere pal-40k]

For each sample it
  1. tessellates the exact design with `lensqc tessellate --chord-mm 0.0005` (vertices lie on the
     exact surface; the vertex spacing is checked to be <= 0.3 mm, else a finer chord is used) and
     takes the vertices with the mesh's vertex normals (oriented to +z) as the ICP target;
  2. builds the ICP source in the MACHINE frame: the probe-ball centres of measured.xyz compensated
     by the ball radius along Open3D-estimated normals oriented to +z (centre - r * n);
  3. runs `lensqc check` --runs times and keeps the best timings and the poses of the first run;
  4. runs Open3D's point-to-plane ICP (max correspondence distance 1 mm, then 0.2 mm; relative
     fitness and RMSE 1e-10; at most 200 iterations per stage) from
       a) the pose after lensqc's initial guess (registration.stages[0]), the start lensqc's own
          depth-buffer + exact stages get, and
       b) the true pose perturbed by 0.5 mm and 1 deg (fixed seed),
     timing only the registration_icp calls (best of --runs);
  5. compares poses by the largest change, over the source points, of their signed distance to the
     design (closest point on the 0.5 um-chord mesh, distance in double precision to that
     triangle's plane), by the rotation angle between them and by the translation difference at the
     points' centroid.
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

from pose_points import apply, read_xyz, rotation_urad
import open3d as o3d

REG = o3d.pipelines.registration
PROBE_RADIUS_MM = 1.0
ICP_DISTANCES_MM = (1.0, 0.2)
ICP_MAX_ITERATIONS = 200
ICP_RELATIVE = 1e-10
PERTURB_MM = 0.5
PERTURB_DEG = 1.0
MAX_SPACING_MM = 0.3


def tessellate(lensqc, design, out_dir):
    """Dense mesh of the exact design; refines the chord until the vertex spacing is <= 0.3 mm."""
    for chord in ("0.0005", "0.0002", "0.0001"):
        d = os.path.join(out_dir, "tess_" + chord)
        subprocess.run([lensqc, "tessellate", "--design", design, "--chord-mm", chord,
                        "--format", "ply", "--out", d, "--quiet"], check=True)
        mesh = o3d.io.read_triangle_mesh(os.path.join(d, "lod_%smm.ply" % chord))
        v = np.asarray(mesh.vertices)
        f = np.asarray(mesh.triangles)
        edges = np.concatenate([np.linalg.norm(v[f[:, i]] - v[f[:, (i + 1) % 3]], axis=1)
                                for i in range(3)])
        # The shortest edge of each triangle is the grid spacing (the others include diagonals).
        spacing = np.median(np.min(np.stack([np.linalg.norm(v[f[:, i]] - v[f[:, (i + 1) % 3]],
                                                            axis=1) for i in range(3)]), axis=0))
        if spacing <= MAX_SPACING_MM:
            return mesh, float(chord), float(spacing), float(np.median(edges)), float(edges.max())
    raise RuntimeError("%s: no chord gave a vertex spacing <= %g mm" % (design, MAX_SPACING_MM))


class DesignDistance:
    """Signed distance to the dense mesh: closest triangle by Open3D, then the point's distance to
    that triangle's plane in double precision (Open3D's raycasting scene is float32), + on +z."""

    def __init__(self, mesh):
        self.v = np.asarray(mesh.vertices)
        self.f = np.asarray(mesh.triangles)
        a, b, c = (self.v[self.f[:, i]] for i in range(3))
        n = np.cross(b - a, c - a)
        n /= np.linalg.norm(n, axis=1)[:, None]
        n[n[:, 2] < 0] *= -1
        self.n = n
        self.scene = o3d.t.geometry.RaycastingScene()
        self.scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))

    def __call__(self, p):
        q = o3d.core.Tensor(p.astype(np.float32))
        ids = self.scene.compute_closest_points(q)["primitive_ids"].numpy().astype(np.int64)
        return np.einsum("ij,ij->i", p - self.v[self.f[ids, 0]], self.n[ids])


def compare(a, b, points, dist):
    """Pose a vs pose b on the machine-frame points: max |change of distance to the design| um,
    rotation angle urad, translation difference at the points' centroid um."""
    dd = dist(apply(a, points)) - dist(apply(b, points))
    c = points.mean(axis=0)
    dt = np.linalg.norm(apply(a, c[None])[0] - apply(b, c[None])[0])
    return float(np.abs(dd).max() * 1e3), rotation_urad(a, b), float(dt * 1e3)


def rms_um(t, points, dist, good):
    """RMS distance to the design of the points that are not the sample's planted outliers."""
    d = dist(apply(t, points[good]))
    return float(np.sqrt(np.mean(d * d)) * 1e3)


def perturbed(t_true, points, seed=7):
    rng = np.random.default_rng(seed)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    a = np.radians(PERTURB_DEG)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    r = np.eye(3) + np.sin(a) * k + (1 - np.cos(a)) * k @ k
    c = apply(t_true, points.mean(axis=0)[None])[0]  # rotate about the points' design centroid
    d = np.eye(4)
    d[:3, :3] = r
    d[:3, 3] = c - r @ c + PERTURB_MM * direction
    return d @ t_true


def icp_once(source, target, start):
    t = start
    results = []
    for dist in ICP_DISTANCES_MM:
        t0 = time.perf_counter()
        res = REG.registration_icp(
            source, target, dist, t, REG.TransformationEstimationPointToPlane(),
            REG.ICPConvergenceCriteria(relative_fitness=ICP_RELATIVE, relative_rmse=ICP_RELATIVE,
                                       max_iteration=ICP_MAX_ITERATIONS))
        results.append((time.perf_counter() - t0, res))
        t = res.transformation
    return t, results


def icp_iterations(source, target, start):
    """Iterations per stage, counted from Open3D's debug log (an untimed extra run)."""
    sys.stdout.flush()
    saved = os.dup(1)
    counts = []
    with tempfile.TemporaryFile(mode="w+") as log:
        os.dup2(log.fileno(), 1)
        try:
            t = start
            for dist in ICP_DISTANCES_MM:
                pos = log.tell()
                o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Debug)
                res = REG.registration_icp(
                    source, target, dist, t, REG.TransformationEstimationPointToPlane(),
                    REG.ICPConvergenceCriteria(relative_fitness=ICP_RELATIVE,
                                               relative_rmse=ICP_RELATIVE,
                                               max_iteration=ICP_MAX_ITERATIONS))
                o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Warning)
                sys.stdout.flush()
                log.seek(0, os.SEEK_END)
                end = log.tell()
                log.seek(pos)
                counts.append(log.read(end - pos).count("ICP Iteration #"))
                log.seek(end)
                t = res.transformation
        finally:
            o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Warning)
            sys.stdout.flush()
            os.dup2(saved, 1)
            os.close(saved)
    return counts


def run_icp(source, target, start, runs):
    best = None
    for _ in range(runs):
        t, results = icp_once(source, target, start)
        total = sum(s for s, _ in results)
        if best is None or total < best[0]:
            best = (total, t, results)
    total, t, results = best
    return {
        "pose": t,
        "seconds": total,
        "stage_seconds": [s for s, _ in results],
        "fitness": results[-1][1].fitness,
        "iterations": icp_iterations(source, target, start),
    }


def run_lensqc(lensqc, sample_dir, out_dir, runs):
    best = {}
    first = None
    for k in range(runs):
        out = os.path.join(out_dir, "check_%d" % k)
        t0 = time.perf_counter()
        proc = subprocess.run([lensqc, "check", "--design", os.path.join(sample_dir, "design.step"),
                               "--measured", os.path.join(sample_dir, "measured.xyz"),
                               "--probe-radius", str(PROBE_RADIUS_MM), "--index", "1.53",
                               "--out", out, "--quiet"])
        wall = time.perf_counter() - t0
        if proc.returncode == 2:
            raise RuntimeError("lensqc check could not check %s" % sample_dir)
        with open(os.path.join(out, "result.json")) as f:
            r = json.load(f)
        reg = r["registration"]
        figures = {
            "stages": sum(s["seconds"] for s in reg["stages"]),
            "register_lens": reg["seconds"],
            "registration_lap": r["timing_seconds"]["registration"],
            "read_design": r["timing_seconds"]["read_design"],
            "end_to_end": r["seconds"],
            "process_wall": wall,
        }
        for key, v in figures.items():
            best[key] = min(best.get(key, v), v)
        if first is None:
            first = r
    reg = first["registration"]
    return {
        "seconds": best,
        "initial_guess": np.array(reg["stages"][0]["design_from_measurement"]),
        "depth_buffer": np.array(reg["stages"][1]["design_from_measurement"])
        if len(reg["stages"]) > 2 else None,
        "final": np.array(reg["design_from_measurement"]),
        "stage_names": [s["name"] for s in reg["stages"]],
    }


def source_points(centres):
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(centres))
    pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2.5, max_nn=30))
    pc.orient_normals_to_align_with_direction([0.0, 0.0, 1.0])
    n = np.asarray(pc.normals)
    return centres - PROBE_RADIUS_MM * n


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("samples", nargs="*", default=["pal", "toric", "asphere", "pal-40k"])
    ap.add_argument("--runs", type=int, default=3, help="repetitions; the best time is kept")
    ap.add_argument("--lensqc", default="build/src/cli/lensqc", help="lensqc executable")
    ap.add_argument("--json", help="also write the figures to this JSON file")
    args = ap.parse_args()
    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Warning)

    rows = []
    with tempfile.TemporaryDirectory(prefix="icp_lens_") as work:
        meshes = {}
        for name in args.samples:
            sdir = os.path.join("samples", name)
            design = os.path.join(sdir, "design.step")
            with open(os.path.join(sdir, "truth.json")) as f:
                truth = json.load(f)
            t_true = np.array(truth["design_from_measurement"])
            outliers = truth.get("measurement", {}).get("outliers", {}).get("indices", [])
            with open(design, "rb") as f:
                key = hash(f.read())
            if key not in meshes:
                mesh, chord, spacing, med_edge, max_edge = tessellate(
                    args.lensqc, design, os.path.join(work, name))
                mesh.compute_vertex_normals()
                normals = np.asarray(mesh.vertex_normals)
                normals[normals[:, 2] < 0] *= -1
                target = o3d.geometry.PointCloud(mesh.vertices)
                target.normals = o3d.utility.Vector3dVector(normals)
                meshes[key] = (target, DesignDistance(mesh), chord, spacing, med_edge, max_edge)
            target, dist, chord, spacing, med_edge, max_edge = meshes[key]

            t0 = time.perf_counter()
            points = source_points(read_xyz(os.path.join(sdir, "measured.xyz")))
            prep_s = time.perf_counter() - t0
            source = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
            good = np.ones(len(points), dtype=bool)
            good[outliers] = False
            # registration_icp builds this k-d tree of the target inside every call.
            t0 = time.perf_counter()
            o3d.geometry.KDTreeFlann(target)
            kdtree_s = time.perf_counter() - t0

            lq = run_lensqc(args.lensqc, sdir, os.path.join(work, name), args.runs)
            starts = {"lensqc initial guess": lq["initial_guess"],
                      "truth +0.5mm/1deg": perturbed(t_true, points)}
            for start_name, start in starts.items():
                icp = run_icp(source, target, start, args.runs)
                vs_lq = compare(icp["pose"], lq["final"], points, dist)
                vs_true = compare(icp["pose"], t_true, points, dist)
                rows.append({
                    "sample": name, "points": len(points), "start": start_name,
                    "target_vertices": len(target.points), "chord_mm": chord,
                    "vertex_spacing_mm": spacing, "edge_median_mm": med_edge,
                    "edge_max_mm": max_edge, "source_prep_seconds": prep_s,
                    "start_vs_lensqc": compare(start, lq["final"], points, dist),
                    "icp_iterations": icp["iterations"], "icp_seconds": icp["seconds"],
                    "icp_stage_seconds": icp["stage_seconds"], "icp_fitness": icp["fitness"],
                    "kdtree_seconds": kdtree_s,
                    "rms_um_without_outliers": {
                        "icp": rms_um(icp["pose"], points, dist, good),
                        "lensqc": rms_um(lq["final"], points, dist, good),
                        "truth": rms_um(t_true, points, dist, good)},
                    "icp_vs_lensqc": vs_lq, "icp_vs_truth": vs_true,
                    "lensqc_vs_truth": compare(lq["final"], t_true, points, dist),
                    "lensqc_seconds": lq["seconds"],
                })
                print("%s / %s done" % (name, start_name), file=sys.stderr, flush=True)

    print("best of %d runs; Open3D %s; %d CPU cores (shared: other jobs may load the machine)"
          % (args.runs, o3d.__version__, os.cpu_count()))
    print("pose comparison: max |change of point-to-design distance| um / rotation urad / "
          "translation at the points' centroid um")
    print("lensqc: stages = sum of registration stage seconds; RegisterLens = registration.seconds; "
          "reg. lap = timing 'registration' (adds the EGL context); read design = timing "
          "'read design' (includes the depth-buffer tessellation); e2e = result.json seconds")
    hdr = ("%-8s %-21s %9s %8s %22s %22s %22s | %7s %8s %8s %8s %7s"
           % ("sample", "ICP start", "ICP iter", "ICP s", "ICP vs lensqc",
              "ICP vs truth", "lensqc vs truth", "stages", "RegLens", "reg.lap", "readdes",
              "e2e"))
    print(hdr)
    print("-" * len(hdr))
    fmt = lambda c: "%7.3f/%6.1f/%7.3f" % c
    for r in rows:
        s = r["lensqc_seconds"]
        print("%-8s %-21s %9s %8.3f %22s %22s %22s | %7.3f %8.3f %8.3f %8.3f %7.3f"
              % (r["sample"], r["start"], "+".join(str(i) for i in r["icp_iterations"]),
                 r["icp_seconds"], fmt(r["icp_vs_lensqc"]), fmt(r["icp_vs_truth"]),
                 fmt(r["lensqc_vs_truth"]), s["stages"], s["register_lens"],
                 s["registration_lap"], s["read_design"], s["end_to_end"]))
    print()
    for r in rows:
        print("%-8s %-21s target %d vertices (chord %g mm, spacing %.3f mm, max edge %.3f mm); "
              "source %d points (prep %.3f s); ICP stages %s s (each builds the target k-d tree, "
              "%.3f s), fitness %.4f; RMS to design without outliers: ICP %.4f, lensqc %.4f, "
              "truth %.4f um; start vs lensqc %s; lensqc process wall %.3f s"
              % (r["sample"], r["start"], r["target_vertices"], r["chord_mm"],
                 r["vertex_spacing_mm"], r["edge_max_mm"], r["points"], r["source_prep_seconds"],
                 "+".join("%.3f" % x for x in r["icp_stage_seconds"]), r["kdtree_seconds"],
                 r["icp_fitness"], r["rms_um_without_outliers"]["icp"],
                 r["rms_um_without_outliers"]["lensqc"], r["rms_um_without_outliers"]["truth"],
                 fmt(r["start_vs_lensqc"]),
                 r["lensqc_seconds"]["process_wall"]))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
