"""Issue 5 end to end on a live run: record the demo, read it back, replay it
into a fresh filter_node, refilter it offline.

Real processes and real DDS. The demo (``cbf_filter.tools.demo.run``) runs its three
nodes and its ``cbf-filter record`` subprocess on a free domain of its own; the
replay stage (a fresh filter_node, a recorder, ``cbf-filter replay``) runs on
the isolated domain of conftest.py.

What a live run can and cannot reproduce
----------------------------------------
* The demo (trajectory route) remaps the filter's ``~/filtered_trajectory``
  to the arm's ``/joint_trajectory_controller/joint_trajectory`` (demo.py);
  ``/filter_node/filtered_command`` (the velocity array with its expiry) is
  recorded as published. ``/obstacles`` and the velocity-route topics are
  never published in the demo. Every other default topic is there.
* The demo's recorder sees a topic only once it has a publisher and polls
  for new ones every 0.5 s after its first 2 s, while the follower starts
  late: the first ~0.5-1 s of nominal commands is usually not in the bag (the
  node had them: its commands and status of those ticks are). Replayed, the
  fresh node therefore starts ticking at the first *recorded* nominal; the
  comparison starts there.
* Replay is open loop and live, on the bag's clock: ``replay --clock``
  publishes the recorded time on ``/clock`` and the fresh node runs on
  ``use_sim_time``, so the replayed stamps are on the clock it reads (the
  node judges every stamp on its own clock: docs/safety.md, "Clocks"). It
  predicts the state over the measurement's age (arrival time plus
  header-stamp lag, on that clock), uses
  its own measured tick periods for the horizon, its timer has its own phase
  against the replayed inputs, and its sampler is keyed by its own tick
  times, not the original node's. Exact reproduction is impossible; the fast-path ticks
  (u = clipped nominal) agree, the constructed ones agree to a few 0.01 rad/s
  (docs/benchmarks.md, "Single measurements"). Stated tolerance (asserted): median
  < 0.05 rad/s, 95th percentile < 0.15 rad/s, mean per-joint |diff| < 0.02
  rad/s, constructed-tick median < 0.25 x the median correction; every
  replayed command finite and inside the velocity limits.
* ``refilter`` of the live bag with no option is exact: the node records
  every tick's inputs (``~/tick_input``) and what ran (``~/run_info``, kept
  as MCAP metadata and attachments by the recorder), so refilter takes the
  robot, scene, parameters and topic roles from the bag and re-runs each
  tick with what the node had (issue 15; before, pairing the inputs with the
  ticks by log time left some ticks off by up to 0.62 rad/s). Asserted:
  every tick record compared, max |diff| <= 1e-9 rad/s, ``--check`` exit 0.
* A different kappa (10 instead of 100) makes ``--check`` exit 1; the
  offline refiltered streams (``--out``) of both show kappa's own effect.
"""
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from bagtable import read_ros2_messages, refilter_figures, topic_counts
from cbf_filter.tools import bag as bagmod

# The whole module runs `alone` (after the two workers, in one process): the
# live replay's tolerance counts ticks matched by time between two live runs,
# and a second worker's load beside either run breaks their timing, not the
# reproduction (with the demo recorded beside the other worker, one clean clone
# matched 906 of 1 145 ticks against the 85 %). The other tests share its one
# recorded demo.
pytestmark = pytest.mark.alone

SCENE = 'one_ball'
STATE = '/joint_states'
NOMINAL = '/filter_node/nominal_command'
FILTERED = '/filter_node/filtered_command'
STATUS = '/filter_node/status'
DIAG = '/diagnostics'
ARM_CMD = FILTERED  # the demo's filtered commands (velocity array, recorded as published)
ARM_TRAJ = '/joint_trajectory_controller/joint_trajectory'  # what the demo's arm executes
# The default topics a demo run publishes (see the module docstring).
RUN_INFO, TICK_INPUT = '/filter_node/run_info', '/filter_node/tick_input'
DEMO_TOPICS = {STATE, NOMINAL, ARM_CMD, ARM_TRAJ, DIAG, STATUS, RUN_INFO, TICK_INPUT}
# The recorder follows /parameter_events once it has the filter's run_info: a
# node that declares its parameters after that (the follower, late on a loaded
# machine) lands there too. Only the demo's own nodes may publish it.
PARAM_EVENTS = '/parameter_events'
DEMO_NODES = ('/mock_arm', '/filter_node', '/waypoint_follower', '/demo_monitor', '/cbf_filter_')
TICK = 0.01  # s, rate_hz 100 in config/gen3_filter.yaml
HELD = 4  # status codes >= 4: stale, invalid (zero, not filtered) and deadline (decided by the clock)


