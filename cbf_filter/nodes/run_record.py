"""filter_node's ``~/run_info`` and ``~/tick_input`` publishers (layouts:
:mod:`cbf_filter.core.runinfo`). A recording of them re-runs every tick exactly
(``cbf-filter refilter``)."""
from __future__ import annotations

import array
import dataclasses
import math

import numpy as np
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, String

from cbf_filter.core import runinfo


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
        self._guard(self._publish_tick, *args, cloud, q_cmd, v_arm)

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
        info = runinfo.make_run_info(
            node=node.get_fully_qualified_name(), version=self.version, tick=self.count,
            stamp_ns=node.get_clock().now().nanoseconds, parameters=params,
            filter_config=dataclasses.asdict(filt.config), robot=node.robot,
            scene_file=node.scene.source, scene=node.scene, scene_text=self.scene_text,
            topics=self.topics)
        self.pub_info.publish(String(data=runinfo.encode(info)))

    def _publish_tick(self, state: int, t: float, q_age: float, horizon: float, q, u_nom,
                      u_prev, res, u, cloud, q_cmd, v_arm) -> None:
        self.check()
        n, nan = self.node.robot.n, math.nan
        filt = self.node.filter
        scene_version = filt.scene.version if filt.scene is not None else -1
        head = [self.count, state, t, q_age, horizon, scene_version, self.version]
        vecs = [q, u_nom, u_prev, res.q_used if res is not None else None, u]
        c_stamp, c_t, c_q = cloud if cloud is not None else (nan, nan, None)
        data = array.array('d')
        data.frombytes(np.concatenate(
            [np.asarray(head, dtype=float)] + [np.full(n, nan) if v is None else
                                               np.asarray(v, dtype=float) for v in vecs]
            + [np.array([c_stamp, c_t])]
            + [np.full(n, nan) if v is None else np.asarray(v, dtype=float)
               for v in (c_q, q_cmd, v_arm)]).tobytes())
        self.msg.data = data
        self.pub_tick.publish(self.msg)
        self.count += 1
