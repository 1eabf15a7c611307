"""MCAP bags: ``record``, ``replay``, ``refilter`` and ``bag-info``.

The files are ordinary ROS 2 bags (MCAP profile ``ros2``, schema encoding
``ros2msg``, message encoding ``cdr``), so ``ros2 bag info``/``play`` and
Foxglove open them. Message definitions are read from the installed interface
packages (``share/<pkg>/msg/*.msg``) and written in the concatenated form that
rosbag2 and mcap-ros2-support use (the type's text, then one
``MSG: pkg/Type`` section per nested type).

Values are exact: the recorder subscribes with ``raw=True`` and writes the
serialized CDR bytes it received; replay publishes those bytes unchanged.

* ``record`` writes 64 KiB zstd chunks and flushes at least once a second, so a
  recorder killed with SIGKILL leaves a file whose complete chunks are still
  readable (it then has no summary section: see below). SIGINT/SIGTERM stop it
  cleanly; the per-topic counts it prints are the counts in the file.
* ``record`` also turns a filter node's ``~/run_info`` (cbf_filter/runinfo.py)
  into MCAP metadata and attachments (robot description, SRDF, scene file)
  and parameter changes on ``/parameter_events`` into metadata; ``bag-info``
  prints them.
* ``refilter`` runs :class:`~cbf_filter.core.safety_filter.SafetyFilter` offline
  (no DDS) and compares with the recorded commands. With the node's tick
  records (``~/tick_input``) it re-runs every tick in order from what the
  node had (:func:`refilter_run`: configuration and obstacle-set versions,
  the previous command, the step's arguments): exact, with robot, scene,
  parameters and topics from the run_info. Without them (older bags) it runs
  once per recorded filtered command with the latest recorded joint state
  and nominal command (:func:`refilter`); with a recorded
  ``/filter_node/status`` (paired with the commands by order) it uses the
  node's own tick time, both as ``step``'s ``t`` and to pick the inputs, and
  reproduces the ticks the node held at zero for stale/invalid input; the
  inputs are then paired by log time and some ticks differ.
* A file without a summary section (a killed or still running recorder) is
  *truncated*: ``bag-info`` prints what its complete chunks hold and exits 2;
  ``replay``/``refilter`` refuse it (exit 2) unless ``--allow-truncated``.

Every user-facing problem is a :class:`BagError`: one line, exit status 2.
"""
from __future__ import annotations

import argparse
import bisect
import importlib
import math
import os
import re
import signal
import struct
import sys
import time
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Sequence

from .cli import _nonneg_float, _positive_float  # the CLI's argparse number types
from .robot_args import add_robot_args

__all__ = [
    "BagError", "BagWriter", "Bag", "Recorder", "message_definition", "message_class",
    "DEFAULT_TOPICS", "main",
]

#: Topics ``record`` subscribes to when ``--topics`` is not given.
DEFAULT_TOPICS: tuple[str, ...] = (
    "/joint_states",
    "/filter_node/nominal_command",
    "/filter_node/filtered_command",
    "/obstacles",
    "/diagnostics",
    "/filter_node/status",
    "/forward_velocity_controller/commands",
    "/filter_node/run_info",
    "/filter_node/tick_input",
)
REFILTERED_TOPIC_SUFFIX = "_refiltered"
CHUNK_SIZE = 64 * 1024
FLUSH_PERIOD = 1.0  # s; bound on what a SIGKILL can lose
PROGRESS_THRESHOLD = 2000  # messages; longer bags get a progress bar
MCAP_MAGIC = b"\x89MCAP0\r\n"
# Metadata keys on each channel: the QoS the recorded publishers offered, so
# replay can offer the same (transient-local topics stay latched).
QOS_RELIABILITY_KEY = "cbf_filter.reliability"
QOS_DURABILITY_KEY = "cbf_filter.durability"


class BagError(Exception):
    """A problem the user must fix; ``str()`` is one line."""


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


# =========================================================================
# Message definitions and classes from the installed interface packages
# =========================================================================
_PRIMITIVES = frozenset({
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
    "int32", "uint32", "int64", "uint64", "string", "wstring",
})
_SEPARATOR = "=" * 80
_CONSTANT = re.compile(r"^\S+\s+[A-Za-z_][A-Za-z0-9_]*\s*=")


def split_type(type_name: str) -> tuple[str, str]:
    """``pkg/msg/Type`` or ``pkg/Type`` -> ``(pkg, Type)``."""
    parts = type_name.strip().split("/")
    if len(parts) == 3 and parts[1] == "msg" and all(parts):
        return parts[0], parts[2]
    if len(parts) == 2 and all(parts):
        return parts[0], parts[1]
    raise BagError(f"'{type_name}' is not a message type name (pkg/msg/Type)")


def _share_dirs(pkg: str) -> list[Path]:
    """Candidate ``share`` folders for ``pkg``: the ament index, the folder
    above the Python package (a wheel or colcon install), ``sys.prefix``."""
    out: list[Path] = []
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            out.append(Path(prefix) / "share")
    try:
        spec = importlib.util.find_spec(pkg)
    except (ImportError, ValueError):
        spec = None
    if spec is not None and spec.origin:
        out.extend(p / "share" for p in Path(spec.origin).resolve().parents)
    out.append(Path(sys.prefix) / "share")
    return out


def _msg_file(pkg: str, name: str) -> Path:
    for share in _share_dirs(pkg):
        f = share / pkg / "msg" / f"{name}.msg"
        if f.is_file():
            return f
    raise BagError(f"message type '{pkg}/msg/{name}' is not installed "
                   f"(no share/{pkg}/msg/{name}.msg found)")


def _field_types(pkg: str, text: str) -> list[tuple[str, str]]:
    """The (type, name) of every field of a .msg text (constants excluded);
    nested types as ``pkg/Type``."""
    out = []
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.split()
        if len(parts) < 2 or _CONSTANT.match(line):
            continue  # a constant ('int8 FOO=1') or junk
        t = re.sub(r"\[[^\]]*\]$", "", parts[0])
        t = re.sub(r"<=\d+$", "", t)
        if t in _PRIMITIVES:
            out.append((t, parts[1]))
            continue
        if "/" in t:
            tp, tn = split_type(t)
        elif t == "Header":
            tp, tn = "std_msgs", "Header"
        else:
            tp, tn = pkg, t
        out.append((f"{tp}/{tn}", parts[1]))
    return out


_DEFINITIONS: dict[str, str] = {}


def message_definition(type_name: str) -> str:
    """The full ``ros2msg`` definition of ``type_name`` (with every nested type)."""
    pkg, name = split_type(type_name)
    key = f"{pkg}/{name}"
    if key in _DEFINITIONS:
        return _DEFINITIONS[key]
    main_text = _msg_file(pkg, name).read_text()
    sections: list[str] = [main_text.rstrip("\n")]
    seen = {key}
    stack = [t for t, _ in reversed(_field_types(pkg, main_text)) if "/" in t]
    while stack:
        dep = stack.pop()
        if dep in seen:
            continue
        seen.add(dep)
        dpkg, dname = dep.split("/")
        text = _msg_file(dpkg, dname).read_text()
        sections.append(f"{_SEPARATOR}\nMSG: {dep}\n{text.rstrip(chr(10))}")
        stack.extend(t for t, _ in reversed(_field_types(dpkg, text)) if "/" in t)
    _DEFINITIONS[key] = "\n".join(sections) + "\n"
    return _DEFINITIONS[key]


