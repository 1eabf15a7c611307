"""The demo: mock_arm -> filter_node -> waypoint_follower as processes.

``run_demo`` starts the nodes on a ROS domain of their own (a free
``ROS_DOMAIN_ID``, discovery kept on this host) with the remappings

    waypoint_follower/nominal_command -> filter_node/nominal_command
    route trajectory (default): filter_node/filtered_trajectory
        -> /joint_trajectory_controller/joint_trajectory (mock_arm)
    route velocity: filter_node/filtered_command -> command_watchdog
        -> /forward_velocity_controller/commands (mock_arm)

Either way the arm stops by the command's validity when no newer command
arrives. ``--load K`` runs K busy processes beside the loop.
``--obstacles cloud``: the filter's scene keeps no obstacle; a mock_camera
(:data:`CLOUD_CAMERA`) ray-casts the scene's obstacles and the arm, and
filter_node sees only its cloud on ``/points``; the true clearance is still
measured against the scene's exact geometry.

and watches the loop from a monitor node in this process: ``joint_states``
(the true clearance is recomputed from them with the core ``DistanceModel``),
``filter_node/status`` and ``waypoint_follower/arrived``. It prints a progress
line while it runs and a summary at the end, writes a PNG of clearance and
barrier value over time, and shuts the processes down (SIGINT, wait, kill).
"""
from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from cbf_filter.tools.bench.doc_block import add_write_args
from cbf_filter.tools.demo_loop import Monitor, ParamChanges, spin_loop
from cbf_filter.tools.demo_tally import tally, write_tally
from cbf_filter.tools.robot_args import RobotFiles, add_robot_args
from cbf_filter.tools.rosprocs import claim_domain, release_domain, stop

NODES = ('mock_arm', 'filter_node', 'waypoint_follower')
#: The command routes: filter_node parameters and remaps, and extra nodes.
ROUTES = {
    'trajectory': ({'command_out_type': 'trajectory'},
                   {'/filter_node/filtered_trajectory':
                    '/joint_trajectory_controller/joint_trajectory'}, ()),
    'velocity': ({'command_out_type': 'velocity'}, {}, ('command_watchdog',)),
}
#: --obstacles cloud: the camera, its image and rate. A camera sees only the
#: faces turned to it: this one is in
#: front of and below the Gen3's wrist path of one_ball (the bracelet comes
#: from +y, under the ball), so it sees the face the arm approaches.
CLOUD_CAMERA = {'position': [1.2, 0.0, 0.2], 'target': [0.42, -0.15, 0.45], 'width': 160,
                'height': 120, 'rate_hz': 15.0}


def cloud_setup(spath: Path, out: Path, robot_params: dict) -> tuple[Path, dict, dict]:
    """--obstacles cloud: the filter's scene file (the scene without its
    obstacles), filter_node's cloud parameters and mock_camera's parameters."""
    import yaml
    from scipy.spatial.transform import Rotation

    from cbf_filter.core.obstacles.cloud.camera import look_at
    c = CLOUD_CAMERA
    doc = yaml.safe_load(spath.read_text())
    doc['obstacles'] = []
    blind = out / f'{spath.stem}_no_obstacles.yaml'
    blind.write_text(yaml.safe_dump(doc))
    R, _ = look_at(c['position'], c['target'])
    quat = [float(v) for v in Rotation.from_matrix(R).as_quat()]  # (x, y, z, w), as tf2_echo
    # The demo knows what its camera shows (as the bench does): the scene's fastest
    # obstacle, not filter_node's default for people (1.6 m/s), which a deployment keeps
    # unless it knows better.
    from cbf_filter.core.obstacles.scene import load_scene
    filt = {'cloud_topic': '/points', 'cloud_frame': 'camera_optical_frame',
            'camera_position': c['position'], 'camera_quaternion': quat,
            'max_obstacle_speed': float(load_scene(spath).max_obstacle_speed())}
    cam = {**robot_params, 'scene_file': spath, 'camera_position': c['position'],
           'camera_target': c['target'], 'width': c['width'], 'height': c['height'],
           'rate_hz': c['rate_hz']}
    return blind, filt, cam


