"""Shadows (core/obstacles/cloud/shadow.py): the separable erosion is the 3×3×3 cube's,
and the cells added are exactly the shell of the unseen space behind the kept
cells (every sampled shadow cell is added or has no free neighbour)."""
from __future__ import annotations

import numpy as np
from scipy.ndimage import binary_erosion

from cbf_filter.core.obstacles.cloud.preprocess import CloudConfig, VoxelGrid, voxelize
from cbf_filter.core.obstacles.cloud.shadow import _erode_cube, add_shadows


def test_separable_erosion_is_the_cube_erosion():
    rng = np.random.default_rng(3)
    cube = np.ones((3, 3, 3), dtype=bool)
    for shape, p in [((9, 11, 7), 0.9), ((5, 5, 5), 0.97), ((14, 6, 10), 0.8)]:
        occ = rng.random(shape) < p
        assert np.array_equal(_erode_cube(occ), binary_erosion(occ, structure=cube))


def _sampled_shadow(cloud, origin, depth):
    """The shadow's cells by its definition, one ray sample at a time."""
    g = cloud.grid
    out = set()
    n = int(np.ceil(2 * depth / g.voxel))
    for c in cloud.centres:
        u = (c - origin) / np.linalg.norm(c - origin)
        for k in range(1, n + 1):
            ijk = np.floor((c + k * 0.5 * g.voxel * u - g.lo) / g.voxel).astype(int)
            if np.all(ijk >= 0) and np.all(ijk < g.dims):
                out.add(tuple(ijk))
    return out


def test_shadow_cells_are_the_shell_of_the_space_behind():
    cfg = CloudConfig(voxel=0.05, workspace_min=(-0.5, -0.5, 0.0), workspace_max=(0.5, 0.5, 0.8),
                      min_points_per_voxel=1)
    rng = np.random.default_rng(4)
    # a patch of a plane facing the camera plus scattered cells
    P = np.column_stack([rng.uniform(-0.2, 0.2, 400), np.full(400, 0.0), rng.uniform(0.2, 0.5, 400)])
    P = np.vstack([P, rng.uniform((-0.4, -0.4, 0.05), (0.4, 0.4, 0.7), (30, 3))])
    cloud = voxelize(P, VoxelGrid.of(cfg), 1)
    origin = np.array([0.05, -1.5, 0.4])
    out, added = add_shadows(cloud, origin, 0.3)
    g = cloud.grid
    ny, nz = g.dims[1], g.dims[2]
    ijk = lambda keys: {(int(k // (ny * nz)), int(k // nz % ny), int(k % nz)) for k in keys}  # noqa: E731
    kept, result = ijk(cloud.keys), ijk(out.keys)
    vol = kept | _sampled_shadow(cloud, origin, 0.3)
    assert added == len(result - kept) > 0 and kept <= result
    offsets = [(a, b, c) for a in (-1, 0, 1) for b in (-1, 0, 1) for c in (-1, 0, 1)]
    for cell in vol - kept:
        inner = all(tuple(np.add(cell, o)) in vol for o in offsets)
        # the unseen space is covered: a cell behind is added unless all its
        # neighbours are occupied (then any path from outside meets the shell)
        assert (cell in result) != inner, cell
    assert result <= vol  # nothing but the volume
    assert np.allclose(out.centres[len(cloud.keys):], g.centres(out.keys[len(cloud.keys):]))
