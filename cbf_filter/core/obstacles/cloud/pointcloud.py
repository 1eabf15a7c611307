"""A ``sensor_msgs/PointCloud2`` buffer, as plain values, to and from (N, 3) points.

ROS-free: the node passes the message's fields as Python values. The x, y, z
coordinates are found through the message's ``fields`` (name, offset,
datatype, count), not assumed at offsets 0/4/8, so a cloud with rgb or
intensity interleaved parses the same. One structured numpy dtype with
``itemsize = point_step`` reads the whole buffer without a loop over points;
an organised cloud's row padding (``row_step > width · point_step``) is cut
off by viewing the buffer as ``(height, row_step)`` bytes first.

Only float32 x/y/z (``count`` 1) are accepted; every other layout is
refused with a :class:`CloudFormatError` of one line naming the field. So is a
cloud whose values are no measurements: more than :data:`IMPLAUSIBLE_SHARE`
of its finite points with a coordinate beyond :data:`PLAUSIBLE_RANGE` or
subnormal (a failed sensor, a wrong layout, or an ``is_bigendian`` flag that
contradicts the data: the reason then says the other byte order reads
plausibly). Such a cloud is not free space, and it is not emptied.
Points with a NaN or an infinite coordinate (no return, a driver's "invalid"
marker) are dropped; :attr:`Points.index` keeps the flat pixel index of each
kept point (row-major), so an organised cloud's points can still be matched
to its pixels.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

#: sensor_msgs/PointField datatype codes
INT8, UINT8, INT16, UINT16, INT32, UINT32, FLOAT32, FLOAT64 = range(1, 9)
DATATYPE_NAMES = {INT8: "int8", UINT8: "uint8", INT16: "int16", UINT16: "uint16",
                  INT32: "int32", UINT32: "uint32", FLOAT32: "float32", FLOAT64: "float64"}

#: A field as the message has it: (name, offset, datatype, count).
Field = tuple[str, int, int, int]

#: The layout :func:`pack_xyz` writes: x, y, z float32, 16-byte points (the
#: padding to 16 keeps each point aligned, as depth drivers publish it).
XYZ_FIELDS: tuple[Field, ...] = (("x", 0, FLOAT32, 1), ("y", 4, FLOAT32, 1),
                                 ("z", 8, FLOAT32, 1))
XYZ_POINT_STEP = 16


#: m: no sensor of an arm's cell measures a coordinate this far; beyond it a
#: value is not a measurement (a byte-swapped float is beyond it about half the time).
PLAUSIBLE_RANGE = 1000.0
#: A cloud with more than this share of implausible finite points is refused ...
IMPLAUSIBLE_SHARE = 0.01
#: ... counted on every k-th point, k such that about this many are read (a
#: share of 1 % is seen in 4096 points; a pass over all 300 000 of a 640x480
#: cloud cost 7 ms here, the sample 0.1 ms).
PLAUSIBILITY_SAMPLE = 4096
_TINY = np.finfo(np.float32).tiny  # the smallest normal float32: below it (not 0), subnormal


class CloudFormatError(ValueError):
    """A cloud whose layout cannot be read; the message is one line naming the field."""


@dataclass(frozen=True)
class Points:
    """Finite points of a cloud: ``xyz`` (N, 3) float32 in the cloud's frame,
    ``index`` (N,) their flat pixel index ``row · width + column``, and the
    cloud's ``width`` × ``height``."""

    xyz: np.ndarray
    index: np.ndarray
    width: int
    height: int

    @property
    def received(self) -> int:
        """Points in the message, finite or not."""
        return self.width * self.height


def _xyz_dtype(fields: Sequence[Field], point_step: int, bigendian: bool) -> np.dtype:
    by_name: dict[str, Field] = {}
    for f in fields:
        if len(f) != 4:
            raise CloudFormatError(f"field {f!r}: expected (name, offset, datatype, count)")
        by_name.setdefault(str(f[0]), f)
    names, offsets = [], []
    for axis in ("x", "y", "z"):
        found = by_name.get(axis)
        if found is None:
            have = ", ".join(by_name) or "none"
            raise CloudFormatError(f"field '{axis}' is missing (fields: {have})")
        _, off, dtype, count = found
        if dtype != FLOAT32:
            raise CloudFormatError(f"field '{axis}': datatype {DATATYPE_NAMES.get(dtype, dtype)}, "
                                   "only float32 is accepted")
        if count != 1:
            raise CloudFormatError(f"field '{axis}': count {count}, expected 1")
        if off < 0 or off + 4 > point_step:
            raise CloudFormatError(f"field '{axis}': offset {off} does not fit in point_step "
                                   f"{point_step}")
        names.append(axis)
        offsets.append(int(off))
    f4 = ">f4" if bigendian else "<f4"
    return np.dtype({"names": names, "formats": [f4] * 3, "offsets": offsets,
                     "itemsize": int(point_step)})