@dataclass
class DemoSetup:
    """How the demo's nodes are started (every field optional).

    ``robot_files``: the robot of all the nodes (default: the scene's, else
    the Gen3). ``route``: how the filtered command reaches the arm
    (:data:`ROUTES`). ``obstacles``: ``scene`` (the filter's scene file has
    them) or ``cloud`` (only a mock_camera's cloud of them: :func:`cloud_setup`).
    ``rate_hz``: the filter's and the arm's rate (default: the parameter
    file's, 100 Hz). ``acceleration_limits`` False: every node without the
    params file's acceleration limits (an arm that changes its velocity at
    once). ``extra_params``/``follower_params``: more filter_node /
    waypoint_follower parameters. ``param_changes``: ``[(seconds after the
    loop started, {name: value}), ...]`` set on filter_node at run time (its
    set_parameters service), as ``ros2 param set`` would."""

    robot_files: RobotFiles | None = None
    route: str = 'trajectory'
    obstacles: str = 'scene'
    rate_hz: float | None = None
    acceleration_limits: bool = True
    extra_params: dict | None = None
    follower_params: dict | None = None
    param_changes: list | None = None
    # (FILE.md, block, argv): where demo --runs writes its tally (demo_tally.write_tally)
    tally_to: tuple[str, str, list[str]] | None = None


@dataclass
class DemoResult:
    """What a demo run measured (``run`` returns it; ``run_demo`` prints it)."""

    scene: str
    method: str
    goal_reached: bool = False
    min_clearance_mm: float = math.nan   # recomputed from joint_states
    min_status_h_mm: float = math.nan    # as the filter reported it
    tick_median_ms: float = math.nan
    tick_p99_ms: float = math.nan
    fast_share: float = math.nan
    fallbacks: int = 0
    deadlines: int = 0  # ticks answered with the deadline command
    constructed: int = 0  # ticks that built or kept a barrier
    kept: int = 0  # of them, the previous barrier kept (reuse_barrier)
    overruns: int = 0  # ticks over their period (from the last diagnostics)
    ticks: int = 0
    elapsed: float = 0.0
    arm: str = ''  # the arm's execution summary (mock_arm's exit line: accelerations)
    plot: str = ''
    error: str = ''
    logs: dict = field(default_factory=dict)
    record: str | None = None
    param_results: list = field(default_factory=list)  # (names, successful, reason) per change
    status: np.ndarray | None = field(default=None, repr=False)  # rows of ~/status
    clearance: list = field(default_factory=list, repr=False)    # (t, h) from joint_states

    @property
    def collided(self) -> bool:
        return not (self.min_clearance_mm > 0.0)


def _node_cmd(node: str, params_file: Path, overrides: dict, remaps: dict) -> list[str]:
    cmd = [sys.executable, '-m', f'cbf_filter.nodes.{node}', '--ros-args',
           '--params-file', str(params_file)]
    for k, v in overrides.items():
        cmd += ['-p', f'{k}:={v}']
    for k, v in remaps.items():
        cmd += ['-r', f'{k}:={v}']
    return cmd


def _last_diag_int(diag: list, name_part: str, key: str) -> int:
    """The newest integer value ``key`` of a diagnostic status named ``*name_part*``."""
    for msg in reversed(diag):
        for st in msg.status:
            if name_part in st.name:
                for kv in st.values:
                    if kv.key == key:
                        try:
                            return int(float(kv.value))
                        except ValueError:
                            return 0
    return 0


def _demo_env() -> tuple[int, dict]:
    """A free ROS domain and the environment of the demo's processes (discovery on
    this host, announced every 0.25 s: :func:`local_discovery_profile`). The profile
    goes into this process's environment too, for the monitor: both ends of a link
    must announce often (it takes effect if this process has no participant yet)."""
    from cbf_filter.core.paths import local_discovery_profile
    os.environ.update(local_discovery_profile(os.environ))
    domain = claim_domain(avoid=int(os.environ.get('ROS_DOMAIN_ID', '0') or 0))
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONUNBUFFERED='1')
    env.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
    env.pop('ROS_LOCALHOST_ONLY', None)
    return domain, env


def limits_params(robot) -> dict:
    """``joint_limits_file`` off (``""``) for a robot whose joints the params
    file's Gen3 limits do not name: it then runs without acceleration limits
    (the nodes say so) instead of being refused."""
    from cbf_filter.core.robot.limits import load_joint_limits
    from cbf_filter.core.paths import share_dir
    try:
        load_joint_limits(str(share_dir() / 'config' / 'gen3_joint_limits.yaml'),
                          robot.joint_names)
    except ValueError:
        return {'joint_limits_file': '""'}
    return {}


