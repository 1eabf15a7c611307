"""The robot of a node: from its parameters or from the ROS graph.

:func:`robot_config.load_robot` gives the robot when the parameters name
one (``robot_description``, else ``urdf_path``). When they do not, the node
takes it where ROS publishes it: robot_state_publisher (Jazzy) latches the
URDF on ``robot_description`` and MoveIt the SRDF on
``robot_description_semantic``, both std_msgs/String, reliable, transient
local, depth 1, so a node that starts later still gets the last message.
:class:`RobotFromTopics` subscribes both that way and calls ``on_robot``
once with the robot:

- the SRDF is waited for ``semantic_timeout`` s after the URDF arrived; if
  none came by then the robot is built without one (links joined by a joint
  and pairs touching at the default pose are not checked) and that is logged;
  an SRDF given by parameter (``robot_description_semantic``, ``srdf_path``)
  wins and is not waited for;
- a description that cannot be used (URDF or SRDF) is logged at ERROR (one
  line) and the node keeps waiting for a newer one (robot_state_publisher
  republishes when its parameter changes);
- a different description arriving after the robot was built is ignored with
  a WARN: a running node never changes its robot (restart it).

While waiting, ``on_wait(reason, error)`` is called every ``period`` s (the
filter publishes a ``waiting`` diagnostic from it).
"""
from __future__ import annotations

import time
from typing import Callable

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from cbf_filter.nodes.params import StartupError
from cbf_filter.nodes.robot_config import load_robot

#: The QoS robot_state_publisher and MoveIt publish the descriptions with.
DESCRIPTION_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                             reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)


class RobotFromTopics:
    def __init__(self, node, p: dict, on_robot: Callable, on_wait: Callable | None = None,
                 period: float = 0.5) -> None:
        self.node, self.p, self.on_robot, self.on_wait = node, p, on_robot, on_wait
        self.urdf = self.srdf = None
        self.t_urdf, self.error, self.used = 0.0, '', None
        self.want_srdf = not (p['robot_description_semantic'].strip() or p['srdf_path'].strip())
        sub = node.create_subscription(String, 'robot_description', self._on_urdf,
                                       DESCRIPTION_QOS)
        self.urdf_topic, self.srdf_topic = sub.topic_name, None
        if self.want_srdf:
            self.srdf_topic = node.create_subscription(
                String, 'robot_description_semantic', self._on_srdf, DESCRIPTION_QOS).topic_name
        self.timer = node.create_timer(period, self.poll)
        node.get_logger().info(f'no robot_description or urdf_path parameter: waiting for the '
                               f'robot on {self.urdf_topic}' + (f' and {self.srdf_topic}'
                                                                if self.srdf_topic else ''))

    def _late(self, what: str, topic: str) -> None:
        self.node.get_logger().warning(f'a new {what} arrived on {topic}: ignored (the node '
                                       'keeps the robot it started with; restart it to use '
                                       'the new one)')

    def _on_urdf(self, msg: String) -> None:
        if self.used is not None:
            if msg.data != self.used[0]:
                self._late('URDF', self.urdf_topic)
            return
        self.urdf, self.t_urdf, self.error = msg.data, time.monotonic(), ''

    def _on_srdf(self, msg: String) -> None:
        if self.used is not None:
            if msg.data != self.used[1]:
                self._late('SRDF', self.srdf_topic)
            return
        self.srdf, self.error = msg.data, ''

    def poll(self) -> None:
        if self.used is not None:
            return
        reason, timeout = self.error, self.p['semantic_timeout']
        if self.urdf is None:
            reason = (f'waiting for the URDF on {self.urdf_topic} (std_msgs/String, transient '
                      'local, as robot_state_publisher publishes it)')
        elif not reason and self.want_srdf and self.srdf is None \
                and time.monotonic() - self.t_urdf < timeout:
            reason = f'URDF received; waiting up to {timeout:g} s for the SRDF on {self.srdf_topic}'
        elif not reason:
            try:
                robot = load_robot(self.p, self.urdf, self.srdf or '',
                                   (self.urdf_topic, self.srdf_topic or ''))
            except StartupError as exc:
                what = self.urdf_topic + (f' and {self.srdf_topic}' if self.srdf else '')
                self.error = reason = (f'the robot from {what} cannot be used: {exc}; waiting '
                                       'for a new description')
                self.node.get_logger().error(reason)
            else:
                if self.want_srdf and self.srdf is None:
                    self.node.get_logger().warning(
                        f'no SRDF on {self.srdf_topic} within semantic_timeout {timeout:g} s: '
                        'going on without one')
                self.used = (self.urdf, self.srdf)
                self.timer.cancel()
                self.on_robot(robot)
                return
        if self.on_wait is not None:
            self.on_wait(reason, bool(self.error))


def start_robot(node, p: dict, on_robot: Callable, on_wait: Callable | None = None,
                period: float = 0.5):
    """Call ``on_robot(robot)`` now if the parameters name the robot, else once
    the topics have given it (returns the :class:`RobotFromTopics`). The
    robot is logged first (:func:`log_robot`)."""
    def start(robot) -> None:
        log_robot(node.get_logger(), robot)
        on_robot(robot)

    robot = load_robot(p)
    if robot is not None:
        return start(robot)
    return RobotFromTopics(node, p, start, on_wait, period)


def log_robot(logger, robot) -> None:
    """What the node runs, then Robot.notes one line each (pairs excluded
    from self-collision checking at WARN)."""
    logger.info(f"robot '{robot.name}' from {robot.source}: {robot.n} joints "
                f"({', '.join(robot.joint_names)}), {len(robot.self_pairs)} self-collision "
                f"pairs checked, SRDF {robot.srdf_source or 'none'}, collision geometry "
                f'{robot.collision_geometry}')
    for note in robot.notes:
        # (rclpy wants one severity per call site: two calls, not a chosen method)
        if 'not checked for self-collision' in note:
            logger.warning(note)
        else:
            logger.info(note)


def report_contacts(logger, robot, q, fallback: str) -> None:
    """At the first joint state: self pairs already in contact, one WARN each."""
    try:
        hits = robot.contact_pairs(q)
    except Exception as exc:  # a report, never a reason to stop
        return logger.warning(f'self-contact check at the first joint state failed: {exc}')
    does = ('falls back to zero velocity every tick: the arm will not move' if fallback == 'zero'
            else 'falls back to a recovery step that drives the links apart')
    for a, b, d in hits:
        logger.warning(
            f"links '{robot.bodies[a].link}' and '{robot.bodies[b].link}' are in contact at the "
            f'first joint state ({d * 1e3:.1f} mm): the filter counts it as a collision and '
            f"{does} (fallback '{fallback}'); if these links always touch, disable the pair in "
            'an SRDF (cbf-filter srdf)')
