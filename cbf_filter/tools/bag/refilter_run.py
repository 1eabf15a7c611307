"""Refiltering from the node's tick records (``~/tick_input``): every tick
re-run in order exactly as the node ran it (:func:`refilter_run`)."""
from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field
from typing import Any

from .common import BagError
from .reader import Bag
from .refilter import (HELD_STATES, BagCopy, RefilterOutput, RefilterResult, ReplayTopics,
                       replay_deadline)
from .writer import BagWriter

class _SceneReplay:
    """The obstacle set as the node had it: the recorded MarkerArrays applied
    in log order through the node's own path (:class:`SceneUpdater`, one
    version per applied array, refused arrays leave it), up to the version a
    tick record names."""

    def __init__(self, filt, max_obstacles: int, arrays: list[bytes]) -> None:
        from collections import deque

        from cbf_filter.core.obstacles.scene.updates import SceneUpdater
        self.filt = filt
        self.updater = SceneUpdater(filt.scene, max_obstacles)
        self.queue = deque(arrays)

    @property
    def scene(self):
        return self.updater.scene

    def advance(self, version: int) -> bool:
        """Apply arrays until the scene has ``version``; False if it cannot."""
        from rclpy.serialization import deserialize_message
        from visualization_msgs.msg import MarkerArray

        from cbf_filter.core.obstacles.scene.updates import too_many_markers
        from cbf_filter.nodes.inputs import cdr_sequence_length
        from cbf_filter.nodes.markers import marker_updates
        up = self.updater
        while up.scene.version < version and self.queue:
            data = self.queue.popleft()
            if too_many_markers(cdr_sequence_length(data), up.max_obstacles):
                continue  # the node refuses it unread
            try:
                msg = deserialize_message(data, MarkerArray)
                up.apply(marker_updates(msg.markers, up.scene.frame))
            except Exception:
                continue  # refused as a whole: no new version
            try:
                self.filt.set_scene(up.scene)
            except Exception:
                pass  # the node then holds zero (its tick records say so)
        return up.scene.version == version


def _read_records(bag: Bag, tick_topic: str, n: int) -> list[tuple[int, int, int, dict]]:
    """The tick records (tick, log_time, publish_time, record) in log order."""
    from cbf_filter.core.filter import runinfo
    need = runinfo.TICK_SCALARS + runinfo.TICK_VECTORS
    dec = bag.decoder(tick_topic)
    recs = []
    for m in bag.raw_messages([tick_topic]):
        msg = dec(m.data)
        layout = [(d.label, d.size) for d in msg.layout.dim]
        r = runinfo.decode_tick(layout, list(msg.data))
        if any(k not in r for k in need):
            raise BagError(f"{bag.path}: {tick_topic} lacks fields "
                           f"{[k for k in need if k not in r]}")
        if len(r["u"]) != n:
            raise BagError(f"{bag.path}: {tick_topic} has {len(r['u'])} joints, the robot {n}")
        recs.append((int(r["tick"]), m.log_time, m.publish_time, r))
    return recs


def _one_run(bag: Bag, recs: list, uncompared: list[str]) -> list:
    """The records of the node's first run, without duplicates; what is not
    compared (a later run, ticks before the recording, lost ticks) said in
    ``uncompared``. In log order (one publisher, reliable: its order); a tick
    index going back means the node restarted."""
    restart = next((i for i in range(1, len(recs)) if recs[i][0] < recs[i - 1][0]), None)
    if restart is not None:
        uncompared.append(f"{len(recs) - restart} ticks of a later run of the node (it "
                          f"restarted at {(recs[restart][1] - bag.start_ns()) / 1e9:.3f} s)")
        recs = recs[:restart]
    if recs and recs[0][0] > 0:
        uncompared.append(f"{recs[0][0]} ticks before the recording started")
    gaps = sum(b[0] - a[0] - 1 for a, b in zip(recs, recs[1:]) if b[0] > a[0] + 1)
    if gaps:
        uncompared.append(f"{gaps} ticks missing in the bag (the recorder lost them)")
    if any(b[0] == a[0] for a, b in zip(recs, recs[1:])):
        recs = [x for i, x in enumerate(recs) if i == 0 or x[0] != recs[i - 1][0]]
    return recs


def _clouds(bag: Bag, recs: list, cloud_topic: str | None, parameters, robot):
    """The clouds the records name (:class:`~.refilter_cloud.CloudReplay`, None
    if none) and their stamps."""
    topics = bag.topics()
    stamps = {r["cloud_stamp"] for *_, r in recs if math.isfinite(r.get("cloud_stamp", math.nan))}
    if not stamps:
        return None, stamps
    if not (cloud_topic and topics.get(cloud_topic) and topics[cloud_topic].count):
        raise BagError(f"{bag.path}: the tick records name {len(stamps)} clouds, but the bag "
                       f"has no messages on the cloud topic {cloud_topic or '(none)'}")
    from .refilter_cloud import CloudReplay
    return CloudReplay(bag, cloud_topic, parameters or {}, robot, stamps), stamps


