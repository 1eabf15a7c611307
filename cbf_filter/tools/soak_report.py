"""What ``cbf-filter soak`` counts and reports: the per-tick tallies
(:class:`Tally`), the memory trace (:class:`MemoryTrace`), the report's
fields (:func:`build_report`) and its text (:func:`format_report`)."""
from __future__ import annotations

import math
import sys
from collections import Counter
from dataclasses import dataclass, field

import numpy as np


def rss_mb() -> float:
    """Resident set size of this process (MB) from /proc/self/status (nan elsewhere)."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return math.nan


def _slope_per_10k(ticks: list[int], values: list[float]) -> float:
    """Least-squares slope of ``values`` over ``ticks``, per 10 000 ticks."""
    if len(ticks) < 2:
        return 0.0
    x, y = np.asarray(ticks, float), np.asarray(values, float)
    if np.ptp(x) == 0:
        return 0.0
    return float(np.polyfit(x, y, 1)[0] * 1e4)


@dataclass
class MemoryTrace:
    """RSS and Python's allocated blocks, sampled at chosen ticks."""

    ticks: list[int] = field(default_factory=list)
    rss: list[float] = field(default_factory=list)
    blocks: list[int] = field(default_factory=list)

    def sample(self, k: int) -> None:
        self.ticks.append(k)
        self.rss.append(rss_mb())
        self.blocks.append(sys.getallocatedblocks())

    def report(self, warmup: int) -> dict:
        """Start, after ``warmup`` ticks and end, with the least-squares slopes after warm-up."""
        after = [i for i, kk in enumerate(self.ticks) if kk >= warmup]
        i_w = after[0] if after else 0
        rss_w = self.rss[i_w]
        ticks_after = [self.ticks[i] for i in after]
        return {
            "warmup_ticks": warmup,
            "rss_start_mb": self.rss[0],
            "rss_after_warmup_mb": rss_w,
            "rss_end_mb": self.rss[-1],
            "rss_growth_after_warmup_mb": self.rss[-1] - rss_w,
            "rss_slope_mb_per_10k_ticks": _slope_per_10k(ticks_after, [self.rss[i] for i in after]),
            "blocks_after_warmup": self.blocks[i_w],
            "blocks_end": self.blocks[-1],
            "blocks_slope_per_10k_ticks": _slope_per_10k(ticks_after,
                                                         [self.blocks[i] for i in after]),
            "samples": len(self.ticks),
        }


def _reason_key(reason: str) -> str:
    """Group fallback reasons (drop numbers so that similar ones add up)."""
    import re

    return re.sub(r"[-+]?\d[\d.e+-]*", "#", reason)[:80]


@dataclass
class Tally:
    """The soak's counts: what the filter answered and what the truth saw."""

    counts: Counter = field(default_factory=Counter)
    reasons: Counter = field(default_factory=Counter)  # fallback reasons, numbers dropped
    paths: Counter = field(default_factory=Counter)
    injected: Counter = field(default_factory=Counter)  # garbage by kind
    collision_pairs: Counter = field(default_factory=Counter)
    collision_ticks: list[int] = field(default_factory=list)  # the first 20
    h_min_true: float = math.inf
    h_min_tick: int = -1

    def output(self, res, bad: str | None, vmax: np.ndarray,
               stop: np.ndarray | None = None) -> np.ndarray:
        """Count the tick's answer ``res`` (a ``FilterResult``; ``bad``: the kind
        of garbage given as the nominal, or None; ``stop``: the filter's
        fallback command for the tick, zero when not given or without
        acceleration limits, the braking step with them); returns the command
        the arm executes (zero for a non-finite one)."""
        n = len(vmax)
        u = res.u
        self.paths[res.path] += 1
        if res.path == "fallback":
            self.reasons[_reason_key(res.reason)] += 1
        finite = u.shape == (n,) and bool(np.all(np.isfinite(u)))
        if not finite:
            self.counts["nan_outputs"] += 1
            u = np.zeros(n)
        elif np.any(np.abs(u) > vmax * (1 + 1e-9)):
            self.counts["over_limit_outputs"] += 1
        if bad not in (None, "huge") and not np.array_equal(u, np.zeros(n) if stop is None
                                                            else stop):
            # (a finite 1e308 is a valid command to the core: it is filtered and clipped)
            self.counts["garbage_leaked"] += 1
        return u

    def truth(self, k: int, h_seg: float, seg_pair, u: np.ndarray) -> None:
        """Count tick ``k``'s true clearance ``h_seg`` along its segment (``seg_pair``
        the pair that had it) under the executed command ``u``."""
        if h_seg < self.h_min_true:
            self.h_min_true, self.h_min_tick = h_seg, k
        if h_seg < 0:
            self.counts["collision_ticks"] += 1
            self.collision_pairs[f"{seg_pair.name_a}-{seg_pair.name_b}"] += 1
            if not np.any(u):
                self.counts["collision_ticks_stopped"] += 1
            if len(self.collision_ticks) < 20:
                self.collision_ticks.append(k)


