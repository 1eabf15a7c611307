"""Issue 15: bags that explain themselves and re-run every tick exactly.

* Offline (fast): a bag written here the way filter_node and ``cbf-filter
  record`` write one — tick records (``~/tick_input``), the run_info on its
  topic only (as ``ros2 bag record`` would keep it, no MCAP metadata), an
  obstacle marker logged *before* the tick the node applied it at, a
  configuration change mid-run announced *after* its first tick, stale
  ticks. ``refilter`` with no option reproduces every tick bit for bit; a bag
  without tick records or run_info still works through the options, with
  one line saying what is missing.
* Live: ``demo --record`` (``demo.run``, the CLI's code) with a run-time
  change of kappa and velocity_scale (both strengthen the filter) half-way;
  then ``refilter BAG --check`` with no option, the metadata and attachments
  through mcap's reader, mcap-ros2-support and a reader of the MCAP records
  written here from the specification, and ``bag-info``.
"""
import dataclasses
import json
import math
import re
import struct
import subprocess
import sys
import zlib

import numpy as np
import pytest
import yaml

from bagtable import BALL_SCENE, JOINTS, refilter_figures
from cbf_filter.tools import bag as bagmod
from cbf_filter.core.filter import runinfo

SCENE = dict(BALL_SCENE, name='run_test_ball')
TICKS, RATE = 140, 100.0
MARKER_TICK = 31      # the node applies the marker before this tick ...
CHANGE_TICK = 60      # ... and kappa 100 -> 40 before this one
HELD = range(100, 104)
DEADLINE = (20, 21, 75, 120)  # the node ran out of time (state deadline): replayed as such
TOL = 1e-9


def _tick_msg(values, n):
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension
    msg = Float64MultiArray(data=[float(v) for v in values])
    msg.layout.dim = [MultiArrayDimension(label=k, size=s, stride=s)
                      for k, s in runinfo.tick_layout(n)]
    return msg


