"""``record``: raw subscriptions written to a :class:`BagWriter` as their
publishers appear, with a filter node's run_info and parameter changes as
metadata."""
from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from typing import Any, Sequence

from .common import (DEFAULT_TOPICS, FLUSH_PERIOD, QOS_DURABILITY_KEY, QOS_RELIABILITY_KEY,
                     BagError, error_line, resolve_topic, topic_table, private_node)
from .schema import has_header, header_stamp_ns, message_class, message_definition
from .writer import BagWriter

class Recorder:
    """Subscribes (raw) to ``topics`` on ``node`` as their publishers appear and
    writes every message to ``writer`` with its receive time.

    Call :meth:`poll` now and then (it subscribes newly published topics);
    the node must be spun by the caller. ``error`` is set (and the topic left
    out) when a topic's type is not installed."""

    def __init__(self, node, writer: BagWriter, topics: Sequence[str],
                 follow_roles: bool = False) -> None:
        self.node = node
        self.writer = writer
        self.wanted = [resolve_topic(t) for t in topics]
        self.subs: dict[str, Any] = {}
        self.error: str | None = None
        self._bad: set[str] = set()
        self.follow_roles = follow_roles  # also record the topics a run_info names
        self.run_infos: list[dict] = []

    # A filter node's run_info becomes metadata and attachments; parameter
    # changes on /parameter_events become metadata too (runinfo.py).
    def _on_run_info(self, data: bytes, now: int) -> None:
        from rclpy.serialization import deserialize_message
        from std_msgs.msg import String

        from cbf_filter.core.filter import runinfo
        info = runinfo.decode(deserialize_message(data, String).data)
        if info is None:
            return
        self.writer.add_run_info(info, now)
        self.run_infos.append(info)
        if self.follow_roles:  # its topics, wherever remapped, and its parameter changes
            for t in [info["topics"].get(role) for role in (
                    "state", "nominal", "obstacles", "cloud", "filtered_command", "status",
                    "tick_input")] + ["/parameter_events"]:
                if t and t not in self.wanted:
                    self.wanted.append(t)

    def _on_parameter_event(self, data: bytes, now: int) -> None:
        import json

        from rcl_interfaces.msg import ParameterEvent
        from rclpy.parameter import parameter_value_to_python
        from rclpy.serialization import deserialize_message

        from cbf_filter.core.filter import runinfo
        ev = deserialize_message(data, ParameterEvent)
        if not ev.changed_parameters:
            return  # new_parameters: the declarations at start-up (the run_info has them)
        md = {"node": ev.node, "stamp_ns": str(ev.stamp.sec * 10**9 + ev.stamp.nanosec),
              "log_time_ns": str(now)}
        for prm in ev.changed_parameters:
            md[f"param.{prm.name}"] = json.dumps(runinfo.json_plain(
                parameter_value_to_python(prm.value)))
        self.writer.add_metadata(runinfo.PARAMETER_CHANGE_METADATA, md)

    def poll(self) -> None:
        from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile,
                               ReliabilityPolicy)
        names = dict(self.node.get_topic_names_and_types())
        for topic in self.wanted:
            if topic in self.subs or topic in self._bad or topic not in names:
                continue
            pubs = self.node.get_publishers_info_by_topic(topic)
            pubs = [p for p in pubs if p.node_name != self.node.get_name()]
            if not pubs:
                continue  # only subscribers so far: wait for a publisher's QoS
            type_name = names[topic][0]
            try:
                cls = message_class(type_name)
                definition = message_definition(type_name)
                stamped = has_header(type_name)
            except BagError as exc:
                self._bad.add(topic)
                self.error = f"topic {topic}: {exc}"
                continue
            reliable = all(p.qos_profile.reliability == ReliabilityPolicy.RELIABLE for p in pubs)
            latched = all(p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
                          for p in pubs)
            qos = QoSProfile(
                history=HistoryPolicy.KEEP_LAST, depth=1000,
                reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                            else DurabilityPolicy.VOLATILE))
            cid = self.writer.add_channel(topic, type_name, definition, {
                QOS_RELIABILITY_KEY: "reliable" if reliable else "best_effort",
                QOS_DURABILITY_KEY: "transient_local" if latched else "volatile"})

            special = (self._on_run_info if type_name == "std_msgs/msg/String"
                       and topic.endswith("/run_info") else
                       self._on_parameter_event if type_name == "rcl_interfaces/msg/ParameterEvent"
                       else None)

            def callback(data: bytes, cid: int = cid, stamped: bool = stamped,
                         special=special, topic: str = topic) -> None:
                now = time.time_ns()
                stamp = header_stamp_ns(data) if stamped else 0
                self.writer.write(cid, data, now, stamp or now)
                if special is not None:
                    try:
                        special(data, now)
                    except Exception as exc:  # a malformed message: recorded, not explained
                        if self.error is None:
                            print(f"warning: {topic}: {error_line(exc)}", file=sys.stderr)

            self.subs[topic] = self.node.create_subscription(cls, topic, callback, qos, raw=True)

    def close(self) -> None:
        for sub in self.subs.values():
            self.node.destroy_subscription(sub)
        self.subs.clear()


