"""The space a camera cannot see behind what it sees, counted as occupied.

A depth camera measures the surfaces facing it. The faces turned away (the
back of a box, the far side of a person) are not in the cloud, and a filter
that kept clear only of the measured points would let the arm slide along an
unseen face into the obstacle (measured: ``box_in_path`` with one camera in
front, the wrist touched the box's back face). As occupancy maps do with
unknown space, each kept cell ``c`` casts a **shadow**: the cells along the
camera ray beyond it, ``c + s·(c − o)/|c − o|`` for ``0 < s ≤ depth`` (``o``
the camera's origin), sampled every half voxel. ``depth`` is how thick an
obstacle is assumed to be at most (0: off).

Only the shell of the shadow volume is kept (cells with a free neighbour
among their 26: ``scipy.ndimage.binary_erosion``), which bounds the count;
distances from outside to the volume are then those to its shell, within
the cell quantisation (a distance to the shell's centres can exceed the one
to a removed inner centre by at most ``h − voxel/2``: these cells stand for
unknown space, not for measured points). Measured cells facing the camera
are never inner cells (their neighbour towards the camera is free).
"""

from __future__ import annotations

import numpy as np

from .preprocess import VoxelCloud


def add_shadows(cloud: VoxelCloud, origin: np.ndarray, depth: float) -> tuple[VoxelCloud, int]:
    """``(cloud with the shadow shells, number of shadow cells added)``.

    Args:
        cloud: the kept cells (after the self-filter: the arm casts no shadow).
        origin: the camera's origin in the scene frame (3,).
        depth: the shadow's length behind each cell (m); 0 returns ``cloud``.
    """
    if depth <= 0 or len(cloud.keys) == 0:
        return cloud, 0
    from scipy.ndimage import binary_erosion

    g = cloud.grid
    ray = cloud.centres - np.asarray(origin, dtype=float)
    ray /= np.maximum(np.linalg.norm(ray, axis=1, keepdims=True), 1e-12)
    steps = np.arange(1, int(np.ceil(2 * depth / g.voxel)) + 1) * (0.5 * g.voxel)
    P = (cloud.centres[:, None, :] + steps[None, :, None] * ray[:, None, :]).reshape(-1, 3)
    inside = np.all((P >= g.lo) & (P < g.lo + np.array(g.dims) * g.voxel), axis=1)
    ny, nz = g.dims[1], g.dims[2]
    ijk = np.floor((P[inside] - g.lo) / g.voxel).astype(np.int64)
    own = np.column_stack([cloud.keys // (ny * nz), (cloud.keys // nz) % ny, cloud.keys % nz])
    allijk = np.vstack([own, ijk])
    lo = allijk.min(axis=0) - 1
    occ = np.zeros(tuple(allijk.max(axis=0) - lo + 2), dtype=bool)
    occ[tuple((allijk - lo).T)] = True
    shell = occ & ~binary_erosion(occ, structure=np.ones((3, 3, 3), dtype=bool))
    cells = np.argwhere(shell) + lo
    keys = (cells[:, 0] * ny + cells[:, 1]) * nz + cells[:, 2]
    new = np.setdiff1d(keys, cloud.keys, assume_unique=False)
    if new.size == 0:
        return cloud, 0
    keys = np.concatenate([cloud.keys, new])
    return VoxelCloud(keys, np.vstack([cloud.centres, g.centres(new)]),
                      np.concatenate([cloud.counts, np.zeros(new.size, dtype=cloud.counts.dtype)]),
                      g, cloud.points_in), int(new.size)
