"""filter_node with a cloud_topic, as a real process over real DDS: the cloud
states (waiting, stale, invalid, fresh) on ~/status and in the diagnostics'
cloud entry, each kind of bad cloud refused with its one-line reason while the
tick keeps its rate, and a bad camera pose refused at start-up; all of it with
the preprocessing in a worker thread and in a child process
(``cloud_preprocess``). In process mode: a stalled child makes the cloud stale
(the reason names the silence), a killed one makes it stale at once with its
exit code, and a killed filter takes its child with it.

The test process plays planner, arm and camera. Every wait is bounded.
"""
import os
import re
import signal
import time

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import PointCloud2, PointField

from cbf_filter.nodes.cloud_msg import cloud_message
from cbf_filter.core.filter.states import STATE_CODES
from cbf_filter.nodes.status import STATUS_FIELDS
from rosproc import EVENTUALLY, start_node, stop_node
from test_nodes import START, Probe, ros  # noqa: F401 (ros: the probe fixture)

COL = {f: i for i, f in enumerate(STATUS_FIELDS)}
CAM = [0.0, 0.0, 1.5]  # camera frame origin in the scene; identity orientation
TOPIC = '/cam/points'
BOOT = 60.0  # s: a process start on a loaded machine, not a timing claim
ARGS = ('-p', f'cloud_topic:={TOPIC}', '-p', 'cloud_frame:=cam', '-p',
        f'camera_position:={CAM}', '-p', 'cloud_timeout:=0.5', '-p', 'max_voxels:=2000',
        '-p', 'cloud_max_bytes:=3000000', '-p', 'cloud_max_rate:=30.0')


def patch(centre, half=0.05, step=0.01) -> np.ndarray:
    """A square of points (scene frame ``centre``, in the plane z = const),
    as the camera at CAM sees it (its frame: scene minus CAM)."""
    g = np.arange(-half, half + 1e-9, step)
    x, y = np.meshgrid(g, g)
    pts = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], axis=1) + np.asarray(centre)
    return (pts - CAM).astype(np.float32)


FAR = patch([1.0, 1.0, 1.0])            # a small obstacle far from the arm: accepted
WIDE = patch([0.0, 0.0, 1.45], 1.0)     # 40 000 points, ~10 000 voxels: over max_voxels
HUGE = np.zeros((210_000, 3), np.float32) + np.float32(0.3)  # 3.4 MB: over cloud_max_bytes


class CloudProbe(Probe):
    """Probe plus a camera: ``stream`` (xyz or None) is published at 10 Hz
    with the current time; :meth:`send` publishes one message now."""

    def __init__(self, node, ex, ns: str = '') -> None:
        super().__init__(node, ex, ns=ns)
        self.pub_cloud = node.create_publisher(PointCloud2, TOPIC, 5)
        self.stream, self._next_cloud = None, 0.0
        self.cloud_diag = []
        node.create_subscription(
            DiagnosticArray, '/diagnostics', lambda m: self.cloud_diag.extend(
                s for s in m.status if s.name == f'{ns}/filter_node: cloud'), 50)

    def now(self) -> Time:
        return self.node.get_clock().now().to_msg()

    def send(self, msg) -> None:
        msg.header.stamp = self.now()
        self.pub_cloud.publish(msg)

    def _publish(self) -> None:
        super()._publish()
        now = time.monotonic()
        if self.stream is not None and now >= self._next_cloud:
            self._next_cloud = now + 0.1
            self.pub_cloud.publish(cloud_message(self.stream, 'cam', self.now()))

    def state(self):
        return int(self.status[-1][COL['state']]) if self.status else None

    def cloud_values(self) -> dict:
        return {kv.key: kv.value for kv in self.cloud_diag[-1].values} if self.cloud_diag else {}

    def wait_state(self, name: str, timeout: float = 5.0) -> bool:
        return self.wait(lambda: self.state() == STATE_CODES[name], timeout)

    def wait_reason(self, text: str, timeout: float = 5.0) -> bool:
        return self.wait(lambda: bool(self.cloud_diag) and text in
                         self.cloud_values().get('cloud_reason', ''), timeout)