@dataclass
class RecordOptions:
    """``cbf-filter record``'s options (see its ``--help``)."""

    out: str
    topics: Sequence[str] | None = None  # None: DEFAULT_TOPICS and what a run_info names
    duration: float | None = None  # s; None: until SIGINT/SIGTERM
    overwrite: bool = False


def record(opt: RecordOptions) -> int:
    """Record until ``opt.duration`` or a signal; prints what was recorded."""
    topics = list(dict.fromkeys(resolve_topic(t) for t in (opt.topics or DEFAULT_TOPICS)))

    writer = BagWriter(opt.out, overwrite=opt.overwrite)
    with private_node("recorder") as (node, executor, stop):
        rec = Recorder(node, writer, topics, follow_roles=opt.topics is None)
        t_start = time.monotonic()
        interactive = sys.stderr.isatty()
        print(f"recording {len(topics)} topics to {writer.path} (Ctrl-C to stop)",
              file=sys.stderr)
        try:
            next_poll = next_flush = next_progress = t_start
            while stop["why"] is None:
                now = time.monotonic()
                if opt.duration is not None and now - t_start >= opt.duration:
                    stop["why"] = "duration"
                    break
                if now >= next_poll:
                    rec.poll()
                    if rec.error:
                        break
                    starting = len(rec.subs) < len(rec.wanted) and now - t_start < 2
                    next_poll = now + (0.1 if starting else 0.5)
                if now >= next_flush:
                    writer.flush()
                    next_flush = now + FLUSH_PERIOD
                if interactive and now >= next_progress:
                    n = sum(writer.counts.values())
                    print(f"\r  {now - t_start:7.1f} s  {n} messages", end="", file=sys.stderr)
                    next_progress = now + 1.0
                executor.spin_once(timeout_sec=0.05)
        finally:
            # (said before the slow part, so that a recorder stopped by force
            # shows in its log where it was)
            print(f"stopping ({stop['why'] or 'error'}): closing {writer.path}", file=sys.stderr,
                  flush=True)
            try:
                rec.close()
            finally:
                writer.close()  # the summary, whatever destroying the subscriptions did
    if interactive:
        print(file=sys.stderr)
    elapsed = time.monotonic() - t_start
    total = sum(writer.counts.values())
    span = (writer.last_ns - writer.first_ns) / 1e9 if total else 0.0
    print(f"recorded {total} messages in {elapsed:.2f} s (message span {span:.2f} s) "
          f"to {writer.path}")
    rows = [(t, writer.types.get(t, "(not published)"), writer.counts.get(t, 0), "")
            for t in rec.wanted]
    print("\n".join(topic_table(rows)))
    print(f"metadata: {writer.metadata_count} records ({len(rec.run_infos)} run_info of a "
          f"filter node), {writer.attachment_count} attachments")
    if rec.error:
        raise BagError(rec.error)
    return 0
