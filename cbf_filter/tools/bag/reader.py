"""Reading ROS 2 MCAP files, complete or truncated (:class:`Bag`)."""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator

from .common import MCAP_MAGIC, BagError, error_line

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
            raise BagError(f"{self.path}: cannot read: {exc.strerror or error_line(exc)}") from None
        if head != MCAP_MAGIC:
            raise BagError(f"{self.path}: not an MCAP file" + (" (empty)" if not head else ""))
        self.truncated: str | None = None
        self.summary = None
        try:
            with open(self.path, "rb") as f:
                self.summary = SeekingReader(f).get_summary()
        except Exception as exc:
            self.truncated = f"no valid summary section ({error_line(exc)})"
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
                stop = error_line(exc)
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
            for _cid, ch in sorted(s.channels.items()):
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
            for _cid, ch in sorted(channels.items()):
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
            raise BagError(f"{self.path}: corrupt: {error_line(exc)}") from None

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
            raise BagError(f"{self.path}: corrupt: {error_line(exc)}") from None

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
                           f"{error_line(exc)}") from None
        if dec is None:
            raise BagError(f"{self.path}: topic {topic}: schema encoding '{schema.encoding}' "
                           "is not ros2msg")

        def decode(data: bytes) -> Any:
            try:
                return dec(data)
            except Exception as exc:
                raise BagError(f"{self.path}: cannot decode a {schema.name} message on "
                               f"{topic}: {error_line(exc)}") from None
        return decode
