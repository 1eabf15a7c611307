"""The cloud side of the filter, ROS-free: accept or refuse each cloud, keep the
newest good one ready for the tick, and say what state it is in.

A node (or a preprocessing thread/process) calls :meth:`CloudMonitor.add_joint_state`
for every joint state and :meth:`CloudMonitor.on_cloud` for every cloud; the tick
calls :meth:`CloudMonitor.snapshot`. Each accepted cloud is preprocessed with the
joint state nearest its stamp (:class:`JointHistory`), self-filtered, and a new
:class:`~.cloud_clearance.CloudClearance` is built over it; the snapshot is swapped in
as one reference assignment, so a tick running in another thread always reads one
consistent cloud with its own stamp.

States (:meth:`CloudMonitor.state`), the reason always one line:

* ``waiting``: no cloud accepted yet;
* ``invalid``: the newest cloud was refused (frame, layout, implausible
  values, no finite point, over the voxel bound, no joint state near its
  stamp) — the filter must not keep using an older one as if nothing happened;
* ``stale``: the newest accepted cloud is older than ``cloud_timeout``, or
  the newest cloud was refused for its stamp (ahead of the clock, older
  than ``cloud_timeout``, out of order);
* ``fresh``: usable, with the margin ``max_obstacle_speed · (age + horizon)``.

Clouds arriving faster than ``max_update_rate`` (by stamp) are dropped
before any work (MoveIt's ``max_update_rate``): a 1 kHz burst costs a
comparison each. A cloud refused for its stamp changes nothing the next
cloud is judged against (:meth:`CloudMonitor.on_cloud`).
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..obstacles.cloud.preprocess import import_preprocessing
from ..obstacles.cloud.arm import ArmBodies
from .cloud_clearance import REPRESENTATIONS, CloudClearance, KDTreeClearance
from ..stamps import offset_reason
from .cloud_pairs import CloudPairs
from ..obstacles.cloud.pipeline import CloudPipeline
from ..obstacles.cloud.pointcloud import CloudFormatError, Points
from ..obstacles.cloud.preprocess import CloudConfig, CloudLimitError, VoxelCloud
from ..obstacles.cloud.selffilter import SelfFilter
from ..obstacles.cloud.staleness import age_margin, cloud_state


#: m/s: what a cloud point is assumed to move at unless the user says otherwise:
#: ISO/TS 15066's walking speed of a person (a camera cannot tell what moves).
PERSON_SPEED = 1.6


@dataclass(frozen=True)
class CloudSettings:
    """What the monitor needs besides the arm (lengths m, times s, speeds m/s).

    ``R``, ``t``: the cloud frame's pose in the scene frame; ``frame_id``: the
    frame clouds must be stamped in; ``joint_tolerance``: the largest gap
    between a cloud's stamp and the joint state used for its self-filter;
    ``max_obstacle_speed``: what the cloud shows may move this fast
    (:data:`PERSON_SPEED` unless set); ``clock_tolerance``: how far a cloud's
    stamp may be ahead of the clock it arrives on (behind: ``cloud_timeout``)."""

    R: np.ndarray = field(default_factory=lambda: np.eye(3))
    t: np.ndarray = field(default_factory=lambda: np.zeros(3))
    frame_id: str = "camera_optical_frame"
    config: CloudConfig = field(default_factory=CloudConfig)
    padding: float = 0.05
    scale: float = 1.0
    cloud_timeout: float = 0.5
    max_obstacle_speed: float = PERSON_SPEED
    max_update_rate: float = 30.0
    joint_tolerance: float = 0.05
    representation: str = "kdtree"
    empty_is_invalid: bool = True
    clock_tolerance: float = 0.05

    def __post_init__(self) -> None:
        if self.representation not in REPRESENTATIONS:
            raise ValueError(f"cloud settings 'representation': '{self.representation}', "
                             f"must be one of {', '.join(REPRESENTATIONS)}")
        for name in ("cloud_timeout", "max_obstacle_speed", "max_update_rate",
                     "joint_tolerance", "clock_tolerance"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"cloud settings '{name}': {getattr(self, name)} must be >= 0")


class JointHistory:
    """The last ``size`` joint states by stamp; :meth:`nearest` to a time."""

    def __init__(self, size: int = 256) -> None:
        self._stamps: deque[float] = deque(maxlen=size)
        self._q: deque[np.ndarray] = deque(maxlen=size)

    def add(self, stamp: float, q: np.ndarray) -> None:
        """Append (a stamp older than the newest is ignored: out of order)."""
        if self._stamps and stamp < self._stamps[-1]:
            return
        self._stamps.append(float(stamp))
        self._q.append(np.asarray(q, dtype=float).copy())

    def nearest(self, stamp: float) -> tuple[np.ndarray, float] | None:
        """``(q, |gap|)`` of the state nearest ``stamp``, or None when empty."""
        if not self._stamps:
            return None
        s = list(self._stamps)
        i = bisect.bisect_left(s, stamp)
        best = min((j for j in (i - 1, i) if 0 <= j < len(s)), key=lambda j: abs(s[j] - stamp))
        return self._q[best], abs(s[best] - stamp)


def pairs_for(clearance: CloudClearance) -> CloudPairs | None:
    """The filter's cloud pairs over ``clearance``, for the robot its bodies
    were built on (None for a representation the filter does not take: its
    ``set_cloud`` then says why). Building them costs ~0.2 ms, which the
    tick that takes a new cloud no longer pays."""
    if not isinstance(clearance, KDTreeClearance):
        return None
    return CloudPairs(clearance.bodies.robot, clearance)


@dataclass(frozen=True)
class CloudSnapshot:
    """One accepted cloud ready for the tick: its clearance structure, stamp,
    the joint state it was self-filtered at, and its size.

    ``hidden_within`` (m): the self-filter removed every cell within this of
    the arm at ``q``, obstacle points included. A filter that keeps the arm
    at least this far from the cloud's points never lets an obstacle get
    that close, so the next cloud's self-filter has nothing of it to remove
    (:meth:`SafetyFilter.set_cloud` adds it to the margin).

    ``pairs``: the filter's per-body cloud pairs over ``clearance``
    (:class:`~.cloud_pairs.CloudPairs`), built with the snapshot, off the tick
    (:meth:`CloudMonitor.snapshot_of`); None: ``set_cloud`` builds them."""

    clearance: CloudClearance
    stamp: float
    q: np.ndarray
    voxels: int
    arm_voxels: int
    times_ms: dict
    hidden_within: float = 0.0
    pairs: CloudPairs | None = None

    def margin(self, now: float, max_obstacle_speed: float, horizon: float = 0.0) -> float:
        """``v · (age + horizon)``: the clearance to keep against this cloud."""
        return age_margin(now - self.stamp, max_obstacle_speed, horizon)


@dataclass(frozen=True)
class CompactCloud:
    """What an accepted cloud leaves after preprocessing, before its clearance
    structure: the kept cells, the stamp, the joint state of the self-filter,
    the arm's cell count, stage times (ms) and the self-filter's reach (m).
    Small and picklable (a preprocessing process sends this, not the points)."""

    cloud: VoxelCloud
    stamp: float
    q: np.ndarray
    arm_voxels: int
    times_ms: dict
    hidden_within: float


class CloudMonitor:
    """Accepts clouds, keeps the newest good one, reports the state (module docstring)."""

    def __init__(self, bodies: ArmBodies, settings: CloudSettings) -> None:
        import_preprocessing()
        self.bodies = bodies
        self.settings = settings
        self.self_filter = SelfFilter(bodies, settings.padding, settings.scale)
        self.pipeline = CloudPipeline(settings.config, settings.R, settings.t, self.self_filter)
        self.joints = JointHistory()
        self.snapshot: CloudSnapshot | None = None
        # (stamp, reason, state) of the newest cloud when it was refused
        self._refused: tuple[float, str, str] | None = None
        self._last_stamp: float | None = None
        self.counts = {"received": 0, "accepted": 0, "dropped_rate": 0, "refused": 0}

    def add_joint_state(self, stamp: float, q: np.ndarray) -> None:
        self.joints.add(stamp, q)

    def on_cloud(self, stamp: float, frame_id: str, parse: Callable[[], Points],
                 now: float | None = None) -> str | None:
        """Handle one cloud: ``parse`` gives its points (called only if the cloud
        is not dropped for the rate). Returns None when accepted, else the reason
        (one line; a refused cloud also sets the ``invalid`` state, or ``stale``
        for its stamp, until the next accepted cloud).

        ``now``: the clock the cloud arrived on (s, the stamps' clock; None:
        no clock, as in a replay of recorded clouds). A stamp more than
        ``clock_tolerance`` ahead of it, or more than ``cloud_timeout`` behind,
        is refused before anything else and leaves the rate limit as it was,
        so the next cloud is judged on its own. The rate limit counts from
        the last cloud whose stamp passed (accepted or refused for its
        content); a stamp before that one is refused as out of order."""
        self.counts["received"] += 1
        s = self.settings
        if now is not None:
            why = offset_reason("cloud", now - stamp, s.cloud_timeout or math.inf,
                                "cloud_timeout", s.clock_tolerance)
            if why is not None:
                return self._judged(stamp, why, "stale")
        rate, last = s.max_update_rate, self._last_stamp
        if last is not None and stamp < last:
            return self._judged(stamp, f"cloud stamped {last - stamp:.3f} s before the last "
                                f"cloud handled: out of order", "stale")
        if rate > 0 and last is not None and stamp - last < 1.0 / rate:
            self.counts["dropped_rate"] += 1
            return f"dropped: {stamp - last:.4f} s after the last cloud " \
                   f"(max_update_rate {rate:g} Hz)"
        self._last_stamp = stamp
        return self._judged(stamp, self._process(stamp, frame_id, parse), "invalid")

    def _judged(self, stamp: float, reason: str | None, state: str) -> str | None:
        """Count the cloud accepted (``reason`` None) or refused, the state it sets."""
        if reason is None:
            self.counts["accepted"] += 1
            self._refused = None
        else:
            self.counts["refused"] += 1
            self._refused = (stamp, reason, state)
        return reason

    def _process(self, stamp: float, frame_id: str, parse: Callable[[], Points]) -> str | None:
        s = self.settings
        if frame_id != s.frame_id:
            return f"cloud in frame '{frame_id}', expected '{s.frame_id}'"
        try:
            pts = parse()
        except CloudFormatError as exc:
            return str(exc)
        if len(pts.xyz) == 0 and s.empty_is_invalid:
            return f"cloud has no finite point ({pts.received} points, all NaN/Inf)"
        near = self.joints.nearest(stamp)
        if near is None or near[1] > s.joint_tolerance:
            gap = "no joint state" if near is None else f"nearest joint state {near[1]:.3f} s away"
            return f"cloud at {stamp:.3f} s: {gap} (joint_tolerance {s.joint_tolerance:g} s)"
        q = near[0]
        try:
            res = self.pipeline.run(pts.xyz, q)
        except CloudLimitError as exc:
            return str(exc)
        self.snapshot = self.make_snapshot(
            CompactCloud(res.cloud, stamp, q, res.arm_cells, res.times_ms, self.self_filter.reach))
        return None

    def make_snapshot(self, compact: CompactCloud) -> CloudSnapshot | None:
        """The snapshot of an accepted cloud, its clearance structure built
        here. A preprocessing process overrides this to send ``compact`` to
        the filter (which calls :meth:`snapshot_of` with it) and return None."""
        return self.snapshot_of(compact)

    def snapshot_of(self, compact: CompactCloud) -> CloudSnapshot:
        """A :class:`CloudSnapshot` over ``compact`` (this monitor's bodies and
        representation; the same arrays give the same snapshot in any process)."""
        clearance = REPRESENTATIONS[self.settings.representation](self.bodies)
        clearance.set_cloud(compact.cloud)
        c = compact
        return CloudSnapshot(clearance, c.stamp, c.q, len(c.cloud.keys), c.arm_voxels, c.times_ms,
                             c.hidden_within, pairs_for(clearance))

    def adopt(self, snapshot: CloudSnapshot | None, refused: tuple[float, str, str] | None,
              counts: dict) -> None:
        """Take the state of a monitor that runs elsewhere (a preprocessing
        process): its newest snapshot (None: keep ours), its newest refusal
        and its counts; :meth:`state` then answers for it."""
        if snapshot is not None:
            self.snapshot = snapshot
        self._refused = refused
        self.counts = dict(counts)

    @property
    def refused(self) -> tuple[float, str, str] | None:
        """``(stamp, reason, state)`` of the newest cloud when it was refused, else None."""
        return self._refused

    def state(self, now: float) -> tuple[str, str]:
        """``(state, reason)`` at time ``now`` (same clock as the stamps)."""
        if self._refused is not None:
            return self._refused[2], self._refused[1]
        snap = self.snapshot
        st = cloud_state(now, None if snap is None else snap.stamp, self.settings.cloud_timeout)
        if st == "waiting":
            return st, "no cloud received yet"
        if st == "stale" and snap is not None:
            return st, (f"newest cloud is {now - snap.stamp:.3f} s old (cloud_timeout "
                        f"{self.settings.cloud_timeout:g} s)")
        return st, ""
