"""The soak report as text (``cbf-filter soak`` prints it)."""
from __future__ import annotations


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
                     f"{rt['validity_s'] * 1e3:g} ms, late ticks {rt['late_ticks']}, deadline "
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