def build_report(opt, scene_file: str, filt, tally: Tally, memory: MemoryTrace,
                 tick_ms: np.ndarray, wall: float, warmup: int,
                 realtime: dict | None = None) -> dict:
    """The soak's report (``opt`` its ``SoakOptions``, ``filt`` its ``SafetyFilter``,
    ``realtime`` the real-time arm's own report); ``ok`` when the "must be 0"
    counts are 0."""
    counts = tally.counts
    report = {
        "scene": scene_file,
        "method": opt.method,
        "seed": opt.seed,
        "ticks": opt.ticks,
        "rate_hz": opt.rate_hz,
        "samples": filt.samples,
        "substeps": opt.substeps,
        "wall_s": wall,
        "load_processes": opt.load,
        "collision_ticks": counts["collision_ticks"],
        "first_collision_ticks": tally.collision_ticks,
        "collision_ticks_stopped": counts["collision_ticks_stopped"],
        "collision_pairs": dict(tally.collision_pairs.most_common(10)),
        "nan_outputs": counts["nan_outputs"],
        "over_limit_outputs": counts["over_limit_outputs"],
        "garbage_injected": sum(tally.injected.values()),
        "garbage_by_kind": dict(tally.injected),
        "garbage_leaked": counts["garbage_leaked"],
        "position_limit_ticks": counts["position_limit_ticks"],
        "scene_changes": counts["scene_changes"],
        "min_true_h_m": tally.h_min_true,
        "min_true_h_tick": tally.h_min_tick,
        "paths": dict(tally.paths),
        "fallbacks": filt.fallbacks,
        "kept": filt.kept,
        "fallback_reasons": dict(tally.reasons.most_common(10)),
        "tick_ms": {"median": float(np.median(tick_ms)), "p99": float(np.percentile(tick_ms, 99)),
                    "max": float(np.max(tick_ms)), "mean": float(np.mean(tick_ms))},
        "memory": memory.report(warmup),
    }
    if realtime is not None:
        report["realtime"] = realtime
    report["ok"] = (report["collision_ticks"] == 0 and report["nan_outputs"] == 0
                    and report["over_limit_outputs"] == 0 and report["garbage_leaked"] == 0)
    return report