def _copy_bag(bag: Bag, writer: BagWriter, tick_topic: str, out_topic: str) -> BagCopy:
    """The whole bag (messages, metadata, attachments) copied to ``writer``,
    then the refiltered commands' channel."""
    copy = BagCopy(bag, writer, tick_topic, out_topic)  # a Float64MultiArray, like the commands
    for md in bag.metadata():
        writer.add_metadata(md.name, dict(md.metadata))
    for at in bag.attachments():
        writer.add_attachment(at.name, at.media_type, at.data, at.log_time)
    for m in bag.raw_messages(None):
        copy.message(m)
    copy.open_out()
    return copy


class _TickReplay:
    """Each tick record re-run as the node ran it, with the counts the
    summary reports."""

    def __init__(self, filt, configs: dict[int, dict], overrides: dict[str, Any],
                 version: int, scenes: _SceneReplay, clouds) -> None:
        self.filt, self.configs, self.overrides = filt, configs, overrides
        self.version, self.scenes, self.clouds = version, scenes, clouds
        self.missing_cfg: set[int] = set()
        self.scene_off = self.stepped = self.same_q = self.cloud_off = 0

    def _configure(self, r: dict) -> None:
        """The configuration and obstacle set versions the record names."""
        v = int(r["config_version"])
        if v != self.version:
            if v in self.configs:
                try:
                    self.filt.update_config(**{**self.configs[v], **self.overrides})
                except ValueError as exc:
                    raise BagError(f"configuration version {v} with the options: "
                                   f"filter parameter {exc}") from None
            else:
                self.missing_cfg.add(v)
            self.version = v
        if not self.scenes.advance(int(r["scene_version"])):
            self.scene_off += 1

    def run(self, r: dict):
        """The command, whether the node held zero, and whether the tick's
        cloud is lost (re-run, not compared)."""
        import numpy as np
        self._configure(r)
        if int(r["state"]) in HELD_STATES:  # stale/invalid/late: zero, or braking
            out = self.filt.motion.brake(r["u_prev"], self.filt.vmax), True, False
        else:
            out = self._step(r)
        # What the node recorded after every tick: the command sent, joining the
        # plan when it went out as a trajectory (a finite q_cmd).
        q_cmd = r.get("q_cmd")
        planned = q_cmd is not None and np.all(np.isfinite(q_cmd))
        self.filt.record_command(np.asarray(r["u"], dtype=float), r["t"] if planned else None)
        return out

    def _step(self, r: dict):
        """The tick's step, as the node ran it: ``(u, False, cloud lost)``."""
        import numpy as np

        from cbf_filter.core.methods.barrier import QuadraticBarrier
        filt = self.filt
        # (a no-op after a replayed tick; the command before a bag's first record)
        filt.record_command(np.asarray(r["u_prev"], dtype=float), repeat=True)
        lost = False
        if self.clouds is not None and not self.clouds.apply(filt, r):
            self.cloud_off, lost = self.cloud_off + 1, True
        # The barrier the node kept on this tick, and on no other (older bags: none).
        filt.offer_barrier(QuadraticBarrier.from_vector(r["kept_from"])
                           if r.get("kept_from") is not None else None)
        v_arm = r.get("v_arm")  # (newer bags: the measured velocity step had)
        v_arm = np.asarray(v_arm, dtype=float) if v_arm is not None \
            and np.all(np.isfinite(v_arm)) else None
        try:
            res = filt.step(np.asarray(r["q"], dtype=float),
                            np.asarray(r["u_nom"], dtype=float), r["t"], r["q_age"],
                            r["horizon"], deadline=replay_deadline(r["state"]), v_arm=v_arm)
            u = np.asarray(res.u, dtype=float)
            self.stepped += 1
            if res.q_used is not None and np.array_equal(
                    res.q_used, np.asarray(r["q_used"], dtype=float)):
                self.same_q += 1
        except Exception:  # the node brakes (or sends zero) on a filter error too
            u = filt.motion.brake(r["u_prev"], filt.vmax)
        vmax = filt.robot.velocity * filt.config.velocity_scale
        u = np.clip(u, -vmax, vmax) if np.all(np.isfinite(u)) else filt.motion.brake(r["u_prev"], filt.vmax)
        return u, False, lost


def _command_check(bag: Bag, filtered_topic: str | None, recs: list) -> str | None:
    """How many records' commands are, in order, on ``filtered_topic`` (None
    without messages there)."""
    import numpy as np
    topics = bag.topics()
    if not (filtered_topic and topics.get(filtered_topic) and topics[filtered_topic].count):
        return None
    dec_f = bag.decoder(filtered_topic)
    sent = [np.asarray(dec_f(m.data).data, dtype=float).tobytes()
            for m in bag.raw_messages([filtered_topic])]
    found, j = 0, 0
    for x in recs:  # in order; a command the recorder lost does not stop the search
        u = np.asarray(x[3]["u"], dtype=float).tobytes()
        k = next((k for k in range(j, min(j + 50, len(sent))) if sent[k] == u), None)
        if k is not None:
            found, j = found + 1, k + 1
    return (f"{found} of the {len(recs)} recorded ticks' commands are, in order, "
            f"among the {len(sent)} messages on {filtered_topic}")