def missing_z() -> PointCloud2:
    msg = cloud_message(FAR, 'cam', Time())
    msg.fields = [PointField(name=n, offset=o, datatype=PointField.FLOAT32, count=1)
                  for n, o in (('x', 0), ('y', 4))]
    return msg


def _filtering_then_quiet(probe) -> None:
    """Good clouds until the tick filters, then none for longer than the rate limit."""
    probe.stream = FAR
    assert probe.wait(lambda: probe.state() in (STATE_CODES['fast'], STATE_CODES['constructed']),
                      10.0), probe.cloud_values()
    probe.stream = None
    probe.spin(0.15)  # past the rate limit (30 Hz) since the last good cloud


def big_endian_flag() -> PointCloud2:
    """FAR, little-endian data, flagged big-endian: read as flagged, its values
    are implausible (without the check the box would vanish: free space)."""
    msg = cloud_message(FAR, 'cam', Time())
    msg.is_bigendian = True
    return msg


@pytest.fixture(scope='module', params=['thread', 'process'])
def cloud_node(ros, tmp_path_factory, request):  # noqa: F811
    tmp = tmp_path_factory.mktemp(f'cloud_node_{request.param}')
    probe = CloudProbe(*ros)
    probe.q, probe.u = probe.joint_state(START), np.full(7, 0.05)
    p = start_node(tmp, 'filter_node', *ARGS, '-p', f'cloud_preprocess:={request.param}')
    try:
        assert probe.wait(lambda: probe.status or p.poll() is not None, BOOT), p.log.read_text()
        yield probe, p
    finally:
        probe.stream = None
        assert stop_node(p) == 0, p.log.read_text()


def test_no_cloud_yet_is_waiting_with_zero(cloud_node):
    probe, p = cloud_node
    assert probe.wait_state('waiting'), p.log.read_text()
    assert probe.wait_cmd(lambda c: np.all(c == 0.0), EVENTUALLY)
    assert probe.wait_reason('no cloud received yet'), probe.cloud_values()
    assert probe.cloud_diag[-1].level == b'\x01'


def test_a_cloud_then_none_is_fresh_then_stale(cloud_node):
    probe, p = cloud_node
    probe.stream = FAR
    assert probe.wait(lambda: probe.state() in (STATE_CODES['fast'], STATE_CODES['constructed']),
                      10.0), (probe.state(), probe.cloud_values(), p.log.read_text()[-2000:])
    assert probe.wait_cmd(lambda c: np.allclose(c, probe.u), EVENTUALLY)  # far cloud: unchanged
    vals = probe.cloud_values()
    assert int(vals['cloud_accepted']) >= 1 and int(vals['cloud_voxels']) > 0, vals
    probe.stream = None
    assert probe.wait_state('stale', EVENTUALLY), probe.cloud_values()
    assert probe.wait_reason('cloud_timeout 0.5 s')
    assert probe.wait_cmd(lambda c: np.all(c == 0.0), EVENTUALLY)


