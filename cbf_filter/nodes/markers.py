"""Obstacles as RViz markers, both ways: a ``MarkerArray`` on ``obstacles`` to
the core's marker updates (:func:`marker_updates`, refused ones raising
:class:`~.inputs.InputError`), and the filter's scene with its closest pair
out as markers (:func:`scene_markers`)."""
from __future__ import annotations

import math
from functools import partial
from typing import Sequence

import numpy as np
from builtin_interfaces.msg import Duration
from geometry_msgs.msg import Point
from visualization_msgs.msg import Marker, MarkerArray

from cbf_filter.core.obstacles.scene import Obstacle, Pose, SceneError, obstacle_from_marker_fields
from cbf_filter.core.obstacles.scene.updates import MarkerUpdate
from cbf_filter.nodes.inputs import InputError


def marker_key(marker) -> str:
    return f'{marker.ns}/{marker.id}'


def _obstacle(marker, key: str, frame: str) -> Obstacle:
    """The obstacle an ADD marker (CUBE, SPHERE, CYLINDER) describes."""
    if marker.action != Marker.ADD:
        raise InputError(f"obstacles marker '{key}': action {marker.action} is not "
                         'ADD (0), DELETE (2) or DELETEALL (3)')
    got = marker.header.frame_id.lstrip('/')
    if got != frame:
        raise InputError(f"obstacles marker '{key}': frame '{got}' is not the scene frame "
                         f"'{frame}' (no TF lookup is done)")
    p, o, s = marker.pose.position, marker.pose.orientation, marker.scale
    try:
        pose = Pose.from_marker([p.x, p.y, p.z], [o.x, o.y, o.z, o.w])
        return obstacle_from_marker_fields(key, int(marker.type), [s.x, s.y, s.z], pose)
    except SceneError as exc:
        msg = str(exc)
        raise InputError(msg if key in msg else f"obstacles marker '{key}': {msg}") from None


def marker_update(marker, frame: str) -> MarkerUpdate:
    """One obstacle marker as a plain :class:`MarkerUpdate` (ADD, DELETE,
    DELETEALL; any other action is an 'add' that is refused when built)."""
    if marker.action == Marker.DELETEALL:
        return MarkerUpdate('clear', marker.ns)
    key = marker_key(marker)
    if marker.action == Marker.DELETE:
        return MarkerUpdate('delete', key)
    return MarkerUpdate('add', key, partial(_obstacle, marker, key, frame))


def marker_updates(markers, frame: str) -> list[MarkerUpdate]:
    """A ``MarkerArray``'s markers for :func:`cbf_filter.core.obstacles.scene.updates.apply_updates`."""
    return [marker_update(m, frame) for m in markers]


def _marker(frame: str, stamp, ns: str, mid: int, mtype: int) -> Marker:
    m = Marker()
    m.header.frame_id = frame
    m.header.stamp = stamp
    m.ns, m.id, m.type, m.action = ns, mid, mtype, Marker.ADD
    m.pose.orientation.w = 1.0
    m.lifetime = Duration(sec=1)  # vanish if the node stops
    return m


def obstacle_marker(ob: Obstacle, pose: Pose, frame: str, stamp, mid: int) -> Marker:
    """An RViz marker drawing ``ob`` at ``pose``."""
    shape = ob.shape
    if shape == 'box':
        m = _marker(frame, stamp, 'obstacles', mid, Marker.CUBE)
        sx, sy, sz = ob.size
    elif shape == 'sphere':
        m = _marker(frame, stamp, 'obstacles', mid, Marker.SPHERE)
        sx = sy = sz = 2 * ob.radius
    elif shape == 'ellipsoid':
        m = _marker(frame, stamp, 'obstacles', mid, Marker.SPHERE)
        sx, sy, sz = 2 * ob.radii
    elif shape in ('cylinder', 'capsule'):
        m = _marker(frame, stamp, 'obstacles', mid, Marker.CYLINDER)
        sx = sy = 2 * ob.radius
        sz = ob.length + (2 * ob.radius if shape == 'capsule' else 0.0)
    else:
        m = _marker(frame, stamp, 'obstacles', mid, Marker.TRIANGLE_LIST)
        verts, faces = ob.hull()
        m.points = [Point(x=float(x), y=float(y), z=float(z)) for f in faces
                    for x, y, z in verts[f]]
        sx = sy = sz = 1.0
    m.scale.x, m.scale.y, m.scale.z = float(sx), float(sy), float(sz)
    m.pose.position.x, m.pose.position.y, m.pose.position.z = (float(v) for v in pose.position)
    x, y, z, w = (float(v) for v in pose.quaternion)
    m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z = x, y, z
    m.pose.orientation.w = w
    m.color.r, m.color.g, m.color.b, m.color.a = 0.8, 0.3, 0.2, 0.6
    m.text = ob.name
    return m


def scene_markers(obstacles: Sequence[Obstacle], t: float, frame: str, stamp,
                  closest=None) -> MarkerArray:
    """Obstacles, the closest pair (a line between the nearest points) and the
    minimum distance as text. ``closest`` is a ``DistanceReport`` or None."""
    arr = MarkerArray()
    clear = Marker()
    clear.action = Marker.DELETEALL
    arr.markers.append(clear)
    for i, ob in enumerate(obstacles):
        arr.markers.append(obstacle_marker(ob, ob.pose_at(t), frame, stamp, i))
    if closest is not None and closest.pair is not None and math.isfinite(closest.h):
        a, b = np.asarray(closest.point_a, float), np.asarray(closest.point_b, float)
        line = _marker(frame, stamp, 'closest_pair', 0, Marker.LINE_LIST)
        line.points = [Point(x=float(v[0]), y=float(v[1]), z=float(v[2])) for v in (a, b)]
        line.scale.x = 0.005
        danger = closest.h < 0.01
        line.color.r, line.color.g, line.color.b, line.color.a = (
            (1.0, 0.0, 0.0, 1.0) if danger else (0.1, 0.9, 0.1, 1.0))
        arr.markers.append(line)
        text = _marker(frame, stamp, 'closest_pair', 1, Marker.TEXT_VIEW_FACING)
        mid = (a + b) / 2
        text.pose.position.x, text.pose.position.y = float(mid[0]), float(mid[1])
        text.pose.position.z = float(mid[2]) + 0.05
        text.scale.z = 0.04
        text.color.r = text.color.g = text.color.b = text.color.a = 1.0
        text.text = f'h = {closest.h * 1000:.1f} mm ({closest.label})'
        arr.markers.append(text)
    return arr
