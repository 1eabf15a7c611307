"""Writing ROS 2 MCAP files from serialized CDR messages (:class:`BagWriter`)."""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from .common import CHUNK_SIZE, BagError, error_line
from .schema import message_definition, split_type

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
            raise BagError(f"{self.path}: cannot write: {exc.strerror or error_line(exc)}") from None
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
        from cbf_filter.core.filter import runinfo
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
