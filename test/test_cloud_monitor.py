"""CloudMonitor: every way a cloud is refused (frame, layout, all-NaN, over the
bound, no joint state near its stamp), the rate limit against bursts, the
states waiting / invalid / stale / fresh, and the snapshot the tick reads."""
from __future__ import annotations

import numpy as np
import pytest

from cbf_filter.core.obstacles.cloud.arm import ArmBodies
from cbf_filter.core.obstacles.cloud.camera import DepthCamera, arm_targets, look_at, scene_targets
from cbf_filter.core.distance.cloud_monitor import CloudMonitor, CloudSettings, JointHistory
from cbf_filter.core.obstacles.cloud.pointcloud import XYZ_FIELDS, pack_xyz, parse_xyz
from cbf_filter.core.obstacles.cloud.preprocess import CloudConfig
from cbf_filter.core.paths import default_urdf, scene_path
from cbf_filter.core.robot.model import Robot
from cbf_filter.core.obstacles.scene import load_scene


@pytest.fixture(scope="module")
def arm():
    return ArmBodies(Robot.from_file(default_urdf()))


@pytest.fixture(scope="module")
def view(arm):
    scene = load_scene(scene_path("window"))
    q = np.asarray(scene.waypoints[0])
    R, t = look_at([0.4, -1.4, 0.8], [0.35, 0.0, 0.35])
    frame = DepthCamera(160, 120, 70.0, R, t).render(arm_targets(arm, q) + scene_targets(scene))
    return R, t, q, frame.xyz


def _parser(xyz, **kw):
    data, ps, rs = pack_xyz(xyz)
    h, w = xyz.shape[:2]
    args = dict(fields=XYZ_FIELDS, point_step=ps, row_step=rs, width=w, height=h,
                is_bigendian=False, data=data)
    args.update(kw)
    return lambda: parse_xyz(**args)


def _monitor(arm, view, **kw):
    R, t, q, _ = view
    m = CloudMonitor(arm, CloudSettings(R=R, t=t, frame_id="cam", cloud_timeout=0.5,
                                        max_obstacle_speed=1.6, **kw))
    m.add_joint_state(9.99, q)
    return m


def test_accepted_cloud_states_and_margin(arm, view):
    m = _monitor(arm, view)
    assert m.state(10.0) == ("waiting", "no cloud received yet")
    assert m.on_cloud(10.0, "cam", _parser(view[3])) is None
    assert m.state(10.2)[0] == "fresh"
    snap = m.snapshot
    assert snap.voxels > 100 and snap.arm_voxels > 10 and np.array_equal(snap.q, view[2])
    assert snap.margin(10.1, 1.6, 0.05) == pytest.approx(1.6 * 0.15)
    d = snap.clearance.body_distances(view[2])
    assert np.all(np.isfinite(d)) and np.all(d > -0.02)  # its own points are gone
    st, reason = m.state(10.6)
    assert st == "stale" and "0.600 s old (cloud_timeout 0.5 s)" in reason


def test_the_snapshot_brings_the_filters_cloud_pairs(arm, view):
    """The cloud's pairs are built with the snapshot (off the tick): a filter
    on the same robot takes them as they are; one on another robot object
    builds its own over the same clearance, with the same values."""
    from cbf_filter.core.filter.safety_filter import FilterConfig, SafetyFilter

    m = _monitor(arm, view)
    assert m.on_cloud(10.0, "cam", _parser(view[3])) is None
    snap, q = m.snapshot, view[2]
    assert snap.pairs is not None and snap.pairs.clearance is snap.clearance
    same = SafetyFilter(arm.robot, None, FilterConfig())
    same.set_cloud(snap)
    assert same.distance.cloud is snap.pairs
    other = SafetyFilter(Robot.from_file(default_urdf()), None, FilterConfig())
    other.set_cloud(snap)
    assert other.distance.cloud is not snap.pairs
    assert np.array_equal(other.distance.cloud.distances(q), snap.pairs.distances(q))


@pytest.mark.parametrize("case, message", [
    ("frame", "cloud in frame 'other', expected 'cam'"),
    ("layout", "field 'z' is missing"),
    ("nan", "cloud has no finite point (19200 points, all NaN/Inf)"),
    ("bound", "voxels kept, over the bound max_voxels = 10"),
    ("joints", "nearest joint state 0.400 s away (joint_tolerance 0.05 s)"),
])
def test_refused_clouds_make_the_state_invalid_with_the_reason(arm, view, case, message):
    xyz = view[3]
    m = _monitor(arm, view, **({"config": CloudConfig(max_voxels=10)} if case == "bound" else {}))
    m.add_joint_state(10.1, view[2])
    stamp, frame, parse = 10.1, "cam", _parser(xyz)
    if case == "frame":
        frame = "other"
    elif case == "layout":
        parse = _parser(xyz, fields=XYZ_FIELDS[:2])
    elif case == "nan":
        parse = _parser(np.full_like(xyz, np.nan))
    elif case == "joints":
        stamp = 10.5
    reason = m.on_cloud(stamp, frame, parse)
    assert reason is not None and message in reason and "\n" not in reason, reason
    assert m.state(10.2) == ("invalid", reason)
    assert m.snapshot is None and m.counts["refused"] == 1
    if case != "bound":  # the next good cloud clears it
        m.add_joint_state(10.6, view[2])
        assert m.on_cloud(10.6, "cam", _parser(xyz)) is None
        assert m.state(10.7)[0] == "fresh"


