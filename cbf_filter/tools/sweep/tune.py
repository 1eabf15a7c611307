"""``cbf-filter tune``: the parameter set to ship for one arm.

Over the sweep's scenes (all of one arm), a candidate is a (method,
parameter set) with its trials in every scene. It qualifies when it has no
collision and no lost trial in any scene and its tick p99 is within the
budget in every scene; among those the most successes win, ties going to
the lower worst-scene tick p99. The winner is written as a params file for
``filter_node`` (a ``/**:`` block, so it applies under any node name and
namespace) with the evidence table (Markdown) beside it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from cbf_filter.core.paths import scene_path
from cbf_filter.core.obstacles.scene import load_scene

from .spec import group_of
from .summary import Group, format_table, groups, plot_pareto


@dataclass
class Candidate:
    """One (method, parameter set) over all scenes."""

    method: str
    params: str
    per_scene: list[Group] = field(default_factory=list)
    rows: list = field(default_factory=list, repr=False)
    timed_p99: float | None = None  # worst-scene tick p99 of a dedicated run (ms)

    @property
    def successes(self) -> int:
        return sum(g.successes for g in self.per_scene)

    @property
    def trials(self) -> int:
        return sum(g.trials for g in self.per_scene)

    @property
    def collisions(self) -> int:
        return sum(g.collisions for g in self.per_scene)

    @property
    def worst_p99(self) -> float:
        """Worst-scene tick p99 of the sweep itself (under load when parallel)."""
        ps = [g.tick_p99 for g in self.per_scene]
        return max(ps) if ps and all(math.isfinite(p) for p in ps) else math.inf

    @property
    def budget_p99(self) -> float:
        """The tick p99 the budget is judged on: the dedicated run's if there was one."""
        return self.worst_p99 if self.timed_p99 is None else self.timed_p99

    def unsafe(self, scenes: int) -> str:
        """'' when the outcomes allow the candidate, else why not."""
        if len(self.per_scene) < scenes:
            return "not run in every scene"
        if any(g.errors for g in self.per_scene):
            return "lost trials"
        if self.collisions:
            return f"{self.collisions} collision(s)"
        if self.method == "passthrough":
            return "passthrough does not filter"
        return ""

    def why_not(self, scenes: int, budget_ms: float) -> str:
        """'' when the candidate qualifies, else the first reason it does not."""
        why = self.unsafe(scenes)
        if not why and not self.budget_p99 <= budget_ms:
            why = f"tick p99 {self.budget_p99:.2f} ms > {budget_ms:g} ms"
        return why


def candidates(rows: list[dict]) -> list[Candidate]:
    """The sweep's groups gathered per (method, parameter set)."""
    out: dict[tuple, Candidate] = {}
    for g in groups(rows):
        out.setdefault((g.method, g.params), Candidate(g.method, g.params)).per_scene.append(g)
    for r in rows:
        out[group_of(r["key"])[1:]].rows.append(r)
    return list(out.values())


def dedicated_p99(cand: Candidate, per_scene: int) -> float:
    """Rerun the first ``per_scene`` trials of each scene of ``cand`` one after
    another in this process (no parallel workers of the sweep's own) and
    return the worst scene's tick p99 (ms). Each rerun must reproduce its
    sweep row's outcome (the trial is deterministic); RuntimeError if not."""
    import numpy as np

    from .summary import deterministic
    from .trial import run_key

    ticks: dict[str, list] = {}
    for r in cand.rows:
        sc = r["key"]["scene"]
        if "error" in r or len(ticks.setdefault(sc, [])) >= per_scene:
            continue
        again = run_key(r["key"])
        if deterministic(again) != deterministic(r):
            raise RuntimeError(f"trial {r['id']} did not reproduce its sweep result")
        ticks[sc].append(again["ticks_ms"])
    return max(float(np.percentile([t for run in runs for t in run], 99))
               for runs in ticks.values())


def choose(cands: list[Candidate], scenes: int, budget_ms: float,
           timing_trials: int = 0) -> Candidate | None:
    """The allowed candidate with the most successes (then the lowest sweep
    tick p99) whose tick p99 meets the budget. With ``timing_trials`` the
    budget is judged on a dedicated rerun of that many trials per scene
    (:func:`dedicated_p99`), candidate by candidate in that order."""
    ok = sorted((c for c in cands if not c.unsafe(scenes)),
                key=lambda c: (-c.successes, c.worst_p99))
    for c in ok:
        if timing_trials > 0:
            c.timed_p99 = dedicated_p99(c, timing_trials)
        if c.budget_p99 <= budget_ms:
            return c
    return None


