"""Measuring the self-filter on a rendered frame, whose every pixel knows
what it hit (:class:`~.camera.Frame`).

A point counts as *removed* when it is not represented in the output: its
cell was dropped by the noise filter, removed as the arm's, or it was
cropped. Two figures come out (the goals of the issue):

* ``arm_removed``: the fraction of the arm's own points removed (≥ 99 %);
* ``obstacle_far_removed``: obstacle points farther than ``padding`` from
  every scaled arm body that were removed by the self-filter (must be 0),
  with ``obstacle_removed_max_distance`` the largest distance of a removed
  obstacle point (exact, also for hull bodies: :func:`exact_distances`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .camera import Frame
from .pipeline import CloudPipeline
from .pointcloud import parse_xyz, pack_xyz, XYZ_FIELDS
from .preprocess import crop_and_transform
from .shapes import exact_distances


@dataclass(frozen=True)
class SelfFilterStats:
    arm_points: int
    arm_removed: float
    obstacle_points: int
    obstacle_removed: int
    obstacle_far_removed: int
    obstacle_removed_max_distance: float


def measure_self_filter(frame: Frame, arm_targets: int, pipeline: CloudPipeline,
                        q: np.ndarray) -> SelfFilterStats:
    """Run ``pipeline`` on ``frame`` (through a packed PointCloud2 buffer, as
    a node receives it) and score the self-filter against the labels; the
    targets ``0 .. arm_targets − 1`` are the arm's bodies."""
    h, w = frame.label.shape
    data, ps, rs = pack_xyz(frame.xyz)
    pts = parse_xyz(XYZ_FIELDS, ps, rs, w, h, False, data)
    label = frame.label.reshape(-1)[pts.index]
    res = pipeline.run(pts.xyz, q)
    P, idx = crop_and_transform(pts.xyz, pipeline.R, pipeline.t, pipeline.cfg)
    keys = pipeline.grid.keys(P)
    kept = np.zeros(len(pts.xyz), dtype=bool)
    kept[idx] = np.isin(keys, res.cloud.keys)
    is_arm = (label >= 0) & (label < arm_targets)
    is_obs = label >= arm_targets
    sf = pipeline.self_filter
    # obstacle points whose cell the self-filter removed (not the noise filter)
    by_self = np.zeros(len(pts.xyz), dtype=bool)
    if sf is not None:
        cells = pipeline.grid.centres(keys)
        by_self[idx] = sf.arm_mask(cells, q, 0.5 * np.sqrt(3) * pipeline.grid.voxel) & ~kept[idx]
    obs_self = np.flatnonzero(is_obs & by_self)
    dist = np.full(len(obs_self), -np.inf)
    if sf is not None and len(obs_self):
        R, t = sf.bodies.placements(q)
        Ps = crop_and_transform(pts.xyz[obs_self], pipeline.R, pipeline.t,
                                pipeline.cfg)[0].astype(float)
        dist = np.min([exact_distances(s, (Ps - t[b]) @ R[b]) for b, s in enumerate(sf.shapes)],
                      axis=0)
    n_arm = int(is_arm.sum())
    return SelfFilterStats(
        arm_points=n_arm,
        arm_removed=float(np.mean(~kept[is_arm])) if n_arm else float("nan"),
        obstacle_points=int(is_obs.sum()),
        obstacle_removed=int(len(obs_self)),
        obstacle_far_removed=int(np.sum(dist > (sf.padding if sf else 0.0) + 1e-9)),
        obstacle_removed_max_distance=float(dist.max()) if len(dist) else float("nan"))
