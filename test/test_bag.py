"""MCAP record / replay / refilter / bag-info (cbf_filter/tools/bag/).

Real rclpy processes on the isolated domain of conftest.py: a publisher of
deterministic JointState + Float64MultiArray messages, the recorder (stopped
with SIGINT, and one killed with SIGKILL), a subscriber fed by replay. The
refilter tests are offline: a bag written here from a SafetyFilter run over a
synthetic closed loop past one ball.
"""
import json
import os
import re
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
import yaml

from bagtable import BALL_SCENE, read_ros2_messages, topic_counts
from cbf_filter.tools import bag as bagmod

# The recorder and replay tests start rclpy processes (child code below).
pytestmark = pytest.mark.ros


N_MSGS = 150  # per topic, 50 Hz -> 3 s
JOINTS = [f'joint_{i}' for i in range(1, 8)]
STATE_TOPIC = '/joint_states'
NOMINAL_TOPIC = '/filter_node/nominal_command'
RUN_BAG = [sys.executable, '-c',
           'import sys; from cbf_filter.tools.bag import main; sys.exit(main(sys.argv[1], sys.argv[2:]))']


def position(k, i):
    return 0.001 * k + 0.1 * i


def nominal(k, i):
    return -0.5 * k + i / 8.0


PUBLISHER = textwrap.dedent(f'''
    import sys, time
    import rclpy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    rclpy.init()
    node = rclpy.create_node('bag_test_publisher')
    ps = node.create_publisher(JointState, {STATE_TOPIC!r}, 10)
    pn = node.create_publisher(Float64MultiArray, {NOMINAL_TOPIC!r}, 10)
    # Wait until every recorder listens: then reliable delivery loses nothing.
    need = int(sys.argv[1])
    deadline = time.monotonic() + 60.0
    while (ps.get_subscription_count() < need or pn.get_subscription_count() < need) \\
            and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
    time.sleep(0.5)
    print('publishing', flush=True)
    t0 = time.monotonic()
    for k in range({N_MSGS}):
        js = JointState(name={JOINTS!r}, position=[0.001 * k + 0.1 * i for i in range(7)])
        js.header.stamp.sec, js.header.stamp.nanosec = 1000 + k, 250
        ps.publish(js)
        pn.publish(Float64MultiArray(data=[-0.5 * k + i / 8.0 for i in range(7)]))
        time.sleep(max(0.0, t0 + (k + 1) / 50.0 - time.monotonic()))
    time.sleep(0.5)
    print('done', flush=True)
    node.destroy_node()
    rclpy.shutdown()
''')

SUBSCRIBER = textwrap.dedent(f'''
    import json, sys, time
    import rclpy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    got = []
    rclpy.init()
    node = rclpy.create_node('bag_test_subscriber')
    node.create_subscription(JointState, {STATE_TOPIC!r},
                             lambda m: got.append(('s', list(m.position), m.header.stamp.sec)), 100)
    node.create_subscription(Float64MultiArray, {NOMINAL_TOPIC!r},
                             lambda m: got.append(('n', list(m.data), 0)), 100)
    print('ready', flush=True)
    deadline, last = time.monotonic() + 30.0, None
    while time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
        if got and last is None:
            last = time.monotonic()
        if got and len(got) >= int(sys.argv[1]):
            break
    print(json.dumps(got))
    node.destroy_node()
    rclpy.shutdown()
''')


def _popen(args):
    return subprocess.Popen(args, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=os.environ.copy())


def _run(args, timeout=60):
    return subprocess.run(args, stdin=subprocess.DEVNULL, capture_output=True, text=True,
                          env=os.environ.copy(), timeout=timeout)


def _kill(*procs):
    for p in procs:
        if p.poll() is None:
            p.kill()
        try:
            p.communicate(timeout=10)
        except Exception:
            pass


def _one_line_error(proc):
    """Exit 2 with a single line on stderr (argparse usage lines aside) and no traceback."""
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    assert 'Traceback' not in proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip() and not ln.startswith('usage:')]
    lines = [ln for ln in lines if not ln.startswith('warning:')]
    assert len(lines) == 1, proc.stderr
    return lines[0]


def _reader_counts(path):
    counts = {}
    for m in read_ros2_messages(str(path)):
        counts[m.channel.topic] = counts.get(m.channel.topic, 0) + 1
    return counts