def _arm_line(log: Path) -> str:
    """What mock_arm's exit line says about accelerations ('' without one)."""
    try:
        text = log.read_text(encoding='utf-8', errors='replace')
    except OSError:
        return ''
    lines = [ln for ln in text.splitlines() if 'peak commanded acceleration' in ln]
    return lines[-1].split('; peak ', 1)[-1] if lines else ''


def _commands(spath: Path, out: Path, rp: dict, method: str, route: str, obstacles: str,
              extra_params: dict | None, follower_params: dict | None,
              rate_hz: float | None = None) -> dict[str, list[str]]:
    """Each node's command line (mock_camera only for ``obstacles`` = cloud).
    ``rate_hz``: the filter's tick rate and the arm's (integration and
    ``joint_states``); the follower keeps its own. The filter's validity and
    deadline follow the period (``command_validity`` 0 = 1.5 periods,
    ``tick_budget`` a fraction of it)."""
    from cbf_filter.core.paths import share_dir
    params_file = share_dir() / 'config' / 'gen3_filter.yaml'
    route_params, route_remaps, route_nodes = ROUTES[route]
    filter_scene, cloud_params, camera = spath, {}, None
    if obstacles not in ('scene', 'cloud'):
        raise ValueError(f"obstacles: '{obstacles}', must be scene or cloud")
    if obstacles == 'cloud':
        filter_scene, cloud_params, camera = cloud_setup(spath, out, rp)
    rate = {} if rate_hz is None else {'rate_hz': float(rate_hz)}
    return {
        'mock_arm': _node_cmd('mock_arm', params_file, {**rp, 'scene_file': spath, **rate}, {}),
        'filter_node': _node_cmd('filter_node', params_file,
                                 {**rp, 'scene_file': filter_scene, 'method': method,
                                  'allow_passthrough': str(method == 'passthrough').lower(),
                                  **route_params, **cloud_params, **rate, **(extra_params or {})},
                                 route_remaps),
        **({'mock_camera': _node_cmd('mock_camera', params_file, camera, {})} if camera else {}),
        **{n: _node_cmd(n, params_file, {k: v for k, v in rp.items()
                                         if k == 'joint_limits_file'}, {})
           for n in route_nodes},
        'waypoint_follower': _node_cmd('waypoint_follower', params_file,
                                       {**rp, 'scene_file': spath, **(follower_params or {})},
                                       {'/waypoint_follower/nominal_command':
                                        '/filter_node/nominal_command'}),
    }


class _Processes:
    """The demo's node processes (and the recorder), logging to ``out/logs``."""

    def __init__(self, cmds: dict, env: dict, out: Path) -> None:
        self.cmds, self.env = cmds, env
        self.logs = {n: open(out / 'logs' / f'{n}.log', 'w') for n in cmds}  # noqa: SIM115
        self.procs: dict = {}
        self.recorder: dict = {}

    def start(self, n: str) -> None:
        self.procs[n] = subprocess.Popen(self.cmds[n], env=self.env, stdin=subprocess.DEVNULL,
                                         stdout=self.logs[n], stderr=subprocess.STDOUT,
                                         start_new_session=True)

    def record(self, record: str, out: Path) -> None:
        """A separate recorder process on the demo's domain (cbf-filter record)."""
        self.recorder['recorder'] = subprocess.Popen(
            [sys.executable, '-m', 'cbf_filter.tools.cli', 'record', str(record), '--overwrite'],
            env=self.env, stdin=subprocess.DEVNULL,
            stdout=open(out / 'logs' / 'recorder.log', 'w'),  # noqa: SIM115
            stderr=subprocess.STDOUT, start_new_session=True)
        time.sleep(1.0)  # let it subscribe before the motion starts

    def stop(self) -> dict:
        codes = stop(self.procs, timeout=10.0)  # (a loaded machine: exits take seconds)
        if self.recorder:  # (it writes the bag's summary on its way out)
            codes.update(stop(self.recorder, timeout=30.0))
        for f in self.logs.values():
            f.close()
        return codes


