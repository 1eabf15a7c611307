"""Refiltering without tick records (older bags): the filter stepped once per
recorded filtered command, with the inputs paired by log time; and
:class:`RefilterResult`, the per-tick comparison every refilter returns."""
from __future__ import annotations

import bisect
import math
import sys
from dataclasses import dataclass, field, replace
from typing import Any, NamedTuple

from cbf_filter.core.obstacles.scene.updates import SceneUpdater
from cbf_filter.core.filter.states import STATE_CODES, ZERO_STATES

from .common import BagError, error_line
from .reader import Bag
from .writer import BagWriter

HELD_STATES = {STATE_CODES[s] for s in ZERO_STATES}  # the node sent zero, whatever step answered


@dataclass(frozen=True)
class ReplayTopics:
    """The recorded topics a refilter reads, by role (the node's names after
    remapping); None: not recorded, or not read."""

    filtered: str  # the node's filtered commands
    state: str = ""  # joint states (by log time)
    nominal: str = ""  # nominal commands (by log time)
    status: str | None = None  # ~/status (by log time)
    obstacles: str | None = None  # obstacle MarkerArrays
    tick_input: str = ""  # ~/tick_input (the tick records)
    cloud: str | None = None  # the node's cloud input (tick records)


@dataclass
class RefilterOutput:
    """Where a refilter writes the bag copy: ``writer``, with the refiltered
    commands on ``topic``."""

    writer: BagWriter
    topic: str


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

    @classmethod
    def from_rows(cls, rows: list[tuple], t0: int, joint_names, tolerance: float,
                  skipped: int, warnings: list[str], uncompared: list[str] | None = None,
                  checks: list[str] | None = None) -> "RefilterResult":
        """From rows (log_time, u_rec, u, held); times relative to ``t0`` (ns)."""
        import numpy as np
        n = len(joint_names)
        shape = (0, n)
        return cls(np.array([(r[0] - t0) / 1e9 for r in rows]),
                   np.array([r[1] for r in rows]).reshape(-1, n) if rows else np.zeros(shape),
                   np.array([r[2] for r in rows]).reshape(-1, n) if rows else np.zeros(shape),
                   np.array([r[3] for r in rows], dtype=bool), list(joint_names), tolerance,
                   skipped, warnings, uncompared or [], checks or [])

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
    from cbf_filter.nodes.markers import marker_updates
    try:
        refused = updater.apply(marker_updates(msg.markers, updater.scene.frame))
    except Exception as exc:
        if len(warnings) < 20:
            warnings.append(f"obstacle markers refused: {error_line(exc)}")
        return
    for key in refused:
        if len(warnings) < 20:
            reason = " ".join(updater.obstacles.refused[key].split())
            warnings.append(f"obstacle marker refused: {reason}")
    filt.set_scene(updater.scene)


def _check_inputs(bag: Bag, topics: dict, expect: dict[str, str]) -> None:
    """Each topic of ``expect`` has messages of its type, else :class:`BagError`."""
    for t, ty in expect.items():
        if t not in topics or topics[t].count == 0:
            raise BagError(f"{bag.path}: no messages on {t} (topics: "
                           f"{', '.join(sorted(k for k, v in topics.items() if v.count)) or 'none'})")
        if topics[t].type != ty:
            raise BagError(f"{bag.path}: {t} has type {topics[t].type}, expected {ty}")


def _read_status(bag: Bag, status_topic: str) -> tuple[list[int], list[tuple]]:
    """The status messages with a finite time: log times and (state, time,
    q_age, horizon), NaN for fields an older node did not publish."""
    status_t: list[int] = []
    status_v: list[tuple] = []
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
    return status_t, status_v


