"""Reading a serialized PointCloud2 straight from its CDR bytes
(cloud_msg.cdr_points, what the node and the replay parse clouds with) gives
the points rclpy's deserialization gives, for layouts that move the fields'
alignment (frame names of every length, rgb interleaved, row padding, a
big-endian cloud, no points); a cut or lying message is refused with one line.
And the compact cloud a preprocessing process sends back rebuilds the
snapshot the monitor makes in-process (the replay's exactness rests on it).
"""
import pickle

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from rclpy.serialization import serialize_message
from sensor_msgs.msg import PointCloud2, PointField

from cbf_filter.core.obstacles.cloud.pointcloud import CloudFormatError
from cbf_filter.nodes.cloud_msg import cdr_points, cloud_message, cloud_points, raw_cloud

RNG = np.random.default_rng(3)


def _with_rgb(xyz: np.ndarray, frame: str) -> PointCloud2:
    """x, rgb, y, z at offsets 0, 4, 8, 12 ... in a 20-byte point; rows padded by 8 bytes."""
    h, w = xyz.shape[:2]
    rec = np.zeros((h, w * 20 + 8), np.uint8)
    pts = rec[:, :w * 20].reshape(h, w, 20)
    for axis, off in ((0, 0), (1, 8), (2, 12)):
        pts[..., off:off + 4] = xyz[..., axis].astype('<f4')[..., None].view(np.uint8)
    pts[..., 4:8] = 7
    msg = PointCloud2(height=h, width=w, point_step=20, row_step=w * 20 + 8, is_dense=False)
    msg.header.frame_id = frame
    msg.fields = [PointField(name='x', offset=0, datatype=7, count=1),
                  PointField(name='rgb', offset=4, datatype=7, count=1),
                  PointField(name='y', offset=8, datatype=7, count=1),
                  PointField(name='z', offset=12, datatype=7, count=1)]
    msg.data = rec.tobytes()
    return msg


def _same(msg: PointCloud2) -> None:
    want = cloud_points(msg)
    got = cdr_points(serialize_message(msg))
    assert np.array_equal(got.xyz, want.xyz) and np.array_equal(got.index, want.index)
    assert (got.width, got.height) == (want.width, want.height)


@pytest.mark.parametrize('frame', ['', 'c', 'ca', 'cam', 'cam_', 'camera_optical_frame'])
def test_cdr_points_are_the_deserialized_points(frame):
    xyz = RNG.normal(size=(6, 5, 3)).astype(np.float32)
    xyz[1, 2] = np.nan
    _same(cloud_message(xyz, frame, Time(sec=3, nanosec=7)))
    _same(_with_rgb(xyz, frame))
    _same(cloud_message(np.zeros((0, 3), np.float32), frame, Time()))


def test_a_big_endian_cloud_reads_the_same():
    xyz = RNG.normal(size=(40, 3)).astype(np.float32)
    msg = cloud_message(xyz, 'cam', Time())
    msg.is_bigendian = True
    msg.data = np.frombuffer(bytes(msg.data), '<f4').astype('>f4').tobytes()
    got = cdr_points(serialize_message(msg))
    assert np.array_equal(got.xyz, xyz)


def test_a_cut_or_lying_message_is_refused_with_one_line():
    data = serialize_message(cloud_message(RNG.normal(size=(50, 3)).astype(np.float32), 'cam',
                                           Time()))
    for bad, text in ((data[:40], 'ends early'), (data[:-200], "field 'data'"),
                      (b'\x07' + data[1:], 'not plain CDR')):
        with pytest.raises(CloudFormatError, match=text) as err:
            cdr_points(bad)
        assert '\n' not in str(err.value)
    stamp, frame, parse = raw_cloud(data, len(data) - 1)
    with pytest.raises(CloudFormatError, match='over cloud_max_bytes'):
        parse()


def test_the_compact_cloud_rebuilds_the_monitors_snapshot():
    from cbf_filter.core.obstacles.cloud.arm import ArmBodies
    from cbf_filter.core.distance.cloud_monitor import CloudMonitor, CloudSettings
    from cbf_filter.core.paths import default_urdf
    from cbf_filter.core.robot.model import Robot
    from cbf_filter.nodes.cloud_process import _SendingMonitor
    arm = ArmBodies(Robot.from_file(default_urdf()))
    settings = CloudSettings(t=np.array([1.5, 0.0, 0.5]), frame_id='cam', max_update_rate=0.0)
    pts = (RNG.uniform(-0.6, 0.6, (4000, 3)) + [0.0, 0.0, 1.2]).astype(np.float32)
    data = serialize_message(cloud_message(pts, 'cam', Time(sec=2)))
    q = np.array([0.0, 0.26, 3.14, -2.27, 0.0, 0.96, 1.57])
    local, remote = CloudMonitor(arm, settings), _SendingMonitor(pickle.loads(pickle.dumps(arm)),
                                                                 settings)
    for m in (local, remote):
        m.add_joint_state(2.0, q)
        stamp, frame, parse = raw_cloud(data, 10**8)
        assert m.on_cloud(stamp, frame, parse) is None
    assert remote.snapshot is None and remote.pending is not None
    snap = local.snapshot_of(pickle.loads(pickle.dumps(remote.pending)))
    want = local.snapshot
    assert (snap.stamp, snap.voxels, snap.arm_voxels, snap.hidden_within) == \
        (want.stamp, want.voxels, want.arm_voxels, want.hidden_within)
    assert np.array_equal(snap.q, want.q)
    Q = q + RNG.normal(0.0, 0.2, (20, 7))
    assert np.array_equal(snap.clearance.batch(Q), want.clearance.batch(Q))