def has_header(type_name: str) -> bool:
    """True if the type's first field is a ``std_msgs/Header`` (its stamp is
    the first 8 CDR bytes after the encapsulation)."""
    pkg, name = split_type(type_name)
    ft = _field_types(pkg, _msg_file(pkg, name).read_text())
    return bool(ft) and ft[0][0] == "std_msgs/Header"


def header_stamp_ns(data: bytes) -> int:
    """The header stamp (ns) of a CDR message whose first field is a Header; 0 if unreadable."""
    if len(data) < 12:
        return 0
    endian = "<" if data[1] & 1 else ">"
    sec, nsec = struct.unpack_from(endian + "iI", data, 4)
    return sec * 1_000_000_000 + nsec if sec >= 0 and nsec < 1_000_000_000 else 0


def message_class(type_name: str) -> type:
    """The installed Python class of ``pkg/msg/Type``."""
    pkg, name = split_type(type_name)
    try:
        cls = getattr(importlib.import_module(f"{pkg}.msg"), name)
    except (ImportError, AttributeError):
        raise BagError(f"message type '{pkg}/msg/{name}' is not installed "
                       f"(cannot import {pkg}.msg.{name})") from None
    return cls


# =========================================================================
# Writing
# =========================================================================
class BagWriter:
    """A ROS 2 MCAP file written from serialized CDR messages.

    Small zstd chunks plus :meth:`flush` keep a killed writer's file readable up
    to its last complete chunk. Counts per topic are what a reader will find."""

    def __init__(self, path: str | os.PathLike, chunk_size: int = CHUNK_SIZE,
                 overwrite: bool = True) -> None:
        from mcap.writer import CompressionType, Writer
        try:
            import zstandard  # noqa: F401
            compression = CompressionType.ZSTD
        except ImportError:  # pragma: no cover - zstandard comes with mcap's extras
            compression = CompressionType.NONE
        self.path = Path(path)
        if self.path.exists() and not overwrite:
            raise BagError(f"{self.path}: already exists (give another name or --overwrite)")
        try:
            self._stream = open(self.path, "wb")
        except OSError as exc:
            raise BagError(f"{self.path}: cannot write: {exc.strerror or _one_line(exc)}") from None
        self._writer = Writer(self._stream, chunk_size=chunk_size, compression=compression)
        try:
            import mcap_ros2
            library = f"cbf_filter bag.py; mcap-ros2-support/{mcap_ros2.__version__}"
        except Exception:  # pragma: no cover
            library = "cbf_filter bag.py"
        self._writer.start(profile="ros2", library=library)
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self.types: dict[str, str] = {}
        self.counts: dict[str, int] = {}
        self.first_ns: int | None = None
        self.last_ns: int | None = None
        self._topic_of: dict[int, str] = {}
        self._closed = False
        self.metadata_count = self.attachment_count = 0
        self._attached: dict[str, bytes] = {}

    def add_channel(self, topic: str, type_name: str, definition: str | None = None,
                    metadata: dict[str, str] | None = None) -> int:
        """Register ``topic`` (once) with its schema; returns the channel id."""
        if topic in self._channels:
            return self._channels[topic]
        pkg, name = split_type(type_name)
        full = f"{pkg}/msg/{name}"
        if full not in self._schemas:
            text = definition if definition is not None else message_definition(full)
            self._schemas[full] = self._writer.register_schema(full, "ros2msg", text.encode())
        cid = self._writer.register_channel(topic, "cdr", self._schemas[full], metadata or {})
        self._channels[topic] = cid
        self._topic_of[cid] = topic
        self.types[topic] = full
        self.counts[topic] = 0
        return cid

    def write(self, channel_id: int, data: bytes, log_time: int, publish_time: int | None = None,
              sequence: int = 0) -> None:
        self._writer.add_message(channel_id=channel_id, log_time=log_time, data=bytes(data),
                                 publish_time=log_time if publish_time is None else publish_time,
                                 sequence=sequence)
        self.counts[self._topic_of[channel_id]] += 1
        self.first_ns = log_time if self.first_ns is None else min(self.first_ns, log_time)
        self.last_ns = log_time if self.last_ns is None else max(self.last_ns, log_time)

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """An MCAP metadata record (``mcap list metadata`` shows it)."""
        self._writer.add_metadata(name, {str(k): str(v) for k, v in data.items()})
        self.metadata_count += 1

    def add_attachment(self, name: str, media_type: str, data: bytes, log_time: int) -> None:
        """An MCAP attachment (``mcap list attachments`` shows it)."""
        self._writer.add_attachment(log_time, log_time, name, media_type, bytes(data))
        self.attachment_count += 1

    def add_run_info(self, info: dict, log_time: int) -> None:
        """A filter node's run_info as metadata, its texts as attachments
        (each text once, again only if it changed)."""
        from cbf_filter.core import runinfo
        self.add_metadata(runinfo.METADATA_NAME, runinfo.to_metadata(info))
        for name, media, data in runinfo.attachments(info):
            if self._attached.get(name) != data:
                self._attached[name] = data
                self.add_attachment(name, media, data, log_time)

    def flush(self) -> None:
        """Close the chunk in progress and hand everything to the OS."""
        self._writer.flush()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.finish()
        finally:
            self._stream.close()

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


# =========================================================================
# Reading
# =========================================================================
@dataclass
class TopicInfo:
    topic: str
    type: str
    count: int = 0
    first_ns: int | None = None
    last_ns: int | None = None


@dataclass
class RawMessage:
    topic: str
    type: str
    log_time: int
    publish_time: int
    data: bytes
    channel_id: int
    sequence: int = 0