@pytest.fixture(scope='module')
def synthetic(tmp_path_factory):
    """A bag as the node and a recorder would leave it (see the docstring)."""
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray, String
    from visualization_msgs.msg import MarkerArray

    from cbf_filter.core.obstacles.scene.updates import SceneUpdater
    from cbf_filter.core.filter.states import STATE_CODES
    from cbf_filter.nodes.markers import marker_updates
    from cbf_filter.core.paths import default_urdf
    from cbf_filter.core.robot.model import Robot
    from cbf_filter.core.filter.safety_filter import FilterConfig, SafetyFilter
    from cbf_filter.core.obstacles.scene import scene_from_dict
    from rosproc import sphere_marker

    d = tmp_path_factory.mktemp('run')
    scene_file = d / 'ball.yaml'
    scene_file.write_text(yaml.safe_dump(SCENE))
    robot = Robot.from_file(default_urdf())
    scene = scene_from_dict(SCENE, source=str(scene_file))
    filt = SafetyFilter(robot, scene, FilterConfig(kappa=100.0))
    n = robot.n
    markers = SceneUpdater(scene, 256)
    # A second ball beside the path, applied by the node before MARKER_TICK.
    array = MarkerArray(markers=[sphere_marker(1, (0.55, -0.05, 0.45), (0.06, 0.06, 0.06),
                                               ns='live')])

    def info(version, tick, config):
        return runinfo.make_run_info(
            runinfo.RunStamp('/filter_node', version, tick, 0),
            parameters={'scene_file': str(scene_file), 'kappa': config.kappa,
                        'max_obstacles': 256},
            filter_config=dataclasses.asdict(config), robot=robot,
            scene=scene, scene_text=scene_file.read_text(),
            topics={'state': '/joint_states', 'nominal': '/filter_node/nominal_command',
                    'obstacles': '/obstacles', 'filtered_command': '/arm/commands',
                    'status': '/filter_node/status', 'tick_input': '/filter_node/tick_input',
                    'run_info': '/filter_node/run_info'})

    q = np.array(SCENE['start'])
    goal = np.array(SCENE['waypoints'][0])
    path = d / 'run.mcap'
    t0 = 1_700_000_000 * 10**9
    version, paths = 0, {}
    with bagmod.BagWriter(path) as w:
        cs = w.add_channel('/joint_states', 'sensor_msgs/msg/JointState')
        cn = w.add_channel('/filter_node/nominal_command', 'std_msgs/msg/Float64MultiArray')
        cf = w.add_channel('/arm/commands', 'std_msgs/msg/Float64MultiArray')
        ct = w.add_channel('/filter_node/tick_input', 'std_msgs/msg/Float64MultiArray')
        ci = w.add_channel('/filter_node/run_info', 'std_msgs/msg/String')
        co = w.add_channel('/obstacles', 'visualization_msgs/msg/MarkerArray')
        w.write(ci, serialize_message(String(data=runinfo.encode(info(0, 0, filt.config)))), t0)
        for k in range(TICKS):
            tk = t0 + int((k + 1) * 1e9 / RATE)
            u_nom = np.clip(2.0 * (goal - q), -0.8, 0.8)
            w.write(cs, serialize_message(JointState(name=JOINTS, position=q.tolist())),
                    tk - 4 * 10**6)
            w.write(cn, serialize_message(Float64MultiArray(data=u_nom.tolist())),
                    tk - 3 * 10**6)
            if k == MARKER_TICK - 2:  # logged two ticks before the node applied it
                w.write(co, serialize_message(array), tk + 10**6)
            if k == MARKER_TICK:  # the node's on_obstacles
                markers.apply(marker_updates(array.markers, scene.frame))
                scene = markers.scene
                filt.set_scene(scene)
            if k == CHANGE_TICK:  # the node's on_set, then ~/run_info at the tick
                filt.update_config(kappa=40.0)
                version = 1
            u_prev = filt.last_command
            t, q_age, horizon = 0.5 + k / RATE, 0.001 * (k % 4), 0.015
            kept = np.full(runinfo.barrier_size(n), np.nan)
            if k in HELD:  # stale input: zero, step() not called
                state, u, q_used = 4, np.zeros(n), np.full(n, np.nan)
                q_age = horizon = float('nan')
            else:
                res = filt.step(q, u_nom, t, q_age, horizon,
                                deadline=-math.inf if k in DEADLINE else math.inf)
                paths[res.path] = paths.get(res.path, 0) + 1
                state, u, q_used = STATE_CODES[res.path], res.u, res.q_used
                if res.kept_from is not None:  # (the node records the barrier it kept)
                    kept = res.kept_from.to_vector()
                    paths['kept'] = paths.get('kept', 0) + 1
            filt.record_command(u)
            rec = [k, state, t, q_age, horizon, filt.scene.version, version,
                   *q, *u_nom, *u_prev, *q_used, *u, *np.full(2 + 3 * n, np.nan), *kept]
            w.write(cf, serialize_message(Float64MultiArray(data=u.tolist())), tk)
            w.write(ct, serialize_message(_tick_msg(rec, n)), tk + 10**5)
            if k == CHANGE_TICK:  # received after the tick's record
                w.write(ci, serialize_message(String(data=runinfo.encode(
                    info(1, k, filt.config)))), tk + 2 * 10**6)
            q = q + u / RATE
    assert paths.get('constructed', 0) > 20, paths  # the filter is active
    assert paths.get('deadline', 0) == len(DEADLINE), paths
    assert paths.get('kept', 0) > 0, paths  # ticks that kept the previous barrier
    return path, scene_file