def _series(path, topic):
    """(log times [ns], rows of data) of a Float64MultiArray topic."""
    t, v = [], []
    for m in read_ros2_messages(path, topics=[topic]):
        t.append(m.log_time_ns)
        v.append(list(m.ros_msg.data))
    return np.array(t, dtype=np.int64), np.array(v, dtype=float)


EXIT_ZEROS = 3  # filter_node's zero commands on its way out (process.ZeroOnExit), no status


def _paired_status(cmd_t, st_t, st):
    """The status row of each command: the node publishes a tick's command and
    status back to back, so they pair by order (as refilter does); the exit
    zeros come last, without status."""
    assert -2 <= len(cmd_t) - len(st_t) <= 2 + EXIT_ZEROS, (len(cmd_t), len(st_t))
    k = min(len(cmd_t), len(st_t))
    lag = np.abs(cmd_t[:k] - st_t[:k]) / 1e9
    assert np.median(lag) < TICK / 2, np.median(lag)
    return k, st[:k]


def _stop(proc, timeout=20.0):
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        return proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        return proc.communicate(timeout=10)


@pytest.fixture(scope='module')
def demo_bag(tmp_path_factory):
    from cbf_filter.tools.demo import DemoSetup, run
    d = tmp_path_factory.mktemp('demo')
    # No deadline, as in the replay's node below: the two runs then compute
    # every constructed tick whole, and the replay compares like with like. With
    # it, a loaded original answered most of its constructed ticks with the
    # deadline's step (3 constructed ticks were left in one clean-clone run,
    # too few for the constructed-tick median).
    # No acceleration limits either, here and in the replay's node: the live
    # replay's tolerance (module docstring) is the instant-velocity model's.
    # With limits each command also depends on the node's own plan (the rate
    # box is centred on the velocity the arm has at the command's start), which
    # a replay ticking at other phases does not reproduce; `refilter --check`
    # shows exactness with limits (test_bag_run, test_cloud_bag).
    res = run(SCENE, 'sampled_cbf', duration=12.0, out_dir=d, progress=False,
              record=str(d / 'run.mcap'),
              setup=DemoSetup(extra_params={'tick_budget': 0.0}, acceleration_limits=False))
    logs = {n: open(p).read()[-2000:] for n, p in res.logs.items()}
    assert not res.error, (res.error, logs)
    assert res.record == str(d / 'run.mcap')
    assert res.ticks > 300, res
    return d / 'run.mcap', res


