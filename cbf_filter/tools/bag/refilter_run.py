"""Refiltering from the node's tick records (``~/tick_input``): every tick
re-run in order exactly as the node ran it (:func:`refilter_run`)."""
from __future__ import annotations

import math
import sys
from typing import Any

from .common import BagError
from .reader import Bag
from .refilter import _HELD, RefilterResult, replay_deadline
from .writer import BagWriter

class _SceneReplay:
    """The obstacle set as the node had it: the recorded MarkerArrays applied
    in log order through the node's own path (:class:`SceneUpdater`, one
    version per applied array, refused arrays leave it), up to the version a
    tick record names."""

    def __init__(self, filt, max_obstacles: int, arrays: list[bytes]) -> None:
        from collections import deque

        from cbf_filter.core.scene.updates import SceneUpdater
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

        from cbf_filter.core.scene.updates import too_many_markers
        from cbf_filter.nodes import convert as cv
        up = self.updater
        while up.scene.version < version and self.queue:
            data = self.queue.popleft()
            if too_many_markers(cv.cdr_sequence_length(data), up.max_obstacles):
                continue  # the node refuses it unread
            try:
                msg = deserialize_message(data, MarkerArray)
                up.apply(cv.marker_updates(msg.markers, up.scene.frame))
            except Exception:
                continue  # refused as a whole: no new version
            try:
                self.filt.set_scene(up.scene)
            except Exception:
                pass  # the node then holds zero (its tick records say so)
        return up.scene.version == version