class Bag:
    """A ROS 2 MCAP file opened for reading, complete or truncated.

    ``truncated`` is None for a complete file, else why it is not (then only
    a linear read of its complete chunks is possible)."""

    def __init__(self, path: str | os.PathLike) -> None:
        from mcap.reader import SeekingReader

        self.path = Path(path)
        if not self.path.exists():
            raise BagError(f"{self.path}: no such file")
        if self.path.is_dir():
            mc = sorted(self.path.glob("*.mcap"))
            hint = f" (did you mean {mc[0]}?)" if mc else ""
            raise BagError(f"{self.path}: is a folder, not an MCAP file{hint}")
        try:
            with open(self.path, "rb") as f:
                head = f.read(len(MCAP_MAGIC))
        except OSError as exc:
            raise BagError(f"{self.path}: cannot read: {exc.strerror or _one_line(exc)}") from None
        if head != MCAP_MAGIC:
            raise BagError(f"{self.path}: not an MCAP file" + (" (empty)" if not head else ""))
        self.truncated: str | None = None
        self.summary = None
        try:
            with open(self.path, "rb") as f:
                self.summary = SeekingReader(f).get_summary()
        except Exception as exc:
            self.truncated = f"no valid summary section ({_one_line(exc)})"
        if self.summary is None and self.truncated is None:
            self.truncated = "no summary section"
        self._scan: tuple[dict[int, Any], dict[int, Any], list, str | None] | None = None
        self._topics: dict[str, TopicInfo] | None = None
        self._spans = False

    # -- linear scan of an incomplete file ------------------------------- #
    def _linear(self) -> tuple[dict[int, Any], dict[int, Any], list, str | None]:
        """Schemas, channels and messages of the complete chunks, plus why the
        read stopped early (None if it reached the footer)."""
        if self._scan is not None:
            return self._scan
        from mcap.records import Attachment, Channel, Message, Metadata, Schema
        from mcap.stream_reader import StreamReader

        schemas: dict[int, Any] = {}
        channels: dict[int, Any] = {}
        messages: list = []
        stop = None
        self._extras: tuple[list, list] = ([], [])
        with open(self.path, "rb") as f:
            try:
                for rec in StreamReader(f, validate_crcs=True).records:
                    if isinstance(rec, (Metadata, Attachment)):
                        self._extras[isinstance(rec, Attachment)].append(rec)
                    elif isinstance(rec, Schema):
                        schemas[rec.id] = rec
                    elif isinstance(rec, Channel):
                        channels[rec.id] = rec
                    elif isinstance(rec, Message):
                        messages.append(rec)
            except Exception as exc:  # the torn end of the file
                stop = _one_line(exc)
        self._scan = (schemas, channels, messages, stop)
        return self._scan

    # -- queries --------------------------------------------------------- #
    def topics(self, full_scan: bool = False) -> dict[str, TopicInfo]:
        """Topic -> type and message count; with ``full_scan`` (or when the file
        has no statistics) every message is read, which also gives each
        topic's time span and checks every chunk."""
        if self._topics is not None and (self._spans or not full_scan):
            return self._topics
        out: dict[str, TopicInfo] = {}
        if self.truncated is None:
            s = self.summary
            for cid, ch in sorted(s.channels.items()):
                schema = s.schemas.get(ch.schema_id)
                out.setdefault(ch.topic, TopicInfo(ch.topic, schema.name if schema else "?"))
            if s.statistics is not None and not full_scan:
                for cid, ch in s.channels.items():
                    out[ch.topic].count += s.statistics.channel_message_counts.get(cid, 0)
            else:
                for m in self.raw_messages(log_time_order=False):
                    ti = out[m.topic]
                    ti.count += 1
                    ti.first_ns = m.log_time if ti.first_ns is None else min(ti.first_ns, m.log_time)
                    ti.last_ns = m.log_time if ti.last_ns is None else max(ti.last_ns, m.log_time)
                self._spans = True
        else:
            schemas, channels, messages, _ = self._linear()
            for cid, ch in sorted(channels.items()):
                schema = schemas.get(ch.schema_id)
                out.setdefault(ch.topic, TopicInfo(ch.topic, schema.name if schema else "?"))
            for m in messages:
                ch = channels.get(m.channel_id)
                if ch is None:
                    continue
                ti = out[ch.topic]
                ti.count += 1
                ti.first_ns = m.log_time if ti.first_ns is None else min(ti.first_ns, m.log_time)
                ti.last_ns = m.log_time if ti.last_ns is None else max(ti.last_ns, m.log_time)
            self._spans = True
        self._topics = out
        return out

    def start_ns(self) -> int:
        """Log time of the first message (0 for an empty bag)."""
        if self.truncated is None and self.summary.statistics is not None:
            return int(self.summary.statistics.message_start_time)
        starts = [t.first_ns for t in self.topics(full_scan=True).values()
                  if t.first_ns is not None]
        return min(starts) if starts else 0

    def message_count(self) -> int:
        return sum(t.count for t in self.topics().values())

    def require_complete(self, allow_truncated: bool) -> None:
        if self.truncated is not None and not allow_truncated:
            _, _, messages, _ = self._linear()
            raise BagError(f"{self.path}: truncated or corrupt ({self.truncated}); "
                           f"{len(messages)} messages are readable up to the last complete "
                           "chunk: use --allow-truncated to use them")

    def raw_messages(self, topics: Iterable[str] | None = None,
                     log_time_order: bool = True) -> Iterator[RawMessage]:
        """Messages (serialized) of ``topics`` (all if None), in log-time order."""
        want = None if topics is None else set(topics)
        if self.truncated is not None:
            schemas, channels, messages, _ = self._linear()
            sel = []
            for m in messages:
                ch = channels.get(m.channel_id)
                if ch is None or (want is not None and ch.topic not in want):
                    continue
                sel.append((m, ch))
            if log_time_order:
                sel.sort(key=lambda mc: mc[0].log_time)
            for m, ch in sel:
                schema = schemas.get(ch.schema_id)
                yield RawMessage(ch.topic, schema.name if schema else "?", m.log_time,
                                 m.publish_time, m.data, m.channel_id, m.sequence)
            return
        from mcap.reader import SeekingReader
        try:
            with open(self.path, "rb") as f:
                reader = SeekingReader(f, validate_crcs=True)
                for schema, ch, m in reader.iter_messages(
                        topics=None if want is None else sorted(want),
                        log_time_order=log_time_order):
                    yield RawMessage(ch.topic, schema.name if schema else "?", m.log_time,
                                     m.publish_time, m.data, m.channel_id, m.sequence)
        except BagError:
            raise
        except Exception as exc:
            raise BagError(f"{self.path}: corrupt: {_one_line(exc)}") from None

    def schema_of(self, topic: str):
        """The Schema record of ``topic``'s channel."""
        if self.truncated is None:
            s = self.summary
            for ch in s.channels.values():
                if ch.topic == topic:
                    return s.schemas.get(ch.schema_id)
            return None
        schemas, channels, _, _ = self._linear()
        for ch in channels.values():
            if ch.topic == topic:
                return schemas.get(ch.schema_id)
        return None

    def channel_metadata(self, topic: str) -> dict[str, str]:
        chans = (self.summary.channels if self.truncated is None else self._linear()[1])
        for ch in chans.values():
            if ch.topic == topic:
                return dict(ch.metadata)
        return {}

    def metadata(self) -> list:
        """The MCAP metadata records (``.name``, ``.metadata``), in file order."""
        return self._records(0)

    def attachments(self) -> list:
        """The MCAP attachments (``.name``, ``.media_type``, ``.log_time``, ``.data``)."""
        return self._records(1)

    def _records(self, which: int) -> list:
        if self.truncated is not None:
            self._linear()
            return list(self._extras[which])
        from mcap.reader import SeekingReader
        try:
            with open(self.path, "rb") as f:
                r = SeekingReader(f, validate_crcs=True)
                return list(r.iter_attachments() if which else r.iter_metadata())
        except Exception as exc:
            raise BagError(f"{self.path}: corrupt: {_one_line(exc)}") from None

    def decoder(self, topic: str) -> Callable[[bytes], Any]:
        """A function decoding ``topic``'s CDR bytes with the schema in the file."""
        from mcap_ros2.decoder import DecoderFactory

        schema = self.schema_of(topic)
        if schema is None:
            raise BagError(f"{self.path}: topic {topic} has no schema")
        try:
            dec = DecoderFactory().decoder_for("cdr", schema)
        except Exception as exc:
            raise BagError(f"{self.path}: cannot parse the definition of {schema.name}: "
                           f"{_one_line(exc)}") from None
        if dec is None:
            raise BagError(f"{self.path}: topic {topic}: schema encoding '{schema.encoding}' "
                           "is not ros2msg")

        def decode(data: bytes) -> Any:
            try:
                return dec(data)
            except Exception as exc:
                raise BagError(f"{self.path}: cannot decode a {schema.name} message on "
                               f"{topic}: {_one_line(exc)}") from None
        return decode


