"""The table of a multi-scene, multi-method ``cbf-filter bench`` run.

Tick times are machine-dependent; each row's ratio to the first row (run in
the same process, moments apart) is the figure that carries over between
machines."""

from __future__ import annotations

import math


def _ratio(x: float, ref: float) -> str:
    return f"{x / ref:.2f}" if ref and math.isfinite(x) and math.isfinite(ref) else "-"


def format_table(outs: list[dict]) -> str:
    """Markdown: robot, geometry, scene, method, success, collisions, min
    clearance, tick median / p99, constructed-tick p99, load time, and the
    tick-time ratios against the first row."""
    ref = outs[0]["summary"]
    head = ("| robot | geometry | scene | method | success | collisions | min clearance (mm) | "
            "tick median (ms) | tick p99 (ms) | constructed p99 (ms) | load (s) | "
            "median / ref | constructed p99 / ref |")
    rows = [head, "|" + "---|" * (head.count("|") - 1)]
    for o in outs:
        s = o["summary"]
        k = len(o["trials"])
        ok = sum(t["success"] for t in o["trials"])
        coll = sum(t["collided"] for t in o["trials"])
        rows.append(
            f"| {o['robot_name']} | {_geometry(o)} | {o['scene']} | {o['method']} | "
            f"{ok}/{k} | {coll}/{k} | {s['min_clearance_m'] * 1e3:.2f} | "
            f"{s['tick_ms_median']:.2f} | {s['tick_ms_p99']:.2f} | "
            f"{s['constructed_tick_ms_p99']:.2f} | {s['load_s']:.2f} | "
            f"{_ratio(s['tick_ms_median'], ref['tick_ms_median'])} | "
            f"{_ratio(s['constructed_tick_ms_p99'], ref['constructed_tick_ms_p99'])} |")
    return "\n".join(rows)


def _geometry(o: dict) -> str:
    return "cloud" if o.get("obstacles") == "cloud" else o["collision_geometry"]


def cloud_line(o: dict) -> str:
    """One line of a cloud run: the camera, the clouds' costs, safe stops."""
    c, s = o["cloud"], o["summary"]
    pre, ren = c["preprocess_ms"], c["render_ms"]
    return (f"  cloud {c['width']}x{c['height']} at {c['rate_hz']:g} Hz (latency "
            f"{c['latency_s'] * 1e3:.0f} ms, v = {c['max_obstacle_speed']:g} m/s): "
            f"{c['accepted']} clouds ({c['refused']} refused), preprocessing median "
            f"{pre['median']:.1f} ms p99 {pre['p99']:.1f} ms, rendering median "
            f"{ren['median']:.1f} ms, voxels median {c['voxels']['median']:.0f}, arm voxels "
            f"removed median {c['arm_voxels']['median']:.0f}; stopped safely (no collision, "
            f"goal not reached) {s['stopped_safely']}/{len(o['trials'])}")


def _cpu_ratio(s: dict, ref: dict) -> str:
    """The same ratios in the tick's CPU time (thread_time), when both runs have it."""
    if "tick_cpu_ms_median" not in s or "tick_cpu_ms_median" not in ref:
        return ""
    return (f"; CPU median {_ratio(s['tick_cpu_ms_median'], ref['tick_cpu_ms_median'])} "
            f"({s['tick_cpu_ms_median']:.2f} / {ref['tick_cpu_ms_median']:.2f} ms), p99 "
            f"{_ratio(s['tick_cpu_ms_p99'], ref['tick_cpu_ms_p99'])} "
            f"({s['tick_cpu_ms_p99']:.2f} / {ref['tick_cpu_ms_p99']:.2f} ms)")


def cloud_ratios(outs: list[dict]) -> list[str]:
    """``cloud / primitives`` tick median and p99 per scene and method run both ways."""
    prim = {(o["scene"], o["method"]): o["summary"] for o in outs if o.get("obstacles") != "cloud"}
    lines = []
    for o in outs:
        ref = prim.get((o["scene"], o["method"]))
        if o.get("obstacles") == "cloud" and ref is not None:
            s = o["summary"]
            lines.append(f"{o['scene']} / {o['method']}: tick median cloud / primitives "
                         f"{_ratio(s['tick_ms_median'], ref['tick_ms_median'])} "
                         f"({s['tick_ms_median']:.2f} / {ref['tick_ms_median']:.2f} ms), p99 "
                         f"{_ratio(s['tick_ms_p99'], ref['tick_ms_p99'])} "
                         f"({s['tick_ms_p99']:.2f} / {ref['tick_ms_p99']:.2f} ms)" + _cpu_ratio(s, ref))
    return lines


def _arm(o: dict) -> str:
    a = o.get("arm_acceleration")
    if a is None:
        return "-"
    acc = [x for x in a["acceleration"] if math.isfinite(x)]
    if not acc:
        return "inf"
    return f"{min(acc):g}" if min(acc) == max(acc) else f"{min(acc):g}-{max(acc):g} ({a['spec']})"


def _time_to_goal(o: dict) -> str:
    ttg = sorted(t["time_to_goal_s"] for t in o["trials"] if t["success"])
    return f"{ttg[len(ttg) // 2]:.2f}" if ttg else "-"


#: The summary's constructed-tick CPU-time p99 (ms; runs with a plant limit).
CPU = "constructed_tick_cpu_ms_p99"


def accel_table(outs: list[dict]) -> str:
    """Markdown of an ``--arm-acceleration`` run: scene, method, the arm's
    limit ``A`` (rad/s²) and whether the filter was told it, success,
    collisions, min clearance, median time to goal (successful trials), peak
    commanded acceleration and its ratio to ``A``, peak jerk, and the
    constructed-tick p99, wall and CPU time (``time.thread_time``: what a
    busy neighbour adds stays out of it), each with its ratio to the first
    row's (same process)."""
    ref = outs[0]["summary"]
    head = ("| scene | method | replan | A (rad/s²) | filter told | success | collisions | "
            "min clearance (mm) | time to goal (s, median) | peak accel (rad/s²) | "
            "peak accel / A | peak jerk (rad/s³) | constructed p99 (ms) | "
            "constructed p99 / ref | constructed CPU p99 (ms) | CPU p99 / ref |")
    rows = [head, "|" + "---|" * (head.count("|") - 1)]
    for o in outs:
        s, a = o["summary"], o.get("arm_acceleration") or {}
        k = len(o["trials"])
        ok = sum(t["success"] for t in o["trials"])
        coll = sum(t["collided"] for t in o["trials"])
        told = ("yes" if a.get("filter_told") else "no") if _arm(o) not in ("-", "inf") else "-"
        ratio = s.get("peak_accel_ratio", math.nan)
        rows.append(
            f"| {o['scene']} | {o['method']} | {'yes' if o['follower']['replan'] else 'no'} | "
            f"{_arm(o)} | {told} | {ok}/{k} | {coll}/{k} | {s['min_clearance_m'] * 1e3:.2f} | "
            f"{_time_to_goal(o)} | {s['peak_accel']:.1f} | "
            f"{f'{ratio:.2f}' if math.isfinite(ratio) else '-'} | {s['peak_jerk']:.0f} | "
            f"{s['constructed_tick_ms_p99']:.2f} | "
            f"{_ratio(s['constructed_tick_ms_p99'], ref['constructed_tick_ms_p99'])} | "
            f"{s.get(CPU, math.nan):.2f} | {_ratio(s.get(CPU, math.nan), ref.get(CPU, math.nan))} |")
    return "\n".join(rows)
