"""sensor_msgs/PointCloud2 <-> arrays: the message side of cbf_filter.core.obstacles.cloud.

:func:`cloud_message` builds a message from an (H, W, 3) organised or (N, 3)
array (x, y, z float32, 16-byte points, NaN kept for pixels without a
return); :func:`cloud_points` reads the finite x/y/z of any message whose
fields hold float32 x, y, z (core/obstacles/cloud/pointcloud.py does the work and
refuses other layouts with one line naming the field), and refuses a cloud
in a frame other than the expected one with the frame's name.
"""
from __future__ import annotations

import struct
from typing import Callable

import numpy as np
from sensor_msgs.msg import PointCloud2, PointField

from cbf_filter.core.obstacles.cloud.pointcloud import (XYZ_FIELDS, CloudFormatError, Points, pack_xyz,
                                                        parse_xyz)


def cloud_message(xyz: np.ndarray, frame_id: str, stamp) -> PointCloud2:
    """A PointCloud2 of ``xyz`` (H, W, 3: organised, or N, 3: one row)."""
    a = np.asarray(xyz)
    height, width = (a.shape[0], a.shape[1]) if a.ndim == 3 else (1, a.shape[0])
    data, point_step, row_step = pack_xyz(a)
    msg = PointCloud2()
    msg.header.frame_id = frame_id
    msg.header.stamp = stamp
    msg.height, msg.width = int(height), int(width)
    msg.fields = [PointField(name=n, offset=o, datatype=d, count=c) for n, o, d, c in XYZ_FIELDS]
    msg.is_bigendian = False
    msg.point_step, msg.row_step = point_step, row_step
    msg.is_dense = bool(np.isfinite(a).all())
    msg.data = data
    return msg


def cloud_points(msg: PointCloud2, frame_id: str | None = None) -> Points:
    """The finite points of ``msg`` in its own frame. Raises
    :class:`~cbf_filter.core.obstacles.cloud.pointcloud.CloudFormatError` (one line) for
    a layout it cannot read or a ``frame_id`` other than the expected one."""
    if frame_id is not None and msg.header.frame_id != frame_id:
        raise CloudFormatError(f"field 'header.frame_id': cloud in frame "
                               f"'{msg.header.frame_id}', expected '{frame_id}'")
    fields = [(f.name, f.offset, f.datatype, f.count) for f in msg.fields]
    return parse_xyz(fields, msg.point_step, msg.row_step, msg.width, msg.height,
                     msg.is_bigendian, msg.data)


def cdr_header(data: bytes) -> tuple[int, str] | None:
    """``(stamp ns, frame_id)`` of a serialized message that starts with a
    ``std_msgs/Header`` (PointCloud2), read from the CDR bytes without
    deserializing the rest; None when the bytes are not plain CDR or too short.

    CDR: 4 bytes of encapsulation (byte 1: 1 little-, 0 big-endian), then
    ``stamp.sec`` (int32), ``stamp.nanosec`` (uint32), ``frame_id`` (uint32
    length with the NUL, the characters)."""
    if len(data) < 16 or data[0] != 0 or data[1] not in (0, 1):
        return None
    order = 'little' if data[1] == 1 else 'big'
    sec = int.from_bytes(data[4:8], order, signed=True)
    nsec = int.from_bytes(data[8:12], order)
    length = int.from_bytes(data[12:16], order)
    if length < 1 or 16 + length > len(data):
        return None
    try:
        frame = data[16:16 + length - 1].decode('utf-8')
    except UnicodeDecodeError:
        return None
    return sec * 10**9 + nsec, frame


class _CdrReader:
    """Plain CDR (XCDR1) as rmw writes a message: primitives aligned to their
    size, counted from the end of the 4-byte encapsulation header."""

    def __init__(self, data, order: str) -> None:
        self.data, self.pos, self.end = memoryview(data), 4, '<' if order == 'little' else '>'

    def _take(self, fmt: str, size: int):
        self.pos = 4 + -(-(self.pos - 4) // size) * size  # align
        if self.pos + size > len(self.data):
            raise CloudFormatError('serialized PointCloud2 ends early')
        value = struct.unpack_from(self.end + fmt, self.data, self.pos)[0]
        self.pos += size
        return value

    def u8(self) -> int:
        return self._take('B', 1)

    def u32(self) -> int:
        return self._take('I', 4)

    def string(self) -> str:
        n = self.u32()
        if n < 1 or self.pos + n > len(self.data):
            raise CloudFormatError('serialized PointCloud2: a string runs past the end')
        text = bytes(self.data[self.pos:self.pos + n - 1]).decode('utf-8', 'replace')
        self.pos += n
        return text

    def octets(self) -> memoryview:
        n = self.u32()
        if self.pos + n > len(self.data):
            raise CloudFormatError(f'field \'data\': {n} bytes announced, '
                                   f'{len(self.data) - self.pos} in the message')
        out = self.data[self.pos:self.pos + n]
        self.pos += n
        return out


def cdr_points(data) -> Points:
    """The finite x/y/z of a serialized PointCloud2, read from its CDR bytes
    (no deserialization: the point buffer is a view into ``data``, parsed by
    :func:`~cbf_filter.core.obstacles.cloud.pointcloud.parse_xyz` as for a message).

    Layout: Header (stamp sec, nanosec, frame_id), height, width, fields
    (count; each name, offset, datatype u8, count), is_bigendian, point_step,
    row_step, data (length, bytes), is_dense. Raises CloudFormatError."""
    if len(data) < 16 or data[0] != 0 or data[1] not in (0, 1):
        raise CloudFormatError("field 'header': not readable from the serialized message "
                               "(not plain CDR)")
    r = _CdrReader(data, 'little' if data[1] == 1 else 'big')
    r.u32(), r.u32(), r.string()  # the header (read by cdr_header)
    height, width = r.u32(), r.u32()
    n_fields = r.u32()
    if n_fields > 4096:
        raise CloudFormatError(f"field 'fields': {n_fields} fields announced")
    fields = []
    for _ in range(n_fields):
        name = r.string()
        fields.append((name, r.u32(), r.u8(), r.u32()))
    bigendian = bool(r.u8())
    point_step, row_step = r.u32(), r.u32()
    return parse_xyz(fields, point_step, row_step, width, height, bigendian, r.octets())


def raw_cloud(data: bytes, max_bytes: int, arrival: float = 0.0,
              frame_id: str = '') -> tuple[float, str, Callable[[], Points]]:
    """A serialized PointCloud2 as :meth:`CloudMonitor.on_cloud` takes it:
    ``(stamp s, frame_id, parse)`` from the header bytes, where ``parse``
    reads the points only when called (the monitor calls it after the rate and
    frame checks), straight from the CDR bytes (:func:`cdr_points`: measured
    here, a 640×480 cloud's deserialization alone cost 3–48 ms, more than its
    parse). ``parse`` raises CloudFormatError for a message over
    ``max_bytes`` (refused unread), an unreadable header (then the stamp is
    ``arrival`` and the frame ``frame_id``) or bytes that are no PointCloud2.
    The node and the replay both read clouds through here."""
    head = cdr_header(data)
    stamp, frame = (head[0] * 1e-9, head[1]) if head else (arrival, frame_id)
    size = len(data)

    def parse() -> Points:
        if head is None:
            raise CloudFormatError("field 'header': not readable from the serialized message "
                                   "(not plain CDR)")
        if size > max_bytes:
            raise CloudFormatError(f'message of {size} bytes is over cloud_max_bytes '
                                   f'{max_bytes}: refused unread')
        return cdr_points(data)
    return stamp, frame, parse