# =========================================================================
# Formatting helpers
# =========================================================================
def _fmt_time(ns: int | None) -> str:
    if ns is None:
        return "-"
    t = ns / 1e9
    lt = time.localtime(t)
    return time.strftime("%Y-%m-%d %H:%M:%S", lt) + f".{int(ns % 1_000_000_000) // 1_000_000:03d}" \
        + f" ({t:.3f})"


def _fmt_size(n: int) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n} B"  # pragma: no cover


def _topic_table(rows: Sequence[tuple[str, str, int, str]]) -> list[str]:
    if not rows:
        return ["  (none)"]
    w0 = max(len(r[0]) for r in rows)
    w1 = max(len(r[1]) for r in rows)
    w2 = max(len(str(r[2])) for r in rows)
    return [f"  {t:<{w0}}  {ty:<{w1}}  {c:>{w2}}{('  ' + extra) if extra else ''}"
            for t, ty, c, extra in rows]


def _resolve_topic(name: str) -> str:
    name = name.strip()
    return name if name.startswith("/") else "/" + name


# =========================================================================
# bag-info
# =========================================================================
def _short(v: Any, width: int = 70) -> str:
    import json
    text = json.dumps(v)
    return text if len(text) <= width else f"{text[:width - 10]}... ({len(text)} chars)"


def _run_lines(bag: Bag, run: Run) -> list[str]:
    """bag-info's account of what ran: robot, scene, topic roles, parameters
    at start and every change."""
    from cbf_filter.core import runinfo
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
            changed.append(f"  parameter event at {_fmt_time(int(m.get('log_time_ns', 0)))}: "
                           f"{m.get('node', '?')} {vals}")
    lines += changed or ["  none"]
    atts = bag.attachments()
    lines.append("attachments: " + ("; ".join(f"{x.name} ({x.media_type}, "
                                              f"{_fmt_size(len(x.data))})" for x in atts)
                                    or "none"))
    return lines


def cmd_info(argv: list[str]) -> int:
    p = _parser("bag-info", "Summarise an MCAP bag: topics, types, counts, time span, and "
                "what ran (a filter node's robot, scene, parameters, topic roles).")
    p.add_argument("bag", metavar="IN.mcap")
    a = p.parse_args(argv)
    bag = Bag(a.bag)
    topics = bag.topics(full_scan=True)
    total = sum(t.count for t in topics.values())
    starts = [t.first_ns for t in topics.values() if t.first_ns is not None]
    ends = [t.last_ns for t in topics.values() if t.last_ns is not None]
    start, end = (min(starts), max(ends)) if starts else (None, None)
    dur = (end - start) / 1e9 if starts else 0.0
    lines = [f"file:      {bag.path} ({_fmt_size(bag.path.stat().st_size)})",
             f"state:     {'complete' if bag.truncated is None else 'TRUNCATED: ' + bag.truncated}",
             f"messages:  {total}",
             f"start:     {_fmt_time(start)}",
             f"end:       {_fmt_time(end)}",
             f"duration:  {dur:.3f} s",
             f"topics:    {len(topics)}"]
    rows = []
    for t in sorted(topics.values(), key=lambda t: t.topic):
        span = ((t.last_ns - t.first_ns) / 1e9) if t.count > 1 else 0.0
        rate = f"{(t.count - 1) / span:.1f} Hz" if span > 0 else ""
        rows.append((t.topic, t.type, t.count, rate))
    print("\n".join(lines + _topic_table(rows)))
    run = load_run(bag)
    print("\n".join(_run_lines(bag, run)) if run is not None else
          "run:       no run_info of a filter node in this bag (robot, scene, parameters and "
          "topic roles unknown: refilter needs them as options)")
    if bag.truncated is not None:
        raise BagError(f"{bag.path}: truncated or corrupt ({bag.truncated}); shown are the "
                       f"{total} messages of its complete chunks")
    return 0