# ------------------------------------------------------------------ record
@pytest.fixture(scope='module')
def recorded(tmp_path_factory):
    """One publisher run, recorded twice: a clean (SIGINT) and a killed (SIGKILL) recorder."""
    d = tmp_path_factory.mktemp('rec')
    clean, killed = d / 'run.mcap', d / 'killed.mcap'
    rec = _popen(RUN_BAG + ['record', str(clean)])
    rec_k = _popen(RUN_BAG + ['record', str(killed), '--topics', STATE_TOPIC, NOMINAL_TOPIC])
    pub = _popen([sys.executable, '-c', PUBLISHER, '2'])
    try:
        line = pub.stdout.readline()
        assert line.strip() == 'publishing', pub.stderr.read() if pub.poll() is not None else line
        time.sleep(2.2)
        rec_k.send_signal(signal.SIGKILL)
        pub_out, pub_err = pub.communicate(timeout=20)
        assert pub.returncode == 0, pub_err
        rec.send_signal(signal.SIGINT)
        out, err = rec.communicate(timeout=20)
        rec_k.communicate(timeout=10)
    finally:
        _kill(rec, rec_k, pub)
    assert rec.returncode == 0, err
    return clean, killed, out, err


def test_record_reads_back_with_mcap_ros2(recorded):
    path, _, out, _ = recorded
    counts = _reader_counts(path)
    assert counts == {STATE_TOPIC: N_MSGS, NOMINAL_TOPIC: N_MSGS}
    printed = topic_counts(out)
    assert {t: c for t, c in printed.items() if c} == counts  # summary == what a reader finds
    assert printed['/filter_node/filtered_command'] == 0  # listed, never published
    assert f'recorded {2 * N_MSGS} messages' in out
    ks = {STATE_TOPIC: [], NOMINAL_TOPIC: []}
    for m in read_ros2_messages(str(path)):
        assert m.schema.encoding == 'ros2msg' and m.channel.message_encoding == 'cdr'
        msg = m.ros_msg
        if m.channel.topic == STATE_TOPIC:
            assert m.schema.name == 'sensor_msgs/msg/JointState'
            k = msg.header.stamp.sec - 1000
            assert list(msg.name) == JOINTS
            assert list(msg.position) == [position(k, i) for i in range(7)]  # exact
            assert m.publish_time_ns == (1000 + k) * 10**9 + 250  # the header stamp
        else:
            assert m.schema.name == 'std_msgs/msg/Float64MultiArray'
            k = round(-2 * msg.data[0])
            assert list(msg.data) == [nominal(k, i) for i in range(7)]
        ks[m.channel.topic].append(k)
    assert ks[STATE_TOPIC] == list(range(N_MSGS))  # every message, in order
    assert ks[NOMINAL_TOPIC] == list(range(N_MSGS))
    # log_time is the receive time: about 50 Hz over ~3 s
    times = [m.log_time_ns for m in read_ros2_messages(str(path), topics=[STATE_TOPIC])]
    assert 2.0 < (times[-1] - times[0]) / 1e9 < 6.0


def test_bag_info(recorded):
    path = recorded[0]
    r = _run(RUN_BAG + ['bag-info', str(path)])
    assert r.returncode == 0, r.stderr
    assert 'state:     complete' in r.stdout
    assert f'messages:  {2 * N_MSGS}' in r.stdout
    counts = topic_counts(r.stdout)
    assert counts == {STATE_TOPIC: N_MSGS, NOMINAL_TOPIC: N_MSGS}
    assert 'sensor_msgs/msg/JointState' in r.stdout and 'Hz' in r.stdout


def test_killed_recorder_leaves_readable_chunks(recorded):
    _, killed, _, _ = recorded
    # mcap's own linear reader gets the complete chunks before the torn end.
    from mcap.stream_reader import StreamReader
    from mcap.records import Message
    n = 0
    with open(killed, 'rb') as f:
        try:
            for rec in StreamReader(f).records:
                n += isinstance(rec, Message)
        except Exception:
            pass
    assert n > 0
    r = _run(RUN_BAG + ['bag-info', str(killed)])
    line = _one_line_error(r)
    assert 'truncated' in line
    assert 'TRUNCATED' in r.stdout
    assert sum(topic_counts(r.stdout).values()) == n
    r = _run(RUN_BAG + ['replay', str(killed)])
    assert 'allow-truncated' in _one_line_error(r)