def _nearest_status(status_t: list[int], period_ns: int, log_time: int) -> int | None:
    """The status message within half a period of ``log_time``, if any."""
    k = bisect.bisect_left(status_t, log_time)
    best = None
    for j in (k - 1, k):
        if 0 <= j < len(status_t):
            d = abs(status_t[j] - log_time)
            if d < period_ns / 2 and (best is None or d < best[0]):
                best = (d, j)
    return best[1] if best else None


def _pair_by_order(ticks: list[list], status_t: list[int], period_ns: int) -> None:
    """Pair commands and statuses by order: the node publishes a tick's command
    and status back to back (the recorder's receive times jitter under load);
    find the shift that a recording starting or ending mid-tick introduces."""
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


def _read_ticks(bag: Bag, filtered_topic: str, n: int, status_t: list[int],
                status_v: list[tuple], period_ns: int) -> tuple[list[list], int]:
    """The ticks ``[tick_ns, log_time, publish_time, u_rec, status index]`` in
    tick order, and how many have a status. A paired tick's time is the
    node's own (its status ``time``) mapped onto the recorder's clock by the
    smallest status delay seen."""
    import numpy as np
    dec_filt = bag.decoder(filtered_topic)
    ticks = []
    for m in bag.raw_messages([filtered_topic]):
        u_rec = np.asarray(dec_filt(m.data).data, dtype=float)
        if u_rec.shape != (n,):
            raise BagError(f"{bag.path}: {filtered_topic} has {u_rec.size} values, "
                           f"the robot has {n} joints")
        ticks.append([m.log_time, m.log_time, m.publish_time, u_rec,
                      _nearest_status(status_t, period_ns, m.log_time)])
    if status_t and ticks:
        _pair_by_order(ticks, status_t, period_ns)
    paired = [tk[4] for tk in ticks if tk[4] is not None]
    if paired:
        offset = min(status_t[j] - int(round(status_v[j][1] * 1e9)) for j in paired)
        for tk in ticks:
            if tk[4] is not None:
                tk[0] = int(round(status_v[tk[4]][1] * 1e9)) + offset
        ticks.sort(key=lambda tk: tk[0])
    return ticks, len(paired)


class BagCopy:
    """The bag copied to ``writer`` with the refiltered commands on ``out_topic``
    (a Float64MultiArray, the schema of ``schema_topic``)."""

    def __init__(self, bag: Bag, writer: BagWriter, schema_topic: str, out_topic: str) -> None:
        from mcap_ros2._dynamic import serialize_dynamic
        schema = bag.schema_of(schema_topic)
        self.writer = writer
        self.encode = serialize_dynamic(schema.name, schema.data.decode())[schema.name]
        self.chan = {}
        for t, ti in bag.topics().items():
            s = bag.schema_of(t)
            self.chan[t] = writer.add_channel(t, ti.type, s.data.decode() if s else None,
                                              bag.channel_metadata(t))
        self.schema_text = schema.data.decode()
        self.out_topic = out_topic
        self.out_cid: int | None = None

    def open_out(self) -> None:
        """Add the refiltered commands' channel (after the copied ones)."""
        self.out_cid = self.writer.add_channel(self.out_topic, "std_msgs/msg/Float64MultiArray",
                                               self.schema_text)

    def message(self, m) -> None:
        self.writer.write(self.chan[m.topic], m.data, m.log_time, m.publish_time, m.sequence)

    def command(self, u, log_time: int, publish_time: int) -> None:
        assert self.out_cid is not None, "open_out() first"
        self.writer.write(self.out_cid, self.encode({"layout": {"dim": [], "data_offset": 0},
                                                     "data": [float(x) for x in u]}),
                          log_time, publish_time)