# =========================================================================
# record
# =========================================================================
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
        self.wanted = [_resolve_topic(t) for t in topics]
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

        from cbf_filter.core import runinfo
        info = runinfo.decode(deserialize_message(data, String).data)
        if info is None:
            return
        self.writer.add_run_info(info, now)
        self.run_infos.append(info)
        if self.follow_roles:  # its topics, wherever remapped, and its parameter changes
            for t in [info["topics"].get(role) for role in (
                    "state", "nominal", "obstacles", "filtered_command", "status",
                    "tick_input")] + ["/parameter_events"]:
                if t and t not in self.wanted:
                    self.wanted.append(t)

    def _on_parameter_event(self, data: bytes, now: int) -> None:
        import json

        from rcl_interfaces.msg import ParameterEvent
        from rclpy.parameter import parameter_value_to_python
        from rclpy.serialization import deserialize_message

        from cbf_filter.core import runinfo
        ev = deserialize_message(data, ParameterEvent)
        if not ev.changed_parameters:
            return  # new_parameters: the declarations at start-up (the run_info has them)
        md = {"node": ev.node, "stamp_ns": str(ev.stamp.sec * 10**9 + ev.stamp.nanosec),
              "log_time_ns": str(now)}
        for prm in ev.changed_parameters:
            md[f"param.{prm.name}"] = json.dumps(runinfo._plain(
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
                         special=special) -> None:
                now = time.time_ns()
                stamp = header_stamp_ns(data) if stamped else 0
                self.writer.write(cid, data, now, stamp or now)
                if special is not None:
                    try:
                        special(data, now)
                    except Exception as exc:  # a malformed message: recorded, not explained
                        if self.error is None:
                            print(f"warning: {topic}: {_one_line(exc)}", file=sys.stderr)

            self.subs[topic] = self.node.create_subscription(cls, topic, callback, qos, raw=True)

    def close(self) -> None:
        for sub in self.subs.values():
            self.node.destroy_subscription(sub)
        self.subs.clear()


def cmd_record(argv: list[str]) -> int:
    p = _parser("record", "Record topics to an MCAP bag (ROS 2 profile, CDR). Ctrl-C or "
                "SIGTERM stops and closes the file.")
    p.add_argument("out", metavar="OUT.mcap")
    p.add_argument("--topics", nargs="+", default=None, metavar="TOPIC",
                   help="topics to record (default: " + " ".join(DEFAULT_TOPICS) + "; and "
                        "once a filter node's run_info arrives, the topics it names and "
                        "/parameter_events)")
    p.add_argument("--duration", type=_positive_float, default=None, metavar="T",
                   help="stop after T seconds (default: until Ctrl-C)")
    p.add_argument("--overwrite", action="store_true", help="replace OUT.mcap if it exists")
    a = p.parse_args(argv)
    topics = list(dict.fromkeys(_resolve_topic(t) for t in (a.topics or DEFAULT_TOPICS)))

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    stop = {"why": None}

    def on_signal(signum, _frame) -> None:
        stop["why"] = signal.Signals(signum).name

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    writer = BagWriter(a.out, overwrite=a.overwrite)
    context = rclpy.Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node(f"cbf_filter_recorder_{os.getpid()}", context=context,
                             start_parameter_services=False)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    rec = Recorder(node, writer, topics, follow_roles=a.topics is None)
    t_start = time.monotonic()
    interactive = sys.stderr.isatty()
    print(f"recording {len(topics)} topics to {writer.path} (Ctrl-C to stop)", file=sys.stderr)
    try:
        next_poll = next_flush = next_progress = t_start
        while stop["why"] is None:
            now = time.monotonic()
            if a.duration is not None and now - t_start >= a.duration:
                stop["why"] = "duration"
                break
            if now >= next_poll:
                rec.poll()
                if rec.error:
                    break
                next_poll = now + (0.1 if len(rec.subs) < len(rec.wanted) and now - t_start < 2
                                   else 0.5)
            if now >= next_flush:
                writer.flush()
                next_flush = now + FLUSH_PERIOD
            if interactive and now >= next_progress:
                n = sum(writer.counts.values())
                print(f"\r  {now - t_start:7.1f} s  {n} messages", end="", file=sys.stderr)
                next_progress = now + 1.0
            executor.spin_once(timeout_sec=0.05)
    finally:
        rec.close()
        writer.close()
        executor.shutdown(timeout_sec=0.5)
        node.destroy_node()
        if context.ok():
            rclpy.shutdown(context=context)
        for s, h in old.items():
            signal.signal(s, h)
    if interactive:
        print(file=sys.stderr)
    elapsed = time.monotonic() - t_start
    total = sum(writer.counts.values())
    span = (writer.last_ns - writer.first_ns) / 1e9 if total else 0.0
    print(f"recorded {total} messages in {elapsed:.2f} s (message span {span:.2f} s) "
          f"to {writer.path}")
    rows = [(t, writer.types.get(t, "(not published)"), writer.counts.get(t, 0), "")
            for t in rec.wanted]
    print("\n".join(_topic_table(rows)))
    print(f"metadata: {writer.metadata_count} records ({len(rec.run_infos)} run_info of a "
          f"filter node), {writer.attachment_count} attachments")
    if rec.error:
        raise BagError(rec.error)
    return 0


# =========================================================================
# replay
# =========================================================================
def cmd_replay(argv: list[str]) -> int:
    p = _parser("replay", "Publish the messages of an MCAP bag with their recorded timing.")
    p.add_argument("bag", metavar="IN.mcap")
    p.add_argument("--rate", type=_positive_float, default=1.0, metavar="R",
                   help="time scale: 2 = twice as fast (default 1)")
    p.add_argument("--topics", nargs="+", default=None, metavar="TOPIC",
                   help="replay only these topics (default: all)")
    p.add_argument("--inputs", action="store_true",
                   help="replay only the filter node's inputs (its joint state, nominal and "
                        "obstacle topics, named by the bag's run_info) to feed a fresh node")
    p.add_argument("--loop", action="store_true", help="start over at the end (until Ctrl-C)")
    p.add_argument("--delay", type=_nonneg_float, default=1.0, metavar="D",
                   help="seconds between creating the publishers and the first message, "
                        "for discovery (default 1)")
    p.add_argument("--wait-for-subscribers", type=_nonneg_float, default=0.0, metavar="S",
                   help="first wait up to S seconds until every replayed topic has a "
                        "subscriber (then --delay)")
    p.add_argument("--allow-truncated", action="store_true",
                   help="replay the complete chunks of a truncated bag")
    a = p.parse_args(argv)
    bag = Bag(a.bag)
    bag.require_complete(a.allow_truncated)
    topics = bag.topics()
    if a.inputs and a.topics:
        raise BagError("give --inputs or --topics, not both")
    if a.inputs:
        run = load_run(bag)
        if run is None:
            print(f"warning: {bag.path.name} has no run_info of a filter node: --inputs "
                  "replays the default input topics", file=sys.stderr)
        want = [(run.topic(r) if run else None) or d for r, d in
                (("state", "/joint_states"), ("nominal", "/filter_node/nominal_command"),
                 ("obstacles", "/obstacles"))]
        want = [t for t in want if t in topics]
    elif a.topics:
        want = [_resolve_topic(t) for t in a.topics]
        missing = [t for t in want if t not in topics]
        if missing:
            raise BagError(f"{bag.path}: has no topic {missing[0]} "
                           f"(topics: {', '.join(sorted(topics)) or 'none'})")
    else:
        want = sorted(topics)
    want = [t for t in want if topics[t].count > 0]
    if not want:
        raise BagError(f"{bag.path}: no messages to replay")
    classes = {t: message_class(topics[t].type) for t in want}

    import rclpy
    from rclpy.duration import Duration
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.signals import SignalHandlerOptions

    stop = {"why": None}

    def on_signal(signum, _frame) -> None:
        stop["why"] = signal.Signals(signum).name

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    context = rclpy.Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node(f"cbf_filter_replay_{os.getpid()}", context=context,
                             start_parameter_services=False)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    pubs = {}
    for t in want:
        md = bag.channel_metadata(t)
        latched = md.get(QOS_DURABILITY_KEY) == "transient_local"
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000 if not latched else 100,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                                     else DurabilityPolicy.VOLATILE))
        pubs[t] = node.create_publisher(classes[t], t, qos)
    counts = {t: 0 for t in want}
    total = sum(topics[t].count for t in want)

    def wait_until(deadline: float) -> None:
        while stop["why"] is None:
            left = deadline - time.monotonic()
            if left <= 0:
                return
            executor.spin_once(timeout_sec=min(left, 0.05))

    print(f"replaying {total} messages on {len(want)} topics from {bag.path} "
          f"at rate {a.rate:g}{' (looping)' if a.loop else ''}", file=sys.stderr)
    try:
        deadline = time.monotonic() + a.wait_for_subscribers
        while (stop["why"] is None and time.monotonic() < deadline
               and any(pub.get_subscription_count() == 0 for pub in pubs.values())):
            executor.spin_once(timeout_sec=0.05)
        lonely = [t for t, pub in pubs.items() if pub.get_subscription_count() == 0]
        if a.wait_for_subscribers and lonely:
            print(f"warning: no subscriber on {', '.join(lonely)} after "
                  f"{a.wait_for_subscribers:g} s; replaying anyway", file=sys.stderr)
        wait_until(time.monotonic() + a.delay)
        while stop["why"] is None:
            t0_bag = t0_wall = None
            for m in bag.raw_messages(want):
                if stop["why"] is not None:
                    break
                if t0_bag is None:
                    t0_bag, t0_wall = m.log_time, time.monotonic()
                wait_until(t0_wall + (m.log_time - t0_bag) / 1e9 / a.rate)
                if stop["why"] is not None:
                    break
                pubs[m.topic].publish(bytes(m.data))
                counts[m.topic] += 1
            if not a.loop:
                break
        for pub in pubs.values():  # let reliable subscribers get the tail
            pub.wait_for_all_acked(Duration(seconds=2.0))
    finally:
        for pub in pubs.values():
            node.destroy_publisher(pub)
        executor.shutdown(timeout_sec=0.5)
        node.destroy_node()
        if context.ok():
            rclpy.shutdown(context=context)
        for s, h in old.items():
            signal.signal(s, h)
    print(f"published {sum(counts.values())} messages")
    print("\n".join(_topic_table([(t, topics[t].type, counts[t], "") for t in want])))
    return 0


