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
among their 26), which bounds the count;
distances from outside to the volume are then those to its shell, within
the cell quantisation (a distance to the shell's centres can exceed the one
to a removed inner centre by at most ``h − voxel/2``: these cells stand for
unknown space, not for measured points). Measured cells facing the camera
are never inner cells (their neighbour towards the camera is free).

The erosion by the 3×3×3 cube is done as three 1-D erosions by three cells
(the cube is the Minkowski sum of three segments, so eroding by each in turn
is eroding by the cube: the same cells as ``scipy.ndimage.binary_erosion``
with the full structure, at six array ANDs instead of 27 shifted passes).
"""

from __future__ import annotations

import numpy as np

from .preprocess import VoxelCloud


def _erode_cube(occ: np.ndarray) -> np.ndarray:
    """Erosion of ``occ`` by the 3×3×3 cube, the outside counted as free:
    a cell stays iff all 27 cells around it (itself included) are set."""
    out = occ.copy()
    for axis in range(occ.ndim):
        a = np.moveaxis(out, axis, 0)
        e = np.zeros_like(a)
        e[1:-1] = a[:-2] & a[1:-1] & a[2:]
        out = np.moveaxis(e, 0, axis)
    return out


def _sample_cells(cloud: VoxelCloud, origin: np.ndarray, depth: float
                  ) -> tuple[list[np.ndarray], np.ndarray]:
    """The cells of the shadow samples, per axis: ``(f, valid)`` with ``f``
    three (M, S) float arrays of cell indices ``floor((c + s·u − lo) / voxel)``
    (``u`` the unit ray, ``S`` samples per ray) and ``valid`` (M, S) true for
    the samples inside the grid. Column by column: the same floating-point
    operations per sample as on the (M·S, 3) array, at a third of the memory
    traffic (no strided reductions over rows of three)."""
    g = cloud.grid
    ray = cloud.centres - np.asarray(origin, dtype=float)
    ray /= np.maximum(np.linalg.norm(ray, axis=1, keepdims=True), 1e-12)
    steps = np.arange(1, int(np.ceil(2 * depth / g.voxel)) + 1) * (0.5 * g.voxel)
    f, valid = [], None
    for a in range(3):
        fa = cloud.centres[:, a, None] + steps[None, :] * ray[:, a, None]
        fa -= g.lo[a]
        fa /= g.voxel
        np.floor(fa, out=fa)
        inside = (fa >= 0) & (fa < g.dims[a])
        valid = inside if valid is None else valid & inside
        f.append(fa)
    assert valid is not None  # (three axes)
    return f, valid


def add_shadows(cloud: VoxelCloud, origin: np.ndarray, depth: float) -> tuple[VoxelCloud, int]:
    """``(cloud with the shadow shells, number of shadow cells added)``.

    Args:
        cloud: the kept cells (after the self-filter: the arm casts no shadow).
        origin: the camera's origin in the scene frame (3,).
        depth: the shadow's length behind each cell (m); 0 returns ``cloud``.
    """
    if depth <= 0 or len(cloud.keys) == 0:
        return cloud, 0
    g = cloud.grid
    f, valid = _sample_cells(cloud, origin, depth)
    ny, nz = g.dims[1], g.dims[2]
    own = (cloud.keys // (ny * nz), (cloud.keys // nz) % ny, cloud.keys % nz)
    # The local box: the kept cells and the samples, one free cell around.
    # A ray's samples are monotone along each axis, so its first and last
    # sample bound it (clipped to the grid: samples outside are dropped).
    lo, hi = np.empty(3, dtype=np.int64), np.empty(3, dtype=np.int64)
    for a in range(3):
        ends = np.clip(np.concatenate([f[a][:, 0], f[a][:, -1]]), 0, g.dims[a] - 1)
        lo[a] = min(int(own[a].min()), int(ends.min())) - 1
        hi[a] = max(int(own[a].max()), int(ends.max())) + 1
    shape = tuple(int(v) for v in hi - lo + 1)
    # flat index in the box of each valid sample; invalid ones go to a spare cell
    flat = (f[0] - lo[0]) * shape[1]
    flat += f[1] - lo[1]
    flat *= shape[2]
    flat += f[2] - lo[2]
    size = shape[0] * shape[1] * shape[2]
    flat[~valid] = size
    marks = np.zeros(size + 1, dtype=bool)
    marks[flat.astype(np.intp).ravel()] = True
    occ = marks[:size].reshape(shape)
    mine = np.zeros_like(occ)
    mine[own[0] - lo[0], own[1] - lo[1], own[2] - lo[2]] = True
    occ |= mine
    # the shell less the kept cells, in increasing key order (C order of
    # (i, j, k) is the order of the keys (i·ny + j)·nz + k)
    cells = np.argwhere(occ & ~_erode_cube(occ) & ~mine) + lo
    new = (cells[:, 0] * ny + cells[:, 1]) * nz + cells[:, 2]
    if new.size == 0:
        return cloud, 0
    keys = np.concatenate([cloud.keys, new])
    return VoxelCloud(keys, np.vstack([cloud.centres, g.centres(new)]),
                      np.concatenate([cloud.counts, np.zeros(new.size, dtype=cloud.counts.dtype)]),
                      g, cloud.points_in), int(new.size)
