"""What receiving clouds costs filter_node's tick, measured on the real process.

``python -m cbf_filter.tools.cloud_node_bench [--seconds S] [--width W --height H] [--rate R]
[--preprocess thread|process|both] [--best-effort]``

Runs filter_node (Gen3, no scene obstacles) on a ROS domain of its own, once
without a cloud and then with organised W×H clouds at R Hz for each
``cloud_preprocess`` mode asked (default both: a worker thread, a child
process), this process playing arm, planner and camera: joint states and a
small nominal at 100 Hz, and the clouds (a wall 1.2 m in front of the camera, a
box near the arm: ~300 000 points at 640×480, the camera's NaN-free worst
case; serialized once and restamped in its bytes, so the camera keeps up).
Prints per run, from ``~/status``: the tick's compute time (``tick_ms``) and
the interval between tick starts (the executor's jitter: what the cloud's
work steals from the tick), median and p99, the intervals over 20 ms, and for
the cloud runs the clouds published, received and accepted per second and the
worker's time per cloud (diagnostics). Figures depend on the machine's load:
compare the runs of one invocation.
"""
from __future__ import annotations

import argparse
import os
import struct
import subprocess
import sys
import time

import numpy as np

from cbf_filter.core.filter.states import STATE_CODES, ZERO_STATES
from cbf_filter.tools.rosprocs import claim_domain, stop

#: The states of a tick whose command came from the filter (a cloud tick on a
#: loaded machine may answer with the deadline command or the fallback).
FILTERING = tuple(float(c) for s, c in STATE_CODES.items() if s not in ZERO_STATES)

START = [0.0, 0.26, 3.14, -2.27, 0.0, 0.96, 1.57]
JOINTS = [f'joint_{i}' for i in range(1, 8)]


def _frame(width: int, height: int) -> np.ndarray:
    """An organised cloud in the camera frame (z forward): a wall at 1.2 m and
    a 20 cm box 0.8 m out in the middle of the image."""
    u = (np.arange(width) - width / 2) / (width / 2)
    v = (np.arange(height) - height / 2) / (width / 2)
    uu, vv = np.meshgrid(u, v)
    z = np.full(uu.shape, 1.2)
    z[(np.abs(uu) < 0.12) & (np.abs(vv) < 0.12)] = 0.8
    return np.stack([uu * z * 0.7, vv * z * 0.7, z], axis=-1).astype(np.float32)