def node_parameters(row: dict) -> dict:
    """filter_node parameters of a trial key: the arm (URDF, joints, collision
    geometry) and every FilterConfig field the node declares."""
    from cbf_filter.nodes.filter_node import PARAMS  # the node's own declarations

    key = row["key"]
    declared = {p.name for p in PARAMS}
    scene = load_scene(scene_path(key["scene"]))
    urdf = key["robot"]["urdf"] or scene.robot or "package://cbf_filter/urdf/gen3.urdf"
    out: dict = {"urdf_path": urdf}
    if key["robot"]["srdf"] or (scene.srdf and not key["robot"]["urdf"]):
        out["srdf_path"] = key["robot"]["srdf"] or scene.srdf
    if scene.joints:
        out["joints"] = list(scene.joints)
    out["collision_geometry"] = key["robot"]["collision_geometry"]
    out.update({k: v for k, v in key["filter"].items() if k in declared})
    return out


def evidence(cands: list[Candidate], chosen: Candidate | None, rows: list[dict],
             scenes: int, budget_ms: float, command: str) -> str:
    """The Markdown beside the params file: ranking, rule, per-scene table."""
    timing = any(c.timed_p99 is not None for c in cands)
    judged = ("a dedicated rerun's tick p99 (its first trials per scene, one after another in "
              "this process: the sweep's parallel tick times are taken under load)" if timing
              else "the sweep's tick p99")
    lines = ["# cbf-filter tune: evidence", "", f"Command: `{command}`", "",
             f"Rule: no collision and no lost trial in any of the {scenes} scene(s); in order "
             f"of most successes, then lowest sweep tick p99, the first set whose worst-scene "
             f"tick p99 is <= {budget_ms:g} ms, judged on {judged}.", "",
             "| method | parameters | success | collisions | worst tick p99, sweep (ms) | "
             "worst tick p99, dedicated (ms) | verdict |",
             "|---|---|---|---|---|---|---|"]
    for c in sorted(cands, key=lambda c: (bool(c.why_not(scenes, budget_ms)), -c.successes,
                                          c.worst_p99)):
        verdict = "**chosen**" if c is chosen else (c.why_not(scenes, budget_ms) or "qualifies")
        if timing and c is not chosen and not c.unsafe(scenes) and c.timed_p99 is None:
            verdict = "allowed, not timed (ranked below the chosen set)"
        timed = "-" if c.timed_p99 is None else f"{c.timed_p99:.2f}"
        lines.append(f"| {c.method} | {c.params} | {c.successes}/{c.trials} | "
                     f"{c.collisions}/{c.trials} | {c.worst_p99:.2f} | {timed} | {verdict} |")
    lines += ["", "Per scene:", "", format_table(groups(rows)), ""]
    return "\n".join(lines)


def write_params(path: Path, params: dict, header: str) -> None:
    """A params file ``filter_node --ros-args --params-file`` takes."""
    body = yaml.safe_dump({"/**": {"ros__parameters": params}}, sort_keys=False,
                          default_flow_style=None)
    path.write_text("".join(f"# {line}\n" if line else "#\n" for line in header.splitlines())
                    + body)


def check_params(params: dict) -> None:
    """Every key a filter_node parameter, every value of its declared type
    and within its bounds or choices (ValueError naming the first bad one)."""
    from cbf_filter.nodes.filter_node import PARAMS

    specs = {p.name: p for p in PARAMS}
    for k, v in params.items():
        s = specs.get(k)
        if s is None:
            raise ValueError(f"params: '{k}' is not a filter_node parameter")
        if s.array is not None:
            if not isinstance(v, list) or not all(isinstance(x, s.array) for x in v):
                raise ValueError(f"params: '{k}' must be a list of {s.array.__name__}")
            continue
        if type(v) is not type(s.default):
            raise ValueError(f"params: '{k}' must be {type(s.default).__name__}, got {v!r}")
        if s.choices and v not in s.choices:
            raise ValueError(f"params: '{k}' must be one of {', '.join(s.choices)}, got {v!r}")
        lo_bad = s.lo is not None and (v <= s.lo if s.open_lo else v < s.lo)
        hi_bad = s.hi is not None and (v >= s.hi if s.open_hi else v > s.hi)
        if lo_bad or hi_bad:
            raise ValueError(f"params: '{k}' = {v!r} is outside [{s.lo}, {s.hi}]")


def _undeclared(rows: list[dict]) -> list[str]:
    """Swept or fixed FilterConfig fields the node does not declare (it runs
    its default for them: the params file cannot carry them)."""
    from cbf_filter.nodes.filter_node import PARAMS

    declared = {p.name for p in PARAMS}
    names = {k for r in rows for k in r["key"]["params"] if not k.startswith("follower.")}
    return sorted(n for n in names if n not in declared)


