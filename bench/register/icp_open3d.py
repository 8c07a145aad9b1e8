#!/usr/bin/python3
"""Point-to-plane ICP baseline (Open3D) on the pairs of bench/register/register_bench.cc.

Same pairs, same start (Stanford's alignment perturbed by 5 deg about an oblique axis through the
moving scan's centroid and 5 mm along an oblique direction), same error measures (rotation angle of
estimate * truth^-1, displacement of the moving scan's centroid). Open3D is not a lensqc dependency:
  apt-get install python3-open3d
  /usr/bin/python3 bench/register/icp_open3d.py [DATA_DIR] [--angle-deg A] [--shift-mm S]
        [--max-distance-mm D,D,..]   (one ICP stage per distance, coarse first; default 5,1.5)
(Debian's python3-open3d lives in /usr/bin/python3, not in a pyenv interpreter.)
DATA_DIR defaults to ../shared/data. The scans' vertices are read from the range-grid PLY files
directly (Open3D's reader ignores the range_grid element: a point cloud is all ICP needs).
"""
import argparse
import math
import time

import numpy as np
import open3d as o3d

PAIRS = [
    ("stanford_bunny_scans", "bun.conf", "bun000.ply", "bun045.ply", "bun045->bun000"),
    ("stanford_bunny_scans", "bun.conf", "bun000.ply", "bun315.ply", "bun315->bun000"),
    ("stanford_bunny_scans", "bun.conf", "bun045.ply", "bun090.ply", "bun090->bun045"),
    ("stanford_bunny_scans", "bun.conf", "bun315.ply", "chin.ply", "chin->bun315"),
    ("stanford_bunny_scans", "bun.conf", "bun180.ply", "top2.ply", "top2->bun180"),
    ("stanford_bunny_scans", "bun.conf", "bun045.ply", "top3.ply", "top3->bun045"),
    ("stanford_dragon_stand_scans", "dragonStandRight.conf", "dragonStandRight_0.ply", "dragonStandRight_24.ply", "dragon24->0"),
    ("stanford_dragon_stand_scans", "dragonStandRight.conf", "dragonStandRight_0.ply", "dragonStandRight_336.ply", "dragon336->0"),
    ("stanford_dragon_stand_scans", "dragonStandRight.conf", "dragonStandRight_24.ply", "dragonStandRight_48.ply", "dragon48->24"),
]


def quat_matrix(qi, qj, qk, qr):
    n = math.sqrt(qi * qi + qj * qj + qk * qk + qr * qr)
    x, y, z, w = qi / n, qj / n, qk / n, qr / n
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def read_conf(path):
    poses = {}
    for line in open(path):
        w = line.split()
        if len(w) == 9 and w[0] == "bmesh":
            t = np.array([float(v) for v in w[2:5]])
            qi, qj, qk, qr = (float(v) for v in w[5:9])
            m = np.eye(4)
            m[:3, :3] = quat_matrix(qi, qj, qk, qr).T  # Stanford: p_common = R(q)^T p + t
            m[:3, 3] = t
            poses[w[1]] = m
    return poses


def read_vertices(path):
    with open(path) as f:
        n = None
        for line in f:
            if line.startswith("element vertex"):
                n = int(line.split()[2])
            if line.strip() == "end_header":
                break
        rows = [f.readline().split()[:3] for _ in range(n)]
    return np.array(rows, dtype=float)


def axis_angle(axis, angle):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k


def perturb(truth, centroid, angle_deg, shift):
    c = truth[:3, :3] @ centroid + truth[:3, 3]
    r = axis_angle([0.3, -0.8, 0.5], math.radians(angle_deg))
    d = np.array([0.6, 0.7, -0.4])
    m = np.eye(4)
    m[:3, :3] = r
    m[:3, 3] = c - r @ c + shift * d / np.linalg.norm(d)
    return m @ truth


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("data", nargs="?", default="../shared/data")
    ap.add_argument("--angle-deg", type=float, default=5.0)
    ap.add_argument("--shift-mm", type=float, default=5.0)
    ap.add_argument("--max-distance-mm", default="5,1.5")
    a = ap.parse_args()
    print(f"{'pair':22s} {'rot_deg':>8s} {'disp_mm':>8s} {'seconds':>8s} {'fitness':>8s}")
    rots, disps = [], []
    for folder, conf, fixed, moving, label in PAIRS:
        d = f"{a.data}/{folder}"
        poses = read_conf(f"{d}/{conf}")
        pf, pm = read_vertices(f"{d}/{fixed}"), read_vertices(f"{d}/{moving}")
        truth = np.linalg.inv(poses[fixed]) @ poses[moving]
        centroid = pm.mean(axis=0)
        start = perturb(truth, centroid, a.angle_deg, a.shift_mm * 1e-3)
        target = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pf))
        source = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pm))
        t0 = time.perf_counter()
        target.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=0.003, max_nn=30))
        est = start
        for dist in (float(v) for v in a.max_distance_mm.split(",")):
            res = o3d.pipelines.registration.registration_icp(
                source, target, dist * 1e-3, est,
                o3d.pipelines.registration.TransformationEstimationPointToPlane(),
                o3d.pipelines.registration.ICPConvergenceCriteria(max_iteration=100))
            est = res.transformation
        sec = time.perf_counter() - t0
        est = res.transformation
        dr = est[:3, :3] @ truth[:3, :3].T
        rot = math.degrees(math.acos(max(-1.0, min(1.0, (np.trace(dr) - 1) / 2))))
        disp = np.linalg.norm((est[:3, :3] @ centroid + est[:3, 3]) - (truth[:3, :3] @ centroid + truth[:3, 3]))
        rots.append(rot)
        disps.append(disp * 1e3)
        print(f"{label:22s} {rot:8.3f} {disp * 1e3:8.3f} {sec:8.3f} {res.fitness:8.3f}")
    print(f"median rotation {np.median(rots):.3f} deg, median displacement {np.median(disps):.3f} mm")


if __name__ == "__main__":
    main()
