"""filter_node's cloud input: a PointCloud2 subscription whose work never runs on the tick.

The node's executor stays single-threaded (the tick, the joint states and the
commands are handled in order, as without clouds). The cloud subscription
takes the message **raw** (the serialized bytes: a copy, no deserialization)
and puts it in a one-message mailbox; a worker thread (normal scheduling,
also when the executor thread runs under SCHED_FIFO) reads the header from
the bytes, then deserializes, parses, crops, voxelizes, self-filters and
builds the clearance structure through
:class:`~cbf_filter.core.distance.cloud_monitor.CloudMonitor`. A cloud still in the
mailbox when a newer one arrives is replaced (counted as ``overwritten``):
the worker always takes the newest. The tick reads ``monitor.snapshot``
once (one reference: a consistent cloud with its stamp) and the state.

Joint states reach the monitor through a queue the worker drains before
each cloud, so only the worker touches the monitor's history.
"""
from __future__ import annotations

import math
import os
import threading
import time
from collections import deque
from typing import Callable

import numpy as np
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import PointCloud2

from cbf_filter.core.obstacles.cloud.arm import ArmBodies
from cbf_filter.core.distance.cloud_monitor import CloudMonitor, CloudSettings, CloudSnapshot
from cbf_filter.core.obstacles.cloud.staleness import cloud_state
from cbf_filter.nodes.cloud_msg import cdr_header, raw_cloud
from cbf_filter.nodes.policy import reason_kind
from cbf_filter.nodes.throttle import Throttle


