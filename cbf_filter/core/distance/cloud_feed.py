"""The cloud as the filter is given it: one path for the node and the replay.

A tick that filters with a cloud gives ``SafetyFilter.set_cloud`` the newest
accepted snapshot with its stamp on the filter's clock (the ``t`` of
``step``: seconds since the node started), so the age margin
``v · (t − stamp + horizon)`` is computed from two numbers the tick record
holds. The replay (``cbf-filter refilter``) rebuilds the same snapshot from
the recorded cloud message and the joint state it was self-filtered at
(:func:`rebuild_snapshot`: the monitor's own code, with a history holding just
that state) and feeds it through the same :class:`CloudFeed`; the decision
per tick then depends only on recorded inputs.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Callable

import numpy as np

from ..obstacles.cloud.arm import ArmBodies
from .cloud_monitor import CloudMonitor, CloudSettings, CloudSnapshot
from ..obstacles.cloud.pointcloud import Points


class CloudFeed:
    """Calls ``filt.set_cloud(snapshot on the filter clock, max_obstacle_speed)``
    when a tick uses another cloud than the tick before it that filtered
    (``set_cloud`` rebuilds the cloud's pairs: once per cloud, not per tick).
    The node and the replay apply the same ticks' clouds in the same order,
    so the filter sees the same calls."""

    def __init__(self, max_obstacle_speed: float) -> None:
        self.max_obstacle_speed = float(max_obstacle_speed)
        self._key: tuple[int, float] | None = None
        self._snap: CloudSnapshot | None = None

    def apply(self, filt, snap: CloudSnapshot, stamp: float) -> CloudSnapshot:
        """Give ``filt`` the cloud ``snap`` stamped ``stamp`` (filter clock, s).

        Returns:
            The snapshot given (``snap`` with ``stamp``)."""
        key = (id(snap), stamp)
        if key != self._key:
            self._snap, self._key = dataclasses.replace(snap, stamp=float(stamp)), key
            filt.set_cloud(self._snap, self.max_obstacle_speed)
        assert self._snap is not None  # (set with the key)
        return self._snap


def rebuild_snapshot(bodies: ArmBodies, settings: CloudSettings, stamp: float, frame_id: str,
                     parse: Callable[[], Points], q: np.ndarray) -> CloudSnapshot:
    """The snapshot a :class:`CloudMonitor` with ``settings`` made of one cloud
    (stamp ``stamp`` s, frame ``frame_id``, points from ``parse``) self-filtered
    at the joint state ``q``: the monitor's own path, with no rate limit and a
    joint history of just ``q`` at the cloud's stamp.

    Raises:
        ValueError: the monitor refuses the cloud (the one-line reason)."""
    monitor = CloudMonitor(bodies, dataclasses.replace(settings, max_update_rate=0.0,
                                                       joint_tolerance=math.inf))
    monitor.add_joint_state(stamp, np.asarray(q, dtype=float))
    reason = monitor.on_cloud(stamp, frame_id, parse)
    if reason is not None:
        raise ValueError(reason)
    assert monitor.snapshot is not None  # (an accepted cloud sets it)
    return monitor.snapshot