def _measure(res: DemoResult, mon: Monitor, t0: float, out: Path, name: str) -> None:
    """The figures of :class:`DemoResult` from what the monitor heard."""
    from cbf_filter.core.filter.states import HELD_STATES
    from cbf_filter.core.filter.states import STATE_CODES
    from cbf_filter.nodes.status import STATUS_FIELDS
    states, status = mon.states, mon.status
    res.goal_reached = bool(mon.arrived)
    res.overruns = _last_diag_int(mon.diag, 'safety filter', 'overruns')
    if states:
        res.min_clearance_mm = min(h for _, h in states) * 1e3
    if not status:
        return
    col = {f: i for i, f in enumerate(STATUS_FIELDS)}
    S = np.array(status, dtype=float)
    res.status, res.clearance = S, states
    ok = ~np.isin(S[:, col['state']], [STATE_CODES[s] for s in HELD_STATES])
    tick = S[ok, col['tick_ms']]
    tick = tick[np.isfinite(tick)]
    if tick.size:
        res.tick_median_ms = float(np.median(tick))
        res.tick_p99_ms = float(np.percentile(tick, 99))
    res.ticks = len(S)
    res.fast_share = float(np.mean(S[:, col['state']] == STATE_CODES['fast']))
    res.fallbacks = int(np.nanmax(S[:, col['fallbacks']]))
    res.deadlines = int(np.nanmax(S[:, col['deadlines']]))
    res.constructed = int(np.sum(S[:, col['state']] == STATE_CODES['constructed']))
    res.kept = int(np.nanmax(S[:, col['kept']]))
    hs = S[:, col['h']]
    if np.any(np.isfinite(hs)):
        res.min_status_h_mm = float(np.nanmin(hs)) * 1e3
    res.plot = str(plot(S, col, states, t0, out, name, res.method))


def run(scene: str = 'window', method: str = 'sampled_cbf', duration: float = 60.0,
        out_dir: str | os.PathLike = 'out', progress: bool = True,
        record: str | None = None, setup: DemoSetup | None = None) -> DemoResult:
    """Run the loop once and measure it (no printing except the progress line).

    Args:
        scene: the scene name or file.
        method: filter_node's ``method``.
        duration: s of loop at most (it stops at the goal).
        out_dir: where the logs and the plot go.
        progress: print a progress line.
        record: record a bag there (None: none).
        setup: how the nodes are started (:class:`DemoSetup`; default its defaults).

    Returns:
        The :class:`DemoResult`; the outcome of each run-time parameter
        change is in ``param_results``.
    """
    setup = setup or DemoSetup()
    route, obstacles, rate_hz = setup.route, setup.obstacles, setup.rate_hz
    from cbf_filter.core.distance.model import DistanceModel
    from cbf_filter.core.paths import scene_path
    from cbf_filter.core.filter.safety_filter import obstacle_geometries
    from cbf_filter.core.obstacles.scene import load_scene

    spath = scene_path(scene).resolve()
    res = DemoResult(scene=str(scene), method=method)
    out = Path(out_dir)
    (out / 'logs').mkdir(parents=True, exist_ok=True)
    sc = load_scene(spath)
    robot_files = setup.robot_files or RobotFiles()
    # The true clearance is measured on the exact meshes (the filter checks hulls).
    robot = robot_files.load(sc, collision_geometry='mesh')
    rp = {**robot_files.node_params(robot), **limits_params(robot)}  # the same robot everywhere
    if not setup.acceleration_limits:
        rp['joint_limits_file'] = '""'
    dist = DistanceModel(robot, obstacle_geometries(sc, 0.0))
    domain, env = _demo_env()
    # The scene's filter settings, as the bench runs it (window: margin 1.5 mm: its 4.2 mm
    # free per side holds margin + the lag margin of an arm at the Gen3's 8.6 rad/s², 1.65 mm).
    from cbf_filter.tools.bench import SCENE_FILTER_DEFAULTS
    extra_params = {**SCENE_FILTER_DEFAULTS.get(sc.name, {}), **(setup.extra_params or {})}
    cmds = _commands(spath, out, rp, method, route, obstacles, extra_params,
                     setup.follower_params, rate_hz)
    procs = _Processes(cmds, env, out)
    res.logs = {n: str(out / 'logs' / f'{n}.log') for n in cmds}
    mon = Monitor(domain, robot, dist)
    t_ref, t_start = None, time.monotonic()
    try:
        if record:
            procs.record(record, out)
        for n in ROUTES[route][2]:
            procs.start(n)
        procs.start('mock_arm')
        if 'mock_camera' in cmds:
            procs.start('mock_camera')
        procs.start('filter_node')
        params = ParamChanges(mon.node, setup.param_changes)
        t_ref, t_start, res.error = spin_loop(mon, procs, params, 'mock_camera' in cmds,
                                          duration, progress)
        res.param_results = params.results(mon.executor)
    finally:
        if progress and sys.stdout.isatty():
            sys.stdout.write('\n')
        codes = procs.stop()
        if procs.recorder:
            res.record = str(record)
        mon.close()
        release_domain(domain)
    bad = {n: c for n, c in codes.items() if c not in (0, -signal.SIGINT)}
    if bad and not res.error:
        res.error = 'unclean shutdown: ' + ', '.join(  # (None: killed, no exit after SIGINT)
            f'{n} ' + ('killed' if c is None else f'exit {c}') for n, c in bad.items())
    res.elapsed = (time.monotonic() - t_ref) if t_ref else 0.0
    res.arm = _arm_line(out / 'logs' / 'mock_arm.log')
    _measure(res, mon, t_ref or t_start, out, sc.name or str(scene))
    return res


