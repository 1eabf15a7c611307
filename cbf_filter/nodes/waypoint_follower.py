"""waypoint_follower: the paper's nominal controller (IV-B).

P-control in joint space toward the next waypoint of a scene,
``u = kp (w_k − q)``, scaled down uniformly (the direction is kept) so that no
joint exceeds ``velocity_scale`` × its URDF velocity limit. The follower
moves to the next waypoint when ``‖q − w_k‖ ≤ switch_tolerance`` or when the
distance to ``w_k`` has not shrunk by ``stall_progress`` for ``stall_time``
(the filter is holding the arm back: try the next one). The final waypoint is
never skipped; reaching it within the scene's ``goal_tolerance`` is logged
and reported on ``~/arrived``.
"""
from __future__ import annotations

import math
import time

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64MultiArray

from cbf_filter.nodes.convert import InputError, float_array, joint_positions
from cbf_filter.nodes.params import (Param, StartupError, Throttle, declare, load_robot,
                                     load_scene_param, run)

PARAMS = (
    Param('joints', [], 'Joint order of the command; empty = the URDF\'s movable joints',
          array=str),
    Param('robot_description', '', 'URDF XML (for the velocity limits); empty = urdf_path'),
    Param('urdf_path', '', 'URDF file; empty = the package\'s urdf/gen3.urdf'),
    Param('scene_file', 'window', 'Scene name (config/scenes/<name>.yaml) or YAML path with '
          'the waypoints'),
    Param('rate_hz', 100.0, 'Command rate', 'Hz', 1.0, 1000.0),
    Param('kp', 1.0, 'Proportional gain', '1/s', 0.0, 100.0, open_lo=True),
    Param('velocity_scale', 0.5, 'Fraction of the URDF velocity limits the command may use',
          '1', 0.0, 1.0, open_lo=True),
    Param('switch_tolerance', 0.01, 'Switch to the next waypoint within this distance',
          'rad', 0.0, 10.0, open_lo=True),
    Param('stall_time', 3.0, 'Switch when progress stalls this long (not the final '
          'waypoint)', 's', 0.0, 3600.0, open_lo=True),
    Param('stall_progress', 0.01, 'Progress that counts as not stalled', 'rad', 0.0, 10.0),
)


class WaypointFollower(Node):
    def __init__(self) -> None:
        super().__init__('waypoint_follower')
        p = declare(self, PARAMS)
        self.p = p
        self.robot = load_robot(p['robot_description'], p['urdf_path'], p['joints'])
        scene = load_scene_param(p['scene_file'])
        if not scene.waypoints:
            raise StartupError(f"parameter 'scene_file': scene '{p['scene_file']}' has no "
                               'waypoints')
        names = self.robot.joint_names
        order = scene.joints or names
        missing = [j for j in names if j not in order]
        if missing:
            raise StartupError(f"scene '{scene.name}' gives no waypoint value for joint "
                               f"'{missing[0]}'")
        self.waypoints = [np.array([dict(zip(order, np.asarray(w, float)))[j] for j in names])
                          for w in scene.waypoints]
        self.goal_tolerance = float(scene.goal_tolerance)
        self.vmax = self.robot.velocity * p['velocity_scale']
        self.k, self.q, self.arrived = 0, None, False
        self.best, self.t_progress = math.inf, time.monotonic()
        self.warn = Throttle(self.get_logger())
        self.pub = self.create_publisher(Float64MultiArray, '~/nominal_command', 10)
        self.pub_arrived = self.create_publisher(Bool, '~/arrived', 10)
        self.create_subscription(JointState, 'joint_states', self.on_state, 10)
        self.create_timer(1.0 / p['rate_hz'], self.tick)
        self.get_logger().info(f"following {len(self.waypoints)} waypoints of scene "
                               f"'{scene.name}'")

    def on_state(self, msg: JointState) -> None:
        try:
            self.q = joint_positions(msg, self.robot.joint_names)
        except InputError as exc:
            self.warn.warn('state', f'refused: {exc}')

    def error(self, q: np.ndarray, w: np.ndarray) -> np.ndarray:
        e = w - q
        c = self.robot.continuous
        e[c] = (e[c] + math.pi) % (2 * math.pi) - math.pi  # the short way round
        return e

    def tick(self) -> None:
        if self.q is None:
            return
        now, last = time.monotonic(), len(self.waypoints) - 1
        e = self.error(self.q, self.waypoints[self.k])
        dist = float(np.linalg.norm(e))
        if dist < self.best - self.p['stall_progress']:
            self.best, self.t_progress = dist, now
        if self.k < last and (dist <= self.p['switch_tolerance']
                              or now - self.t_progress > self.p['stall_time']):
            why = 'reached' if dist <= self.p['switch_tolerance'] else 'stalled at'
            self.get_logger().info(f'{why} waypoint {self.k + 1}/{last + 1} '
                                   f'(distance {dist:.3f} rad)')
            self.k += 1
            self.best, self.t_progress = math.inf, now
            e = self.error(self.q, self.waypoints[self.k])
            dist = float(np.linalg.norm(e))
        if self.k == last and not self.arrived and dist <= self.goal_tolerance:
            self.arrived = True
            self.get_logger().info(f'arrived at the final waypoint (distance {dist:.4f} rad '
                                   f'<= goal tolerance {self.goal_tolerance:g})')
        u = self.p['kp'] * e
        ratio = np.max(np.abs(u) / self.vmax)
        if ratio > 1.0:
            u = u / ratio
        self.pub.publish(float_array(u))
        self.pub_arrived.publish(Bool(data=self.arrived))


def main(args=None) -> int:
    return run(WaypointFollower, 'waypoint_follower', args)


if __name__ == '__main__':
    raise SystemExit(main())
