"""``visualization_msgs/Marker`` fields -> :class:`Obstacle` (plain data in,
no ROS import: the node unpacks the message)."""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from .errors import SceneError, ErrorContext, short_repr
from .model import Obstacle, Pose
from .motion import Motion

#: Marker type names accepted by :func:`obstacle_from_marker_fields`, with the
#: ``visualization_msgs/Marker`` integer constants.
MARKER_TYPES: dict[int, str] = {1: "CUBE", 2: "SPHERE", 3: "CYLINDER"}


def obstacle_from_marker_fields(name: str, marker_type: str | int, scale: Sequence[float],
                                pose: Pose, motion: Motion | None = None) -> Obstacle:
    """An obstacle from the fields of a ``visualization_msgs/Marker``.

    ``marker_type`` is ``'CUBE'``, ``'SPHERE'`` or ``'CYLINDER'`` (any case) or
    the Marker constant 1, 2 or 3; ``scale`` is ``Marker.scale`` as (x, y, z);
    ``pose`` is already in the scene frame (use :meth:`Pose.from_marker` for an
    all-zero default orientation).

    * CUBE -> box, ``size = scale``;
    * SPHERE -> sphere, ``radius = scale.x / 2`` if x = y = z (within 1e-6),
      otherwise an ellipsoid with semi-axes ``scale / 2`` (what RViz draws);
    * CYLINDER -> cylinder, ``radius = scale.x / 2`` (requires scale.x = scale.y
      within 1e-6), ``length = scale.z``.

    Errors raise :class:`SceneError`, e.g.
    ``obstacles marker 'ns/3': scale.x must be positive finite, got nan``.
    """
    ctx = ErrorContext(None, f"obstacles marker '{name}'")

    def bad(msg: str) -> SceneError:
        return ctx.error(msg)

    if isinstance(marker_type, (int, np.integer)) and not isinstance(marker_type, bool):
        mt = MARKER_TYPES.get(int(marker_type))
        if mt is None:
            raise bad(f"type must be CUBE (1), SPHERE (2) or CYLINDER (3), got {int(marker_type)}")
    elif isinstance(marker_type, str):
        mt = marker_type.strip().upper()
        if mt not in MARKER_TYPES.values():
            raise bad(f"type must be CUBE, SPHERE or CYLINDER, got {marker_type!r}")
    else:
        raise bad(f"type must be CUBE, SPHERE or CYLINDER, got {short_repr(marker_type)}")

    try:
        sc = [float(v) for v in scale]
    except (TypeError, ValueError):
        raise bad(f"scale must be 3 numbers, got {short_repr(scale)}") from None
    if len(sc) != 3:
        raise bad(f"scale must be 3 numbers, got {short_repr(sc)}")
    for axis, v in zip("xyz", sc):
        if not math.isfinite(v) or v <= 0.0:
            raise bad(f"scale.{axis} must be positive finite, got {v}")
    if not isinstance(pose, Pose):
        raise bad(f"pose must be a Pose, got {type(pose).__name__}")
    x, y, z = sc
    if mt == "CUBE":
        return Obstacle(name, "box", pose, size=np.array(sc), motion=motion)
    if mt == "SPHERE":
        if abs(x - y) <= 1e-6 and abs(x - z) <= 1e-6:
            return Obstacle(name, "sphere", pose, radius=x / 2, motion=motion)
        return Obstacle(name, "ellipsoid", pose, radii=np.array(sc) / 2, motion=motion)
    if abs(x - y) > 1e-6:
        raise bad(f"scale.y must equal scale.x for a CYLINDER (elliptic cylinders are not "
                  f"supported), got x={x}, y={y}")
    return Obstacle(name, "cylinder", pose, radius=x / 2, length=z, motion=motion)
