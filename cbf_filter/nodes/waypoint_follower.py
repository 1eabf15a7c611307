"""waypoint_follower: the paper's nominal controller (IV-B), as a node.

The controller is ``cbf_filter.planner.follower.WaypointFollower`` (the benchmark's):
P-control in joint space toward the next waypoint of a scene, scaled into
``velocity_scale`` × the URDF velocity limits, switching at
``switch_tolerance`` or after ``stall_time`` without ``stall_progress``
(never past the final waypoint). With ``replan`` a deadlock (the arm covering
less than a fifth of what it is commanded, over a second) shifts the rest of
the route in the workspace against the scene's static obstacles
(``cbf_filter.planner.replan``). Reaching the final waypoint within the scene's
``goal_tolerance`` is logged and reported on ``~/arrived``.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from rclpy.node import Node
from rclpy.publisher import Publisher
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64MultiArray

from cbf_filter.planner.follower import FollowerConfig, WaypointFollower as Follower
from cbf_filter.nodes.inputs import InputError, joint_positions
from cbf_filter.nodes.status import float_array
from cbf_filter.nodes.params import Param, StartupError, declare
from cbf_filter.nodes.process import run
from cbf_filter.nodes.robot_config import load_scene_param, robot_params
from cbf_filter.nodes.throttle import Throttle
from cbf_filter.nodes.robot_source import start_robot
from cbf_filter.planner.replan import ReplanConfig, RouteShifter

if TYPE_CHECKING:
    from cbf_filter.core.robot.model import Robot

PARAMS = (
    *robot_params('Joint order of the command; empty = the URDF\'s movable joints'),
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
    Param('replan', False, 'Shift the rest of the route (scene\'s static obstacles) when the '
          'arm stalls'),
)


class WaypointFollower(Node):
    def __init__(self) -> None:
        super().__init__('waypoint_follower')
        self.p = declare(self, PARAMS)
        self.warn = Throttle(self.get_logger())
        # Set by _start once the robot is known (from the parameters or the topics).
        self.robot: Robot | None = None
        self.follower: Follower | None = None
        self.q: np.ndarray | None = None  # newest joint state (None: none yet)
        self.arrived = False
        self.t0 = 0  # node time [ns] the route started at
        self.pub: Publisher | None = None
        self.pub_arrived: Publisher | None = None
        start_robot(self, self.p, self._start)

    def _start(self, robot) -> None:
        p, self.robot = self.p, robot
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
        waypoints = [np.array([dict(zip(order, np.asarray(w, float)))[j] for j in names])
                     for w in scene.waypoints]
        cfg = FollowerConfig(p['kp'], p['velocity_scale'], p['switch_tolerance'],
                             p['stall_time'], p['stall_progress'],
                             ReplanConfig(enabled=bool(p['replan'])))
        shifter = RouteShifter.for_scene(self.robot, scene, cfg.replan) if p['replan'] else None
        self.follower = Follower(waypoints, self.robot.velocity, self.robot.continuous,
                                 float(scene.goal_tolerance), cfg, shifter)
        # The node's clock (the timer's: sim time with use_sim_time) times the stall logic.
        self.t0 = self.get_clock().now().nanoseconds
        self.pub = self.create_publisher(Float64MultiArray, '~/nominal_command', 10)
        self.pub_arrived = self.create_publisher(Bool, '~/arrived', 10)
        self.create_subscription(JointState, 'joint_states', self.on_state, 10)
        self.create_timer(1.0 / p['rate_hz'], self.tick)
        self.get_logger().info(f"following {len(waypoints)} waypoints of scene '{scene.name}'"
                               + (' (replanning on stalls)' if shifter else ''))

    def on_state(self, msg: JointState) -> None:
        try:
            self.q = joint_positions(msg, self.robot.joint_names)
        except InputError as exc:
            self.warn.warn('state', f'refused: {exc}')

    def tick(self) -> None:
        if self.q is None:
            return
        f, k, shifts = self.follower, self.follower.k, len(self.follower.replans)
        u = f.command(self.q, (self.get_clock().now().nanoseconds - self.t0) * 1e-9)
        log = self.get_logger()
        if len(f.replans) > shifts:
            t, delta, score = f.replans[-1]
            log.info(f'stalled: route shifted by {np.round(delta * 1e3, 2).tolist()} mm '
                     f'(clearance {score * 1e3:.2f} mm)' if np.any(delta) else
                     'stalled: no shifted route is clearer; keeping the route')
        elif f.k != k:
            log.info(f'left waypoint {k + 1}/{len(f.waypoints)} for the next')
        if not self.arrived and f.arrived(self.q):
            self.arrived = True
            log.info(f'arrived at the final waypoint (distance {f.goal_distance(self.q):.4f} '
                     f'rad <= goal tolerance {f.goal_tolerance:g})')
        self.pub.publish(float_array(u))
        self.pub_arrived.publish(Bool(data=self.arrived))


def main(args=None) -> int:
    return run(WaypointFollower, 'waypoint_follower', args)


if __name__ == '__main__':
    raise SystemExit(main())