def _run(seconds: float, cloud: tuple[int, int, float] | None, domain: int,
         mode: str = 'thread', best_effort: bool = False) -> dict:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState, PointCloud2
    from builtin_interfaces.msg import Time
    from rclpy.serialization import serialize_message
    from std_msgs.msg import Float64MultiArray

    from cbf_filter.nodes.cloud_msg import cloud_message
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONUNBUFFERED='1')
    env.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
    args = _filter_args(bool(cloud), mode, best_effort)
    node_proc = subprocess.Popen([sys.executable, '-m', 'cbf_filter.nodes.filter_node',
                                  '--ros-args', *args], env=env, stdin=subprocess.DEVNULL,
                                 stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node('cloud_node_bench', context=ctx)
    ex = rclpy.executors.SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    status, diag = [], []
    node.create_subscription(Float64MultiArray, '/filter_node/status',
                             lambda m: status.append(list(m.data)), 100)
    node.create_subscription(DiagnosticArray, '/diagnostics', lambda m: diag.extend(
        s for s in m.status if s.name.endswith(': cloud')), 10)
    pq = node.create_publisher(JointState, '/joint_states', 10)
    pu = node.create_publisher(Float64MultiArray, '/filter_node/nominal_command', 10)
    pc = node.create_publisher(PointCloud2, '/points', 2)
    # one message serialized once and restamped in its CDR bytes per publish:
    # packing and serializing 640x480 points per cloud cost this process
    # ~70 ms (the camera must keep up with the rate)
    raw = bytearray(serialize_message(cloud_message(_frame(cloud[0], cloud[1]), 'cam', Time()))) \
        if cloud else bytearray()
    u = [0.0, 0.02, 0.0, 0.0, 0.0, 0.0, 0.0]
    try:
        end_boot = time.monotonic() + 90.0
        nxt = nxt_c = 0.0
        published = 0  # clouds published while measuring
        t_meas = None
        while True:
            now = time.monotonic()
            if now >= nxt:
                nxt = now + 0.01
                js = JointState(name=JOINTS, position=START)
                # stamped on the node's clock: the filter self-filters each cloud at
                # the joint state of its stamp
                js.header.stamp = node.get_clock().now().to_msg()
                pq.publish(js)
                pu.publish(Float64MultiArray(data=u))
            if cloud and now >= nxt_c:
                nxt_c = now + 1.0 / cloud[2]
                ns = node.get_clock().now().nanoseconds
                struct.pack_into('<iI', raw, 4, ns // 10**9, ns % 10**9)  # header.stamp
                pc.publish(bytes(raw))
                published += t_meas is not None
            ex.spin_once(timeout_sec=0.001)
            if t_meas is None and status and status[-1][0] in FILTERING:
                t_meas, k, k_diag = now, len(status), len(diag)  # filtering: measure from here
            if t_meas is not None and now - t_meas > seconds:
                break
            if t_meas is None and now > end_boot:
                raise RuntimeError('filter_node did not start filtering within 90 s')
    finally:
        stop({'filter_node': node_proc}, timeout=15.0)  # SIGINT: the node's own shutdown
        ex.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
    return _figures(status[k:], diag, k_diag, seconds, published)


def _filter_args(cloud: bool, mode: str, best_effort: bool) -> list[str]:
    """filter_node's parameters: the package's Gen3 and, with a cloud, a camera
    1.8 m in front of the arm looking back at it (−x) on ``/points``."""
    args = ['-p', 'urdf_path:=package://cbf_filter/urdf/gen3.urdf']
    if cloud:
        from scipy.spatial.transform import Rotation

        from cbf_filter.core.obstacles.cloud.camera import look_at
        R, _ = look_at([1.8, 0.0, 0.5], [0.0, 0.0, 0.5])
        quat = [round(float(v), 9) for v in Rotation.from_matrix(R).as_quat()]
        args += ['-p', 'cloud_topic:=/points', '-p', 'cloud_frame:=cam', '-p',
                 'camera_position:=[1.8, 0.0, 0.5]', '-p', f'camera_quaternion:={quat}',
                 '-p', f'cloud_preprocess:={mode}', '-p',
                 f'cloud_best_effort:={str(best_effort).lower()}']
    return args


def _figures(status: list, diag: list, k_diag: int, seconds: float, published: int) -> dict:
    """The run's figures from the measured ``~/status`` rows and the cloud's
    diagnostics (``k_diag``: the first entry of the measured window)."""
    from cbf_filter.nodes.status import STATUS_FIELDS
    col = {f: i for i, f in enumerate(STATUS_FIELDS)}
    S = np.array(status)
    tick = S[:, col['tick_ms']]
    gaps = np.diff(S[:, col['time']]) * 1e3
    out = {'ticks': len(S), 'tick_med': np.nanmedian(tick), 'tick_p99': np.nanpercentile(tick, 99),
           'gap_med': np.median(gaps), 'gap_p99': np.percentile(gaps, 99),
           'late': int((gaps > 20.0).sum()), 'published_per_s': published / seconds}
    if diag:
        v = {kv.key: kv.value for kv in diag[-1].values}
        for key in ('cloud_accepted', 'cloud_received'):
            at = [float(next((kv.value for kv in d.values if kv.key == key), 'nan'))
                  for d in (diag[k_diag] if k_diag < len(diag) else diag[-1], diag[-1])]
            out[f'{key[6:]}_per_s'] = (at[1] - at[0]) / seconds
        out.update(accepted=v.get('cloud_accepted'), handle_ms=v.get('cloud_handle_ms'),
                   pre_ms=v.get('cloud_preprocess_ms'), voxels=v.get('cloud_voxels'),
                   dropped=v.get('cloud_dropped'), state=v.get('cloud_state'))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='cloud_node_bench', description=__doc__.splitlines()[0])
    ap.add_argument('--seconds', type=float, default=15.0)
    ap.add_argument('--width', type=int, default=640)
    ap.add_argument('--height', type=int, default=480)
    ap.add_argument('--rate', type=float, default=30.0)
    ap.add_argument('--preprocess', choices=('thread', 'process', 'both'), default='both',
                    help='cloud_preprocess of the cloud run(s) (default both: one run each)')
    ap.add_argument('--best-effort', action='store_true',
                    help='the filter subscribes best effort (cloud_best_effort)')
    a = ap.parse_args(argv)
    domain = claim_domain()
    modes = ('thread', 'process') if a.preprocess == 'both' else (a.preprocess,)
    size = f'{a.width}x{a.height} at {a.rate:g} Hz'
    runs = []
    for name, cloud, mode in (('no cloud_topic', None, 'thread'),
                              *((f'{size}, {m}', (a.width, a.height, a.rate), m) for m in modes)):
        r = _run(a.seconds, cloud, domain, mode, a.best_effort)
        line = (f"{name:30s}: {r['ticks']} ticks, tick_ms median {r['tick_med']:.2f} p99 "
                f"{r['tick_p99']:.2f}; tick interval median {r['gap_med']:.1f} p99 "
                f"{r['gap_p99']:.1f} ms, {r['late']} over 20 ms")
        if 'accepted' in r:
            line += (f"; clouds published {r['published_per_s']:.1f}/s, received "
                     f"{r['received_per_s']:.1f}/s, accepted {r['accepted']} "
                     f"({r['accepted_per_s']:.1f}/s; dropped "
                     f"{r['dropped']}, state {r['state']}), worker {r['handle_ms']} ms per "
                     f"cloud, preprocessing {r['pre_ms']} ms, {r['voxels']} voxels")
        print(line, flush=True)
        runs.append((name, r))
    (_, a0), *rest = runs
    for name, a1 in rest:
        print(f"ratio ({name} / none, same invocation): tick_ms median "
              f"{a1['tick_med'] / a0['tick_med']:.2f}, p99 {a1['tick_p99'] / a0['tick_p99']:.2f};"
              f" tick interval p99 {a1['gap_p99'] / a0['gap_p99']:.2f}", flush=True)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