# =========================================================================
# What ran: the run_info of a filter node, from the bag (runinfo.py)
# =========================================================================
@dataclass
class Run:
    """The run_infos of one filter node in a bag (by version) and their source."""

    infos: list[dict]
    source: str  # 'metadata' or 'topic <name>'

    @property
    def first(self) -> dict:
        return self.infos[0]

    def topic(self, role: str) -> str | None:
        return self.first["topics"].get(role)

    def configs(self) -> dict[int, dict]:
        return {i["version"]: i["filter_config"] for i in self.infos}


def load_run(bag: Bag, warnings: list[str] | None = None) -> Run | None:
    """The run_infos of the bag's filter node: from the MCAP metadata the
    recorder wrote, else from a recorded ``*/run_info`` topic (a bag of
    ``ros2 bag record``); None if there are none."""
    from cbf_filter.core import runinfo
    infos: list[dict] = []
    md = [m for m in bag.metadata() if m.name == runinfo.METADATA_NAME]
    source = "metadata"
    if md:
        files = {a.name: a.data for a in bag.attachments()}
        infos = [runinfo.from_metadata(m.metadata, files) for m in md]
    else:
        for t, ti in sorted(bag.topics().items()):
            if t.endswith("/run_info") and ti.type == "std_msgs/msg/String" and ti.count:
                dec = bag.decoder(t)
                infos = [i for i in (runinfo.decode(dec(m.data).data)
                                     for m in bag.raw_messages([t])) if i is not None]
                source = f"topic {t}"
                if infos:
                    break
    if not infos:
        return None
    nodes = list(dict.fromkeys(i["node"] for i in infos))
    if len(nodes) > 1 and warnings is not None:
        warnings.append(f"run_info of {len(nodes)} nodes ({', '.join(nodes)}): using {nodes[0]}")
    by_version: dict[int, dict] = {}
    for i in infos:
        if i["node"] == nodes[0]:
            by_version.setdefault(i["version"], i)
    return Run([by_version[v] for v in sorted(by_version)], source)


def robot_from_run(info: dict, package_path: Sequence[str] = ()):
    """The robot the node loaded, from the URDF and SRDF texts in the bag
    (``package_path`` is searched first for its meshes)."""
    from cbf_filter.core.robot import Robot
    r = info["robot"]
    extra = {k: r[k] for k in ("base_dir", "collision_geometry") if r.get(k)}
    return Robot(r["urdf"], source=r.get("urdf_source") or "<robot_description>",
                 joints=r.get("joints") or None,
                 package_dirs=list(package_path) + list(r.get("package_dirs", [])),
                 srdf_xml=r.get("srdf") or None, srdf_source=r.get("srdf_source") or "<srdf>",
                 **extra)


def scene_from_run(info: dict):
    """The scene the node loaded (its file's text in the bag); empty if none."""
    import yaml

    from cbf_filter.core.scene import Scene, scene_from_dict
    sc = info["scene"]
    if not sc.get("text"):
        return Scene()
    src = sc.get("file") or "<scene from the bag>"
    return scene_from_dict(yaml.safe_load(sc["text"]), source=src,
                           base_dir=os.path.dirname(os.path.abspath(src)))


# =========================================================================
# refilter
# =========================================================================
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


def refilter(bag: Bag, filt, *, state_topic: str, nominal_topic: str, filtered_topic: str,
             status_topic: str | None, obstacles_topic: str | None, tolerance: float,
             writer: BagWriter | None = None, out_topic: str | None = None,
             progress: bool = False) -> RefilterResult:
    """Step ``filt`` once per recorded filtered command with the joint state and
    nominal command the node had at that tick; optionally copy the bag to
    ``writer`` with the refiltered commands on ``out_topic``.

    The tick time: with a recorded status topic, the node's own ``time``
    (seconds since it started, the argument it gave ``step``) mapped onto the
    recorder's clock by the smallest status delay seen; without one, the
    receive time of the filtered command. The inputs are the latest ones
    received before it. A tick whose status says stale/invalid input (the
    node then sends zero without calling ``step``) is reproduced as zero."""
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
    live: set[str] = set()

    def apply_markers(msg) -> None:
        from cbf_filter.nodes import convert as cv
        for mk in msg.markers:
            try:
                up = cv.marker_update(mk, scene.frame)
            except Exception as exc:
                if len(warnings) < 20:
                    warnings.append(f"obstacle marker refused: {_one_line(exc)}")
                continue
            if up.action == "add":
                scene.add_or_replace(up.obstacle)
                live.add(up.key)
                continue
            gone = [up.key] if up.action == "delete" else [
                k for k in list(live) if not up.key or k.rsplit("/", 1)[0] == up.key]
            for k in gone:  # DELETEALL leaves the static scene alone, as the node does
                scene.remove(k)
                live.discard(k)
        filt.set_scene(scene)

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
        if st is not None and st[0] >= 4:  # stale/invalid input: the node held zero
            u, h = np.zeros(n), True
            filt.record_command(u)  # (the node's state prediction continues from it)
        else:
            t = st[1] if st is not None else (log_time - t_first) / 1e9
            # The node's own prediction age and horizon when it recorded them
            # (~/status fields q_age, horizon; older bags: none).
            q_age = st[2] if st is not None and math.isfinite(st[2]) else 0.0
            hor = st[3] if st is not None and math.isfinite(st[3]) else None
            u = np.asarray(filt.step(state["q"], state["u"], t, q_age, hor).u, dtype=float)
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
                apply_markers(dec_obs(m.data))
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


class _SceneReplay:
    """The obstacle set as the node had it: the recorded MarkerArrays applied
    in log order, each as the node applies one (convert.apply_markers, one
    version per applied array, refused arrays leave it), up to the version a
    tick record names."""

    def __init__(self, filt, max_obstacles: int, arrays: list[bytes]) -> None:
        from collections import deque

        from cbf_filter.nodes import convert as cv
        self.cv, self.filt, self.limit = cv, filt, max_obstacles
        self.scene = filt.scene
        self.markers = cv.MarkerSet({o.name: o for o in self.scene.obstacles})
        self.queue = deque(arrays)

    def advance(self, version: int) -> bool:
        """Apply arrays until the scene has ``version``; False if it cannot."""
        import dataclasses

        from rclpy.serialization import deserialize_message
        from visualization_msgs.msg import MarkerArray
        cv = self.cv
        while self.scene.version < version and self.queue:
            data = self.queue.popleft()
            k = cv.cdr_sequence_length(data)
            if k is not None and k > 2 * self.limit + 1:
                continue  # the node refuses it unread
            try:
                msg = deserialize_message(data, MarkerArray)
                new, _ = cv.apply_markers(msg.markers, self.scene.frame, self.markers, self.limit)
            except Exception:
                continue  # refused as a whole: no new version
            self.markers = new
            self.scene = dataclasses.replace(self.scene, obstacles=list(new.obstacles.values()),
                                             version=self.scene.version + 1)
            try:
                self.filt.set_scene(self.scene)
            except Exception:
                pass  # the node then holds zero (its tick records say so)
        return self.scene.version == version


