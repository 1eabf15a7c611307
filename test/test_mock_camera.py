"""mock_camera as a real process: no cloud before the first joint state, then
valid organised PointCloud2 messages whose points lie on the arm or on the
camera's own obstacle; and the message conversion both ways."""
import time

import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import JointState, PointCloud2

from cbf_filter.core.obstacles.cloud.pointcloud import CloudFormatError
from cbf_filter.nodes.cloud_msg import cloud_message, cloud_points
from rosproc import BOOT, start_node, stop_node

JOINTS = [f'joint_{i}' for i in range(1, 8)]
Q = [0.0, 0.26, 3.14, -2.27, 0.0, 0.96, 1.57]
BOX = [0.6, 0.3, 0.3]
SCENE = f"""name: camera_only
frame: base_link
obstacles:
  - name: crate
    shape: box
    size: [0.2, 0.2, 0.2]
    position: {BOX}
"""


def test_cloud_message_round_trip_and_frame_check():
    from builtin_interfaces.msg import Time

    img = np.random.default_rng(0).normal(size=(3, 4, 3)).astype(np.float32)
    img[1, 2] = np.nan
    msg = cloud_message(img, 'cam', Time(sec=1))
    assert (msg.height, msg.width, msg.is_dense) == (3, 4, False)
    pts = cloud_points(msg, 'cam')
    assert np.array_equal(pts.xyz, np.delete(img.reshape(-1, 3), 6, axis=0))
    with pytest.raises(CloudFormatError, match="cloud in frame 'cam', expected 'other'"):
        cloud_points(msg, 'other')


def test_mock_camera_publishes_valid_clouds(tmp_path):
    scene = tmp_path / 'camera_only.yaml'
    scene.write_text(SCENE)
    cam = start_node(tmp_path, 'mock_camera', '-p', f'scene_file:={scene}', '-p', 'rate_hz:=5.0',
                     '-p', 'width:=80', '-p', 'height:=60', '-p', 'camera_position:=[1.4, 0.0, 0.5]',
                     '-p', 'camera_target:=[0.3, 0.1, 0.4]', '-p', 'noise_std:=0.0',
                     '-p', 'dropout:=0.0')
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node('test_mock_camera_probe', context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    got = []
    node.create_subscription(PointCloud2, 'points', got.append, 5)
    pub = node.create_publisher(JointState, 'joint_states', 10)
    try:
        end = time.monotonic() + BOOT  # until it ticks without a joint state
        while time.monotonic() < end and cam.poll() is None \
                and 'waiting for joint_states' not in cam.log.read_text():
            ex.spin_once(timeout_sec=0.05)
        for _ in range(10):
            ex.spin_once(timeout_sec=0.05)
        assert 'waiting for joint_states' in cam.log.read_text(), cam.log.read_text()
        assert got == [], 'a cloud before the first joint state'
        end = time.monotonic() + 30.0
        while time.monotonic() < end and len(got) < 2:
            pub.publish(JointState(name=JOINTS, position=Q))
            ex.spin_once(timeout_sec=0.05)
        assert len(got) >= 2, cam.log.read_text()
    finally:
        rc = stop_node(cam)
        ex.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
    assert rc == 0, cam.log.read_text()
    msg = got[-1]
    assert (msg.width, msg.height, msg.header.frame_id) == (80, 60, 'camera_optical_frame')
    pts = cloud_points(msg, 'camera_optical_frame')
    assert 200 < len(pts.xyz) < 80 * 60
    # back in the scene frame, every point is on the crate or on the arm
    from cbf_filter.core.obstacles.cloud.arm import ArmBodies
    from cbf_filter.core.obstacles.cloud.camera import look_at
    from cbf_filter.core.obstacles.cloud.shapes import Shape
    from cbf_filter.core.paths import default_urdf
    from cbf_filter.core.robot.model import Robot

    R, t = look_at([1.4, 0.0, 0.5], [0.3, 0.1, 0.4])
    P = pts.xyz.astype(float) @ R.T + t
    d = Shape('box', np.full(3, 0.1)).sdf(P - BOX)
    arm = ArmBodies(Robot.from_file(default_urdf()))
    Rb, tb = arm.placements(np.array(Q))
    for b, s in enumerate(arm.shapes):
        d = np.minimum(d, np.abs(s.sdf((P - tb[b]) @ Rb[b])))
    assert np.max(np.abs(d)) < 1e-4
    assert np.sum(np.abs(Shape('box', np.full(3, 0.1)).sdf(P - BOX)) < 1e-4) > 100


def test_camera_pose_parameters():
    from cbf_filter.core.obstacles.scene import Pose
    from cbf_filter.nodes.mock_camera import camera_pose
    from cbf_filter.nodes.params import StartupError

    p = {'camera_position': [1.0, 2.0, 3.0], 'camera_quaternion': [0.0, 0.0, 0.0, 0.0],
         'camera_target': [1.0, 2.0, 0.0]}
    R, t = camera_pose(p)  # straight down: image-up falls back to the scene's +y
    assert np.allclose(R[:, 2], [0, 0, -1]) and np.allclose(t, [1, 2, 3])
    assert np.allclose(R[:, 1], [0, -1, 0]) and np.isclose(np.linalg.det(R), 1.0)
    q = [0.1, 0.2, 0.3, 0.9]
    R, _ = camera_pose(dict(p, camera_quaternion=q))
    assert np.allclose(R, Pose(np.zeros(3), np.array(q)).rotation())
    with pytest.raises(StartupError, match="'camera_position' has 2 values"):
        camera_pose(dict(p, camera_position=[1.0, 2.0]))
    with pytest.raises(StartupError, match="'camera_target': look_at: eye and target coincide"):
        camera_pose(dict(p, camera_target=[1.0, 2.0, 3.0]))