def cloud_qos(best_effort: bool) -> QoSProfile:
    """Depth 1 (the newest cloud only). Reliable by default: a best-effort
    reader loses every multi-megabyte cloud one of whose UDP fragments is
    lost (measured here: a 3.4 MB cloud never arrived over loopback); best
    effort for a camera publishing sensor-data QoS (a reliable reader does
    not match it)."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                      reliability=ReliabilityPolicy.BEST_EFFORT if best_effort
                      else ReliabilityPolicy.RELIABLE)


def lower_priority() -> None:
    """Normal scheduling for the calling thread (threads inherit SCHED_FIFO
    from the executor thread that started them: the worker must never
    outrank the tick)."""
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (OSError, AttributeError):
        pass


class CloudView:
    """What the tick reads of a cloud input, in a thread or a process: the
    state and snapshot of ``self.monitor`` (:meth:`gate`) and the diagnostics
    entry (:meth:`values`). Subclasses set ``monitor``, ``topic_name``,
    ``overwritten``, ``last_reason`` and ``handle_ms``."""

    monitor: CloudMonitor
    topic_name: str
    overwritten: int = 0
    last_reason: str = ''  # the newest refusal or drop, one line
    handle_ms: float = math.nan  # the worker's time for the newest cloud handled

    def gate(self, now: float) -> tuple[str, str, CloudSnapshot | None]:
        """``(state, reason, snapshot)`` for a tick at ``now`` (s, the stamps'
        clock): the snapshot is read once, so the tick uses one cloud."""
        snap = self.monitor.snapshot
        state, why = self.monitor.state(now)
        if state == 'fresh':  # judged on the snapshot read (a newer one may have come since)
            st = cloud_state(now, None if snap is None else snap.stamp,
                             self.monitor.settings.cloud_timeout)
            if st != 'fresh':
                state = st
                why = 'no cloud received yet' if snap is None else (
                    f'newest cloud is {now - snap.stamp:.3f} s old (cloud_timeout '
                    f'{self.monitor.settings.cloud_timeout:g} s)')
        return state, why, snap

    def values(self, now: float) -> dict:
        """The diagnostics entry of the cloud."""
        state, why, snap = self.gate(now)
        c = self.monitor.counts
        out = {'cloud_state': state, 'cloud_reason': why or 'none',
               'cloud_received': c['received'] + self.overwritten,
               'cloud_accepted': c['accepted'],
               'cloud_dropped': c['dropped_rate'] + self.overwritten,
               'cloud_refused': c['refused'], 'cloud_last_problem': self.last_reason or 'none',
               'cloud_handle_ms': self.handle_ms}
        if snap is not None:
            out.update(cloud_voxels=snap.voxels, cloud_arm_voxels=snap.arm_voxels,
                       cloud_preprocess_ms=snap.times_ms.get('total', math.nan),
                       cloud_age_s=now - snap.stamp)
        return out


class CloudInput(CloudView):
    """The subscription, the mailbox, the worker thread and the monitor.

    Args:
        node: the filter node (its subscription and clock).
        topic: the cloud topic.
        settings: the monitor's settings (filter_params.cloud_settings).
        bodies: the arm's collision bodies (self-filter, clearance).
        max_bytes: a serialized message longer than this is refused unread.
        best_effort: subscribe best effort (:func:`cloud_qos`).
        monitor: the monitor to use (default: a new ``CloudMonitor(bodies, settings)``).
        on_handled: called by the worker after each cloud with its reason
            (None: accepted); a preprocessing process reports through it.
    """

    def __init__(self, node, topic: str, settings: CloudSettings, bodies: ArmBodies,
                 max_bytes: int, best_effort: bool = False, monitor: CloudMonitor | None = None,
                 on_handled: Callable[[str | None], None] | None = None) -> None:
        self.node, self.max_bytes = node, int(max_bytes)
        self.monitor = monitor if monitor is not None else CloudMonitor(bodies, settings)
        self.on_handled = on_handled
        self._cv = threading.Condition()
        self._slot: tuple[bytes, float] | None = None  # (message, arrival s ROS clock)
        self._joints: deque = deque(maxlen=256)  # (stamp s, q) for the worker
        self._stop = False
        self._newest_joint = -math.inf  # stamp of the newest joint state queued
        self.overwritten = 0
        self.last_reason = ''
        self.handle_ms = math.nan
        self.warn = Throttle(node.get_logger())  # once a second per kind of reason
        self.sub = node.create_subscription(PointCloud2, topic, self.on_raw, cloud_qos(best_effort),
                                            raw=True)
        self.topic_name = self.sub.topic_name
        self.thread = threading.Thread(target=self._run, name='cloud_input', daemon=True)
        self.thread.start()

    # ------------------------------------------------------------ executor side
    def on_raw(self, data: bytes) -> None:
        """The subscription's callback (executor thread): into the mailbox."""
        arrival = self.node.get_clock().now().nanoseconds * 1e-9
        with self._cv:
            if self._slot is not None:
                self.overwritten += 1
            self._slot = (data, arrival)
            self._cv.notify()

    def add_joint_state(self, stamp: float, q: np.ndarray) -> None:
        """A joint state accepted by the node (stamp s; arrival for unstamped)."""
        with self._cv:
            self._joints.append((stamp, np.array(q, dtype=float)))
            self._newest_joint = max(self._newest_joint, stamp)
            self._cv.notify()

    def close(self) -> None:
        """Stop the worker (it finishes the cloud in hand)."""
        with self._cv:
            self._stop = True
            self._cv.notify()
        self.thread.join(timeout=2.0)

    # -------------------------------------------------------------- worker side
    def _run(self) -> None:
        lower_priority()
        while True:
            with self._cv:
                while self._slot is None and not self._stop:
                    self._cv.wait()
                if self._stop:
                    return
                (data, arrival), self._slot = self._slot, None
                self._await_joints(data)
            while self._joints:
                self.monitor.add_joint_state(*self._joints.popleft())
            start = time.perf_counter()
            try:
                reason = self._handle(data, arrival)
            except Exception as exc:  # the worker must not die on any cloud
                reason = f'cloud handling failed: {type(exc).__name__}: {exc}'
            self.handle_ms = (time.perf_counter() - start) * 1e3
            if reason is not None:
                self.last_reason = reason
                if not reason.startswith('dropped'):  # a refusal: the arm is held until the next
                    self.warn.warn(reason_kind(reason), f'cloud refused: {reason}; commanding '
                                   'zero velocity until a valid cloud')
            if self.on_handled is not None:
                self.on_handled(reason)

    def _await_joints(self, data: bytes) -> None:
        """(Lock held.) A cloud stamped after the newest joint state waits, up
        to joint_tolerance, for the state that brackets its stamp: joint states
        come through the executor, which may be a tick behind the camera. The
        wait is the worker's, never the tick's."""
        head = cdr_header(data)
        if head is None:
            return
        stamp, end = head[0] * 1e-9, time.monotonic() + self.monitor.settings.joint_tolerance
        while self._newest_joint < stamp and not self._stop:
            left = end - time.monotonic()
            if left <= 0:
                return
            self._cv.wait(left)

    def _handle(self, data: bytes, arrival: float) -> str | None:
        """One cloud through the monitor; None when accepted, else the reason."""
        stamp, frame, parse = raw_cloud(data, self.max_bytes, arrival,
                                        self.monitor.settings.frame_id)
        # the clock it arrived on judges its stamp (0: sim time before the first /clock)
        return self.monitor.on_cloud(stamp, frame, parse, arrival or None)
