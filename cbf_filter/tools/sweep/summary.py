"""Per-group figures of a sweep: a Markdown table and a Pareto plot.

A group is (scene, method, parameter set): the trials of its seeds. Per
group: trials, successes, collisions, the minimum true clearance over all
its trials, and the tick median / p99 over all its ticks pooled (as
``cbf-filter bench`` pools them). Tick times measured with more than one
worker on the machine are marked as taken under load: the workers share
cores and caches, so they are pessimistic and only comparable within the
sweep; timing claims belong to a dedicated ``cbf-filter bench`` run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .spec import group_of


@dataclass
class Group:
    """The pooled figures of one (scene, method, parameter set)."""

    scene: str
    method: str
    params: str
    key_params: dict = field(default_factory=dict)  # the set as a mapping (for tune)
    robot: str = ""
    trials: int = 0
    successes: int = 0
    collisions: int = 0
    errors: int = 0
    min_clearance_m: float = math.inf
    ticks: list = field(default_factory=list, repr=False)
    under_load: bool = False

    @property
    def success_rate(self) -> float:
        return self.successes / self.trials if self.trials else 0.0

    @property
    def tick_median(self) -> float:
        return float(np.median(self.ticks)) if self.ticks else math.nan

    @property
    def tick_p99(self) -> float:
        return float(np.percentile(self.ticks, 99)) if self.ticks else math.nan


def groups(rows: list[dict]) -> list[Group]:
    """Groups of result rows, in first-seen order (error rows count as errors)."""
    out: dict[tuple, Group] = {}
    for r in rows:
        g = group_of(r["key"])
        grp = out.get(g)
        if grp is None:
            grp = out[g] = Group(*g, key_params=dict(r["key"]["params"]),
                                 robot=str(r["key"]["robot"].get("urdf") or ""))
        if "error" in r:
            grp.errors += 1
            continue
        res = r["result"]
        grp.trials += 1
        grp.successes += bool(res["success"])
        grp.collisions += bool(res["collided"])
        mc = res["min_clearance_m"]
        grp.min_clearance_m = min(grp.min_clearance_m, math.inf if mc is None else mc)
        grp.ticks.extend(r.get("ticks_ms") or [])
        grp.under_load |= bool(r.get("under_load"))
    return list(out.values())


def _mm(x: float) -> str:
    return f"{x * 1e3:.2f}" if math.isfinite(x) else "-"


def _ms(x: float) -> str:
    return f"{x:.2f}" if math.isfinite(x) else "-"


def format_table(gs: list[Group], workers_note: str = "") -> str:
    """Markdown: one row per group; tick columns marked * when taken under load."""
    load = any(g.under_load for g in gs)
    star = " *" if load else ""
    head = (f"| # | scene | method | parameters | success | collisions | min clearance (mm) | "
            f"tick median (ms){star} | tick p99 (ms){star} |")
    rows = [head, "|" + "---|" * (head.count("|") - 1)]
    for i, g in enumerate(gs, 1):
        err = f" ({g.errors} lost)" if g.errors else ""
        rows.append(f"| {i} | {g.scene} | {g.method} | {g.params} | {g.successes}/{g.trials}{err} "
                    f"| {g.collisions}/{g.trials} | {_mm(g.min_clearance_m)} | "
                    f"{_ms(g.tick_median)} | {_ms(g.tick_p99)} |")
    if load:
        rows.append("")
        rows.append("\\* tick times taken under load: trials ran in parallel and shared the "
                    f"cores{workers_note}; compare them within this table only, and take timing "
                    "claims from a dedicated `cbf-filter bench` run.")
    return "\n".join(rows)


def pareto_front(gs: list[Group]) -> list[Group]:
    """Collision-free groups not dominated in (higher success, lower tick p99)."""
    ok = [g for g in gs if g.collisions == 0 and g.trials and math.isfinite(g.tick_p99)]
    return [g for g in ok if not any(
        (o.success_rate >= g.success_rate and o.tick_p99 <= g.tick_p99)
        and (o.success_rate > g.success_rate or o.tick_p99 < g.tick_p99) for o in ok)]


def plot_pareto(gs: list[Group], path: str, title: str = "") -> None:
    """Success rate against tick p99 per group; groups with a collision as red
    crosses, the collision-free Pareto front joined by a line; each point
    labelled with its table row number."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    for i, g in enumerate(gs, 1):
        if not g.trials or not math.isfinite(g.tick_p99):
            continue
        hit = g.collisions > 0
        ax.scatter(g.tick_p99, g.success_rate * 100, marker="x" if hit else "o",
                   c="tab:red" if hit else "tab:blue", s=40, zorder=3)
        ax.annotate(str(i), (g.tick_p99, g.success_rate * 100), textcoords="offset points",
                    xytext=(4, 3), fontsize=8)
    front = sorted(pareto_front(gs), key=lambda g: g.tick_p99)
    if front:
        ax.plot([g.tick_p99 for g in front], [g.success_rate * 100 for g in front], "-",
                c="tab:blue", alpha=0.5, label="Pareto front (no collision)")
    ax.scatter([], [], marker="x", c="tab:red", label="collided in some trial")
    ax.scatter([], [], marker="o", c="tab:blue", label="no collision")
    load = " (under load: parallel workers)" if any(g.under_load for g in gs) else ""
    ax.set_xlabel(f"tick p99 (ms){load}")
    ax.set_ylabel("success (%)")
    ax.set_ylim(-5, 105)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best", framealpha=0.6)
    ax.set_title(title or "sweep: success vs tick p99 (numbers: table rows)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def deterministic(row: dict) -> tuple:
    """The parts of a result that depend only on the trial, not on the machine
    or its load: success, collision, min clearance, time to goal, ticks,
    fast-path share, fallbacks, replans."""
    r = row["result"]
    return (r["success"], r["collided"], r["min_clearance_m"], r["time_to_goal_s"], r["ticks"],
            r["fast_path_share"], r["fallbacks"], r["replans"])


def compare(a: list[dict], b: list[dict]) -> tuple[int, list[str]]:
    """(trials in both, ids whose deterministic results differ)."""
    da = {r["id"]: r for r in a if "error" not in r}
    db = {r["id"]: r for r in b if "error" not in r}
    common = sorted(set(da) & set(db))
    return len(common), [k for k in common if deterministic(da[k]) != deterministic(db[k])]