@pytest.mark.parametrize('kind, reason', [
    ('frame', "cloud in frame 'other_frame', expected 'cam'"),
    ('fields', "field 'z'"),
    ('nan', 'no finite point'),
    ('voxels', 'over the bound max_voxels = 2000'),
    ('huge', 'over cloud_max_bytes 3000000'),
    ('bigendian', "field 'is_bigendian' true contradicts the data"),
])
def test_a_bad_cloud_is_refused_with_its_reason_until_a_good_one(cloud_node, kind, reason):
    probe, p = cloud_node
    _filtering_then_quiet(probe)
    msg = {'frame': lambda: cloud_message(FAR, 'other_frame', Time()),
           'fields': missing_z,
           'nan': lambda: cloud_message(np.full((20, 3), np.nan, np.float32), 'cam', Time()),
           'voxels': lambda: cloud_message(WIDE, 'cam', Time()),
           'huge': lambda: cloud_message(HUGE, 'cam', Time()),
           'bigendian': big_endian_flag}[kind]()
    k = len(probe.cmds)
    probe.send(msg)
    assert probe.wait_state('invalid', 5.0), (probe.cloud_values(), p.log.read_text()[-2000:])
    assert probe.wait_reason(reason), probe.cloud_values()
    text = probe.cloud_values()['cloud_reason']
    assert '\n' not in text and probe.cloud_diag[-1].level == b'\x02'
    assert probe.wait_cmd(lambda c: np.all(c == 0.0), EVENTUALLY)
    assert len(probe.cmds) > k  # the tick went on
    assert 'RuntimeWarning' not in p.log.read_text()  # (the byte-swapped values overflowed)
    probe.stream = FAR  # the next good cloud ends it
    assert probe.wait(lambda: probe.state() in (STATE_CODES['fast'], STATE_CODES['constructed']),
                      5.0), probe.cloud_values()
    probe.stream = None