def test_a_burst_is_dropped_before_any_work(arm, view):
    m = _monitor(arm, view, max_update_rate=30.0)
    calls = []

    def parse():
        calls.append(1)
        return _parser(view[3])()

    assert m.on_cloud(10.0, "cam", parse) is None
    for k in range(1, 30):  # 1 kHz for 29 ms
        assert m.on_cloud(10.0 + k * 1e-3, "cam", parse).startswith("dropped")
    assert len(calls) == 1 and m.counts["dropped_rate"] == 29 and m.state(10.03)[0] == "fresh"


@pytest.mark.parametrize("stamp, message", [
    (10.0 + 3600.0, "cloud stamped 3600.000 s ahead of this clock (clock_tolerance 0.05 s)"),
    (10.0 - 3598.8, "cloud stamped 3598.800 s behind this clock (cloud_timeout 0.5 s)"),
])
def test_a_cloud_refused_for_its_stamp_does_not_lock_the_next_out(arm, view, stamp, message):
    """A stamp far from the clock it arrives on is refused (stale, with the
    offset) before the rate limit sees it: the next good cloud, 1 ms later, is
    accepted at once."""
    m = _monitor(arm, view, max_update_rate=30.0)
    assert m.on_cloud(9.96, "cam", _parser(view[3]), now=9.98) is None
    reason = m.on_cloud(stamp, "cam", _parser(view[3]), now=10.0)
    assert reason is not None and message in reason and "docs/safety.md#clocks" in reason
    assert m.state(10.0) == ("stale", reason)
    m.add_joint_state(10.0, view[2])
    assert m.on_cloud(10.0, "cam", _parser(view[3]), now=10.001) is None
    assert m.state(10.01)[0] == "fresh" and m.counts["refused"] == 1


def test_a_cloud_out_of_order_is_refused_not_dropped(arm, view):
    m = _monitor(arm, view, max_update_rate=30.0)
    m.add_joint_state(10.0, view[2])
    assert m.on_cloud(10.0, "cam", _parser(view[3]), now=10.01) is None
    reason = m.on_cloud(9.95, "cam", _parser(view[3]), now=10.02)
    assert "0.050 s before the last cloud handled: out of order" in reason
    assert m.state(10.02) == ("stale", reason)


def test_a_byte_swapped_cloud_is_refused_not_emptied(arm, view):
    """is_bigendian true on little-endian data: refused with the reason, no
    numpy warning (warnings are errors here), the state invalid."""
    import warnings
    m = _monitor(arm, view)
    m.add_joint_state(10.1, view[2])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        reason = m.on_cloud(10.1, "cam", _parser(view[3], is_bigendian=True))
    assert reason is not None and "implausible as big-endian floats" in reason, reason
    assert "field 'is_bigendian' true contradicts the data" in reason
    assert m.state(10.1) == ("invalid", reason) and m.snapshot is None


def test_values_beyond_any_sensor_range_are_refused(arm, view):
    xyz = view[3].copy()
    xyz[::2] *= 1e6  # half the points a thousand km away
    reason = _monitor(arm, view).on_cloud(9.99, "cam", _parser(xyz))
    assert reason is not None and "beyond 1000 m or subnormal" in reason, reason
    assert "contradicts" not in reason  # no byte order reads it plausibly


def test_joint_history_nearest():
    h = JointHistory(size=3)
    assert h.nearest(1.0) is None
    for s in (1.0, 2.0, 3.0, 4.0):
        h.add(s, np.array([s]))
    h.add(2.5, np.array([9.0]))  # out of order: ignored
    q, gap = h.nearest(2.4)
    assert q[0] == 2.0 and gap == pytest.approx(0.4)
    assert h.nearest(10.0)[0][0] == 4.0 and h.nearest(0.0)[0][0] == 2.0  # 1.0 fell out


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="representation"):
        CloudSettings(representation="octree")
    with pytest.raises(ValueError, match="cloud_timeout"):
        CloudSettings(cloud_timeout=-1)