def refilter_run(bag: Bag, filt, *, tick_topic: str, configs: dict[int, dict],
                 first_version: int, max_obstacles: int, obstacles_topic: str | None,
                 filtered_topic: str | None, overrides: dict[str, Any], tolerance: float,
                 writer: BagWriter | None = None, out_topic: str | None = None,
                 progress: bool = False) -> RefilterResult:
    """Re-run every recorded tick of ``tick_topic`` (the node's ~/tick_input)
    in order, exactly as the node ran it: the configuration version and the
    obstacle set version it names are applied first (run_info configs, plus
    ``overrides``; recorded markers), the state prediction starts from the
    recorded previous command, and ``step`` gets the recorded q, u_nom, t,
    q_age and horizon. Ticks the node held at zero (stale/invalid input) are
    zero. The recorded command of a tick is the one in its record; it is
    checked against ``filtered_topic``."""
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
    scene_off = stepped = same_q = 0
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
        held = r["state"] >= 4  # stale/invalid: the node sent zero without step()
        if held:
            u = np.zeros(n)
        else:
            filt.record_command(np.asarray(r["u_prev"], dtype=float))
            try:
                res = filt.step(np.asarray(r["q"], dtype=float),
                                np.asarray(r["u_nom"], dtype=float), r["t"], r["q_age"],
                                r["horizon"])
                u = np.asarray(res.u, dtype=float)
                stepped += 1
                if res.q_used is not None and np.array_equal(
                        res.q_used, np.asarray(r["q_used"], dtype=float)):
                    same_q += 1
            except Exception:  # the node sends zero on a filter error too
                u = np.zeros(n)
            vmax = robot.velocity * filt.config.velocity_scale
            u = np.clip(u, -vmax, vmax) if np.all(np.isfinite(u)) else np.zeros(n)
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