def test_synthetic_refilter_without_options_is_exact(synthetic, tmp_path, capsys):
    path, _ = synthetic
    out = tmp_path / 'out.mcap'
    assert bagmod.main('refilter', [str(path), '--check', '--tolerance', str(TOL),
                                    '--out', str(out)]) == 0
    cap = capsys.readouterr()
    f = refilter_figures(cap.out)
    assert f['compared'] == TICKS and f['max'] == 0.0 and f['beyond'] == 0, cap.out
    assert f['uncompared'] == 'none', cap.out
    assert 'from the bag\'s topic /filter_node/run_info' in cap.out
    assert f'{len(HELD)} held at zero' in cap.out
    assert f'{TICKS} of the {TICKS} recorded ticks\' commands are, in order, among' in cap.out
    assert f"equals the node's on {TICKS - len(HELD)} of the {TICKS - len(HELD)} ticks" in cap.out
    assert 'scene run_test_ball (2 obstacles at the end)' in cap.out
    assert 'warning' not in cap.err, cap.err
    # The copy carries the refiltered commands next to the recorded ones.
    from mcap.reader import make_reader
    with open(out, 'rb') as fh:
        summary = make_reader(fh).get_summary()
    counts = {summary.channels[c].topic: k
              for c, k in summary.statistics.channel_message_counts.items()}
    assert counts['/arm/commands_refiltered'] == counts['/arm/commands'] == TICKS


def test_synthetic_changes_are_needed(synthetic, capsys):
    """The marker and the configuration change matter: without either, the
    ticks after them differ."""
    path, _ = synthetic
    # Overriding kappa with the start value undoes the mid-run change.
    assert bagmod.main('refilter', [str(path), '--check', '--kappa', '100']) == 1
    assert refilter_figures(capsys.readouterr().out)['beyond'] > 0
    # Without the markers the second ball is never there.
    assert bagmod.main('refilter', [str(path), '--check', '--obstacles-topic', '/none']) == 1
    cap = capsys.readouterr()
    assert refilter_figures(cap.out)['beyond'] > 0
    assert re.search(r'\d+ ticks name an obstacle set version that the recorded markers on '
                     r'/none do not reach', cap.err), cap.err
    # Without the tick records (old bags): the options, the log-time pairing,
    # and one line saying what is missing. Without --check, 1 is only an
    # internal error (refilter_bag.main): it must be 0.
    assert bagmod.main('refilter', [str(path), '--tick-topic', '/none']) == 0
    cap = capsys.readouterr()
    lines = [ln for ln in cap.err.splitlines() if 'no tick records (/none)' in ln]
    assert len(lines) == 1 and 'paired with the inputs by log time' in lines[0], cap.err


def test_old_bag_says_what_is_missing(tmp_path, capsys):
    """A bag of the old recorder (or ``ros2 bag record`` of a node without
    ~/run_info): the options work as before, one line names what is missing."""
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    p = tmp_path / 'old.mcap'
    with bagmod.BagWriter(p) as w:
        cs = w.add_channel('/joint_states', 'sensor_msgs/msg/JointState')
        cn = w.add_channel('/filter_node/nominal_command', 'std_msgs/msg/Float64MultiArray')
        cf = w.add_channel('/filter_node/filtered_command', 'std_msgs/msg/Float64MultiArray')
        for k in range(5):
            w.write(cs, serialize_message(JointState(name=JOINTS, position=[0.1] * 7)), 10 * k + 1)
            w.write(cn, serialize_message(Float64MultiArray(data=[0.0] * 7)), 10 * k + 2)
            w.write(cf, serialize_message(Float64MultiArray(data=[0.0] * 7)), 10 * k + 3)
    assert bagmod.main('refilter', [str(p), '--method', 'passthrough']) == 0
    cap = capsys.readouterr()
    missing = [ln for ln in cap.err.splitlines() if 'has no run_info' in ln]
    assert len(missing) == 1 and 'no tick records' in missing[0], cap.err
    assert bagmod.main('bag-info', [str(p)]) == 0
    assert 'no run_info of a filter node' in capsys.readouterr().out


# ------------------------------------------------------------------- live
CHANGE = {'kappa': 50.0, 'velocity_scale': 0.8}
ARM_CMD = '/filter_node/filtered_command'  # the demo's trajectory route leaves it as it is