def test_truncated_and_corrupt_files(recorded, tmp_path):
    data = recorded[0].read_bytes()
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(data[:int(0.6 * len(data))])
    r = _run(RUN_BAG + ['bag-info', str(cut)])
    assert 'truncated' in _one_line_error(r)
    assert sum(topic_counts(r.stdout).values()) < 2 * N_MSGS
    assert 'truncated' in _one_line_error(_run(RUN_BAG + ['refilter', str(cut)]))
    # The readable part has no filtered commands: a bag without the needed topics.
    r = _run(RUN_BAG + ['refilter', str(cut), '--allow-truncated'])
    assert '/filter_node/filtered_command' in _one_line_error(r)
    junk = tmp_path / 'junk.mcap'
    junk.write_bytes(b'not a bag at all' * 10)
    assert 'not an MCAP file' in _one_line_error(_run(RUN_BAG + ['bag-info', str(junk)]))
    # A flipped byte inside a chunk: the summary is intact, the CRC is not.
    from mcap.reader import SeekingReader
    with open(recorded[0], 'rb') as f:
        chunk = SeekingReader(f).get_summary().chunk_indexes[0]
    bad = bytearray(data)
    bad[chunk.chunk_start_offset + chunk.chunk_length - 20] ^= 0xFF
    (tmp_path / 'bad.mcap').write_bytes(bytes(bad))
    _one_line_error(_run(RUN_BAG + ['bag-info', str(tmp_path / 'bad.mcap')]))
    assert 'no such file' in _one_line_error(
        _run(RUN_BAG + ['bag-info', str(tmp_path / 'missing.mcap')]))