def plot_report(res: RefilterResult, path: str | os.PathLike, title: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    n = len(res.joint_names)
    fig, axes = plt.subplots(n, 2, figsize=(12, 1.7 * n + 1), sharex=True, squeeze=False)
    d = res.refiltered - res.recorded
    for j, name in enumerate(res.joint_names):
        ax = axes[j][0]
        ax.plot(res.times, res.recorded[:, j], label="recorded", lw=1.6)
        ax.plot(res.times, res.refiltered[:, j], "--", label="refiltered", lw=1.0)
        ax.set_ylabel(f"{name}\n[rad/s]", fontsize=8)
        ax.grid(alpha=0.3)
        ax2 = axes[j][1]
        ax2.plot(res.times, d[:, j], color="C3", lw=1.0)
        ax2.axhline(res.tolerance, color="k", lw=0.5, ls=":")
        ax2.axhline(-res.tolerance, color="k", lw=0.5, ls=":")
        ax2.set_ylabel("refiltered −\nrecorded", fontsize=8)
        ax2.grid(alpha=0.3)
    axes[0][0].legend(fontsize=8, loc="upper right")
    axes[0][0].set_title("filtered command per joint")
    axes[0][1].set_title(f"difference (dotted: ±tolerance {res.tolerance:g} rad/s)")
    for ax in axes[-1]:
        ax.set_xlabel("time since the first message [s]")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    try:
        fig.savefig(path, dpi=90)
    except OSError as exc:
        raise BagError(f"{path}: cannot write the report: {exc.strerror or _one_line(exc)}") from None
    finally:
        plt.close(fig)


def _parse_set(items: Sequence[str]) -> dict[str, Any]:
    from cbf_filter.core.safety_filter import FilterConfig
    types = {f.name: type(getattr(FilterConfig(), f.name)) for f in fields(FilterConfig)}
    out: dict[str, Any] = {}
    for item in items:
        if "=" not in item:
            raise BagError(f"--set {item}: expected NAME=VALUE")
        k, v = item.split("=", 1)
        k = k.strip()
        if k not in types:
            raise BagError(f"--set {k}: unknown filter parameter (one of {', '.join(types)})")
        try:
            if types[k] is bool:
                if v.lower() not in ("true", "false", "1", "0"):
                    raise ValueError(v)
                out[k] = v.lower() in ("true", "1")
            else:
                out[k] = types[k](v)
        except ValueError:
            raise BagError(f"--set {k}={v}: not a valid {types[k].__name__}") from None
    return out


def cmd_refilter(argv: list[str]) -> int:
    p = _parser("refilter", "Re-run the safety filter offline over a recorded bag and compare "
                "with the recorded filtered commands. A bag with the filter node's run_info "
                "and tick records needs no options: robot, scene, parameters and topics come "
                "from the bag; options override them.")
    p.add_argument("bag", metavar="IN.mcap")
    p.add_argument("--method", default=None, metavar="M",
                   help="sampled_cbf | linearized_sdf | passthrough (default: the bag's, "
                        "else sampled_cbf)")
    p.add_argument("--kappa", type=_positive_float, default=None, metavar="K",
                   help="CBF gain in 1/s (default: the bag's, else the FilterConfig default)")
    p.add_argument("--scene", default=None, metavar="S",
                   help="scene name or YAML file (default: the bag's scene file; without "
                        "one no static obstacles; recorded markers are applied either way)")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="any other FilterConfig field, e.g. --set rate_hz=50 (repeatable; "
                        "overrides every configuration version of the bag)")
    add_robot_args(p)
    p.add_argument("--out", default=None, metavar="OUT.mcap",
                   help="write a copy of the bag plus the refiltered commands")
    p.add_argument("--report", default=None, metavar="FILE.png", help="plot the comparison")
    p.add_argument("--tolerance", type=_nonneg_float, default=1e-6, metavar="TOL",
                   help="a tick differs when some joint differs by more (rad/s; default 1e-6)")
    p.add_argument("--check", action="store_true",
                   help="exit 1 when some tick differs beyond the tolerance")
    p.add_argument("--allow-truncated", action="store_true",
                   help="use the complete chunks of a truncated bag")
    roles = (("joint-states", "state", "/joint_states"),
             ("nominal", "nominal", "/filter_node/nominal_command"),
             ("filtered", "filtered_command", "/filter_node/filtered_command"),
             ("status", "status", "/filter_node/status"),
             ("obstacles", "obstacles", "/obstacles"),
             ("tick", "tick_input", "/filter_node/tick_input"))
    for opt, role, default in roles:
        p.add_argument(f"--{opt}-topic", default=None, metavar="TOPIC",
                       help=f"(default: the bag's {role} topic, else {default})")
    a = p.parse_args(argv)
    bag = Bag(a.bag)
    bag.require_complete(a.allow_truncated)
    if a.out is not None and Path(a.out).resolve() == bag.path.resolve():
        raise BagError("--out must differ from the input bag")
    topics = bag.topics()  # validates the whole index before the slow imports

    from cbf_filter.core.paths import scene_path
    from .robot_args import RobotFiles
    from cbf_filter.core.safety_filter import FilterConfig, SafetyFilter
    from cbf_filter.core.scene import Scene, load_scene

    early: list[str] = []
    run = load_run(bag, early)
    tr = _resolve_topic
    topic = {}
    for opt, role, default in roles:
        given = getattr(a, f"{opt.replace('-', '_')}_topic")
        topic[role] = tr(given) if given else (run.topic(role) if run and run.topic(role)
                                               else default)
    ticks = topics.get(topic["tick_input"])
    tick_topic = topic["tick_input"] if ticks and ticks.count else None
    changes = _parse_set(a.set)
    if a.method is not None:
        changes["method"] = a.method
    if a.kappa is not None:
        changes["kappa"] = a.kappa
    known = {f.name for f in fields(FilterConfig)}
    configs = {}
    if run is not None:
        for v, cfg in run.configs().items():
            unknown = sorted(set(cfg) - known)
            if unknown:
                early.append(f"the bag's filter parameters {', '.join(unknown)} are unknown "
                             "here: ignored")
            configs[v] = {k: x for k, x in cfg.items() if k in known}
    try:
        config = FilterConfig(**{**(configs[run.first["version"]] if run else {}),
                                 **changes}).validate()
    except ValueError as exc:
        raise BagError(f"filter parameter {exc}") from None
    try:
        if a.scene:
            scene, scene_name = load_scene(scene_path(a.scene)), a.scene
        elif run is not None:
            scene = scene_from_run(run.first)
            scene_name = scene.name or run.first["scene"].get("file") or "(none)"
        else:
            scene, scene_name = Scene(), "(none)"
            early.append("no --scene: refiltering without static obstacles (give the scene "
                         "the node ran with)")
    except (ValueError, OSError) as exc:
        raise BagError(f"scene: {exc}") from None
    try:
        # Robot options win; else the robot the node loaded (from the bag).
        if a.urdf or a.srdf or run is None:
            robot = RobotFiles.from_args(a).load(scene)
        else:
            robot = robot_from_run(run.first, a.package_path)
    except (ValueError, OSError) as exc:
        raise BagError(f"robot: {exc}") from None
    no_run = ("no run_info of a filter node (robot, scene, parameters, topic roles)")
    no_ticks = f"no tick records ({topic['tick_input']})"
    by_time = "ticks are paired with the inputs by log time and may not reproduce exactly"
    if run is None and tick_topic is None:
        early.append(f"{bag.path.name} has {no_run} and {no_ticks}: using the options and "
                     f"their defaults; {by_time}")
    elif tick_topic is None:
        early.append(f"{bag.path.name} has {no_ticks}: {by_time} (robot, scene, parameters "
                     "and topics from its run_info)")
    elif run is None:
        early.append(f"{bag.path.name} has {no_run}: using the options and their defaults; "
                     "every tick is re-run from its record")
    for w in early:
        print(f"warning: {w}", file=sys.stderr)
    filt = SafetyFilter(robot, scene, config)
    writer = BagWriter(a.out) if a.out else None
    out_topic = topic["filtered_command"] + REFILTERED_TOPIC_SUFFIX
    ok = False
    try:
        if tick_topic is not None:
            res = refilter_run(bag, filt, tick_topic=tick_topic, configs=configs,
                               first_version=run.first["version"] if run else 0,
                               max_obstacles=int(run.first["parameters"].get("max_obstacles", 256))
                               if run else 256,
                               obstacles_topic=topic["obstacles"],
                               filtered_topic=topic["filtered_command"], overrides=changes,
                               tolerance=a.tolerance, writer=writer, out_topic=out_topic,
                               progress=bag.message_count() > PROGRESS_THRESHOLD)
        else:
            res = refilter(bag, filt, state_topic=topic["state"], nominal_topic=topic["nominal"],
                           filtered_topic=topic["filtered_command"], status_topic=topic["status"],
                           obstacles_topic=topic["obstacles"], tolerance=a.tolerance,
                           writer=writer, out_topic=out_topic,
                           progress=bag.message_count() > PROGRESS_THRESHOLD)
        ok = True
    finally:
        if writer is not None:
            writer.close()
            if not ok:
                writer.path.unlink(missing_ok=True)
    for w in res.warnings:
        print(f"warning: {w}", file=sys.stderr)
    T = len(res.times)
    if T == 0:
        raise BagError(f"{bag.path}: no filtered command after both a joint state and a "
                       "nominal command")
    d = res.diff
    k = int(d.argmax())
    tick, joint = divmod(k, d.shape[1])
    c = config
    print(f"refilter {bag.path}: method {c.method}, kappa {c.kappa:g} 1/s, rate {c.rate_hz:g} Hz, "
          f"scene {scene_name} ({len(filt.scene) if filt.scene else 0} obstacles at the end)")
    if run is not None:
        given = [k for k in ("urdf", "scene") if getattr(a, k)] + sorted(changes)
        print(f"what ran:         from the bag's {run.source} (node {run.first['node']}, robot "
              f"{run.first['robot'].get('name', '?')}, {len(run.infos)} configuration "
              f"version{'s' if len(run.infos) != 1 else ''})"
              + (f"; overridden: {', '.join(given)}" if given else ""))
    held = int(res.held.sum())
    if tick_topic is not None:
        print(f"ticks compared:   {T} of {T} tick records ({held} held at zero by the node for "
              f"stale/invalid input, re-run as zero); not compared: "
              f"{'; '.join(res.uncompared) or 'none'}")
    else:
        print(f"ticks compared:   {T} ({held} held at zero by the node for stale/invalid input; "
              f"{res.skipped} not compared: before both inputs or without status)")
    for note in res.checks:
        print(f"check:            {note}")
    print(f"max |diff|:       {d.max():.3e} rad/s ({res.joint_names[joint]} at "
          f"t = {res.times[tick]:.3f} s)")
    print(f"mean |diff|:      {d.mean():.3e} rad/s")
    print(f"beyond tolerance: {res.beyond} of {T} ticks (tolerance {res.tolerance:g} rad/s)")
    if a.report:
        plot_report(res, a.report, f"{bag.path.name}: recorded vs refiltered ({c.method}, "
                    f"kappa {c.kappa:g}); {res.beyond}/{T} ticks beyond {res.tolerance:g} rad/s")
        print(f"report:           {a.report}")
    if writer is not None:
        print(f"refiltered bag:   {writer.path} (topic {out_topic})")
    return 1 if a.check and res.beyond else 0


# =========================================================================
# Entry point
# =========================================================================
class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit 2 (argparse's status)
        raise BagError(f"{message} (see {self.prog} --help)")


def _parser(cmd: str, description: str) -> argparse.ArgumentParser:
    return _Parser(prog=f"cbf-filter {cmd}", description=description)




COMMANDS: dict[str, Callable[[list[str]], int]] = {
    "record": cmd_record,
    "replay": cmd_replay,
    "refilter": cmd_refilter,
    "bag-info": cmd_info,
    "info": cmd_info,
}


def main(subcommand: str, argv: list[str]) -> int:
    """Run one bag subcommand; returns the exit status (2 on any BagError)."""
    cmd = COMMANDS.get(subcommand)
    if cmd is None:
        print(f"cbf-filter: unknown bag command '{subcommand}' "
              f"(one of {', '.join(k for k in COMMANDS if k != 'info')})", file=sys.stderr)
        return 2
    try:
        return int(cmd(list(argv)) or 0)
    except BagError as exc:
        print(f"cbf-filter {subcommand}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"cbf-filter {subcommand}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 1
    except Exception as exc:  # the contract: never a traceback
        if os.environ.get("CBF_FILTER_DEBUG"):
            raise
        print(f"cbf-filter {subcommand}: internal error: {_one_line(exc)} "
              "(CBF_FILTER_DEBUG=1 shows the traceback)", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main(sys.argv[1] if len(sys.argv) > 1 else "", sys.argv[2:]))