@dataclass
class RecordedRun:
    """What the bag's run_info says ran, for the replay: each configuration
    version's ``FilterConfig`` fields, the version of the first record, the
    node's parameters (its cloud settings); and the user's overrides
    (``--set``, ``--method``, ``--kappa``), applied over every version."""

    configs: dict[int, dict]
    first_version: int = 0
    parameters: dict[str, Any] | None = None
    overrides: dict[str, Any] = field(default_factory=dict)


def refilter_run(bag: Bag, filt, topics: ReplayTopics, ran: RecordedRun, *, max_obstacles: int,
                 tolerance: float, out: RefilterOutput | None = None,
                 progress: bool = False) -> RefilterResult:
    """Re-run every recorded tick of ``topics.tick_input`` (the node's
    ~/tick_input) in order, exactly as the node ran it: the configuration
    version and the obstacle set version it names are applied first (the
    run's configs, plus its overrides; recorded markers), the state
    prediction starts from the recorded previous command, and ``step`` gets
    the recorded q, u_nom, t, q_age and horizon, and the cloud it names
    (``topics.cloud``, with the node's parameters:
    :class:`~.refilter_cloud.CloudReplay`). Ticks the node held at zero
    (stale/invalid/waiting input) are zero. The recorded command of a tick is
    the one in its record; it is checked against ``topics.filtered``.

    Args:
        bag: the recording.
        filt: the filter, built with the run's first configuration.
        topics: the recorded topics (tick_input, obstacles, filtered, cloud).
        ran: what the run_info says ran (:class:`RecordedRun`).
        max_obstacles: the node's ``max_obstacles`` (the markers' cap).
        tolerance: rad/s; a tick differing more counts as beyond.
        out: copy the bag there, the refiltered commands on its topic (None: no copy).
        progress: show a progress bar.

    Returns:
        The comparison (:class:`~.refilter.RefilterResult`).
    """
    import numpy as np

    tick_topic, obstacles_topic = topics.tick_input, topics.obstacles
    filtered_topic, cloud_topic = topics.filtered, topics.cloud

    robot = filt.robot
    warnings: list[str] = []
    uncompared: list[str] = []
    checks: list[str] = []
    topics = bag.topics()
    recs = _one_run(bag, _read_records(bag, tick_topic, robot.n), uncompared)
    clouds, stamps = _clouds(bag, recs, cloud_topic, ran.parameters, robot)
    arrays = ([m.data for m in bag.raw_messages([obstacles_topic])]
              if obstacles_topic and topics.get(obstacles_topic) else [])
    replay = _TickReplay(filt, ran.configs, ran.overrides, ran.first_version,
                         _SceneReplay(filt, max_obstacles, arrays), clouds)
    copy = _copy_bag(bag, out.writer, tick_topic, out.topic) if out is not None else None
    rows = []
    for _, log_time, publish_time, r in (tqdm_ticks(recs) if progress else recs):
        u, held, lost = replay.run(r)
        if not lost:
            rows.append((log_time, np.asarray(r["u"], dtype=float), u, held))
        if copy is not None:
            copy.command(u, log_time, publish_time)
    _summarise(replay, obstacles_topic, warnings, uncompared)
    if clouds is not None:
        checks.append(f"{len(stamps)} clouds named by the tick records, read from {cloud_topic}")
    checks.append(f"the predicted state (q_used) equals the node's on {replay.same_q} of the "
                  f"{replay.stepped} ticks re-run through step")
    # The recorded commands: the records' own, checked against the command topic.
    found = _command_check(bag, filtered_topic, recs)
    if found is not None:
        checks.append(found)
    else:
        warnings.append(f"no messages on {filtered_topic}: the recorded commands are the tick "
                        "records' own")
    return RefilterResult.from_rows(rows, bag.start_ns(), robot.joint_names, tolerance, 0,
                                    warnings, uncompared, checks)


def tqdm_ticks(recs: list):
    """``recs`` with a progress bar (closed at the end)."""
    from tqdm import tqdm
    with tqdm(recs, total=len(recs), unit="tick", file=sys.stderr, desc="refilter",
              leave=False) as bar:
        yield from bar


def _summarise(replay: _TickReplay, obstacles_topic: str | None, warnings: list[str],
               uncompared: list[str]) -> None:
    """The replay's counts as warnings and uncompared ticks."""
    if replay.missing_cfg:
        warnings.append(f"run_info versions {sorted(replay.missing_cfg)} are not in the bag: "
                        "their ticks ran with the version before")
    if replay.scene_off:
        warnings.append(f"{replay.scene_off} ticks name an obstacle set version that the "
                        f"recorded markers on {obstacles_topic} do not reach (markers before "
                        "the recording started, or lost)")
    if replay.cloud_off:
        # Such a tick filtered with an input the replay does not have: it is re-run
        # (the sampler's stream stays in step) but its command is not compared.
        clouds = replay.clouds
        uncompared.append(f"{replay.cloud_off} ticks whose cloud could not be rebuilt (not in "
                          f"the bag: {clouds.missing}; refused: "
                          f"{'; '.join(clouds.failed) or 'none'})")
