"""``bag-info``: topics, types, counts, time span, and what ran."""
from __future__ import annotations

from typing import Any

from .common import BagError, fmt_size, fmt_time, topic_table
from .reader import Bag
from .run import Run, load_run

def _short(v: Any, width: int = 70) -> str:
    import json
    text = json.dumps(v)
    return text if len(text) <= width else f"{text[:width - 10]}... ({len(text)} chars)"


def _run_lines(bag: Bag, run: Run) -> list[str]:
    """bag-info's account of what ran: robot, scene, topic roles, parameters
    at start and every change."""
    from cbf_filter.core.filter import runinfo
    first = run.first
    r, sc = first["robot"], first["scene"]
    joints = r.get("joints") or []
    lines = [f"run:       filter node {first['node']} (from the bag's {run.source}; "
             f"{len(run.infos)} configuration version{'s' if len(run.infos) != 1 else ''})",
             f"robot:     {r.get('name', '?')}, {len(joints)} joints "
             f"({', '.join(joints)}); URDF {r.get('urdf_source') or '-'}; "
             f"SRDF {r.get('srdf_source') or '-'}",
             f"scene:     {sc.get('name') or '-'}, {sc.get('obstacles', '?')} obstacles in "
             f"'{sc.get('frame', '?')}'; file {sc.get('file') or '(none)'}",
             "roles:"]
    topics = bag.topics()
    for role, title in runinfo.ROLES.items():
        t = first["topics"].get(role)
        if t:
            have = topics.get(t)
            n = (f"{have.count} message{'s' if have.count != 1 else ''}" if have
                 else "not recorded")
            lines.append(f"  {title:<26} {t} ({n})")
    params = first["parameters"]
    lines.append(f"parameters at start ({len(params)}):")
    lines += [f"  {k} = {_short(v)}" for k, v in sorted(params.items())]
    lines.append("changes during the run:")
    changed = []
    for old, new in zip(run.infos, run.infos[1:]):
        diff = runinfo.changes(old, new)
        text = ", ".join(f"{k} {_short(x, 30)} -> {_short(y, 30)}" for k, (x, y) in diff.items())
        changed.append(f"  configuration version {new['version']} from tick {new['tick']}: "
                       f"{text or 'no parameter value changed'}")
    for md in bag.metadata():
        if md.name == runinfo.PARAMETER_CHANGE_METADATA:
            m = md.metadata
            vals = ", ".join(f"{k[6:]} = {v}" for k, v in sorted(m.items())
                             if k.startswith("param."))
            changed.append(f"  parameter event at {fmt_time(int(m.get('log_time_ns', 0)))}: "
                           f"{m.get('node', '?')} {vals}")
    lines += changed or ["  none"]
    atts = bag.attachments()
    lines.append("attachments: " + ("; ".join(f"{x.name} ({x.media_type}, "
                                              f"{fmt_size(len(x.data))})" for x in atts)
                                    or "none"))
    return lines


def info(path: str) -> int:
    """Print the summary of the bag at ``path``; a truncated bag raises
    :class:`BagError` after its summary."""
    bag = Bag(path)
    topics = bag.topics(full_scan=True)
    total = sum(t.count for t in topics.values())
    starts = [t.first_ns for t in topics.values() if t.first_ns is not None]
    ends = [t.last_ns for t in topics.values() if t.last_ns is not None]
    start, end = (min(starts), max(ends)) if starts else (None, None)
    dur = (end - start) / 1e9 if starts else 0.0
    lines = [f"file:      {bag.path} ({fmt_size(bag.path.stat().st_size)})",
             f"state:     {'complete' if bag.truncated is None else 'TRUNCATED: ' + bag.truncated}",
             f"messages:  {total}",
             f"start:     {fmt_time(start)}",
             f"end:       {fmt_time(end)}",
             f"duration:  {dur:.3f} s",
             f"topics:    {len(topics)}"]
    rows = []
    for t in sorted(topics.values(), key=lambda t: t.topic):
        span = ((t.last_ns - t.first_ns) / 1e9) if t.count > 1 else 0.0
        rate = f"{(t.count - 1) / span:.1f} Hz" if span > 0 else ""
        rows.append((t.topic, t.type, t.count, rate))
    print("\n".join(lines + topic_table(rows)))
    run = load_run(bag)
    print("\n".join(_run_lines(bag, run)) if run is not None else
          "run:       no run_info of a filter node in this bag (robot, scene, parameters and "
          "topic roles unknown: refilter needs them as options)")
    if bag.truncated is not None:
        raise BagError(f"{bag.path}: truncated or corrupt ({bag.truncated}); shown are the "
                       f"{total} messages of its complete chunks")
    return 0
