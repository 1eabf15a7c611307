"""sensor_msgs/PointCloud2 <-> arrays: the message side of cbf_filter.core.cloud.

:func:`cloud_message` builds a message from an (H, W, 3) organised or (N, 3)
array (x, y, z float32, 16-byte points, NaN kept for pixels without a
return); :func:`cloud_points` reads the finite x/y/z of any message whose
fields hold float32 x, y, z (core/cloud/pointcloud.py does the work and
refuses other layouts with one line naming the field), and refuses a cloud
in a frame other than the expected one with the frame's name.
"""
from __future__ import annotations

from typing import Callable

import numpy as np
from sensor_msgs.msg import PointCloud2, PointField

from cbf_filter.core.cloud.pointcloud import XYZ_FIELDS, CloudFormatError, Points, pack_xyz, parse_xyz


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
    :class:`~cbf_filter.core.cloud.pointcloud.CloudFormatError` (one line) for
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


def raw_cloud(data: bytes, max_bytes: int, arrival: float = 0.0,
              frame_id: str = '') -> tuple[float, str, Callable[[], Points]]:
    """A serialized PointCloud2 as :meth:`CloudMonitor.on_cloud` takes it:
    ``(stamp s, frame_id, parse)`` from the header bytes, where ``parse``
    deserializes and reads the points only when called (the monitor calls it
    after the rate and frame checks). ``parse`` raises CloudFormatError for a
    message over ``max_bytes`` (refused unread), an unreadable header (then
    the stamp is ``arrival`` and the frame ``frame_id``) or bytes that are no
    PointCloud2. The node and the replay both read clouds through here."""
    from rclpy.serialization import deserialize_message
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
        try:
            msg = deserialize_message(data, PointCloud2)
        except Exception as exc:
            raise CloudFormatError(f'not a PointCloud2: {exc}') from None
        return cloud_points(msg)
    return stamp, frame, parse