@pytest.mark.parametrize('offset, where', [
    (3600.0, 's ahead of this clock (clock_tolerance 0.05 s)'),
    (-3600.0, 's behind this clock (cloud_timeout 0.5 s)'),
])
def test_a_cloud_stamped_off_the_clock_is_stale_and_the_next_good_one_is_taken(
        cloud_node, offset, where):
    """One cloud an hour ahead (a camera clock running ahead) or behind:
    refused as stale with its offset, in the log too; the very next good
    cloud is accepted (before the fix, every later cloud was dropped unread)."""
    probe, p = cloud_node
    _filtering_then_quiet(probe)
    msg = cloud_message(FAR, 'cam', Time())
    ns = probe.node.get_clock().now().nanoseconds + int(offset * 1e9)
    msg.header.stamp = Time(sec=ns // 10**9, nanosec=ns % 10**9)
    probe.pub_cloud.publish(msg)
    assert probe.wait_state('stale', 5.0), (probe.cloud_values(), p.log.read_text()[-2000:])
    assert probe.wait_reason(where), probe.cloud_values()
    told = re.match(r'cloud stamped (\d+\.\d+) s', probe.cloud_values()['cloud_reason'])
    assert told and abs(float(told.group(1)) - 3600.0) < 1.0, probe.cloud_values()
    assert probe.wait_cmd(lambda c: np.all(c == 0.0), EVENTUALLY)
    accepted = int(probe.cloud_values()['cloud_accepted'])
    probe.spin(0.1)
    probe.send(cloud_message(FAR, 'cam', Time()))  # one good cloud, stamped now
    assert probe.wait(lambda: int(probe.cloud_values().get('cloud_accepted', 0)) == accepted + 1,
                      5.0), probe.cloud_values()
    assert probe.wait(lambda: probe.state() in (STATE_CODES['fast'], STATE_CODES['constructed']),
                      5.0), probe.cloud_values()
    assert re.search(r'cloud refused: cloud stamped \d+\.\d+ ' + re.escape(where),
                     p.log.read_text()), p.log.read_text()[-2000:]


def test_a_1khz_burst_does_not_stall_the_tick(cloud_node):
    probe, p = cloud_node
    probe.stream = FAR
    assert probe.wait(lambda: probe.state() in (STATE_CODES['fast'], STATE_CODES['constructed']),
                      10.0), probe.cloud_values()
    dropped0 = int(probe.cloud_values().get('cloud_dropped', 0))
    k = len(probe.cmds)
    msg = cloud_message(FAR, 'cam', Time())
    end, sent, nxt = time.monotonic() + 2.0, 0, time.monotonic()
    while time.monotonic() < end:
        if time.monotonic() >= nxt:
            probe.send(msg)
            sent, nxt = sent + 1, nxt + 0.001
        probe._publish()
        probe.ex.spin_once(timeout_sec=0.0)
    probe.spin(0.5)
    stamps = [t for t, _ in probe.cmds[k:]]
    gaps = np.diff(stamps)
    # 100 Hz ticks: ~250 commands in 2.5 s; a stall would leave a gap of the burst's length
    assert len(stamps) > 100 and gaps.max() < 0.5, (len(stamps), gaps.max(), sent)
    vals = probe.cloud_values()
    assert int(vals['cloud_dropped']) - dropped0 > 100, (vals, sent)
    assert probe.state() in (STATE_CODES['fast'], STATE_CODES['constructed']), vals
    probe.stream = None


@pytest.mark.parametrize('args, name, text', [
    (('-p', 'camera_quaternion:=[0.0, 0.0, 0.0, 0.0]'), 'camera_quaternion', 'zero norm'),
    (('-p', 'cloud_min_range:=4.0'), 'cloud_min_range', 'need 0 <= 4.0 < 3.0'),
])
def test_a_bad_cloud_setting_is_refused_at_start(tmp_path, args, name, text):
    p = start_node(tmp_path, 'filter_node', '-p', f'cloud_topic:={TOPIC}', *args)
    try:
        p.wait(BOOT)
    finally:
        rc = stop_node(p)
    log = p.log.read_text()
    assert rc == 2, log
    lines = [ln for ln in log.splitlines() if f"parameter '{name}'" in ln]
    assert len(lines) == 1 and text in lines[0], log


def test_the_managed_node_takes_clouds_and_releases_them_on_cleanup(tmp_path):
    """filter_lifecycle_node shares the cloud input: configure opens it,
    activate filters with it (a far cloud: the nominal passes), cleanup
    releases it, and a second configure opens a working one again."""
    from std_msgs.msg import Float64MultiArray
    from test_lifecycle import NODE, Q, U, Supervisor, T
    from rosproc import probe_node
    with probe_node('test_cloud_lifecycle_probe') as (node, ex):
        sup = Supervisor(node, ex)
        status = []
        node.create_subscription(Float64MultiArray, f'{NODE}/status',
                                 lambda m: status.append(int(m.data[0])), 50)
        pub = node.create_publisher(PointCloud2, TOPIC, 5)
        p = start_node(tmp_path, 'filter_lifecycle_node', *ARGS)
        try:
            sup.q = Q
            for round_ in range(2):
                assert sup.transition(T.TRANSITION_CONFIGURE), p.log.read_text()
                k = len(status)
                sup.spin(0.3)
                pub.publish(cloud_message(FAR, 'cam', node.get_clock().now().to_msg()))
                sup.spin(0.2)
                assert sup.transition(T.TRANSITION_ACTIVATE), p.log.read_text()
                filtering = (STATE_CODES['fast'], STATE_CODES['constructed'])
                end = time.monotonic() + 10.0
                while time.monotonic() < end and not (status[k:] and status[-1] in filtering):
                    pub.publish(cloud_message(FAR, 'cam', node.get_clock().now().to_msg()))
                    sup.spin(0.1)
                assert status[k:] and status[-1] in filtering, (round_, status[-5:],
                                                                 p.log.read_text()[-2000:])
                assert sup.spin(2.0, lambda: sup.cmds and np.allclose(sup.cmds[-1], U))
                assert sup.transition(T.TRANSITION_DEACTIVATE)
                assert sup.transition(T.TRANSITION_CLEANUP)
        finally:
            rc = stop_node(p)
    assert rc == 0, p.log.read_text()
    assert 'Traceback' not in p.log.read_text()


FRESH = (STATE_CODES['fast'], STATE_CODES['constructed'])


def child_pid(probe) -> int:
    """The preprocessing process's pid, from the diagnostics' cloud entry."""
    assert probe.wait(lambda: 'pid' in probe.cloud_values().get('cloud_preprocess', ''), 30.0), \
        probe.cloud_values()
    return int(probe.cloud_values()['cloud_preprocess'].split('pid ')[1].rstrip(')'))


def alive(pid: int) -> bool:
    """Running (a zombie waiting for its reaper counts as gone)."""
    try:
        with open(f'/proc/{pid}/stat') as f:
            return f.read().rsplit(')', 1)[1].split()[0] != 'Z'
    except FileNotFoundError:
        return False


@pytest.fixture
def process_node(ros, tmp_path):  # noqa: F811
    """A filter of its own (namespace /proc: the module's filters may still run)."""
    probe = CloudProbe(*ros, ns='/proc')
    probe.q, probe.u = probe.joint_state(START), np.full(7, 0.05)
    p = start_node(tmp_path, 'filter_node', '-r', '__ns:=/proc', *ARGS, '-p',
                   'cloud_preprocess:=process')
    try:
        assert probe.wait(lambda: probe.status or p.poll() is not None, BOOT), p.log.read_text()
        probe.stream = FAR
        assert probe.wait(lambda: probe.state() in FRESH, BOOT), (probe.cloud_values(),
                                                                  p.log.read_text()[-2000:])
        yield probe, p
    finally:
        probe.stream = None
        if p.poll() is None:
            stop_node(p)


def test_a_stalled_then_killed_child_makes_the_cloud_stale_and_the_output_zero(process_node):
    probe, p = process_node
    pid = child_pid(probe)
    os.kill(pid, signal.SIGSTOP)  # stalled: no cloud, no heartbeat
    try:
        assert probe.wait_state('stale', 5.0), probe.cloud_values()
        assert probe.wait_reason('preprocessing process silent for'), probe.cloud_values()
        assert probe.wait_cmd(lambda c: np.all(c == 0.0), EVENTUALLY)
    finally:
        os.kill(pid, signal.SIGCONT)
    assert probe.wait(lambda: probe.state() in FRESH, 10.0), probe.cloud_values()
    assert probe.wait_cmd(lambda c: np.allclose(c, probe.u), EVENTUALLY)
    os.kill(pid, signal.SIGKILL)
    assert probe.wait_reason('exited with code -9', 5.0), probe.cloud_values()
    # (/diagnostics and ~/status are two topics: the status row of the tick that
    # saw the exit may arrive after the diagnostics that report it)
    assert probe.wait_state('stale', EVENTUALLY), probe.cloud_values()
    text = probe.cloud_values()['cloud_reason']
    assert '\n' not in text and probe.cloud_diag[-1].level == b'\x01', text  # stale: WARN
    assert probe.wait_cmd(lambda c: np.all(c == 0.0), EVENTUALLY)
    # Clouds keep coming: nothing revives the dead input, and the tick goes on
    # (50 more ticks, however long a loaded machine takes for them; one clean
    # clone's two-worker load gave exactly 50 in the fixed second this waited before).
    n = len(probe.cmds)
    assert probe.wait(lambda: len(probe.cmds) > n + 50, EVENTUALLY), (len(probe.cmds), n)
    assert probe.state() == STATE_CODES['stale'] and np.all(probe.cmds[-1][1] == 0.0)
    assert stop_node(p) == 0, p.log.read_text()[-2000:]
    assert 'Traceback' not in p.log.read_text()


def test_the_child_dies_with_a_killed_filter(process_node):
    probe, p = process_node
    pid = child_pid(probe)
    p.kill()  # SIGKILL: no exit path of the filter runs
    p.wait(5)
    end = time.monotonic() + 10.0
    while time.monotonic() < end and alive(pid):
        time.sleep(0.1)
    assert not alive(pid), f'preprocessing process {pid} outlived its filter'
