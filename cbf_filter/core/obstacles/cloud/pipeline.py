"""One cloud, start to end: crops, voxels, self-filter, bound; with stage times.

This is what a preprocessing thread or process runs per received cloud
(:mod:`.preprocess` for the steps, :mod:`.selffilter` for the arm's points);
the result is what a :class:`~...distance.cloud_clearance.CloudClearance` is built over.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .preprocess import CloudConfig, VoxelCloud, VoxelGrid, check_bound, crop_and_transform, voxelize
from .selffilter import SelfFilter
from .shadow import add_shadows


@dataclass
class CloudResult:
    """The kept cells, the cells removed as the arm's, and stage times (ms)."""

    cloud: VoxelCloud
    arm_cells: int
    times_ms: dict[str, float] = field(default_factory=dict)


class CloudPipeline:
    """Preprocess clouds from one camera pose with one configuration.

    Args:
        cfg: crop, voxel and bound parameters.
        R, t: the camera pose in the scene frame (``p_s = R p + t``).
        self_filter: removes the arm's cells (None: no self-filter).
    """

    def __init__(self, cfg: CloudConfig, R: np.ndarray, t: np.ndarray,
                 self_filter: SelfFilter | None = None) -> None:
        self.cfg = cfg
        self.R = np.asarray(R, dtype=float).reshape(3, 3)
        self.t = np.asarray(t, dtype=float).reshape(3)
        self.grid = VoxelGrid.of(cfg)
        self.self_filter = self_filter

    def run(self, xyz: np.ndarray, q: np.ndarray | None = None) -> CloudResult:
        """``xyz`` (N, 3) finite sensor-frame points; ``q`` the joint state
        nearest the cloud's stamp (needed when there is a self-filter).
        Raises :class:`~.preprocess.CloudLimitError` over ``max_voxels``."""
        t0 = time.perf_counter()
        P, _ = crop_and_transform(xyz, self.R, self.t, self.cfg)
        t1 = time.perf_counter()
        cloud = voxelize(P, self.grid, self.cfg.min_points_per_voxel)
        t2 = time.perf_counter()
        arm, sf, place = 0, self.self_filter, None
        if sf is not None:
            if q is None:
                raise ValueError("cloud pipeline: a self-filter needs the joint state q")
            place = sf.bodies.placements(q)  # once: both masks are at q
            mask = sf.mask_at(cloud.centres, *place, cloud.half_diagonal)
            arm = int(mask.sum())
            cloud = cloud.subset(~mask)
        t3 = time.perf_counter()
        if self.cfg.shadow_depth > 0:
            # the unseen space behind every obstacle cell (shadow.py); a shadow
            # falling on the arm is removed like the arm's own cells
            n0 = len(cloud.keys)
            cloud, added = add_shadows(cloud, self.t, self.cfg.shadow_depth)
            if added and sf is not None and place is not None:
                mask = sf.mask_at(cloud.centres[n0:], *place, cloud.half_diagonal)
                cloud = cloud.subset(np.concatenate([np.ones(n0, dtype=bool), ~mask]))
        t4 = time.perf_counter()
        check_bound(cloud, self.cfg.max_voxels)
        ms = {"crop": (t1 - t0) * 1e3, "voxel": (t2 - t1) * 1e3, "self_filter": (t3 - t2) * 1e3,
              "shadow": (t4 - t3) * 1e3}
        ms["total"] = (t4 - t0) * 1e3
        return CloudResult(cloud, arm, ms)