def implausible(xyz: np.ndarray) -> tuple[int, int]:
    """``(implausible, read)``: of the finite points ``xyz`` (N, 3), sampled
    every k-th (:data:`PLAUSIBILITY_SAMPLE`), how many of those read have a
    coordinate beyond :data:`PLAUSIBLE_RANGE` or subnormal (no sensor
    measures those)."""
    a = np.abs(xyz[::max(1, len(xyz) // PLAUSIBILITY_SAMPLE)])
    bad = (a > np.float32(PLAUSIBLE_RANGE)) | ((a < _TINY) & (a > 0))
    return int(np.count_nonzero(bad.any(axis=1))), len(a)


def parse_xyz(fields: Sequence[Field], point_step: int, row_step: int, width: int, height: int,
              is_bigendian: bool, data: bytes | bytearray | memoryview | np.ndarray,
              check: bool = True) -> Points:
    """The finite x/y/z of a PointCloud2 (see the module docstring).

    Args:
        fields: the message's ``fields`` as (name, offset, datatype, count).
        point_step, row_step, width, height, is_bigendian: as in the message.
        data: the message's ``data`` (bytes, or a uint8 array: rclpy gives an
            ``array.array``; anything with the buffer protocol works).

    Returns:
        :class:`Points` with the NaN/Inf points dropped.

        check: refuse implausible values (module docstring); False reads them.

    Raises:
        CloudFormatError: x, y or z missing or not float32 ×1, steps and
            sizes that do not match the buffer, or implausible values.
    """
    if width < 0 or height < 0:
        raise CloudFormatError(f"field 'width'/'height': {width} x {height} is negative")
    if point_step <= 0 and width * height > 0:
        raise CloudFormatError(f"field 'point_step': {point_step} must be positive")
    dt = _xyz_dtype(fields, max(point_step, 1), bool(is_bigendian))
    if row_step < width * point_step:
        raise CloudFormatError(f"field 'row_step': {row_step} is less than width x point_step "
                               f"= {width * point_step}")
    buf = np.frombuffer(data, dtype=np.uint8)
    if buf.size != row_step * height:
        raise CloudFormatError(f"field 'data': {buf.size} bytes, expected row_step x height "
                               f"= {row_step * height}")
    n = width * height
    if n == 0:
        return Points(np.zeros((0, 3), dtype=np.float32), np.zeros(0, dtype=np.int64), width,
                      height)
    rows = buf.reshape(height, row_step)[:, :width * point_step]
    rec = np.ascontiguousarray(rows).view(dt).reshape(n)
    x, y, z = rec["x"], rec["y"], rec["z"]
    # NaN and ±inf propagate through the sum (inf − inf is NaN): one test per
    # point instead of three (a sum overflowing float32 needs |x| ~ 1e38,
    # itself implausible; the overflow is expected, not warned about)
    with np.errstate(over="ignore", invalid="ignore"):
        index = np.flatnonzero(np.isfinite(x + y + z))
    xyz = np.empty((len(index), 3), dtype=np.float32)
    xyz[:, 0], xyz[:, 1], xyz[:, 2] = x[index], y[index], z[index]
    bad, read = implausible(xyz) if check else (0, 0)
    if bad > IMPLAUSIBLE_SHARE * read:
        raise CloudFormatError(_implausible_reason(
            bad, read, bool(is_bigendian),
            lambda: parse_xyz(fields, point_step, row_step, width, height, not is_bigendian,
                              data, check=False)))
    return Points(xyz, index, width, height)


def _implausible_reason(bad: int, read: int, bigendian: bool, swapped) -> str:
    """The one line for a cloud with ``bad`` of ``read`` points implausible;
    ``swapped()`` parses it in the other byte order, to tell a wrong flag."""
    order, other = ("big", "little") if bigendian else ("little", "big")
    why = (f"field 'data': {bad} of {read} finite points read are implausible as {order}-endian "
           f"floats (a coordinate beyond {PLAUSIBLE_RANGE:g} m or subnormal): refused, not "
           f"taken as free space")
    alt = swapped()
    bad_alt, read_alt = implausible(alt.xyz)
    if read_alt and bad_alt <= IMPLAUSIBLE_SHARE * read_alt:
        why += (f"; as {other}-endian they are plausible: field 'is_bigendian' "
                f"{str(bigendian).lower()} contradicts the data")
    return why


def pack_xyz(xyz: np.ndarray) -> tuple[bytes, int, int]:
    """``(data, point_step, row_step)`` of an (H, W, 3) or (N, 3) array in the
    :data:`XYZ_FIELDS` layout (little-endian float32, 16-byte points; NaN kept:
    an organised cloud marks its missing pixels so)."""
    a = np.asarray(xyz, dtype=np.float32)
    width = a.shape[-2] if a.ndim == 3 else a.shape[0]
    flat = a.reshape(-1, 3)
    out = np.zeros((flat.shape[0], 4), dtype="<f4")
    out[:, :3] = flat
    return out.tobytes(), XYZ_POINT_STEP, XYZ_POINT_STEP * width
