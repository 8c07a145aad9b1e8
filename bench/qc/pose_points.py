"""What bench/qc's ICP peers share: reading a point file, applying a 4 x 4 pose to points, the
rotation angle between two poses. numpy only (no Open3D), so targets.py runs without the peer."""

import numpy as np


def read_xyz(path):
    """The x y z columns of a point file (comments '#', comma or blank separated)."""
    rows = []
    with open(path) as f:
        for line in f:
            line = line.strip()
            if line and not line.startswith("#"):
                rows.append([float(v) for v in line.replace(",", " ").split()[:3]])
    return np.array(rows)


def apply(t, p):
    return p @ t[:3, :3].T + t[:3, 3]


def rotation_urad(a, b):
    r = a[:3, :3] @ b[:3, :3].T
    return float(np.arccos(np.clip((np.trace(r) - 1) / 2, -1, 1)) * 1e6)
