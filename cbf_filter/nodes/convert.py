"""Message <-> core conversions and input checks for the nodes.

Inputs are checked as they are converted: every problem raises
:class:`InputError` with one line naming it, so a node can refuse the message
with a throttled warning and stay up. The only state kept here is what a check
between consecutive messages needs (:class:`JointStateGate`; the obstacle set is
:class:`cbf_filter.core.scene.updates.ObstacleSet`).
"""
from __future__ import annotations

import math
from functools import partial
from typing import Sequence

import numpy as np
from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from visualization_msgs.msg import Marker, MarkerArray

from cbf_filter.core.scene import Obstacle, Pose, SceneError, obstacle_from_marker_fields
from cbf_filter.core.scene.updates import MarkerUpdate


class InputError(ValueError):
    """An input message that is refused; the message is one line."""


# --------------------------------------------------------------------- inputs
def joint_positions(msg, joints: Sequence[str]) -> np.ndarray:
    """Positions of ``joints`` (in that order) from a ``sensor_msgs/JointState``.

    Extra joints are ignored; a missing or duplicated joint name or a
    non-finite position is refused."""
    names = list(msg.name)
    pos = list(msg.position)
    if len(pos) != len(names):
        raise InputError(f'joint state has {len(names)} names but {len(pos)} positions')
    index = {n: i for i, n in enumerate(names)}
    if len(index) != len(names):
        seen: set[str] = set()
        dup = next(n for n in names if n in seen or seen.add(n))
        raise InputError(f"joint state has duplicate joint name '{dup}' "
                         f'({names.count(dup)} times)')
    missing = [j for j in joints if j not in index]
    if missing:
        raise InputError(f"joint state is missing joint '{missing[0]}'"
                         + (f' (and {len(missing) - 1} more)' if len(missing) > 1 else ''))
    q = np.array([pos[index[j]] for j in joints], dtype=float)
    bad = np.flatnonzero(~np.isfinite(q))
    if bad.size:
        raise InputError(f"joint state position of '{joints[bad[0]]}' is {q[bad[0]]}")
    return q


def command_vector(msg, n: int, what: str = 'nominal command', bound=None,
                   names: Sequence[str] = (), factor: float | None = None) -> np.ndarray:
    """A ``Float64MultiArray`` velocity command of exactly ``n`` finite values.

    ``bound`` (per joint, rad/s): a value with ``|u_j| > bound_j`` is refused as
    implausible, not clipped (``factor`` only names where the bound comes from)."""
    u = np.asarray(msg.data, dtype=float).reshape(-1)
    if u.size != n:
        raise InputError(f'{what} has {u.size} values, expected {n} (one per joint)')
    bad = np.flatnonzero(~np.isfinite(u))
    if bad.size:
        raise InputError(f'{what} value {bad[0]} is {u[bad[0]]}')
    if bound is not None:
        check_plausible(u, bound, names, factor, what)
    return u


def check_plausible(u: np.ndarray, bound: np.ndarray, names: Sequence[str] = (),
                    factor: float | None = None, what: str = 'nominal command') -> None:
    """Refuse (not clip) a velocity with ``|u_j| > bound_j`` as implausible;
    ``factor`` only names where the bound comes from."""
    over = np.flatnonzero(np.abs(u) > bound)
    if over.size:
        j = over[0]
        joint = f" ({names[j]})" if j < len(names) else ''
        src = f'max_nominal_factor {factor:g} x the velocity limit, ' if factor else ''
        raise InputError(f'{what} value {j}{joint} is {u[j]:.6g} rad/s, beyond the '
                         f'plausibility bound ({src}{bound[j]:.6g} rad/s)')


def stamp_ns(stamp) -> int:
    """A ``builtin_interfaces/Time`` in integer nanoseconds (0 = unstamped)."""
    return int(stamp.sec) * 10**9 + int(stamp.nanosec)


