"""From a camera's points to the voxel centres the filter keeps.

Steps, each one numpy pass over the points (no Python loop over them):

1. **range crop** in the sensor frame: ``min_range ≤ ‖p‖ ≤ max_range``
   (depth noise grows with range; MoveIt's ``max_range``);
2. **transform** into the scene frame by the camera pose ``(R, t)``:
   ``p_s = R p + t``;
3. **workspace crop** to the box ``[lo, hi]`` (nav2's ``min_height`` /
   ``max_height``, generalised);
4. **voxel filter**: each point gets the 1-D integer key of its cell in a
   grid anchored at ``lo`` with edge ``voxel``; the occupied cells and their
   point counts come from ``np.bincount`` over the keys when the grid has at
   most :data:`DENSE_CELLS` cells and the points are many enough to pay for
   a pass over every cell (:data:`DENSE_RATIO`; no sort), else from
   ``np.unique``;
5. **noise filter**: cells with fewer than ``min_points_per_voxel`` points
   are dropped (isolated speckle, flying pixels at depth edges);
6. a **bound on the cells kept**: more than ``max_voxels`` raises
   :class:`CloudLimitError` with the count (the caller refuses the cloud
   rather than slowing its tick down).

A kept cell is represented by its centre: every point of the cell is within
half its diagonal ``h = voxel · √3 / 2`` of it, so any distance to the
centres less ``h`` is a lower bound of the distance to the points.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..vectors import finite_vector

#: Grids up to this many cells count points with ``np.bincount`` (8 MB of counts) ...
DENSE_CELLS = 1 << 23
#: ... when there are at least ``cells / DENSE_RATIO`` points: below that the
#: pass over every cell costs more than sorting the keys (measured on the
#: default 1.2 M-cell grid: 20 k points 4.5 ms with bincount, 0.6 ms with
#: np.unique; equal near 66 k; 300 k points 35 vs 38 ms).
DENSE_RATIO = 16


class CloudLimitError(ValueError):
    """A cloud over a configured bound; one line with the count and the bound."""


def _vec3(v, name: str) -> np.ndarray:
    a, ok = finite_vector(v)
    if not ok:
        raise ValueError(f"cloud config '{name}': need 3 finite numbers, got {v!r}")
    return a


@dataclass(frozen=True)
class CloudConfig:
    """Preprocessing parameters (lengths in m)."""

    min_range: float = 0.1
    max_range: float = 3.0
    workspace_min: np.ndarray = field(default_factory=lambda: np.array([-1.2, -1.2, -0.05]))
    workspace_max: np.ndarray = field(default_factory=lambda: np.array([1.2, 1.2, 1.6]))
    voxel: float = 0.02
    min_points_per_voxel: int = 2
    max_voxels: int = 30000
    shadow_depth: float = 0.0  # unseen space behind each cell counted as occupied (m; 0: off)

    def __post_init__(self) -> None:
        object.__setattr__(self, "workspace_min", _vec3(self.workspace_min, "workspace_min"))
        object.__setattr__(self, "workspace_max", _vec3(self.workspace_max, "workspace_max"))
        if not 0 <= self.min_range < self.max_range:
            raise ValueError(f"cloud config 'min_range'/'max_range': need 0 <= {self.min_range} "
                             f"< {self.max_range}")
        if np.any(self.workspace_max <= self.workspace_min):
            raise ValueError("cloud config 'workspace_max': must exceed workspace_min on "
                             "every axis")
        if not self.voxel > 0:
            raise ValueError(f"cloud config 'voxel': {self.voxel} must be > 0")
        if not (self.shadow_depth >= 0 and math.isfinite(self.shadow_depth)):
            raise ValueError(f"cloud config 'shadow_depth': {self.shadow_depth} must be >= 0")
        if self.min_points_per_voxel < 1 or self.max_voxels < 1:
            raise ValueError("cloud config 'min_points_per_voxel' and 'max_voxels' must be >= 1")

    @property
    def half_diagonal(self) -> float:
        """``h``: the largest distance from a cell centre to a point of its cell."""
        return 0.5 * math.sqrt(3.0) * self.voxel


@dataclass(frozen=True)
class VoxelGrid:
    """The grid of the voxel filter: origin ``lo``, edge ``voxel``, ``dims`` cells."""

    lo: np.ndarray
    voxel: float
    dims: tuple[int, int, int]

    @classmethod
    def of(cls, cfg: CloudConfig) -> "VoxelGrid":
        dims = np.maximum(1, np.ceil((cfg.workspace_max - cfg.workspace_min) / cfg.voxel))
        return cls(cfg.workspace_min.copy(), float(cfg.voxel), (int(dims[0]), int(dims[1]), int(dims[2])))

    @property
    def cells(self) -> int:
        return self.dims[0] * self.dims[1] * self.dims[2]

    def keys(self, P: np.ndarray) -> np.ndarray:
        """1-D key ``(i·ny + j)·nz + k`` of each point's cell (points inside the grid)."""
        key = np.zeros(len(P), dtype=np.int64)
        inv = 1.0 / self.voxel
        for a in range(3):
            i = ((P[:, a] - np.float32(self.lo[a])) * np.float32(inv)).astype(np.int64)
            # a point on hi belongs to the last cell (truncation is floor for i >= 0)
            np.clip(i, 0, self.dims[a] - 1, out=i)
            key = key * self.dims[a] + i
        return key

    def centres(self, keys: np.ndarray) -> np.ndarray:
        """Centres (M, 3) of the cells with these keys."""
        ny, nz = self.dims[1], self.dims[2]
        ijk = np.column_stack([keys // (ny * nz), (keys // nz) % ny, keys % nz])
        return self.lo + (ijk + 0.5) * self.voxel


@dataclass(frozen=True)
class VoxelCloud:
    """Kept cells: ``keys`` (M,), ``centres`` (M, 3) in the scene frame,
    ``counts`` (M,) points per cell, the ``grid``, and ``points_in`` (the
    points that survived the crops)."""

    keys: np.ndarray
    centres: np.ndarray
    counts: np.ndarray
    grid: VoxelGrid
    points_in: int

    @property
    def half_diagonal(self) -> float:
        return 0.5 * math.sqrt(3.0) * self.grid.voxel

    def subset(self, keep: np.ndarray) -> "VoxelCloud":
        """The cells where ``keep`` (bool (M,)) is true."""
        return VoxelCloud(self.keys[keep], self.centres[keep], self.counts[keep], self.grid,
                          self.points_in)


def crop_and_transform(xyz: np.ndarray, R: np.ndarray, t: np.ndarray,
                       cfg: CloudConfig) -> tuple[np.ndarray, np.ndarray]:
    """Steps 1–3: the points (K, 3) in the scene frame inside range and
    workspace, and the indices (K,) into ``xyz`` they came from.

    Column by column in float32 (a depth camera's precision): on this
    machine an (N, 3) @ (3, 3) product goes through BLAS and costs more
    than the nine column operations."""
    x, y, z = (np.ascontiguousarray(xyz[:, i], dtype=np.float32) for i in range(3))
    with np.errstate(over="ignore", invalid="ignore"):  # |p| > 1e19: inf, cropped as far
        r2 = x * x + y * y + z * z
    idx = np.flatnonzero((r2 >= np.float32(cfg.min_range ** 2))
                         & (r2 <= np.float32(cfg.max_range ** 2)))
    x, y, z = x[idx], y[idx], z[idx]
    R = np.asarray(R, dtype=np.float32)
    t = np.asarray(t, dtype=np.float32)
    lo, hi = cfg.workspace_min.astype(np.float32), cfg.workspace_max.astype(np.float32)
    cols = []
    inside = np.ones(len(idx), dtype=bool)
    for i in range(3):
        c = x * R[i, 0] + y * R[i, 1] + z * R[i, 2] + t[i]
        inside &= (c >= lo[i]) & (c <= hi[i])
        cols.append(c)
    P = np.column_stack([c[inside] for c in cols])
    return P, idx[inside]


def voxelize(P: np.ndarray, grid: VoxelGrid, min_points: int) -> VoxelCloud:
    """Steps 4–5 on scene-frame points ``P`` (K, 3) inside the grid."""
    keys = grid.keys(P)
    if grid.cells <= DENSE_CELLS and len(keys) * DENSE_RATIO >= grid.cells:
        counts = np.bincount(keys, minlength=grid.cells)
        occupied = np.flatnonzero(counts >= min_points)
        counts = counts[occupied]
    else:
        occupied, counts = np.unique(keys, return_counts=True)
        keep = counts >= min_points
        occupied, counts = occupied[keep], counts[keep]
    return VoxelCloud(occupied, grid.centres(occupied), counts, grid, len(P))


def check_bound(cloud: VoxelCloud, max_voxels: int) -> VoxelCloud:
    """Step 6: the cloud itself, or :class:`CloudLimitError` with the count."""
    if len(cloud.keys) > max_voxels:
        raise CloudLimitError(f"{len(cloud.keys)} voxels kept, over the bound max_voxels "
                              f"= {max_voxels}")
    return cloud


def preprocess(xyz: np.ndarray, R: np.ndarray, t: np.ndarray, cfg: CloudConfig) -> VoxelCloud:
    """Steps 1–6 (no self-filter: see :class:`~.selffilter.SelfFilter`, which
    runs between the voxel filter and the bound in :class:`~.pipeline.CloudPipeline`).

    Args:
        xyz: (N, 3) finite points in the sensor frame.
        R, t: the camera pose in the scene frame (``p_s = R p + t``).
        cfg: the parameters.

    Returns:
        The kept cells. Raises :class:`CloudLimitError` over ``max_voxels``.
    """
    P, _ = crop_and_transform(xyz, R, t, cfg)
    return check_bound(voxelize(P, VoxelGrid.of(cfg), cfg.min_points_per_voxel), cfg.max_voxels)


def import_preprocessing() -> None:
    """Import now what preprocessing imports on first use (scipy.spatial's KD-tree and
    hulls, scipy.ndimage: 0.3-0.5 s here), so that a node's first cloud does not pay
    for it in the thread beside the tick. Nothing else imports them at start-up: the
    robot model does not (:mod:`cbf_filter.core.robot.urdf_facts`)."""
    import scipy.ndimage  # noqa: F401
    import scipy.spatial  # noqa: F401
