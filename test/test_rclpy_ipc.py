"""Two real processes exchange a sensor_msgs/JointState over ROS 2.

This checks the installed ROS 2 stack end to end (rclpy, the middleware,
message type support) on the isolated domain set up by conftest.py, with no
setup script sourced.
"""
import json
import os
import subprocess
import sys
import textwrap

import pytest

# Both ends are rclpy processes (child code below).
pytestmark = pytest.mark.ros

NAMES = ['joint_1', 'joint_2', 'joint_3']
POSITIONS = [0.1, -0.25, 1.5]
TOPIC = 'cbf_filter_test/joint_states'

PUBLISHER = textwrap.dedent(f'''
    import time
    import rclpy
    from sensor_msgs.msg import JointState

    rclpy.init()
    node = rclpy.create_node('ipc_test_publisher')
    pub = node.create_publisher(JointState, {TOPIC!r}, 10)
    msg = JointState(name={NAMES!r}, position={POSITIONS!r})
    deadline = time.monotonic() + 40.0
    while time.monotonic() < deadline:
        msg.header.stamp = node.get_clock().now().to_msg()
        pub.publish(msg)
        rclpy.spin_once(node, timeout_sec=0.05)  # ~20 Hz
    node.destroy_node()
    rclpy.shutdown()
''')

SUBSCRIBER = textwrap.dedent(f'''
    import json
    import sys
    import time
    import rclpy
    from sensor_msgs.msg import JointState

    got = []
    rclpy.init()
    node = rclpy.create_node('ipc_test_subscriber')
    node.create_subscription(JointState, {TOPIC!r}, got.append, 10)
    deadline = time.monotonic() + 60.0
    while not got and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.1)
    node.destroy_node()
    rclpy.shutdown()
    if not got:
        print('no message received', file=sys.stderr)
        sys.exit(1)
    msg = got[0]
    print(json.dumps({{'name': list(msg.name), 'position': list(msg.position)}}))
''')


def _start(code):
    return subprocess.Popen(
        [sys.executable, '-c', code],
        stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True, env=os.environ.copy())


def test_joint_state_between_two_processes(ros_domain_id):
    assert os.environ['ROS_DOMAIN_ID'] == str(ros_domain_id)
    sub = _start(SUBSCRIBER)
    pub = _start(PUBLISHER)
    try:
        out, err = sub.communicate(timeout=90)
        assert sub.returncode == 0, f'subscriber failed:\n{err}'
    finally:
        for proc in (sub, pub):
            if proc.poll() is None:
                proc.kill()
            proc.communicate(timeout=10)
    received = json.loads(out.strip().splitlines()[-1])
    assert received['name'] == NAMES
    assert received['position'] == POSITIONS
