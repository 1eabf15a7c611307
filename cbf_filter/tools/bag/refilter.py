"""Refiltering without tick records (older bags): the filter stepped once per
recorded filtered command, with the inputs paired by log time; and
:class:`RefilterResult`, the per-tick comparison every refilter returns."""
from __future__ import annotations

import bisect
import math
import sys
from dataclasses import dataclass, field
from typing import Any

from cbf_filter.core.scene.updates import SceneUpdater
from cbf_filter.core.states import HELD_STATES, STATE_CODES

from .common import BagError, _one_line
from .reader import Bag
from .writer import BagWriter

_HELD = {STATE_CODES[s] for s in HELD_STATES}


def replay_deadline(state: float | None) -> float:
    """The ``deadline`` argument that repeats a recorded tick's decision: a
    tick the node answered out of time (state ``deadline``) takes the deadline
    command at once; any other runs to the end (no clock in a replay)."""
    return -math.inf if state is not None and int(state) == STATE_CODES['deadline'] else math.inf

@dataclass
class RefilterResult:
    """Per-tick comparison of recorded and re-computed filtered commands."""

    times: "Any"  # (T,) s since the first message
    recorded: "Any"  # (T, n)
    refiltered: "Any"  # (T, n)
    held: "Any"  # (T,) bool: not filtered by the node (stale/invalid input)
    joint_names: list[str]
    tolerance: float
    skipped: int = 0  # filtered commands before both inputs were recorded
    warnings: list[str] = field(default_factory=list)
    uncompared: list[str] = field(default_factory=list)  # ticks not compared, and why
    checks: list[str] = field(default_factory=list)  # consistency checks of the recording

    @property
    def diff(self):
        import numpy as np
        return np.abs(self.refiltered - self.recorded) if len(self.times) else np.zeros((0, 0))

    @property
    def beyond(self) -> int:
        d = self.diff
        return int((d.max(axis=1) > self.tolerance).sum()) if d.size else 0


def _decode_status_fields(msg) -> dict[str, int]:
    labels = [d.label for d in msg.layout.dim]
    return {lab: i for i, lab in enumerate(labels)} if labels else {"state": 0, "time": 1}


def _apply_markers(updater: SceneUpdater, filt, msg, warnings: list[str]) -> None:
    """One recorded MarkerArray through the node's path; refusals as warnings."""
    from cbf_filter.nodes import convert as cv
    try:
        refused = updater.apply(cv.marker_updates(msg.markers, updater.scene.frame))
    except Exception as exc:
        if len(warnings) < 20:
            warnings.append(f"obstacle markers refused: {_one_line(exc)}")
        return
    for key in refused:
        if len(warnings) < 20:
            reason = " ".join(updater.obstacles.refused[key].split())
            warnings.append(f"obstacle marker refused: {reason}")
    filt.set_scene(updater.scene)