class _LatestInputs:
    """The latest joint state (in the robot's joint order) and nominal command."""

    def __init__(self, joint_names: list[str], warnings: list[str]) -> None:
        self.joint_names, self.warnings = joint_names, warnings
        self.q = self.u = None
        self.name_index: tuple[list[str], list[int]] | None = None

    def state(self, js) -> None:
        import numpy as np
        names, pos = list(js.name), list(js.position)
        try:
            if self.name_index is None or self.name_index[0] != names:
                index = {nm: i for i, nm in enumerate(names)}
                self.name_index = (names, [index[jn] for jn in self.joint_names])
            self.q = np.array([pos[i] for i in self.name_index[1]], dtype=float)
        except (KeyError, IndexError):
            self.name_index = None
            if len(self.warnings) < 20:
                self.warnings.append(f"a joint state lacks some of "
                                     f"{', '.join(self.joint_names)}: ignored")

    def nominal(self, msg) -> None:
        import numpy as np
        self.u = np.asarray(msg.data, dtype=float)


def _step_tick(filt, inputs: _LatestInputs, st, log_time: int, t_first: int):
    """One tick's command as the node computed it, and whether it held zero."""
    import numpy as np
    if st is not None and int(st[0]) in HELD_STATES:  # stale/invalid input: the node held
        u = filt.motion.brake(filt.last_command, filt.vmax)
        filt.record_command(u)  # (the node's state prediction continues from it)
        return u, True
    t = st[1] if st is not None else (log_time - t_first) / 1e9
    # The node's own prediction age and horizon when it recorded them
    # (~/status fields q_age, horizon; older bags: none).
    q_age = st[2] if st is not None and math.isfinite(st[2]) else 0.0
    hor = st[3] if st is not None and math.isfinite(st[3]) else None
    u = np.asarray(filt.step(inputs.q, inputs.u, t, q_age, hor,
                             deadline=replay_deadline(st[0] if st else None)).u, dtype=float)
    return u, False


def refilter(bag: Bag, filt, topics: ReplayTopics, *, tolerance: float,
             out: RefilterOutput | None = None, progress: bool = False,
             max_obstacles: int = 256) -> RefilterResult:
    """Step ``filt`` once per recorded filtered command with the joint state and
    nominal command the node had at that tick; optionally copy the bag to
    ``out`` with the refiltered commands on its topic.

    The tick time: with a recorded status topic, the node's own ``time``
    (seconds since it started, the argument it gave ``step``) mapped onto the
    recorder's clock by the smallest status delay seen; without one, the
    receive time of the filtered command. The inputs are the latest ones
    received before it. A tick whose status says stale/invalid input (the
    node then sends zero without calling ``step``) is reproduced as zero.
    The recorded markers are applied as the node applies them
    (:class:`SceneUpdater`, ``max_obstacles`` as the node had it).

    Args:
        bag: the recording.
        filt: the filter to step (its configuration and scene as the node's).
        topics: the recorded topics (state, nominal, filtered, status, obstacles).
        tolerance: rad/s; a tick differing more counts as beyond.
        out: copy the bag there, the refiltered commands on its topic (None: no copy).
        progress: show a progress bar.
        max_obstacles: the node's ``max_obstacles`` (the markers' cap).

    Returns:
        The comparison (:class:`RefilterResult`).
    """
    robot = filt.robot
    in_bag = bag.topics()
    status_topic, obstacles_topic = topics.status, topics.obstacles
    _check_inputs(bag, in_bag, {topics.state: "sensor_msgs/msg/JointState",
                                topics.nominal: "std_msgs/msg/Float64MultiArray",
                                topics.filtered: "std_msgs/msg/Float64MultiArray"})
    warnings: list[str] = []
    have_status = bool(status_topic and in_bag.get(status_topic) and in_bag[status_topic].count)
    # Pass 1: the ticks (recorded command, status)
    status = _Status(*_read_status(bag, status_topic)) if have_status and status_topic \
        else _Status([], [])
    ticks, paired = _read_ticks(bag, topics.filtered, robot.n, status.times, status.values,
                                int(1e9 / filt.config.rate_hz))
    if have_status and paired < len(ticks):
        warnings.append(f"{len(ticks) - paired} filtered commands have no {status_topic} "
                        "message of the same tick: not compared")
    if not have_status:
        warnings.append(f"no {status_topic} in the bag: ticks are timed by the receive time of "
                        "the filtered commands and every tick is filtered")
    # Pass 2: inputs in log-time order, each tick run when its time comes
    markers = bool(obstacles_topic and in_bag.get(obstacles_topic)
                   and in_bag[obstacles_topic].count)
    rows, skipped = _run_ticks(bag, filt, ticks, status, warnings,
                               replace(topics, obstacles=obstacles_topic if markers else None),
                               max_obstacles=max_obstacles,
                               copy=BagCopy(bag, out.writer, topics.filtered, out.topic)
                               if out is not None else None, progress=progress)
    rows.sort(key=lambda r: r[0])
    return RefilterResult.from_rows(rows, bag.start_ns(), robot.joint_names, tolerance,
                                    skipped, warnings)