def test_type_not_installed(tmp_path, capsys):
    p = tmp_path / 'alien.mcap'
    with bagmod.BagWriter(p) as w:
        cid = w.add_channel('/alien', 'alien_msgs/msg/Thing', 'float64 x\n')
        w.write(cid, b'\x00\x01\x00\x00' + bytes(8), 1)
    assert bagmod.main('bag-info', [str(p)]) == 0
    assert bagmod.main('replay', [str(p)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "'alien_msgs/msg/Thing' is not installed" in err[0]
    with pytest.raises(bagmod.BagError, match='not installed'):
        bagmod.message_definition('alien_msgs/msg/Thing')


# ------------------------------------------------------------------ replay
def test_replay_into_subscriber(recorded):
    path = recorded[0]
    sub = _popen([sys.executable, '-c', SUBSCRIBER, str(2 * N_MSGS)])
    try:
        assert sub.stdout.readline().strip() == 'ready'
        r = _run(RUN_BAG + ['replay', str(path), '--rate', '3', '--delay', '0.5',
                            '--wait-for-subscribers', '15'], timeout=40)
        assert r.returncode == 0, r.stderr
        assert topic_counts(r.stdout) == {STATE_TOPIC: N_MSGS, NOMINAL_TOPIC: N_MSGS}
        out, err = sub.communicate(timeout=30)
    finally:
        _kill(sub)
    got = json.loads(out.strip().splitlines()[-1])
    states = [g for g in got if g[0] == 's']
    noms = [g for g in got if g[0] == 'n']
    assert [g[2] - 1000 for g in states] == list(range(N_MSGS))  # count and order
    assert all(g[1] == [position(g[2] - 1000, i) for i in range(7)] for g in states)
    assert [g[1] for g in noms] == [[nominal(k, i) for i in range(7)] for k in range(N_MSGS)]


def test_replay_topic_filter_errors(recorded):
    r = _run(RUN_BAG + ['replay', str(recorded[0]), '--topics', '/nope'])
    assert '/nope' in _one_line_error(r)
    r = _run(RUN_BAG + ['replay', str(recorded[0]), '--rate', '0'])
    _one_line_error(r)


# ---------------------------------------------------------------- refilter
SCENE = BALL_SCENE
TICKS = 120
RATE = 100.0
HELD = range(100, 110)  # ticks the "node" held at zero (stale input)


@pytest.fixture(scope='module')
def synthetic(tmp_path_factory):
    """A bag as filter_node would record it: inputs, then the tick's filtered
    command and status, from a closed loop (q += u dt) past the ball."""
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    from cbf_filter.core.paths import default_urdf
    from cbf_filter.core.robot.model import Robot
    from cbf_filter.core.filter.safety_filter import FilterConfig, SafetyFilter
    from cbf_filter.core.obstacles.scene import scene_from_dict

    d = tmp_path_factory.mktemp('syn')
    scene_file = d / 'ball.yaml'
    scene_file.write_text(yaml.safe_dump(SCENE))
    robot = Robot.from_file(default_urdf())
    filt = SafetyFilter(robot, scene_from_dict(SCENE), FilterConfig(kappa=100.0))
    q = np.array(SCENE['start'])
    goal = np.array(SCENE['waypoints'][0])
    path = d / 'syn.mcap'
    paths = {}
    t0 = 1_700_000_000 * 10**9
    labels = ['state', 'time', 'h']
    with bagmod.BagWriter(path) as w:
        cs = w.add_channel(STATE_TOPIC, 'sensor_msgs/msg/JointState')
        cn = w.add_channel(NOMINAL_TOPIC, 'std_msgs/msg/Float64MultiArray')
        cf = w.add_channel('/filter_node/filtered_command', 'std_msgs/msg/Float64MultiArray')
        cst = w.add_channel('/filter_node/status', 'std_msgs/msg/Float64MultiArray')
        for k in range(TICKS):
            tk = t0 + int(k * 1e9 / RATE)
            u_nom = np.clip(2.0 * (goal - q), -0.8, 0.8)
            js = JointState(name=list(reversed(JOINTS)), position=list(reversed(q.tolist())))
            w.write(cs, serialize_message(js), tk)
            w.write(cn, serialize_message(Float64MultiArray(data=u_nom.tolist())), tk + 10**6)
            t = 0.5 + k / RATE
            if k in HELD:  # like the node on stale input: zero, step() not called
                u, code, h = np.zeros(7), 4.0, float('nan')
            else:
                res = filt.step(q, u_nom, t)
                paths[res.path] = paths.get(res.path, 0) + 1
                u, code, h = res.u, 1.0, res.h
            # Under load the status may be received before the command.
            lag = -2 * 10**6 if k % 7 == 0 else 1000
            w.write(cf, serialize_message(Float64MultiArray(data=u.tolist())), tk + 3 * 10**6)
            st = Float64MultiArray(data=[code, t, h])
            st.layout.dim = [MultiArrayDimension(label=lab, size=1, stride=1) for lab in labels]
            w.write(cst, serialize_message(st), tk + 3 * 10**6 + lag)
            q = q + u / RATE
    assert paths.get('constructed', 0) > 20, paths  # the filter is active
    return path, scene_file


def test_refilter_same_parameters_reproduces(synthetic, tmp_path, capsys):
    path, scene = synthetic
    out, report = tmp_path / 'refiltered.mcap', tmp_path / 'report.png'
    # In-process (the heavy imports are paid once); the CLI path is the same main().
    assert bagmod.main('refilter', [str(path), '--scene', str(scene), '--kappa', '100',
                                    '--out', str(out), '--report', str(report)]) == 0
    stdout = capsys.readouterr().out
    assert re.search(rf'beyond tolerance: 0 of {TICKS} ticks', stdout), stdout
    assert re.search(r'max \|diff\|:\s+0\.000e\+00', stdout), stdout
    assert f'({len(HELD)} held at zero' in stdout and '; 0 not compared' in stdout
    assert report.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    counts = _reader_counts(out)
    assert counts['/filter_node/filtered_command_refiltered'] == TICKS
    assert counts[STATE_TOPIC] == TICKS
    rec = [list(m.ros_msg.data) for m in read_ros2_messages(
        str(out), topics=['/filter_node/filtered_command'])]
    ref = [list(m.ros_msg.data) for m in read_ros2_messages(
        str(out), topics=['/filter_node/filtered_command_refiltered'])]
    assert ref == rec


def test_refilter_other_kappa_differs(synthetic, capsys):
    path, scene = synthetic
    # --check: exit 1 when differences are found
    assert bagmod.main('refilter', [str(path), '--scene', str(scene), '--kappa', '10',
                                    '--check']) == 1
    stdout = capsys.readouterr().out
    m = re.search(r'beyond tolerance: (\d+) of (\d+) ticks', stdout)
    assert m and int(m.group(2)) == TICKS and int(m.group(1)) > 0, stdout


def test_refilter_in_process_and_missing_topics(synthetic, tmp_path, capsys):
    path, scene = synthetic
    assert bagmod.main('refilter', [str(path), '--scene', str(scene),
                                    '--method', 'passthrough']) == 0
    out = capsys.readouterr().out
    assert int(re.search(r'beyond tolerance: (\d+)', out).group(1)) > 0
    # A bag with only joint states.
    p = tmp_path / 'states_only.mcap'
    with bagmod.BagWriter(p) as w:
        from rclpy.serialization import serialize_message
        from sensor_msgs.msg import JointState
        cid = w.add_channel(STATE_TOPIC, 'sensor_msgs/msg/JointState')
        w.write(cid, serialize_message(JointState(name=JOINTS, position=[0.0] * 7)), 5)
    assert bagmod.main('refilter', [str(p)]) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if not ln.startswith('warning')]
    assert len(err) == 1 and 'no messages on /filter_node/nominal_command' in err[0]
    assert bagmod.main('refilter', [str(path), '--set', 'bogus=1']) == 2
    assert bagmod.main('refilter', [str(path), '--kappa', '-1']) == 2
