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
            f"| {o['robot_name']} | {o['collision_geometry']} | {o['scene']} | {o['method']} | "
            f"{ok}/{k} | {coll}/{k} | {s['min_clearance_m'] * 1e3:.2f} | "
            f"{s['tick_ms_median']:.2f} | {s['tick_ms_p99']:.2f} | "
            f"{s['constructed_tick_ms_p99']:.2f} | {s['load_s']:.2f} | "
            f"{_ratio(s['tick_ms_median'], ref['tick_ms_median'])} | "
            f"{_ratio(s['constructed_tick_ms_p99'], ref['constructed_tick_ms_p99'])} |")
    return "\n".join(rows)
