"""mock_camera: a pinhole depth camera over a scene file and the arm, publishing PointCloud2.

At ``rate_hz`` it ray-casts (cbf_filter/core/obstacles/cloud/camera.py) the obstacles
of its own ``scene_file`` (which may hold obstacles the filter's scene does
not: things only the camera knows of; moving ones move with the node's
time) and, when ``render_arm`` is set, the arm's collision bodies at the
newest ``joint_states`` (the static obstacles are cast once at start, each
frame casts the arm and the moving obstacles over them), then publishes an
organised cloud (NaN where
nothing was hit, a dropout, or beyond ``max_range``) on ``points`` in the
frame ``frame_id``. ``camera_position`` / ``camera_quaternion`` place the
optical frame (x right, y down, z forward) in the scene frame: what
``ros2 run tf2_ros tf2_echo <scene_frame> <frame_id>`` prints for a real
camera. With ``render_arm`` it waits for the first joint state (a cloud
without the arm would not exercise the self-filter it is for).
"""
from __future__ import annotations

import time
from typing import TYPE_CHECKING

import numpy as np
from rclpy.node import Node
from rclpy.publisher import Publisher
from sensor_msgs.msg import JointState, PointCloud2

from cbf_filter.nodes.cloud_msg import cloud_message
from cbf_filter.nodes.inputs import InputError, joint_positions
from cbf_filter.nodes.params import Param, StartupError, declare
from cbf_filter.nodes.process import run
from cbf_filter.nodes.robot_config import load_scene_param, robot_params
from cbf_filter.nodes.throttle import Throttle
from cbf_filter.nodes.robot_source import start_robot

if TYPE_CHECKING:
    from cbf_filter.core.obstacles.cloud.arm import ArmBodies
    from cbf_filter.core.obstacles.cloud.camera import DepthCamera
    from cbf_filter.core.robot.model import Robot
    from cbf_filter.core.obstacles.scene import Scene

PARAMS = (
    *robot_params('Joint order of joint_states; empty = the URDF\'s movable joints'),
    Param('scene_file', '', 'Scene name or YAML path of what the camera sees (its own '
          'obstacles; empty = only the arm)'),
    Param('render_arm', True, 'Ray-cast the arm\'s collision bodies at the newest joint_states '
          '(and wait for the first one)'),
    Param('rate_hz', 10.0, 'Frames per second (static obstacles are cast once; the arm and '
          'moving ones per frame: ~3 ms at 160x120, ~30 ms at 640x480 here)', 'Hz', 0.1, 100.0),
    Param('width', 160, 'Image width', 'px', 1, 4096),
    Param('height', 120, 'Image height', 'px', 1, 4096),
    Param('fov_deg', 70.0, 'Horizontal field of view', 'deg', 1.0, 170.0),
    Param('camera_position', [1.2, -1.2, 1.0], 'Optical frame origin in the scene frame',
          unit='m', array=float),
    Param('camera_quaternion', [0.0, 0.0, 0.0, 0.0], 'Optical frame orientation (x, y, z, w) '
          'in the scene frame; all zero = looking at camera_target', array=float),
    Param('camera_target', [0.3, 0.0, 0.3], 'Point looked at when camera_quaternion is all '
          'zero (image up = scene +z; +y when looking straight down)', unit='m', array=float),
    Param('frame_id', 'camera_optical_frame', 'frame_id of the published clouds'),
    Param('max_range', 4.0, 'No return beyond this', 'm', 0.1, 100.0),
    Param('noise_std', 0.002, 'Gaussian noise along each ray', 'm', 0.0, 1.0),
    Param('dropout', 0.01, 'Fraction of pixels without a return', '', 0.0, 0.99),
    Param('seed', 0, 'Noise seed', '', 0, 2**31 - 1),
)