def refilter_run(bag: Bag, filt, *, tick_topic: str, configs: dict[int, dict],
                 first_version: int, max_obstacles: int, obstacles_topic: str | None,
                 filtered_topic: str | None, overrides: dict[str, Any], tolerance: float,
                 writer: BagWriter | None = None, out_topic: str | None = None,
                 progress: bool = False, cloud_topic: str | None = None,
                 parameters: dict[str, Any] | None = None) -> RefilterResult:
    """Re-run every recorded tick of ``tick_topic`` (the node's ~/tick_input)
    in order, exactly as the node ran it: the configuration version and the
    obstacle set version it names are applied first (run_info configs, plus
    ``overrides``; recorded markers), the state prediction starts from the
    recorded previous command, and ``step`` gets the recorded q, u_nom, t,
    q_age and horizon, and the cloud it names (``cloud_topic``, with the
    node's ``parameters``: :class:`~.refilter_cloud.CloudReplay`). Ticks the
    node held at zero (stale/invalid/waiting input) are zero. The recorded
    command of a tick is the one in its record; it is checked against
    ``filtered_topic``."""
    import numpy as np

    from cbf_filter.core import runinfo
    robot, n = filt.robot, filt.robot.n
    warnings: list[str] = []
    topics = bag.topics()
    dec = bag.decoder(tick_topic)
    recs = []
    for m in bag.raw_messages([tick_topic]):
        msg = dec(m.data)
        layout = [(d.label, d.size) for d in msg.layout.dim]
        r = runinfo.decode_tick(layout, list(msg.data))
        if any(k not in r for k in runinfo.TICK_SCALARS + runinfo.TICK_VECTORS):
            raise BagError(f"{bag.path}: {tick_topic} lacks fields "
                           f"{[k for k in runinfo.TICK_SCALARS + runinfo.TICK_VECTORS if k not in r]}")
        if len(r["u"]) != n:
            raise BagError(f"{bag.path}: {tick_topic} has {len(r['u'])} joints, the robot {n}")
        recs.append((int(r["tick"]), m.log_time, m.publish_time, r))
    uncompared: list[str] = []
    checks: list[str] = []
    # In log order (one publisher, reliable: its order); a tick index going
    # back means the node restarted: its later run is not compared.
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
    dup = sum(1 for a, b in zip(recs, recs[1:]) if b[0] == a[0])
    if dup:
        recs = [x for i, x in enumerate(recs) if i == 0 or x[0] != recs[i - 1][0]]
    clouds = None
    stamps = {r["cloud_stamp"] for *_, r in recs if math.isfinite(r.get("cloud_stamp", math.nan))}
    if stamps:
        if not (cloud_topic and topics.get(cloud_topic) and topics[cloud_topic].count):
            raise BagError(f"{bag.path}: the tick records name {len(stamps)} clouds, but the bag "
                           f"has no messages on the cloud topic {cloud_topic or '(none)'}")
        from .refilter_cloud import CloudReplay
        clouds = CloudReplay(bag, cloud_topic, parameters or {}, robot, stamps)
    arrays = ([m.data for m in bag.raw_messages([obstacles_topic])]
              if obstacles_topic and topics.get(obstacles_topic) else [])
    scenes = _SceneReplay(filt, max_obstacles, arrays)
    version = first_version
    if writer is not None:
        from mcap_ros2._dynamic import serialize_dynamic
        schema = bag.schema_of(tick_topic)  # a Float64MultiArray, like the commands
        chan = {}
        for t, ti in topics.items():
            s = bag.schema_of(t)
            chan[t] = writer.add_channel(t, ti.type, s.data.decode() if s else None,
                                         bag.channel_metadata(t))
        for md in bag.metadata():
            writer.add_metadata(md.name, dict(md.metadata))
        for at in bag.attachments():
            writer.add_attachment(at.name, at.media_type, at.data, at.log_time)
        for m in bag.raw_messages(None):
            writer.write(chan[m.topic], m.data, m.log_time, m.publish_time, m.sequence)
        out_cid = writer.add_channel(out_topic, "std_msgs/msg/Float64MultiArray",
                                     schema.data.decode())
        encode = serialize_dynamic(schema.name, schema.data.decode())[schema.name]
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=len(recs), unit="tick", file=sys.stderr, desc="refilter", leave=False)
    rows = []
    missing_cfg: set[int] = set()
    scene_off = stepped = same_q = cloud_off = 0
    for _, log_time, publish_time, r in recs:
        if bar is not None:
            bar.update(1)
        v = int(r["config_version"])
        if v != version:
            if v in configs:
                try:
                    filt.update_config(**{**configs[v], **overrides})
                except ValueError as exc:
                    raise BagError(f"configuration version {v} with the options: "
                                   f"filter parameter {exc}") from None
            else:
                missing_cfg.add(v)
            version = v
        if not scenes.advance(int(r["scene_version"])):
            scene_off += 1
        u_rec = np.asarray(r["u"], dtype=float)
        held = int(r["state"]) in _HELD  # stale/invalid: the node sent zero without step()
        lost = False  # the tick's cloud is not in the bag: re-run, not compared
        if held:
            u = np.zeros(n)
        else:
            filt.record_command(np.asarray(r["u_prev"], dtype=float))
            if clouds is not None and not clouds.apply(filt, r):
                cloud_off, lost = cloud_off + 1, True
            try:
                res = filt.step(np.asarray(r["q"], dtype=float),
                                np.asarray(r["u_nom"], dtype=float), r["t"], r["q_age"],
                                r["horizon"], deadline=replay_deadline(r["state"]))
                u = np.asarray(res.u, dtype=float)
                stepped += 1
                if res.q_used is not None and np.array_equal(
                        res.q_used, np.asarray(r["q_used"], dtype=float)):
                    same_q += 1
            except Exception:  # the node sends zero on a filter error too
                u = np.zeros(n)
            vmax = robot.velocity * filt.config.velocity_scale
            u = np.clip(u, -vmax, vmax) if np.all(np.isfinite(u)) else np.zeros(n)
        if not lost:
            rows.append((log_time, u_rec, u, held))
        if writer is not None:
            writer.write(out_cid, encode({"layout": {"dim": [], "data_offset": 0},
                                      "data": [float(x) for x in u]}), log_time, publish_time)
    if bar is not None:
        bar.close()
    if missing_cfg:
        warnings.append(f"run_info versions {sorted(missing_cfg)} are not in the bag: their "
                        "ticks ran with the version before")
    if scene_off:
        warnings.append(f"{scene_off} ticks name an obstacle set version that the recorded "
                        f"markers on {obstacles_topic} do not reach (markers before the "
                        "recording started, or lost)")
    if cloud_off:
        # Such a tick filtered with an input the replay does not have: it is re-run
        # (the sampler's stream stays in step) but its command is not compared.
        uncompared.append(f"{cloud_off} ticks whose cloud could not be rebuilt (not in the bag: "
                          f"{clouds.missing}; refused: {'; '.join(clouds.failed) or 'none'})")
    if clouds is not None:
        checks.append(f"{len(stamps)} clouds named by the tick records, read from {cloud_topic}")
    checks.append(f"the predicted state (q_used) equals the node's on {same_q} of the "
                  f"{stepped} ticks re-run through step")
    # The recorded commands: the records' own, checked against the command topic.
    if filtered_topic and topics.get(filtered_topic) and topics[filtered_topic].count:
        dec_f = bag.decoder(filtered_topic)
        sent = [np.asarray(dec_f(m.data).data, dtype=float).tobytes()
                for m in bag.raw_messages([filtered_topic])]
        found, j = 0, 0
        for x in recs:  # in order; a command the recorder lost does not stop the search
            u = np.asarray(x[3]["u"], dtype=float).tobytes()
            k = next((k for k in range(j, min(j + 50, len(sent))) if sent[k] == u), None)
            if k is not None:
                found, j = found + 1, k + 1
        checks.append(f"{found} of the {len(recs)} recorded ticks' commands are, in order, "
                     f"among the {len(sent)} messages on {filtered_topic}")
    else:
        warnings.append(f"no messages on {filtered_topic}: the recorded commands are the tick "
                        "records' own")
    t0 = bag.start_ns()
    shape = (0, n)
    res = RefilterResult(
        np.array([(x[0] - t0) / 1e9 for x in rows]),
        np.array([x[1] for x in rows]).reshape(-1, n) if rows else np.zeros(shape),
        np.array([x[2] for x in rows]).reshape(-1, n) if rows else np.zeros(shape),
        np.array([x[3] for x in rows], dtype=bool), list(robot.joint_names), tolerance,
        0, warnings, uncompared, checks)
    return res