def plot(S: np.ndarray, col: dict, states: list, t0: float, out: Path, scene: str,
         method: str) -> Path:
    """PNG of clearance h and barrier value b(q) over time (like the paper's Figs. 4-7)."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    t = S[:, col['time']] - S[0, col['time']]
    fig, (a1, a2) = plt.subplots(2, 1, sharex=True, figsize=(8, 5.5))
    if states:
        ts = np.array([s[0] for s in states]) - t0
        a1.plot(ts, [s[1] * 1e3 for s in states], label='h(q) from joint_states')
    a1.plot(t, S[:, col['h']] * 1e3, '--', lw=0.8, label='h reported by the filter')
    a1.axhline(0.0, color='r', lw=0.8)
    a1.set_ylabel('clearance h [mm]')
    a1.legend(loc='best')
    a1.set_title(f'cbf_filter demo: scene {scene}, method {method}')
    a2.plot(t, S[:, col['barrier_value']] * 1e3, '.', ms=2, label='barrier value b(q)')
    a2.plot(t, S[:, col['min_sample_h']] * 1e3, lw=0.8, label='min sampled h')
    a2.axhline(0.0, color='r', lw=0.8)
    a2.set_ylabel('[mm]')
    a2.set_xlabel('time [s]')
    a2.legend(loc='best')
    fig.tight_layout()
    path = out / f'demo_{scene}_{method}.png'
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def summary(r: DemoResult) -> str:
    lines = [f'scene {r.scene}, method {r.method}, {r.elapsed:.1f} s, {r.ticks} ticks']
    if r.error:
        lines.append(f'error: {r.error} (logs: {Path(r.logs.get("filter_node", "")).parent})')
    lines += [
        f'goal reached:           {"yes" if r.goal_reached else "no"}',
        f'min true clearance:     {r.min_clearance_mm:.1f} mm'
        + ('  (COLLISION)' if r.collided else ''),
        f'tick time median / p99: {r.tick_median_ms:.2f} / {r.tick_p99_ms:.2f} ms',
        f'fast-path ticks:        {r.fast_share * 100:.1f} %',
        f'fallbacks:              {r.fallbacks}',
        f'deadline ticks:         {r.deadlines}',
        f'constructed ticks:      {r.constructed} ({r.kept} kept the barrier)',
        f'overruns:               {r.overruns}',
    ]
    if r.arm:
        lines.append(f'arm (mock_arm):         peak {r.arm}')
    if r.plot:
        lines.append(f'plot:                   {r.plot}')
    if r.record:
        lines.append(f'bag:                    {r.record}  (cbf-filter bag-info {r.record})')
    return '\n'.join(lines)


def run_demo(args=None, *, scene: str = 'window', method: str = 'sampled_cbf',
             duration: float = 60.0, record: str | None = None, out_dir: str = 'out',
             load: int = 0, runs: int = 1, setup: DemoSetup | None = None) -> int:
    """Run the demo ``runs`` times with ``load`` busy processes beside it and
    print each summary (and, for several runs, the tally). ``args`` may be an
    argparse namespace with the same names (and ``route``, ``obstacles``,
    ``rate``, the robot options for ``setup``, and ``write``, ``block``,
    ``argv``: ``setup.tally_to``). Exit code: 0 every run reached
    the goal without collision, 1 a goal missed or a collision, 2 a run failed."""
    from cbf_filter.tools.load import busy_load
    setup = setup or DemoSetup()
    robot_files, route, obstacles, rate = setup.robot_files, setup.route, setup.obstacles, \
        setup.rate_hz
    if args is not None:
        scene = getattr(args, 'scene', scene) or scene
        method = getattr(args, 'method', method) or method
        duration = getattr(args, 'duration', duration) or duration
        record = getattr(args, 'record', record)
        out_dir = getattr(args, 'out_dir', None) or getattr(args, 'out', None) or out_dir
        load, route = getattr(args, 'load', load) or 0, getattr(args, 'route', route) or route
        runs = getattr(args, 'runs', runs) or runs
        obstacles = getattr(args, 'obstacles', obstacles) or obstacles
        rate = getattr(args, 'rate', rate)
        if hasattr(args, 'urdf'):
            robot_files = RobotFiles.from_args(args)
        if getattr(args, 'write', None):
            setup = replace(setup, tally_to=(args.write, args.block, args.argv))
    # None from the CLI means "the default".
    scene, method = scene or 'window', method or 'sampled_cbf'
    duration, out_dir = duration or 60.0, out_dir or 'out'
    setup = replace(setup, robot_files=robot_files, route=route, obstacles=obstacles,
                    rate_hz=rate)
    results = []
    with busy_load(load):
        for k in range(runs):
            bag = record if runs == 1 or not record else str(Path(record).with_suffix(
                f'.{k}{Path(record).suffix}'))
            try:
                r = run(scene, method, float(duration), Path(out_dir) / (f'run{k}' if runs > 1
                                                                         else ''),
                        progress=True, record=bag, setup=setup)
            except Exception as exc:  # a summary line beats a trace for a demo
                print(f'demo failed: {type(exc).__name__}: {exc}', file=sys.stderr)
                return 2
            print(summary(r) + (f'\n(run {k + 1}/{runs}, --load {load}, route {route})'
                                if runs > 1 else ''), flush=True)
            results.append(r)
    if runs > 1:
        print(tally(results, load, route))
        if setup.tally_to is not None:
            write_tally(*setup.tally_to[:2], results, load, route, setup.tally_to[2])
    if any(r.error for r in results):
        return 2
    return 0 if all(r.goal_reached and not r.collided for r in results) else 1


def _rate(text: str) -> float:
    """``--rate``: a tick rate in filter_node's ``rate_hz`` range."""
    import argparse

    from cbf_filter.nodes.filter_params import SPECS
    spec = SPECS['rate_hz']
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not spec.lo <= v <= spec.hi:  # (NaN fails too)
        raise argparse.ArgumentTypeError(f'must be a rate in [{spec.lo:g}, {spec.hi:g}] Hz, '
                                         f'got {text!r}')
    return v