def _scene_updater(filt, max_obstacles: int) -> SceneUpdater:
    """The scene: static obstacles plus the recorded markers (an empty one if none)."""
    scene = filt.scene
    if scene is None:
        from cbf_filter.core.obstacles.scene import Scene
        scene = Scene()
        filt.set_scene(scene)
    return SceneUpdater(scene, max_obstacles)


class _Status(NamedTuple):
    """The recorded status messages: log times and (state, time, q_age, horizon)."""

    times: list[int]
    values: list[tuple]


def _run_ticks(bag: Bag, filt, ticks: list[list], status: _Status, warnings: list[str],
               topics: ReplayTopics, *, max_obstacles: int, copy: BagCopy | None,
               progress: bool) -> tuple[list[tuple], int]:
    """Pass 2 of :func:`refilter`: the rows (log_time, u_rec, u, held) and the
    number of ticks skipped (no inputs yet, or their status not recorded).
    ``topics.obstacles`` is None when no marker was recorded."""
    status_t, status_v = status
    state_topic, nominal_topic, obstacles_topic = topics.state, topics.nominal, topics.obstacles
    updater = _scene_updater(filt, max_obstacles)
    inputs = _LatestInputs(list(filt.robot.joint_names), warnings)
    dec_state, dec_nom = bag.decoder(state_topic), bag.decoder(nominal_topic)
    dec_obs = bag.decoder(obstacles_topic) if obstacles_topic else None
    need = [state_topic, nominal_topic] + ([obstacles_topic] if dec_obs else [])
    if copy is not None:
        copy.open_out()
    rows: list[tuple[int, Any, Any, bool]] = []
    skipped = 0
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=len(ticks), unit="tick", file=sys.stderr, desc="refilter", leave=False)
    t_first = bag.start_ns()

    def run_tick(tk) -> None:
        nonlocal skipped
        _, log_time, publish_time, u_rec, j = tk
        if bar is not None:
            bar.update(1)
        if inputs.q is None or inputs.u is None or (j is None and status_t):
            skipped += 1  # no inputs yet, or a tick whose status was not recorded
            return
        u, held = _step_tick(filt, inputs, status_v[j] if j is not None else None,
                             log_time, t_first)
        rows.append((log_time, u_rec, u, held))
        if copy is not None:
            copy.command(u, log_time, publish_time)

    k = 0
    try:
        for m in bag.raw_messages(None if copy is not None else need):
            while k < len(ticks) and ticks[k][0] < m.log_time:
                run_tick(ticks[k])
                k += 1
            if copy is not None:
                copy.message(m)
            if m.topic == state_topic:
                inputs.state(dec_state(m.data))
            elif m.topic == nominal_topic:
                inputs.nominal(dec_nom(m.data))
            elif dec_obs is not None and m.topic == obstacles_topic:
                _apply_markers(updater, filt, dec_obs(m.data), warnings)
        for tk in ticks[k:]:
            run_tick(tk)
    finally:
        if bar is not None:
            bar.close()
    return rows, skipped