def format_report(r: dict) -> str:
    m, tm = r["memory"], r["tick_ms"]
    lines = [
        f"soak: {r['ticks']} ticks of {r['method']} at {r['rate_hz']:g} Hz on {r['scene']} "
        f"(seed {r['seed']}, N = {r['samples']}, {r['substeps']} substeps), {r['wall_s']:.1f} s",
        f"  collisions (true h < 0 on a tick's segment): {r['collision_ticks']}"
        f" ({r['collision_ticks_stopped']} with the arm stopped: an obstacle moved into it)"
        f"   min true h: {r['min_true_h_m'] * 1e3:.2f} mm (tick {r['min_true_h_tick']})",
        f"  NaN outputs: {r['nan_outputs']}   over-limit outputs: {r['over_limit_outputs']}"
        f"   garbage injected: {r['garbage_injected']}, leaked: {r['garbage_leaked']}",
        f"  paths: {', '.join(f'{k} {v}' for k, v in sorted(r['paths'].items()))}"
        f"   fallbacks: {r['fallbacks']}   scene changes: {r['scene_changes']}"
        f"   position-limit ticks: {r['position_limit_ticks']}",
        f"  tick time: median {tm['median']:.2f} ms, p99 {tm['p99']:.2f} ms, max {tm['max']:.2f} ms",
        f"  memory (RSS): start {m['rss_start_mb']:.1f} MB, after warm-up ({m['warmup_ticks']} "
        f"ticks) {m['rss_after_warmup_mb']:.1f} MB, end {m['rss_end_mb']:.1f} MB, growth "
        f"{m['rss_growth_after_warmup_mb']:+.2f} MB, slope {m['rss_slope_mb_per_10k_ticks']:+.3f}"
        f" MB/10k ticks; Python blocks slope {m['blocks_slope_per_10k_ticks']:+.0f}/10k ticks",
    ]
    if "realtime" in r:
        rt = r["realtime"]
        lines.append(f"  real time (--load {r.get('load_processes', 0)}): validity "
                     f"{rt['validity_s'] * 1e3:g} ms, late ticks {rt['late_ticks']}, sent as "
                     f"zero past their start {rt.get('zeroed_late', 0)}, deadline "
                     f"ticks {r['paths'].get('deadline', 0)}, commands at rest before the next "
                     f"{rt['expired_before_next']}; a held forward-controller command would have "
                     f"outlived its validity by {rt['would_outlive_s'] * 1e3:.0f} ms in all")
    if r["collision_pairs"]:
        lines.append("  collision pairs: " + ", ".join(
            f"{k} {v}" for k, v in r["collision_pairs"].items()))
    if r["fallback_reasons"]:
        lines.append("  fallback reasons: " + "; ".join(
            f"{v}× {k}" for k, v in r["fallback_reasons"].items()))
    lines.append("  result: " + ("OK" if r["ok"] else "FAILED (collision, NaN, over-limit or "
                                 "leaked garbage)"))
    return "\n".join(lines)


def report_table(r: dict) -> str:
    """The report's figures as the Markdown table docs/safety.md shows ("Soak")."""
    from .bench.doc_block import markdown_table
    m, tm = r["memory"], r["tick_ms"]
    paths = r["paths"]
    rows = [
        ["NaN outputs / over-limit outputs / garbage leaked",
         f"{r['nan_outputs']} / {r['over_limit_outputs']} / {r['garbage_leaked']} "
         f"({r['garbage_injected']} injected)"],
        ["collision ticks (true h < 0)", str(r["collision_ticks"])],
        ["min true h", f"{r['min_true_h_m'] * 1e3:.2f} mm"],
        ["paths", ", ".join(f"{k} {v}" for k, v in sorted(paths.items()))],
        ["constructed ticks that kept the barrier", str(r.get("kept", 0))],
        ["tick time median / p99 / max", f"{tm['median']:.2f} / {tm['p99']:.1f} / {tm['max']:.1f} ms"],
        ["RSS after warm-up → end", f"{m['rss_after_warmup_mb']:.1f} → {m['rss_end_mb']:.1f} MB "
         f"({m['rss_slope_mb_per_10k_ticks']:+.2f} MB per 10 000 ticks)"],
        ["wall time", f"{r['wall_s'] / 60:.0f} min"],
    ]
    return markdown_table(["figure", f"{r['ticks']} ticks, N = {r['samples']}, seed {r['seed']}"],
                          rows)
