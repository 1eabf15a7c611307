"""filter_node's ``~/run_info`` and ``~/tick_input`` publishers (layouts:
:mod:`cbf_filter.core.filter.runinfo`). A recording of them re-runs every tick exactly
(``cbf-filter refilter``)."""
from __future__ import annotations

import array
import dataclasses
import math
from typing import Any

import numpy as np
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, String

from cbf_filter.core.filter import runinfo


@dataclasses.dataclass
class TickRecord:
    """One published command as ``~/tick_input`` lays it out (field meanings:
    :data:`~cbf_filter.nodes.reference.TICK_DOCS`)."""

    state: int  # the ~/status state code
    t: float  # step's t (s)
    q_age: float  # step's q_age (s; nan when step did not run)
    horizon: float  # step's horizon (s; nan when step did not run)
    q: np.ndarray
    u_nom: np.ndarray
    u_prev: np.ndarray
    res: Any  # the FilterResult, or None when step did not run
    u: np.ndarray
    cloud: tuple | None = None  # (cloud_stamp, cloud_t, cloud_q) the tick filtered with
    q_cmd: np.ndarray | None = None  # the trajectory's first point (None: velocity route)
    v_arm: np.ndarray | None = None  # the measured velocity step was given


class RunRecord:
    """Call :meth:`tick` after each published command. The run_info is
    published when the filter's configuration is new: checked before every
    tick record (so the record names the version its tick ran with: no
    parameter callback runs between a tick's step and its record) and once a
    second (a node still waiting for its inputs says what it is)."""

    def __init__(self, node, topics: dict[str, str]) -> None:
        self.node, self.topics = node, topics
        latched = QoSProfile(depth=16, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.pub_info = node.create_publisher(String, '~/run_info', latched)
        self.pub_tick = node.create_publisher(Float64MultiArray, '~/tick_input', 10)
        self.topics.update(run_info=self.pub_info.topic_name, tick_input=self.pub_tick.topic_name)
        self.config, self.version, self.count = None, -1, 0
        self.scene_text: str | None = None
        n = node.robot.n
        self.layout = [MultiArrayDimension(label=k, size=s, stride=s)
                       for k, s in runinfo.tick_layout(n)]
        self.msg = Float64MultiArray()
        self.msg.layout.dim = self.layout
        node.create_timer(1.0, self.check)

    def check(self) -> None:
        if self.node.filter.config is not self.config:
            self._guard(self._publish_info)

    def tick(self, *args, cloud=None, q_cmd=None, v_arm=None) -> None:
        """After a published command: ``state, t, q_age, horizon, q, u_nom,
        u_prev, res, u`` (``res`` the FilterResult or None); ``cloud``: the
        ``(cloud_stamp, cloud_t, cloud_q)`` the tick filtered with (None: no
        cloud); ``q_cmd``: the first point of the command's trajectory when
        it joined the filter's plan (None: velocity route); ``v_arm``: the
        measured velocity step was given (None: none)."""
        # (built inside the guard: a wrong call is logged, not raised into the tick)
        self._guard(lambda: self._publish_tick(TickRecord(*args, cloud=cloud, q_cmd=q_cmd,
                                                          v_arm=v_arm)))

    def _guard(self, fn, *args) -> None:
        try:  # the record must never take the control path down
            fn(*args)
        except Exception as exc:
            self.node.get_logger().warning(f'run record: {type(exc).__name__}: {exc}',
                                           throttle_duration_sec=5.0)

    def _publish_info(self) -> None:
        filt = self.node.filter
        self.config, self.version = filt.config, self.version + 1
        node = self.node
        params = {k: p.value for k, p in node.get_parameters_by_prefix('').items()}
        if self.scene_text is None:  # the file the node loaded, read once
            self.scene_text = ''
            if node.scene.source:
                try:
                    with open(node.scene.source, encoding='utf-8') as fh:
                        self.scene_text = fh.read()
                except OSError:
                    pass
        stamp = runinfo.RunStamp(node.get_fully_qualified_name(), self.version, self.count,
                                 node.get_clock().now().nanoseconds)
        info = runinfo.make_run_info(stamp, parameters=params,
                                     filter_config=dataclasses.asdict(filt.config),
                                     robot=node.robot, scene=node.scene,
                                     scene_text=self.scene_text, topics=self.topics)
        self.pub_info.publish(String(data=runinfo.encode(info)))

    def _publish_tick(self, r: TickRecord) -> None:
        self.check()
        n, nan = self.node.robot.n, math.nan
        filt = self.node.filter
        scene_version = filt.scene.version if filt.scene is not None else -1
        head = [self.count, r.state, r.t, r.q_age, r.horizon, scene_version, self.version]
        vecs = [r.q, r.u_nom, r.u_prev, r.res.q_used if r.res is not None else None, r.u]
        c_stamp, c_t, c_q = r.cloud if r.cloud is not None else (nan, nan, None)
        data = array.array('d')
        data.frombytes(np.concatenate(
            [np.asarray(head, dtype=float)] + [np.full(n, nan) if v is None else
                                               np.asarray(v, dtype=float) for v in vecs]
            + [np.array([c_stamp, c_t])]
            + [np.full(n, nan) if v is None else np.asarray(v, dtype=float)
               for v in (c_q, r.q_cmd, r.v_arm)]
            + [kept.to_vector() if (kept := getattr(r.res, 'kept_from', None)) is not None
               else np.full(runinfo.barrier_size(n), nan)]).tobytes())
        self.msg.data = data
        self.pub_tick.publish(self.msg)
        self.count += 1