def refilter(bag: Bag, filt, *, state_topic: str, nominal_topic: str, filtered_topic: str,
             status_topic: str | None, obstacles_topic: str | None, tolerance: float,
             writer: BagWriter | None = None, out_topic: str | None = None,
             progress: bool = False, max_obstacles: int = 256) -> RefilterResult:
    """Step ``filt`` once per recorded filtered command with the joint state and
    nominal command the node had at that tick; optionally copy the bag to
    ``writer`` with the refiltered commands on ``out_topic``.

    The tick time: with a recorded status topic, the node's own ``time``
    (seconds since it started, the argument it gave ``step``) mapped onto the
    recorder's clock by the smallest status delay seen; without one, the
    receive time of the filtered command. The inputs are the latest ones
    received before it. A tick whose status says stale/invalid input (the
    node then sends zero without calling ``step``) is reproduced as zero.
    The recorded markers are applied as the node applies them
    (:class:`SceneUpdater`, ``max_obstacles`` as the node had it)."""
    import numpy as np

    robot = filt.robot
    n = robot.n
    topics = bag.topics()
    expect = {state_topic: "sensor_msgs/msg/JointState", nominal_topic:
              "std_msgs/msg/Float64MultiArray", filtered_topic: "std_msgs/msg/Float64MultiArray"}
    for t, ty in expect.items():
        if t not in topics or topics[t].count == 0:
            raise BagError(f"{bag.path}: no messages on {t} (topics: "
                           f"{', '.join(sorted(k for k, v in topics.items() if v.count)) or 'none'})")
        if topics[t].type != ty:
            raise BagError(f"{bag.path}: {t} has type {topics[t].type}, expected {ty}")
    warnings: list[str] = []
    have_status = bool(status_topic and topics.get(status_topic) and topics[status_topic].count)

    # Pass 1: the ticks (recorded command, status) -----------------------
    status_t: list[int] = []
    status_v: list[tuple[float, float, float, float]] = []  # state, time, q_age, horizon
    if have_status:
        dec = bag.decoder(status_topic)
        idx = None
        for m in bag.raw_messages([status_topic]):
            msg = dec(m.data)
            idx = idx or _decode_status_fields(msg)
            data = list(msg.data)
            if "state" in idx and "time" in idx and len(data) > max(idx["state"], idx["time"]) \
                    and math.isfinite(data[idx["time"]]):
                status_t.append(m.log_time)
                extra = [data[idx[k]] if k in idx and idx[k] < len(data) else math.nan
                         for k in ("q_age", "horizon")]
                status_v.append((data[idx["state"]], data[idx["time"]], *extra))
    period_ns = int(1e9 / filt.config.rate_hz)

    def status_for(log_time: int) -> int | None:
        k = bisect.bisect_left(status_t, log_time)
        best = None
        for j in (k - 1, k):
            if 0 <= j < len(status_t):
                d = abs(status_t[j] - log_time)
                if d < period_ns / 2 and (best is None or d < best[0]):
                    best = (d, j)
        return best[1] if best else None

    dec_filt = bag.decoder(filtered_topic)
    ticks = []  # [tick_ns, log_time, publish_time, u_rec, status index]
    for m in bag.raw_messages([filtered_topic]):
        u_rec = np.asarray(dec_filt(m.data).data, dtype=float)
        if u_rec.shape != (n,):
            raise BagError(f"{bag.path}: {filtered_topic} has {u_rec.size} values, "
                           f"the robot has {n} joints")
        ticks.append([m.log_time, m.log_time, m.publish_time, u_rec, status_for(m.log_time)])
    # The node publishes a tick's command and status back to back, so pair
    # them by order (the recorder's receive times jitter under load); find the
    # shift that a recording starting or ending mid-tick introduces.
    if status_t and ticks:
        import statistics
        best = None
        for shift in range(-3, 4):
            d = [abs(tk[1] - status_t[i + shift]) for i, tk in enumerate(ticks)
                 if 0 <= i + shift < len(status_t)]
            if d and (best is None or statistics.median(d) < best[0]):
                best = (statistics.median(d), shift)
        if best is not None and best[0] < period_ns:
            for i, tk in enumerate(ticks):
                j = i + best[1]
                tk[4] = j if 0 <= j < len(status_t) else None
    paired = [tk[4] for tk in ticks if tk[4] is not None]
    if paired:
        offset = min(status_t[j] - int(round(status_v[j][1] * 1e9)) for j in paired)
        for tk in ticks:
            if tk[4] is not None:
                tk[0] = int(round(status_v[tk[4]][1] * 1e9)) + offset
        ticks.sort(key=lambda tk: tk[0])
    if have_status and len(paired) < len(ticks):
        warnings.append(f"{len(ticks) - len(paired)} filtered commands have no {status_topic} "
                        "message of the same tick: not compared")
    if not have_status:
        warnings.append(f"no {status_topic} in the bag: ticks are timed by the receive time of "
                        "the filtered commands and every tick is filtered")

    # The scene: static obstacles plus the recorded markers ---------------
    scene = filt.scene
    if scene is None:
        from cbf_filter.core.scene import Scene
        scene = Scene()
        filt.set_scene(scene)
    updater = SceneUpdater(scene, max_obstacles)

    dec_state = bag.decoder(state_topic)
    dec_nom = bag.decoder(nominal_topic)
    dec_obs = (bag.decoder(obstacles_topic) if obstacles_topic and topics.get(obstacles_topic)
               and topics[obstacles_topic].count else None)
    need = [state_topic, nominal_topic] + ([obstacles_topic] if dec_obs else [])
    if writer is not None:
        from mcap_ros2._dynamic import serialize_dynamic
        schema = bag.schema_of(filtered_topic)
        encode = serialize_dynamic(schema.name, schema.data.decode())[schema.name]
        chan = {}
        for t, ti in topics.items():
            s = bag.schema_of(t)
            chan[t] = writer.add_channel(t, ti.type, s.data.decode() if s else None,
                                         bag.channel_metadata(t))
        out_cid = writer.add_channel(out_topic, "std_msgs/msg/Float64MultiArray",
                                     schema.data.decode())

    # Pass 2: inputs in log-time order, each tick run when its time comes --
    state = {"q": None, "u": None}
    rows: list[tuple[int, Any, Any, bool]] = []
    skipped = 0
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=len(ticks), unit="tick", file=sys.stderr, desc="refilter", leave=False)
    t_first = bag.start_ns()

    def run_tick(tk) -> None:
        nonlocal skipped
        tick_ns, log_time, publish_time, u_rec, j = tk
        if bar is not None:
            bar.update(1)
        if state["q"] is None or state["u"] is None or (j is None and status_t):
            skipped += 1  # no inputs yet, or a tick whose status was not recorded
            return
        st = status_v[j] if j is not None else None
        if st is not None and int(st[0]) in _HELD:  # stale/invalid input: the node held zero
            u, h = np.zeros(n), True
            filt.record_command(u)  # (the node's state prediction continues from it)
        else:
            t = st[1] if st is not None else (log_time - t_first) / 1e9
            # The node's own prediction age and horizon when it recorded them
            # (~/status fields q_age, horizon; older bags: none).
            q_age = st[2] if st is not None and math.isfinite(st[2]) else 0.0
            hor = st[3] if st is not None and math.isfinite(st[3]) else None
            u = np.asarray(filt.step(state["q"], state["u"], t, q_age, hor,
                                     deadline=replay_deadline(st[0] if st else None)).u,
                           dtype=float)
            h = False
        rows.append((log_time, u_rec, u, h))
        if writer is not None:
            writer.write(out_cid, encode({"layout": {"dim": [], "data_offset": 0},
                                          "data": [float(x) for x in u]}),
                         log_time, publish_time)

    name_index = None
    k = 0
    try:
        for m in bag.raw_messages(None if writer is not None else need):
            while k < len(ticks) and ticks[k][0] < m.log_time:
                run_tick(ticks[k])
                k += 1
            if writer is not None:
                writer.write(chan[m.topic], m.data, m.log_time, m.publish_time, m.sequence)
            if m.topic == state_topic:
                js = dec_state(m.data)
                names, pos = list(js.name), list(js.position)
                try:
                    if name_index is None or name_index[0] != names:
                        index = {nm: i for i, nm in enumerate(names)}
                        name_index = (names, [index[jn] for jn in robot.joint_names])
                    state["q"] = np.array([pos[i] for i in name_index[1]], dtype=float)
                except (KeyError, IndexError):
                    name_index = None
                    if len(warnings) < 20:
                        warnings.append(f"a joint state lacks some of "
                                        f"{', '.join(robot.joint_names)}: ignored")
            elif m.topic == nominal_topic:
                state["u"] = np.asarray(dec_nom(m.data).data, dtype=float)
            elif dec_obs is not None and m.topic == obstacles_topic:
                _apply_markers(updater, filt, dec_obs(m.data), warnings)
        while k < len(ticks):
            run_tick(ticks[k])
            k += 1
    finally:
        if bar is not None:
            bar.close()
    t0 = t_first
    rows.sort(key=lambda r: r[0])
    shape = (0, n)
    return RefilterResult(
        np.array([(r[0] - t0) / 1e9 for r in rows]),
        np.array([r[1] for r in rows]).reshape(-1, n) if rows else np.zeros(shape),
        np.array([r[2] for r in rows]).reshape(-1, n) if rows else np.zeros(shape),
        np.array([r[3] for r in rows], dtype=bool), list(robot.joint_names), tolerance,
        skipped, warnings)