def camera_pose(p: dict) -> tuple[np.ndarray, np.ndarray]:
    """Rotation and origin of the optical frame from the parameters ``p``."""
    from cbf_filter.core.obstacles.cloud.camera import look_at
    from cbf_filter.core.obstacles.scene import Pose, SceneError

    pos = np.asarray(p['camera_position'], dtype=float)
    quat = np.asarray(p['camera_quaternion'], dtype=float)
    if pos.shape != (3,):
        raise StartupError(f"parameter 'camera_position' has {pos.size} values, expected 3")
    if quat.shape != (4,):
        raise StartupError(f"parameter 'camera_quaternion' has {quat.size} values, expected 4")
    if np.all(quat == 0.0):
        target = np.asarray(p['camera_target'], dtype=float)
        if target.shape != (3,):
            raise StartupError(f"parameter 'camera_target' has {target.size} values, expected 3")
        try:
            return look_at(pos, target)
        except ValueError as exc:
            raise StartupError(f"parameter 'camera_target': {exc}") from None
    try:
        pose = Pose(pos, quat)
    except SceneError as exc:
        raise StartupError(f"parameter 'camera_quaternion': {exc}") from None
    return pose.rotation(), pose.position


class MockCamera(Node):
    def __init__(self) -> None:
        super().__init__('mock_camera')
        self.p = p = declare(self, PARAMS)
        self.rng = np.random.default_rng(p['seed'])
        self.warn = Throttle(self.get_logger())
        # Set by _start once the robot is known (from the parameters or the topics).
        self.robot: Robot | None = None
        self.scene: Scene | None = None  # what the camera sees (scene_file)
        self.moving: Scene | None = None  # its moving obstacles, cast every frame
        self.camera: DepthCamera | None = None
        self.arm: ArmBodies | None = None  # None: render_arm is off
        self.base: tuple | None = None  # (depth, label) of the static obstacles, cast once
        self.q: np.ndarray | None = None  # newest joint state (None: none yet)
        self.t0 = 0.0  # monotonic time [s] the moving obstacles' motion starts at
        self.pub: Publisher | None = None
        start_robot(self, p, self._start)

    def _start(self, robot) -> None:
        from cbf_filter.core.obstacles.cloud.arm import ArmBodies
        from cbf_filter.core.obstacles.cloud.camera import DepthCamera

        p = self.p
        self.robot = robot
        self.scene = load_scene_param(p['scene_file'])
        R, t = camera_pose(p)
        self.camera = DepthCamera(p['width'], p['height'], p['fov_deg'], R, t, p['max_range'],
                                  p['noise_std'], p['dropout'])
        self.arm = ArmBodies(robot) if p['render_arm'] else None
        # static obstacles are cast once; every frame adds the arm and the moving ones
        from cbf_filter.core.obstacles.cloud.camera import scene_targets
        from cbf_filter.core.obstacles.scene import Scene

        self.moving = Scene([o for o in self.scene.obstacles if o.is_moving])
        static = Scene([o for o in self.scene.obstacles if not o.is_moving])
        self.base = self.camera.cast(scene_targets(static))
        self.t0 = time.monotonic()
        self.pub = self.create_publisher(PointCloud2, 'points', 2)
        self.create_subscription(JointState, 'joint_states', self.on_joints, 10)
        self.create_timer(1.0 / p['rate_hz'], self.tick)
        self.get_logger().info(
            f"mock_camera: {p['width']}x{p['height']} at {p['rate_hz']:g} Hz, "
            f"{len(self.scene.obstacles)} obstacles, arm {'on' if self.arm else 'off'}, "
            f"frame '{p['frame_id']}' at {np.round(t, 3).tolist()}")

    def on_joints(self, msg: JointState) -> None:
        try:
            self.q = joint_positions(msg, self.robot.joint_names)
        except InputError as exc:
            self.warn.warn('joints', f'joint state refused: {exc}')

    def tick(self) -> None:
        from cbf_filter.core.obstacles.cloud.camera import arm_targets, scene_targets

        targets = scene_targets(self.moving, time.monotonic() - self.t0)
        if self.arm is not None:
            if self.q is None:
                self.warn.warn('waiting', 'waiting for joint_states (render_arm is set)')
                return
            targets = arm_targets(self.arm, self.q) + targets
        stamp = self.get_clock().now().to_msg()
        depth, label = self.camera.cast(targets, self.base[0].copy(), self.base[1].copy())
        frame = self.camera.finish(depth, label, self.rng)
        self.pub.publish(cloud_message(frame.xyz, self.p['frame_id'], stamp))


def main(args=None) -> int:
    return run(MockCamera, 'mock_camera', args)


if __name__ == '__main__':
    raise SystemExit(main())