class JointStateGate:
    """Checks between consecutive joint states (the last accepted one is the
    baseline). :meth:`check` returns True for a new measurement, False for one
    whose stamp does not advance (a repeat: no new measurement, so a frozen
    stream goes stale), and raises :class:`InputError` for a refused one:

    - a stamp older than the last accepted one (both non-zero). A new time
      base (a publisher that restarted its clock) is accepted once its own
      stamps have advanced consistently for more than ``timeout`` seconds;
      a stream running backwards never is. Stamps are on this node's clock
      (the node judges their offset first: :func:`cbf_filter.core.stamps.offset_reason`)
      unless ``foreign_clock``: then :meth:`lag` measures them against the
      smallest delay seen (since the first message, and again after a new
      time base), so a constant delay is invisible;
    - a jump: some joint moved more than ``max_jump + 3 · v_j · dt`` (``dt``:
      the larger of the stamp and arrival intervals; continuous joints the
      short way round). Once ``confirm`` consecutive messages agree with
      each other on the new position, it becomes the baseline.
    """

    def __init__(self, names: Sequence[str], vmax, continuous, max_jump: float,
                 timeout: float, confirm: int = 3, foreign_clock: bool = False) -> None:
        self.names, self.vmax = list(names), np.asarray(vmax, dtype=float)
        self.continuous = np.asarray(continuous, dtype=bool)
        self.max_jump, self.timeout, self.confirm = max_jump, timeout, confirm
        self.foreign_clock = foreign_clock
        self.q: np.ndarray | None = None
        self.stamp, self.t = 0, 0.0  # last accepted non-zero stamp [ns], its arrival
        self._rebase: tuple[float, int] | None = None  # (since, last stamp) of a new base
        self._cand: list[tuple[np.ndarray, float]] = []  # a jump being confirmed
        # foreign_clock: the offset (s) of the stamps' clock behind this one,
        # the smallest delay seen since the first message or the new time base.
        self.offset: float | None = None
        self._new_base = False

    def _excess(self, q, q0, dt: float) -> tuple[np.ndarray, np.ndarray]:
        d = np.asarray(q, dtype=float) - q0
        d = np.where(self.continuous, (d + math.pi) % (2 * math.pi) - math.pi, d)
        return d, self.max_jump + 3.0 * self.vmax * max(dt, 0.0)

    def check(self, q: np.ndarray, stamp: int, now: float) -> bool:
        if self.q is None:
            return self._accept(q, stamp, now)
        s0 = self.stamp
        if stamp and s0 and stamp == s0:
            return False
        if stamp and s0 and stamp < s0:
            since, last = self._rebase or (now, stamp)
            since = since if stamp > last else now
            self._rebase = (since, stamp)
            if now - since <= self.timeout:
                raise InputError(f'joint state stamp {stamp * 1e-9:.3f} s is older than the '
                                 f'last accepted one ({s0 * 1e-9:.3f} s, '
                                 f'{(s0 - stamp) * 1e-6:.0f} ms back)')
            s0 = 0  # a new time base: stamp intervals across it mean nothing
            self._new_base = True
        else:
            self._rebase = None
        dt = max(now - self.t, (stamp - s0) * 1e-9 if stamp and s0 else 0.0)
        d, allowed = self._excess(q, self.q, dt)
        over = np.flatnonzero(np.abs(d) > allowed)
        if over.size == 0:
            self._cand = []
            return self._accept(q, stamp, now)
        c = self._cand
        if c:
            dc, ac = self._excess(q, c[-1][0], now - c[-1][1])
            if np.any(np.abs(dc) > ac):
                c.clear()
        c.append((np.asarray(q, dtype=float), now))
        if len(c) >= self.confirm:
            self._cand = []
            return self._accept(q, stamp, now)
        j = over[np.argmax(np.abs(d[over]) - allowed[over])]
        raise InputError(f"joint state jump: '{self.names[j]}' moved {d[j]:+.3f} rad in "
                         f'{dt * 1e3:.0f} ms (allowed {allowed[j]:.3f} rad = max_jump + 3 x '
                         f'velocity limit x elapsed); taken as the new position after '
                         f'{self.confirm} consistent messages ({len(c)} so far)')

    def lag(self, stamp: int, clock_ns: int) -> float:
        """Delivery delay (s, ≥ 0) of the message just accepted with ``stamp``
        (ns), read at ``clock_ns`` on this node's clock: ``clock − stamp``
        (the node refused stamps too far from it), or with ``foreign_clock``
        that less the smallest delay seen on the stamps' time base. Not
        capped: on this clock a state delivered a second late is a second old.

        Args:
            stamp: the accepted message's header stamp [ns], 0 when unstamped.
            clock_ns: this node's clock when it arrived [ns].
        Returns:
            The delay [s]: 0 unstamped, and for a stamp ahead of this clock.
        """
        if not stamp:
            return 0.0
        raw = (clock_ns - stamp) * 1e-9
        if not self.foreign_clock:
            return max(raw, 0.0)
        if self._new_base or self.offset is None:
            self.offset, self._new_base = raw, False
        self.offset = min(self.offset, raw)
        return max(raw - self.offset, 0.0)

    def _accept(self, q, stamp: int, now: float) -> bool:
        self.q, self.t = np.asarray(q, dtype=float).copy(), now
        self.stamp = stamp or self.stamp
        return True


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
    """A ``MarkerArray``'s markers for :func:`cbf_filter.core.scene.updates.apply_updates`."""
    return [marker_update(m, frame) for m in markers]