# ----------------------------------------------------------------- 1. read
def test_demo_bag_reads_back_with_mcap_ros2(demo_bag):
    path, res = demo_bag
    from cbf_filter.nodes.status import STATUS_FIELDS
    joints = [f'joint_{i}' for i in range(1, 8)]
    counts, status_rows = {}, []
    for m in read_ros2_messages(path):
        topic, msg = m.channel.topic, m.ros_msg
        assert m.schema.encoding == 'ros2msg' and m.channel.message_encoding == 'cdr'
        counts[topic] = counts.get(topic, 0) + 1
        if topic == STATE:
            assert m.schema.name == 'sensor_msgs/msg/JointState'
            assert list(msg.name) == joints
            assert len(msg.position) == 7 and np.all(np.isfinite(msg.position))
            stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
            assert stamp > 0 and m.publish_time_ns == stamp  # the header stamp
        elif topic in (NOMINAL, ARM_CMD):
            assert m.schema.name == 'std_msgs/msg/Float64MultiArray'
            assert len(msg.data) == 7 and np.all(np.isfinite(msg.data))
        elif topic == STATUS:
            assert [dm.label for dm in msg.layout.dim] == list(STATUS_FIELDS)
            status_rows.append(np.array(msg.data, dtype=float))
        elif topic == DIAG:
            assert m.schema.name == 'diagnostic_msgs/msg/DiagnosticArray'
            assert any('filter_node' in s.name for s in msg.status)
        elif topic == PARAM_EVENTS:
            assert msg.node.startswith(DEMO_NODES), msg.node  # nothing from another domain
    assert set(counts) - {PARAM_EVENTS} == DEMO_TOPICS, sorted(counts)
    assert '/filter_node/filtered_trajectory' not in counts  # remapped to ARM_TRAJ
    # Same values as published: the demo's monitor subscribed to the status
    # too; every row it got is in the bag, bit for bit and in order.
    got = [np.asarray(r, dtype=float).tobytes() for r in res.status]
    rec = [r.tobytes() for r in status_rows]
    it = iter(rec)
    assert all(any(g == r for r in it) for g in got), 'a monitor status row is not in the bag'
    assert len(rec) >= len(got) - 2  # the recorder misses no more than the monitor
    # Counts: bag-info and the recorder's own summary say what the reader finds.
    r = subprocess.run([sys.executable, '-m', 'cbf_filter.tools.cli', 'bag-info', str(path)],
                       stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert 'state:     complete' in r.stdout
    assert f'messages:  {sum(counts.values())}' in r.stdout
    assert {t: c for t, c in topic_counts(r.stdout).items() if c} == counts
    log = (path.parent / 'logs' / 'recorder.log').read_text()
    printed = topic_counts(log)
    assert {t: c for t, c in printed.items() if c} == counts, log
    assert printed['/forward_velocity_controller/commands'] == 0 and printed['/obstacles'] == 0


# --------------------------------------------------------------- 2. replay
def test_replay_into_filter_node_reproduces_commands(demo_bag, tmp_path):
    """Replay the demo's inputs into a fresh filter_node and compare its
    commands with the demo's (tolerance and why: module docstring)."""
    from cbf_filter.core.paths import default_urdf, scene_path, share_dir
    from cbf_filter.core.robot.model import Robot

    path, _ = demo_bag
    out2 = tmp_path / 'out2.mcap'
    env = dict(os.environ, PYTHONUNBUFFERED='1')
    node_log = open(tmp_path / 'filter_node.log', 'w+')  # noqa: SIM115
    node = subprocess.Popen(
        [sys.executable, '-m', 'cbf_filter.nodes.filter_node', '--ros-args', '--params-file',
         str(share_dir() / 'config' / 'gen3_filter.yaml'),
         '-p', f'scene_file:={scene_path(SCENE)}',
         # no deadline, as the original (demo_bag): its ticks run to the end,
         # whatever the load
         '-p', 'tick_budget:=0.0',
         '-p', 'joint_limits_file:=""',  # as the original (demo_bag)
         # the bag's clock (replay --clock below): the recorded stamps are on it
         '-p', 'use_sim_time:=true'],
        env=env, stdin=subprocess.DEVNULL, stdout=node_log, stderr=subprocess.STDOUT)
    # The replayed joint states too: their header stamps align the two runs.
    rec = subprocess.Popen(
        [sys.executable, '-m', 'cbf_filter.tools.cli', 'record', str(out2), '--topics', FILTERED,
         STATUS, STATE, '--overwrite'],
        env=env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True)
    try:
        deadline = time.monotonic() + 60.0
        while 'filtering 7 joints' not in open(node_log.name).read():
            assert node.poll() is None, open(node_log.name).read()
            assert time.monotonic() < deadline, 'filter_node did not start in 60 s'
            time.sleep(0.2)
        r = subprocess.run(
            # --inputs: the filter node's input topics, by their roles in the bag
            [sys.executable, '-m', 'cbf_filter.tools.cli', 'replay', str(path), '--inputs',
             '--wait-for-subscribers', '10', '--clock',
             # the second recorder subscribes only once it sees the replay's
             # publishers (it polls every 0.5 s): give it time before the first message
             '--delay', '3'],
            env=env, stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stderr
        assert 'warning' not in r.stderr, r.stderr
        time.sleep(0.3)
        rec_out, rec_err = _stop(rec)
        assert rec.returncode == 0, rec_err
    finally:
        if rec.poll() is None:
            _stop(rec)
        _stop(node, 10.0)
        node_log.close()

    replayed = topic_counts(r.stdout)
    counts = {t: 0 for t in (STATE, NOMINAL)}
    for m in read_ros2_messages(path, topics=[STATE, NOMINAL]):
        counts[m.channel.topic] += 1
    assert replayed == counts

    # Align: the replayed joint states carry the original header stamps.
    def stamps(p):
        return {m.publish_time_ns: m.log_time_ns for m in read_ros2_messages(p, topics=[STATE])}
    s1, s2 = stamps(path), stamps(out2)
    common = sorted(set(s1) & set(s2))
    assert len(common) > 0.9 * len(s1), (len(common), len(s1))
    offset = int(np.median([s2[s] - s1[s] for s in common]))

    to, uo = _series(path, ARM_CMD)
    k, so = _paired_status(to, *_series(path, STATUS))
    to, uo = to[:k], uo[:k]
    tr, ur = _series(out2, FILTERED)
    k, sr = _paired_status(tr, *_series(out2, STATUS))
    tr, ur = tr[:k], ur[:k]

    robot = Robot.from_file(default_urdf())
    assert np.all(np.isfinite(ur))
    assert np.all(np.abs(ur) <= robot.velocity + 1e-9)  # velocity_scale 1.0 in the yaml

    x = tr - offset  # replayed command times on the original clock
    j = np.clip(np.searchsorted(to, x), 1, len(to) - 1)
    j = np.where(np.abs(to[j - 1] - x) <= np.abs(to[j] - x), j - 1, j)
    near = np.abs(to[j] - x) <= TICK * 1e9
    ok = near & (sr[:, 0] < HELD) & (so[j, 0] < HELD)
    t_nom0 = next(iter(read_ros2_messages(path, topics=[NOMINAL]))).log_time_ns
    expected = int(((to > t_nom0) & (so[:, 0] < HELD)).sum())  # ticks after the first recorded nominal
    assert ok.sum() > 0.85 * expected, (int(ok.sum()), expected)
    diff = np.abs(ur[ok] - uo[j[ok]])
    per_tick = diff.max(axis=1)
    med, p95, mx, mean = (np.median(per_tick), np.percentile(per_tick, 95), per_tick.max(),
                          diff.mean())
    print(f'replay vs original: {ok.sum()} ticks compared ({expected} expected), offset '
          f'{offset / 1e9:.3f} s; per-tick max |diff| median {med:.4f}, p95 {p95:.4f}, '
          f'max {mx:.4f} rad/s; mean per-joint |diff| {mean:.4f} rad/s')
    # The comparison can tell: the commands move far more than the tolerance,
    # and the filter's own correction |u - u_nom| on its constructed ticks that
    # changed the nominal (a constructed tick whose barrier row the clipped
    # nominal meets sends it unchanged) is much larger than the replay's
    # difference there.
    from cbf_filter.nodes.status import STATUS_FIELDS
    col = STATUS_FIELDS.index('correction')
    built = (so[j[ok], 0] == 1) & (so[j[ok], col] > 1e-6)
    assert built.sum() > 0, 'no constructed tick changed the nominal near the ball'
    corr = np.median(so[j[ok]][built, col])
    d_built = np.median(np.linalg.norm(ur[ok] - uo[j[ok]], axis=1)[built])
    print(f'constructed ticks {built.sum()}: median correction {corr:.4f}, median |diff| '
          f'{d_built:.4f} rad/s; command range {np.ptp(uo[j[ok]], axis=0).max():.3f} rad/s')
    assert np.ptp(uo[j[ok]], axis=0).max() > 0.2
    assert d_built < 0.25 * corr, (d_built, corr)
    assert med < 0.05 and p95 < 0.15 and mean < 0.02, (med, p95, mx, mean)


# ------------------------------------------------------------- 3. refilter
def test_refilter_live_bag(demo_bag, tmp_path, capsys):
    """No option: robot, scene, parameters and topics from the bag, and every
    tick re-run exactly; another kappa differs (module docstring)."""
    path, _ = demo_bag
    same, other = tmp_path / 'k100.mcap', tmp_path / 'k10.mcap'
    # In-process (the heavy imports paid once); the CLI runs the same main().
    assert bagmod.main('refilter', [str(path), '--check', '--tolerance', '1e-9',
                                    '--out', str(same)]) == 0
    out = capsys.readouterr().out
    f_same = refilter_figures(out)
    assert bagmod.main('refilter', [str(path), '--kappa', '10', '--check',
                                    '--out', str(other)]) == 1
    f_other = refilter_figures(capsys.readouterr().out)
    print(f'refilter same parameters: {f_same}; kappa 10: {f_other}')

    from cbf_filter.core.filter import runinfo
    to, _ = _series(path, ARM_CMD)
    tt, rows = _series(path, TICK_INPUT)
    state = rows[:, runinfo.TICK_SCALARS.index('state')]
    # A record per published command of a tick: at most 2 lost at the start,
    # and commands sent outside a tick (zeros on the node's way out) have none.
    assert -2 <= len(to) - len(tt) <= 2 + 3, (len(to), len(tt))
    assert f_same['compared'] == len(tt) and f_same['max'] <= 1e-9, out
    assert f_same['beyond'] == 0 and 'not compared: none' in out, out
    assert f_other['compared'] == f_same['compared'] and f_other['beyond'] > 0

    # Per tick, from the --out copies: both refiltered streams.
    t100, u100 = _series(same, ARM_CMD + bagmod.REFILTERED_TOPIC_SUFFIX)
    t10, u10 = _series(other, ARM_CMD + bagmod.REFILTERED_TOPIC_SUFFIX)
    assert np.array_equal(t100, t10) and np.array_equal(t100, tt)
    d_kappa = np.abs(u10 - u100).max(axis=1)  # kappa's own effect, deterministic offline
    fast = state == 0
    print(f'fast ticks {fast.sum()}, constructed {(state == 1).sum()}; kappa 10 vs 100: '
          f'{(d_kappa > 1e-6).sum()} ticks differ, max {d_kappa.max():.3f} rad/s')
    assert fast.sum() > 20
    # kappa does not enter the fast path.
    assert (d_kappa[fast] == 0).mean() > 0.9
    assert (d_kappa > 1e-3).sum() > 20 and d_kappa.max() > 0.02