def write_tuned(sweep, rows: list[dict], out: Path, budget_ms: float | None,
                command: str, timing_trials: int = 0) -> int:
    """Choose among the sweep's rows and write ``out`` (params) and ``out.md``
    (evidence); 0 when a set was chosen, 1 when none qualifies (only the
    evidence is written then)."""
    arms = {(r["key"]["robot"]["urdf"], load_scene(scene_path(r["key"]["scene"])).robot)
            for r in rows}
    if len(arms) > 1:
        raise ValueError(f"{sweep.source}: tune wants the scenes of one arm, got "
                         f"{len(arms)} robots")
    rate = rows[0]["key"]["filter"]["rate_hz"] if rows else 100.0
    budget = 1000.0 / rate if budget_ms is None else budget_ms
    cands = candidates(rows)
    loaded = any(r.get("under_load") for r in rows)
    chosen = choose(cands, len(sweep.scenes), budget, timing_trials if loaded else 0)
    md = out.with_suffix(".md")
    md.write_text(evidence(cands, chosen, rows, len(sweep.scenes), budget, command))
    plot_pareto(groups(rows), str(out.with_suffix(".png")),
                f"tune {sweep.name}: success vs tick p99 (numbers: per-scene table rows)")
    if chosen is None:
        stale = out.exists()
        out.unlink(missing_ok=True)  # a params file beside evidence that rejects it would mislead
        print(f"tune: no parameter set qualifies (evidence: {md}); "
              + (f"removed the earlier {out}" if stale else f"nothing written to {out}"))
        return 1
    row = next(r for r in rows if group_of(r["key"])[1:] == (chosen.method, chosen.params))
    params = node_parameters(row)
    check_params(params)
    skipped = _undeclared(rows)
    follower = {k: v for k, v in row["key"]["params"].items() if k.startswith("follower.")}
    header = "\n".join([
        f"filter_node parameters chosen by `{command}`",
        f"over {', '.join(sweep.scenes)}: {chosen.method}, {chosen.params};",
        f"{chosen.successes}/{chosen.trials} successes, {chosen.collisions} collisions, "
        f"worst tick p99 {chosen.budget_p99:.2f} ms (budget {budget:g} ms; "
        + ("a dedicated rerun in one process" if chosen.timed_p99 is not None else
           "the sweep's, under load" if loaded else "the sweep's, one process") + ").",
        f"Evidence: {md.name}. Use: filter_node --ros-args --params-file {out.name} "
        "-p scene_file:=<your cell>",
        *([f"Not node parameters (the node keeps its defaults): {', '.join(skipped)}"]
          if skipped else []),
        *([f"Follower settings of this set (waypoint_follower, not this node): {follower}"]
          if follower else []),
    ])
    write_params(out, params, header)
    print(f"tune: {chosen.method}, {chosen.params}: {chosen.successes}/{chosen.trials} "
          f"successes, no collision, worst tick p99 {chosen.budget_p99:.2f} ms -> {out} "
          f"(evidence {md})")
    return 0


def check_closed_loop(sweep, params_path: Path, duration: float | None = None) -> int:
    """Run the demo loop (mock_arm -> filter_node -> waypoint_follower, real
    processes) on each scene of the sweep with the filter parameters of
    ``params_path``; print and append to the evidence whether it reached the
    goal without collision. 0 when every scene did, else 1."""
    from cbf_filter.tools.demo import DemoSetup, run

    params = yaml.safe_load(params_path.read_text())["/**"]["ros__parameters"]
    robot_keys = ("urdf_path", "srdf_path", "joints", "collision_geometry")
    extra = {k: (str(v).lower() if isinstance(v, bool) else v) for k, v in params.items()
             if k not in robot_keys}
    lines, ok = ["", "Closed loop with these parameters (`cbf-filter tune --check`: mock_arm, "
                 "filter_node, waypoint_follower as processes; the demo's measurement):", "",
                 "| scene | goal reached | min true clearance (mm) | collision | ticks |",
                 "|---|---|---|---|---|"], True
    for sc in sweep.scenes:
        limit = duration or load_scene(scene_path(sc)).time_limit or 60.0
        r = run(sc, params["method"], float(limit), params_path.parent / f"{params_path.stem}_check",
                progress=False, setup=DemoSetup(extra_params=extra))
        good = r.goal_reached and not r.collided and not r.error
        ok &= good
        lines.append(f"| {Path(sc).stem} | {'yes' if r.goal_reached else 'no'} | "
                     f"{r.min_clearance_mm:.2f} | {'yes' if r.collided else 'no'} | {r.ticks} |"
                     + (f" error: {r.error}" if r.error else ""))
        print(f"tune --check: {Path(sc).stem}: goal {'reached' if r.goal_reached else 'MISSED'}, "
              f"min clearance {r.min_clearance_mm:.2f} mm"
              + (", COLLISION" if r.collided else "") + (f", error: {r.error}" if r.error else ""))
    md = params_path.with_suffix(".md")
    md.write_text(md.read_text() + "\n".join(lines) + "\n")
    return 0 if ok else 1