def cdr_sequence_length(data: bytes) -> int | None:
    """The length of a serialized message's first field when that is a
    sequence (``MarkerArray.markers``), read from the CDR bytes without
    deserializing; None for an encoding other than plain CDR (XCDR1)."""
    if len(data) < 8 or data[0] != 0 or data[1] not in (0, 1):
        return None
    return int.from_bytes(data[4:8], 'little' if data[1] == 1 else 'big')


# -------------------------------------------------------------------- outputs
def float_array(values: Sequence[float], labels: Sequence[str] | None = None) -> Float64MultiArray:
    """A ``Float64MultiArray``; with ``labels``, one layout dim per field
    (``dim[i].label`` names ``data[i]``), so a generic tool can read it."""
    msg = Float64MultiArray()
    msg.data = [float(v) for v in values]
    if labels is not None:
        msg.layout.dim = [MultiArrayDimension(label=str(lab), size=1, stride=1)
                          for lab in labels]
    return msg


#: ``~/status`` fields, in order (the layout dims carry these labels).
STATUS_FIELDS: tuple[str, ...] = (
    'state',            # STATE_CODES
    'time',             # s since the node started
    'h',                # true clearance at the current q [m]
    'barrier_value',    # b(q) [m], nan when no barrier was built
    'min_sample_h',     # smallest sampled clearance [m]
    'samples',          # N
    'support',          # support constraints c*
    'risk_bound',       # a-posteriori violation-probability bound
    'tick_ms',          # total filter time this tick [ms]
    'sampling_ms',
    'construction_ms',
    'qp_ms',
    'fallbacks',        # running count
    'correction',       # |u - u_nom| [rad/s]
    'end_h',            # sampled_cbf: checked clearance at q + u*T, less moving-obstacle offsets [m]
    'q_age',            # s: age of the joint state the filter predicted over
    'horizon',          # s: how long this command may act (the filter's T)
    'deadlines',        # running count of ticks answered with the deadline command
)

from cbf_filter.core.states import HELD_STATES, STATE_CODES  # noqa: E402,F401 (re-exported)


def diagnostics(stamp, name: str, level: int, message: str, values: dict) -> DiagnosticArray:
    """One ``DiagnosticStatus`` in a ``DiagnosticArray``."""
    st = DiagnosticStatus(level=bytes([level]), name=name, message=message,
                          hardware_id='cbf_filter')
    st.values = [KeyValue(key=str(k), value=_fmt(v)) for k, v in values.items()]
    arr = DiagnosticArray()
    arr.header.stamp = stamp
    arr.status = [st]
    return arr


def _fmt(v) -> str:
    if isinstance(v, float):
        return 'nan' if math.isnan(v) else f'{v:.6g}'
    return str(v)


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