@pytest.fixture(scope='module')
def live(tmp_path_factory):
    from cbf_filter.tools.demo import DemoSetup, run
    d = tmp_path_factory.mktemp('live')
    res = run('one_ball', 'sampled_cbf', duration=7.0, out_dir=d, progress=False,
              record=str(d / 'run.mcap'), setup=DemoSetup(param_changes=[(2.5, CHANGE)]))
    logs = {k: open(p).read()[-2000:] for k, p in res.logs.items()}
    assert not res.error, (res.error, logs)
    assert res.param_results and all(ok for _, ok, _ in res.param_results), res.param_results
    return d / 'run.mcap'


def _ticks(path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    out = []
    with open(path, 'rb') as fh:
        for _, _, _, msg in make_reader(fh, decoder_factories=[DecoderFactory()]) \
                .iter_decoded_messages(topics=['/filter_node/tick_input']):
            layout = [(dm.label, dm.size) for dm in msg.layout.dim]
            out.append(runinfo.decode_tick(layout, list(msg.data)))
    return out


def test_live_refilter_without_options_is_exact(live, capsys):
    recs = _ticks(live)
    assert len(recs) > 100  # (fewer than 100 Hz x 7 s on a loaded machine)
    versions = sorted({int(r['config_version']) for r in recs})
    assert versions == [0, 1], versions  # the change reached the filter mid-run
    first = next(i for i, r in enumerate(recs) if r['config_version'] == 1)
    assert 10 < first < len(recs) - 10, (first, len(recs))
    from cbf_filter.core.paths import default_urdf
    from cbf_filter.core.robot.model import Robot
    vmax = Robot.from_file(default_urdf()).velocity
    after = np.array([r['u'] for r in recs if r['config_version'] == 1])
    assert np.all(np.abs(after) <= 0.8 * vmax + 1e-12)  # velocity_scale 0.8 in force

    assert bagmod.main('refilter', [str(live), '--check', '--tolerance', str(TOL)]) == 0
    out = capsys.readouterr().out
    f = refilter_figures(out)
    assert f['compared'] == len(recs) and f['max'] <= TOL and f['beyond'] == 0, out
    # Every tick of the node is compared, or the reason is stated.
    last = int(max(r['tick'] for r in recs))
    stated = sum(int(x) for x in re.findall(r'(\d+) ticks (?:before the recording started|'
                                            r'missing in the bag)', f['uncompared']))
    assert f['compared'] + stated == last + 1, out
    assert f['uncompared'] == 'none' or stated, out
    assert '2 configuration versions' in out and 'node /filter_node' in out
    m = re.search(r'(\d+) of the (\d+) recorded ticks\' commands are, in order, among the '
                  rf'(\d+) messages on {ARM_CMD}', out)
    assert m and int(m.group(1)) == int(m.group(2)) == len(recs), out
    assert re.search(r"q_used\) equals the node's on (\d+) of the \1 ticks", out), out
    # Changed parameters: the difference per tick, as before.
    assert bagmod.main('refilter', [str(live), '--check', '--set', 'velocity_scale=0.5']) == 1
    assert refilter_figures(capsys.readouterr().out)['beyond'] > 0


def _spec_records(path):
    """(opcode, body) of every top-level record, read by the MCAP spec
    (https://mcap.dev/spec): magic, then opcode u8, length u64, body."""
    data = path.read_bytes()
    magic = b'\x89MCAP0\r\n'
    assert data[:8] == magic and data[-8:] == magic
    i, out = 8, []
    while i < len(data) - 8:
        op, n = struct.unpack_from('<BQ', data, i)
        out.append((op, data[i + 9: i + 9 + n]))
        i += 9 + n
    return out


def _spec_string(b, i):
    n, = struct.unpack_from('<I', b, i)
    return b[i + 4: i + 4 + n].decode(), i + 4 + n


def _spec_metadata(body):
    name, i = _spec_string(body, 0)
    size, = struct.unpack_from('<I', body, i)
    i, end, md = i + 4, i + 4 + size, {}
    while i < end:
        k, i = _spec_string(body, i)
        v, i = _spec_string(body, i)
        md[k] = v
    return name, md


def _spec_attachment(body):
    log_time, create_time = struct.unpack_from('<QQ', body, 0)
    name, i = _spec_string(body, 16)
    media, i = _spec_string(body, i)
    n, = struct.unpack_from('<Q', body, i)
    data = body[i + 8: i + 8 + n]
    crc, = struct.unpack_from('<I', body, i + 8 + n)
    assert crc == 0 or crc == zlib.crc32(body[: i + 8 + n])
    return name, media, data


def test_live_metadata_and_attachments(live):
    from cbf_filter.core.paths import default_urdf
    from cbf_filter.core.robot.model import Robot
    robot = Robot.from_file(default_urdf())
    urdf = robot.urdf_xml  # the text the node loaded (the file, as read_xml reads it)
    # 1. The independent reader (top-level Metadata 0x0C and Attachment 0x09 records).
    recs = _spec_records(live)
    md = [_spec_metadata(b) for op, b in recs if op == 0x0C]
    att = {a[0]: a for a in (_spec_attachment(b) for op, b in recs if op == 0x09)}
    runs = [m for name, m in md if name == runinfo.METADATA_NAME]
    assert [r['version'] for r in runs] == ['0', '1'], [r.get('version') for r in runs]
    assert runs[0]['robot.name'] == 'gen3' and runs[0]['scene.name'] == 'one_ball'
    assert runs[0]['topic.filtered_command'] == ARM_CMD
    assert runs[0]['topic.state'] == '/joint_states'
    assert json.loads(runs[0]['param.kappa']) == 100.0
    assert json.loads(runs[1]['param.kappa']) == 50.0
    assert json.loads(runs[1]['filter.velocity_scale']) == 0.8
    assert att['robot_description.urdf'][1:] == ('application/xml', urdf.encode())
    assert att['robot_description_semantic.srdf'][2] == robot.srdf_xml.encode()
    assert b'one_ball' in att['scene.yaml'][2]
    changes = [m for name, m in md if name == runinfo.PARAMETER_CHANGE_METADATA]
    got = {k: json.loads(v) for m in changes if m['node'] == '/filter_node'
           for k, v in m.items() if k.startswith('param.')}
    assert got == {f'param.{k}': v for k, v in CHANGE.items()}, changes
    # 2. mcap's reader: the same records through the summary's indexes.
    from mcap.reader import make_reader
    with open(live, 'rb') as fh:
        r = make_reader(fh)
        md2 = [(m.name, dict(m.metadata)) for m in r.iter_metadata()]
        att2 = {a.name: a.data for a in r.iter_attachments()}
    assert md2 == md and att2 == {k: v[2] for k, v in att.items()}
    # 3. mcap-ros2-support: the run_info and tick records as ROS messages.
    from mcap_ros2.decoder import DecoderFactory
    with open(live, 'rb') as fh:
        infos = [runinfo.decode(msg.data) for _, _, _, msg in make_reader(
            fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
                topics=['/filter_node/run_info'])]
    assert [i['version'] for i in infos] == [0, 1]
    assert infos[0]['robot']['urdf'] == urdf
    assert runinfo.to_metadata(infos[0]) == runs[0]


def test_live_bag_info(live):
    r = subprocess.run([sys.executable, '-m', 'cbf_filter.tools.cli', 'bag-info', str(live)],
                       stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    out = r.stdout
    print(out)
    assert re.search(r'^robot:\s+gen3, 7 joints', out, re.M), out
    assert re.search(r'^scene:\s+one_ball, 1 obstacles', out, re.M), out
    assert re.search(rf'^  filtered command \(output\)\s+{ARM_CMD} \(\d+ messages\)', out, re.M)
    assert re.search(r'^  tick records\s+/filter_node/tick_input \(\d+ messages\)', out, re.M)
    assert re.search(r'^  kappa = 100\.0$', out, re.M) and re.search(r'^  rate_hz = 100\.0$',
                                                                    out, re.M)
    assert re.search(r'configuration version 1 from tick \d+: kappa 100\.0 -> 50\.0, '
                     r'velocity_scale 1\.0 -> 0\.8', out), out
    assert re.search(r'parameter event at .*: /filter_node .*kappa = 50\.0', out), out
    assert 'robot_description.urdf (application/xml' in out
