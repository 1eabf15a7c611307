"""The clouds of a recorded run, as the node gave them to the filter.

A tick record names the cloud its tick filtered with (``cloud_stamp``: the
header stamp as the node read it; ``cloud_t``: the stamp given to
``set_cloud``; ``cloud_q``: the joint state it was self-filtered at). The
replay finds that message in the bag (the run_info's ``cloud`` role), reads
it through the node's own reader (``cloud_msg.raw_cloud``), rebuilds the
snapshot with the monitor's code (``feed.rebuild_snapshot``) and gives it to
the filter through the node's :class:`~cbf_filter.core.distance.cloud_feed.CloudFeed`.
"""
from __future__ import annotations

import math
from typing import Any

from .common import BagError

#: s: a cloud not found before one stamped this much later is taken as lost.
LOST_AFTER = 1.0


class CloudReplay:
    """Snapshots by recorded stamp, built once each.

    Args:
        bag: the recording.
        topic: the cloud topic (the run_info's ``cloud`` role).
        parameters: the node's parameters (run_info), for the cloud settings.
        robot: the filter's robot (its bodies for the self-filter and clearance).
        stamps: the ``cloud_stamp`` values the tick records name.
    """

    def __init__(self, bag, topic: str, parameters: dict[str, Any], robot, stamps) -> None:
        from cbf_filter.core.distance.cloud_pairs import arm_bodies_for
        from cbf_filter.core.distance.cloud_feed import CloudFeed
        from cbf_filter.nodes.cloud_msg import raw_cloud
        from cbf_filter.nodes.filter_params import PARAMS, cloud_settings
        from cbf_filter.nodes.params import StartupError

        p = {s.name: s.default for s in PARAMS}
        p.update(parameters)
        try:
            self.settings = cloud_settings(p)
        except StartupError as exc:
            raise BagError(f"the run's cloud parameters: {exc}") from None
        self.max_bytes, self.raw_cloud = int(p['cloud_max_bytes']), raw_cloud
        self.bodies = arm_bodies_for(robot)
        self.feed = CloudFeed(self.settings.max_obstacle_speed)
        self.want = set(stamps)
        # Read in step with the ticks (both in log order): only the clouds
        # between two used ones are held, not the whole topic.
        self._source = iter(bag.raw_messages([topic]))
        self._pending: dict[float, bytes] = {}
        self._last: tuple[float, Any] | None = None
        self._seen = -math.inf  # the newest stamp read from the topic
        self.missing = 0
        self.failed: list[str] = []

    def _message(self, stamp: float) -> bytes | None:
        while stamp not in self._pending:
            # Clouds are logged in about stamp order: one logged well after
            # ``stamp`` means the recorder lost that one (or never had it).
            if self._seen > stamp + LOST_AFTER:
                return None
            m = next(self._source, None)
            if m is None:
                return None
            st = self.raw_cloud(m.data, self.max_bytes)[0]
            self._seen = max(self._seen, st)
            if st in self.want:
                self._pending[st] = m.data
        data = self._pending.pop(stamp)
        for st in [s for s in self._pending if s < stamp]:
            del self._pending[st]
        return data

    def apply(self, filt, record: dict) -> bool:
        """Give ``filt`` the cloud of a tick ``record`` (nothing when it names
        none). False when that cloud cannot be rebuilt (not in the bag, or
        refused now)."""
        import numpy as np

        from cbf_filter.core.distance.cloud_feed import rebuild_snapshot
        stamp = record.get('cloud_stamp', math.nan)
        if not math.isfinite(stamp):
            return True
        if self._last is not None and self._last[0] == stamp:
            snap = self._last[1]
        else:
            data = self._message(stamp)
            if data is None:
                self.missing += 1
                return False
            st, frame, parse = self.raw_cloud(data, self.max_bytes)
            try:
                snap = rebuild_snapshot(self.bodies, self.settings, st, frame, parse,
                                        np.asarray(record['cloud_q'], dtype=float))
            except ValueError as exc:
                if len(self.failed) < 5:
                    self.failed.append(str(exc))
                return False
            self._last = (stamp, snap)
        self.feed.apply(filt, snap, record['cloud_t'])
        return True