def add_demo_args(ap) -> None:
    """The demo's options beyond scene/method/duration (shared with the CLI)."""
    from cbf_filter.tools.load import add_load_arg
    add_load_arg(ap)
    ap.add_argument('--route', default='trajectory', choices=tuple(ROUTES),
                    help='how the filtered command reaches the arm (default trajectory)')
    ap.add_argument('--runs', type=int, default=1, metavar='R',
                    help='run the demo R times and print the tally (default 1)')
    ap.add_argument('--rate', type=_rate, default=None, metavar='HZ',
                    help='the filter\'s and the arm\'s tick rate (default the parameter '
                         'file\'s, 100 Hz); validity and deadline scale with the period')
    add_write_args(ap, 'demo')
    ap.add_argument('--obstacles', default='scene', choices=('scene', 'cloud'),
                    help='scene: the filter has the scene\'s obstacles; cloud: only a mock '
                         'depth camera\'s PointCloud2 of them (default scene)')


def main(argv=None) -> int:
    import argparse
    ap = argparse.ArgumentParser(prog='cbf-filter demo', description=__doc__.splitlines()[0])
    ap.add_argument('--scene', default='window')
    ap.add_argument('--method', default='sampled_cbf',
                    choices=('sampled_cbf', 'linearized_sdf', 'passthrough'))
    ap.add_argument('--duration', type=float, default=60.0)
    ap.add_argument('--out-dir', dest='out_dir', default='out')
    ap.add_argument('--record', default=None, metavar='OUT.mcap')
    add_demo_args(ap)
    add_robot_args(ap)
    args = ap.parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)
    return run_demo(args)


if __name__ == '__main__':
    raise SystemExit(main())
