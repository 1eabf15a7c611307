"""What the per-tick record (``~/tick_input``, ``~/run_info``) costs filter_node.

    python -m cbf_filter.nodes.tick_cost [--scene window] [--ticks 2000]

Builds a real :class:`FilterNode` in this process (its parameters from
config/gen3_filter.yaml plus the scene), feeds it joint states and nominal
commands of a closed loop toward the scene's waypoints (q += u dt, u the
node's own command), and calls its ``tick()`` directly, timing each call.
Ticks with the record on and off (``RunRecord.tick`` replaced by a no-op)
alternate, so that both see the same phases of the motion and the same
drift of a shared machine. Prints the median
and 99th percentile of the whole tick with and without, their ratio, and the
record's own cost (the ``RunRecord`` calls alone, timed inside the ticks
with the record on): the direct figure. The whole-tick ratios carry the
noise of a tick time that is bimodal (fast path ~0.3 ms, constructed ticks
several ms): when the median falls between the two (short runs) its ratio
swings by tens of per cent either way. No DDS subscriber: publishing with
none listening.
"""
from __future__ import annotations

import argparse
import time

import numpy as np


def measure(scene: str = 'window', ticks: int = 2000) -> dict:
    """Time ``ticks`` calls of a real FilterNode's ``tick()``, record on and off alternately.

    Args:
        scene: a scene name or file (its start and waypoints drive the loop).
        ticks: the number of ticks, half of them with the record.

    Returns:
        The figures :func:`main` prints (milliseconds): medians, p99s and
        means with and without the record, their ratios, the record's own cost.
    """
    import rclpy

    from cbf_filter.nodes.filter_node import FilterNode
    from cbf_filter.core.paths import scene_path, share_dir
    from cbf_filter.core.obstacles.scene import load_scene

    spath = scene_path(scene).resolve()
    sc = load_scene(spath)
    args = ['--ros-args', '--params-file', str(share_dir() / 'config' / 'gen3_filter.yaml'),
            '-p', f'scene_file:={spath}']
    rclpy.init(args=args)  # the default context: FilterNode takes no arguments
    node = None
    try:
        node = FilterNode()
        times, own = _closed_loop(node, sc, ticks)
        return _summary(times, own)
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.shutdown()


def _closed_loop(node, sc, ticks: int) -> tuple[dict[bool, list[float]], list[float]]:
    """Drive ``node`` toward the scene's waypoints (q += u·period) for ``ticks`` ticks.

    Returns:
        ``({record on: tick seconds, record off: tick seconds}, RunRecord.tick seconds)``.
    """
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    rec = node.out.record
    real_tick, own = rec.tick, []

    def timed_tick(*a, **k):
        t0 = time.perf_counter()
        real_tick(*a, **k)
        own.append(time.perf_counter() - t0)

    def off(*a, **k):
        return None

    q = np.array(sc.start, dtype=float)
    goals = [np.asarray(w, dtype=float) for w in sc.waypoints]
    names = list(node.robot.joint_names)
    times: dict[bool, list[float]] = {True: [], False: []}
    stamp = time.time_ns()
    for k in range(ticks):
        on = k % 2 == 0
        rec.tick = timed_tick if on else off
        if len(goals) > 1 and np.linalg.norm(goals[0] - q) < 0.02:
            goals.pop(0)
        u_nom = np.clip(2.0 * (goals[0] - q), -0.8, 0.8)
        stamp += 10_000_000
        js = JointState(name=names, position=q.tolist())
        js.header.stamp.sec, js.header.stamp.nanosec = divmod(stamp, 10**9)
        node.on_state(js)
        node.on_command(Float64MultiArray(data=u_nom.tolist()))
        t0 = time.perf_counter()
        node.tick()
        times[on].append(time.perf_counter() - t0)
        q = q + node.filter.last_command * node.settings.period
    return times, own


def _summary(times: dict[bool, list[float]], own: list[float]) -> dict:
    """Milliseconds: median, p99 and mean with (``on``) and without (``off``) the record."""
    on, off_ = (np.array(times[k]) * 1e3 for k in (True, False))
    own_ms = np.array(own) * 1e3
    return {'ticks_on': len(on), 'ticks_off': len(off_),
            'on_median_ms': float(np.median(on)), 'on_p99_ms': float(np.percentile(on, 99)),
            'off_median_ms': float(np.median(off_)),
            'off_p99_ms': float(np.percentile(off_, 99)),
            'on_mean_ms': float(on.mean()), 'off_mean_ms': float(off_.mean()),
            'ratio_median': float(np.median(on) / np.median(off_)),
            'ratio_p99': float(np.percentile(on, 99) / np.percentile(off_, 99)),
            'record_median_ms': float(np.median(own_ms)),
            'record_p99_ms': float(np.percentile(own_ms, 99))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='python -m cbf_filter.nodes.tick_cost',
                                 description=__doc__.splitlines()[0])
    ap.add_argument('--scene', default='window')
    ap.add_argument('--ticks', type=int, default=2000)
    a = ap.parse_args(argv)
    r = measure(a.scene, a.ticks)
    print(f"filter_node tick(), scene {a.scene}, {r['ticks_on']} ticks with the record, "
          f"{r['ticks_off']} without (alternating)")
    for k, what in (('on', 'with record:   '), ('off', 'without record:')):
        print(f"{what} median {r[k + '_median_ms']:.3f} ms, p99 {r[k + '_p99_ms']:.3f} ms, "
              f"mean {r[k + '_mean_ms']:.3f} ms")
    print(f"ratio:          median {r['ratio_median']:.3f}, p99 {r['ratio_p99']:.3f}, mean "
          f"{r['on_mean_ms'] / r['off_mean_ms']:.3f}")
    print(f"the record alone (RunRecord.tick): median {r['record_median_ms'] * 1e3:.1f} us, "
          f"p99 {r['record_p99_ms'] * 1e3:.1f} us")
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
