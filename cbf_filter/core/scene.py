"""Obstacle scenes: YAML files and marker fields -> coal shapes and poses.

Pure Python (numpy, coal, pinocchio, pyyaml, trimesh); no ROS import. The ROS
node converts ``visualization_msgs/Marker`` messages with
:func:`obstacle_from_marker_fields` and applies them to a :class:`Scene` with
:meth:`Scene.add_or_replace`, :meth:`Scene.remove` and :meth:`Scene.clear`.

Conventions
-----------
* Poses are expressed in the scene frame (``Scene.frame``, default
  ``base_link``). Quaternions are ``(x, y, z, w)`` and are normalised on
  construction; ``rpy`` is the URDF convention ``R = Rz(yaw) Ry(pitch) Rx(roll)``.
* Sizes are full lengths: box ``size`` = edge lengths along local x, y, z;
  cylinder / capsule ``length`` = full length of the cylindrical part along
  local z (a capsule's total extent along z is ``length + 2 radius``). This is
  the convention of ``coal.Cylinder(radius, lz)`` / ``coal.Capsule(radius, lz)``
  (coal stores ``halfLength = lz / 2``); ellipsoid ``radii`` are semi-axes.
* Moving obstacles translate only (the orientation stays fixed); the motion
  offset is expressed in the scene frame and added to the nominal position.

Every error about a scene is a :class:`SceneError` (a ``ValueError``) with a
single line that names the file, the entry and the field.
"""

from __future__ import annotations

import math
import os
import warnings
from dataclasses import dataclass, field
from typing import Any, Iterable, Literal, Sequence

import coal
import numpy as np
import pinocchio as pin
import yaml

__all__ = [
    "SceneError",
    "Pose",
    "Motion",
    "Sinusoid",
    "LinearOscillation",
    "CircularMotion",
    "Obstacle",
    "Scene",
    "ShapeName",
    "SHAPES",
    "load_scene",
    "scene_from_dict",
    "obstacle_from_dict",
    "motion_from_dict",
    "obstacle_from_marker_fields",
]

ShapeName = Literal["box", "sphere", "cylinder", "capsule", "ellipsoid", "mesh"]
SHAPES: tuple[str, ...] = ("box", "sphere", "cylinder", "capsule", "ellipsoid", "mesh")

#: Size fields each shape requires (and the only size fields it accepts).
_SHAPE_FIELDS: dict[str, tuple[str, ...]] = {
    "box": ("size",),
    "sphere": ("radius",),
    "cylinder": ("radius", "length"),
    "capsule": ("radius", "length"),
    "ellipsoid": ("radii",),
    "mesh": ("path",),
}
_SIZE_FIELDS = ("size", "radius", "length", "radii", "path", "scale")

_SCENE_KEYS = {
    "name", "frame", "joints", "start", "waypoints", "goal_tolerance",
    "time_limit", "description", "obstacles", "robot", "srdf",
}
_OBSTACLE_KEYS = {
    "name", "shape", "type", "size", "radius", "length", "radii", "path", "mesh",
    "scale", "position", "rpy", "quaternion", "motion",
}
_MOTION_KEYS = {
    "sinusoid": {"type", "amplitude", "frequency", "phase"},
    "linear": {"type", "axis", "amplitude", "frequency", "phase"},
    "circular": {"type", "radius", "frequency", "phase", "normal", "center_offset"},
}

#: Marker type names accepted by :func:`obstacle_from_marker_fields`, with the
#: ``visualization_msgs/Marker`` integer constants.
MARKER_TYPES: dict[int, str] = {1: "CUBE", 2: "SPHERE", 3: "CYLINDER"}


class SceneError(ValueError):
    """A scene file, dictionary or marker is invalid. The message is one line."""


# --------------------------------------------------------------------------- #
# validation helpers
# --------------------------------------------------------------------------- #
class _Ctx:
    """Builds one-line error messages ``<source>: <entry>: field '<f>' ...``."""

    def __init__(self, source: str | None, entry: str | None = None) -> None:
        self.source = source
        self.entry = entry

    def sub(self, entry: str) -> "_Ctx":
        return _Ctx(self.source, entry)

    def prefix(self) -> str:
        parts = [p for p in (self.source, self.entry) if p]
        return ": ".join(parts) + ": " if parts else ""

    def error(self, msg: str) -> SceneError:
        return SceneError(self.prefix() + msg)

    def field_error(self, fld: str, msg: str, got: Any = None, show: bool = True) -> SceneError:
        text = f"field '{fld}' {msg}"
        if show:
            text += f", got {_short(got)}"
        return self.error(text)

    # -- scalar / vector checks ------------------------------------------- #
    def number(self, value: Any, fld: str, *, positive: bool = False,
               nonnegative: bool = False) -> float:
        if positive:
            want = "must be a positive finite number"
        elif nonnegative:
            want = "must be a non-negative finite number"
        else:
            want = "must be a finite number"
        if isinstance(value, (bool, np.bool_)) or not isinstance(
                value, (int, float, np.integer, np.floating)):
            raise self.field_error(fld, want, value)
        v = float(value)
        if not math.isfinite(v) or (positive and v <= 0.0) or (nonnegative and v < 0.0):
            raise self.field_error(fld, want, value)
        return v

    def vector(self, value: Any, fld: str, length: int | None = None, *,
               positive: bool = False) -> np.ndarray:
        what = "positive finite numbers" if positive else "finite numbers"
        if isinstance(value, np.ndarray):
            value = value.tolist()
        if not isinstance(value, (list, tuple)):
            n = f"{length} " if length is not None else ""
            raise self.field_error(fld, f"must be a list of {n}{what}", value)
        if length is not None and len(value) != length:
            raise self.field_error(
                fld, f"must be a list of {length} {what} (has {len(value)} entries)", value)
        out = np.empty(len(value))
        for i, v in enumerate(value):
            if isinstance(v, (bool, np.bool_)) or not isinstance(
                    v, (int, float, np.integer, np.floating)) or not math.isfinite(float(v)) \
                    or (positive and float(v) <= 0.0):
                raise self.field_error(f"{fld}[{i}]", f"must be a {what[:-1]}", v)
            out[i] = float(v)
        return out

    def string(self, value: Any, fld: str) -> str:
        if not isinstance(value, str) or not value.strip():
            raise self.field_error(fld, "must be a non-empty string", value)
        return value

    def mapping(self, value: Any, fld: str | None) -> dict:
        if not isinstance(value, dict):
            if fld is None:
                raise self.error(f"must be a mapping, got {_short(value)}")
            raise self.field_error(fld, "must be a mapping", value)
        return value

    def known_keys(self, d: dict, allowed: Iterable[str], where: str = "") -> None:
        allowed = set(allowed)
        for k in d:
            if k not in allowed:
                raise self.error(
                    f"unknown field '{where}{k}' (allowed: {', '.join(sorted(allowed))})")


def _short(value: Any) -> str:
    """repr() of a value, on one line and cut to a sane length."""
    text = repr(value).replace("\n", " ")
    return text if len(text) <= 80 else text[:77] + "..."


# --------------------------------------------------------------------------- #
# Pose
# --------------------------------------------------------------------------- #
@dataclass(eq=False)
class Pose:
    """A rigid pose: ``position`` (3,) and unit quaternion ``quaternion`` (x, y, z, w).

    The quaternion is normalised on construction; a zero or non-finite
    quaternion raises :class:`SceneError`.
    """

    position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    quaternion: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 0.0, 1.0]))

    def __post_init__(self) -> None:
        p = np.asarray(self.position, dtype=float).reshape(-1)
        q = np.asarray(self.quaternion, dtype=float).reshape(-1)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise SceneError(f"pose position must be 3 finite numbers, got {_short(p.tolist())}")
        if q.shape != (4,) or not np.all(np.isfinite(q)):
            raise SceneError(f"pose quaternion must be 4 finite numbers, got {_short(q.tolist())}")
        n = float(np.linalg.norm(q))
        if n < 1e-12:
            raise SceneError(f"pose quaternion has zero norm, got {_short(q.tolist())}")
        self.position = p
        self.quaternion = q / n

    # -- constructors ------------------------------------------------------ #
    @classmethod
    def identity(cls) -> "Pose":
        """The identity pose."""
        return cls()

    @classmethod
    def from_xyz_rpy(cls, xyz: Sequence[float] = (0.0, 0.0, 0.0),
                     rpy: Sequence[float] = (0.0, 0.0, 0.0)) -> "Pose":
        """Pose from a position and roll-pitch-yaw (URDF: ``Rz(y) Ry(p) Rx(r)``)."""
        r, p, y = (float(a) for a in rpy)
        cr, sr = math.cos(r / 2), math.sin(r / 2)
        cp, sp = math.cos(p / 2), math.sin(p / 2)
        cy, sy = math.cos(y / 2), math.sin(y / 2)
        quat = [
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy,
        ]
        return cls(np.asarray(xyz, dtype=float), np.asarray(quat))

    @classmethod
    def from_marker(cls, position: Sequence[float], quaternion: Sequence[float]) -> "Pose":
        """Like ``Pose(position, quaternion)`` but an all-zero quaternion means
        identity, as RViz treats the default-initialised ``Marker.pose``."""
        q = np.asarray(quaternion, dtype=float)
        if q.shape == (4,) and np.all(q == 0.0):
            q = np.array([0.0, 0.0, 0.0, 1.0])
        return cls(np.asarray(position, dtype=float), q)

    # -- conversions ------------------------------------------------------- #
    def rotation(self) -> np.ndarray:
        """The (3, 3) rotation matrix."""
        x, y, z, w = self.quaternion
        return np.array([
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ])

    def to_se3(self) -> pin.SE3:
        """As a ``pinocchio.SE3``."""
        return pin.SE3(self.rotation(), self.position.copy())

    def to_coal(self) -> coal.Transform3s:
        """As a ``coal.Transform3s``."""
        return coal.Transform3s(self.rotation(), self.position.copy())

    def translated(self, offset: np.ndarray) -> "Pose":
        """The same orientation, position shifted by ``offset`` (scene frame)."""
        return Pose(self.position + np.asarray(offset, dtype=float), self.quaternion.copy())

    def __repr__(self) -> str:
        p = ", ".join(f"{v:.4g}" for v in self.position)
        q = ", ".join(f"{v:.4g}" for v in self.quaternion)
        return f"Pose(position=[{p}], quaternion=[{q}])"


# --------------------------------------------------------------------------- #
# Motion
# --------------------------------------------------------------------------- #
class Motion:
    """A translation of an obstacle as a function of time (scene frame).

    Subclasses implement :meth:`offset`, :meth:`max_speed` and :meth:`to_dict`.
    """

    def offset(self, t: float) -> np.ndarray:
        """Displacement (3,) from the obstacle's nominal position at time ``t`` [s]."""
        raise NotImplementedError

    def velocity(self, t: float) -> np.ndarray:
        """Linear velocity (3,) at time ``t`` [m/s]."""
        raise NotImplementedError

    def max_speed(self) -> float:
        """An upper bound on ``‖velocity(t)‖`` over all t [m/s]."""
        raise NotImplementedError

    def max_displacement(self) -> float:
        """An upper bound on ``‖offset(t)‖`` over all t [m] (for swept bounds)."""
        raise NotImplementedError

    def to_dict(self) -> dict:
        """The YAML form."""
        raise NotImplementedError


@dataclass(eq=False)
class Sinusoid(Motion):
    """``offset(t) = amplitude * sin(2π f t + phase)`` per axis.

    ``phase`` is a scalar or one phase per axis, so ellipses and circles are
    sinusoids too (amplitude ``[r, r, 0]``, phase ``[π/2, 0, 0]``).
    """

    amplitude: np.ndarray
    frequency: float
    phase: float | np.ndarray = 0.0

    def __post_init__(self) -> None:
        self.amplitude = np.asarray(self.amplitude, dtype=float).reshape(3)
        self.frequency = float(self.frequency)
        ph = np.asarray(self.phase, dtype=float)
        self.phase = float(ph) if ph.ndim == 0 else ph.reshape(3)

    def offset(self, t: float) -> np.ndarray:
        return self.amplitude * np.sin(2 * math.pi * self.frequency * t + np.asarray(self.phase))

    def velocity(self, t: float) -> np.ndarray:
        w = 2 * math.pi * self.frequency
        return self.amplitude * w * np.cos(w * t + np.asarray(self.phase))

    def max_speed(self) -> float:
        # exact for a common phase; a bound (≤ √3 too large) for per-axis phases
        return 2 * math.pi * abs(self.frequency) * float(np.linalg.norm(self.amplitude))

    def max_displacement(self) -> float:
        return float(np.linalg.norm(self.amplitude))

    def to_dict(self) -> dict:
        ph = self.phase if isinstance(self.phase, float) else self.phase.tolist()
        return {"type": "sinusoid", "amplitude": self.amplitude.tolist(),
                "frequency": self.frequency, "phase": ph}


@dataclass(eq=False)
class LinearOscillation(Motion):
    """``offset(t) = axis_unit * amplitude * sin(2π f t + phase)``."""

    axis: np.ndarray
    amplitude: float
    frequency: float
    phase: float = 0.0

    def __post_init__(self) -> None:
        a = np.asarray(self.axis, dtype=float).reshape(3)
        n = float(np.linalg.norm(a))
        if not math.isfinite(n) or n < 1e-12:
            raise SceneError(f"linear motion axis must be a non-zero vector, got {a.tolist()}")
        self.axis = a / n
        self.amplitude = float(self.amplitude)
        self.frequency = float(self.frequency)
        self.phase = float(self.phase)

    def offset(self, t: float) -> np.ndarray:
        return self.axis * self.amplitude * math.sin(
            2 * math.pi * self.frequency * t + self.phase)

    def velocity(self, t: float) -> np.ndarray:
        w = 2 * math.pi * self.frequency
        return self.axis * self.amplitude * w * math.cos(w * t + self.phase)

    def max_speed(self) -> float:
        return 2 * math.pi * abs(self.frequency) * abs(self.amplitude)

    def max_displacement(self) -> float:
        return abs(self.amplitude)

    def to_dict(self) -> dict:
        return {"type": "linear", "axis": self.axis.tolist(), "amplitude": self.amplitude,
                "frequency": self.frequency, "phase": self.phase}


@dataclass(eq=False)
class CircularMotion(Motion):
    """Uniform motion on a circle of ``radius`` in the plane normal to ``normal``.

    ``offset(t) = center_offset + radius (cos θ e1 + sin θ e2)``,
    ``θ = 2π f t + phase``, with ``(e1, e2, normal)`` right-handed; ``e1`` is the
    scene x axis projected onto the plane (the y axis if ``normal`` ∥ x).
    """

    radius: float
    frequency: float
    normal: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    phase: float = 0.0
    center_offset: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        nrm = np.asarray(self.normal, dtype=float).reshape(3)
        n = float(np.linalg.norm(nrm))
        if not math.isfinite(n) or n < 1e-12:
            raise SceneError(f"circular motion normal must be a non-zero vector, got {nrm.tolist()}")
        self.normal = nrm / n
        self.radius = float(self.radius)
        self.frequency = float(self.frequency)
        self.phase = float(self.phase)
        self.center_offset = np.asarray(self.center_offset, dtype=float).reshape(3)
        ref = np.array([1.0, 0.0, 0.0])
        if abs(float(ref @ self.normal)) > 0.9:
            ref = np.array([0.0, 1.0, 0.0])
        e1 = ref - (ref @ self.normal) * self.normal
        self._e1 = e1 / np.linalg.norm(e1)
        self._e2 = np.cross(self.normal, self._e1)

    def offset(self, t: float) -> np.ndarray:
        th = 2 * math.pi * self.frequency * t + self.phase
        return self.center_offset + self.radius * (math.cos(th) * self._e1 + math.sin(th) * self._e2)

    def velocity(self, t: float) -> np.ndarray:
        w = 2 * math.pi * self.frequency
        th = w * t + self.phase
        return self.radius * w * (-math.sin(th) * self._e1 + math.cos(th) * self._e2)

    def max_speed(self) -> float:
        return 2 * math.pi * abs(self.frequency) * abs(self.radius)

    def max_displacement(self) -> float:
        return float(np.linalg.norm(self.center_offset)) + abs(self.radius)

    def to_dict(self) -> dict:
        return {"type": "circular", "radius": self.radius, "frequency": self.frequency,
                "normal": self.normal.tolist(), "phase": self.phase,
                "center_offset": self.center_offset.tolist()}


# --------------------------------------------------------------------------- #
# Obstacle
# --------------------------------------------------------------------------- #
@dataclass(eq=False)
class Obstacle:
    """One obstacle: a shape in its local frame, placed at ``pose``.

    Size fields per shape (full lengths unless noted):

    * ``box``: ``size`` (3,) edge lengths along local x, y, z;
    * ``sphere``: ``radius``;
    * ``cylinder`` / ``capsule``: ``radius`` and ``length`` (the cylindrical
      part, along local z; coal's ``lz``);
    * ``ellipsoid``: ``radii`` (3,) semi-axes (from non-uniform SPHERE markers);
    * ``mesh``: ``path`` to a file trimesh can read, scaled by ``scale`` (3,)
      in the local frame and replaced by its convex hull (``coal.Convex``).

    Construction validates the fields (raises :class:`SceneError`).
    """

    name: str
    shape: ShapeName
    pose: Pose = field(default_factory=Pose)
    size: np.ndarray | None = None
    radius: float | None = None
    length: float | None = None
    radii: np.ndarray | None = None
    path: str | None = None
    scale: np.ndarray = field(default_factory=lambda: np.ones(3))
    motion: Motion | None = None
    _geometry: coal.CollisionGeometry | None = field(default=None, init=False, repr=False)
    _hull_vertices: np.ndarray | None = field(default=None, init=False, repr=False)
    _hull_faces: np.ndarray | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        ctx = _Ctx(None, f"obstacle '{self.name}'")
        ctx.string(self.name, "name")
        if self.shape not in SHAPES:
            raise ctx.field_error("shape", f"must be one of {', '.join(SHAPES)}", self.shape)
        if not isinstance(self.pose, Pose):
            raise ctx.field_error("pose", "must be a Pose", self.pose)
        if self.motion is not None and not isinstance(self.motion, Motion):
            raise ctx.field_error("motion", "must be a Motion or None", self.motion)
        need = _SHAPE_FIELDS[self.shape]
        for fld in ("size", "radius", "length", "radii", "path"):
            if fld not in need and getattr(self, fld) is not None:
                raise ctx.error(f"field '{fld}' does not apply to shape '{self.shape}'")
            if fld in need and getattr(self, fld) is None:
                raise ctx.error(f"missing field '{fld}' (required for shape '{self.shape}')")
        if self.size is not None:
            self.size = ctx.vector(self.size, "size", 3, positive=True)
        if self.radii is not None:
            self.radii = ctx.vector(self.radii, "radii", 3, positive=True)
        if self.radius is not None:
            self.radius = ctx.number(self.radius, "radius", positive=True)
        if self.length is not None:
            self.length = ctx.number(self.length, "length", positive=True)
        self.scale = ctx.vector(self.scale, "scale", 3, positive=True)
        if self.shape != "mesh" and not np.all(self.scale == 1.0):
            raise ctx.error(f"field 'scale' does not apply to shape '{self.shape}'")
        if self.path is not None:
            self.path = ctx.string(self.path, "path")

    # -- geometry ---------------------------------------------------------- #
    def geometry(self) -> coal.CollisionGeometry:
        """The coal shape in the obstacle's local frame (created once, cached)."""
        if self._geometry is None:
            s = self.shape
            if s == "box":
                g = coal.Box(*(float(v) for v in self.size))
            elif s == "sphere":
                g = coal.Sphere(self.radius)
            elif s == "cylinder":
                g = coal.Cylinder(self.radius, self.length)
            elif s == "capsule":
                g = coal.Capsule(self.radius, self.length)
            elif s == "ellipsoid":
                g = coal.Ellipsoid(*(float(v) for v in self.radii))
            else:
                verts, faces = self.hull()
                pts = coal.StdVec_Vec3s()
                for p in verts:
                    pts.append(np.array(p, dtype=float))
                tris = coal.StdVec_Triangle()
                for a, b, c in faces:
                    tris.append(coal.Triangle(int(a), int(b), int(c)))
                g = coal.Convex(pts, tris)
            self._geometry = g
        return self._geometry

    def hull(self) -> tuple[np.ndarray, np.ndarray]:
        """Mesh only: the scaled convex hull ``(vertices (V,3), faces (F,3))``.

        Raises :class:`SceneError` if the file cannot be read or the hull is
        degenerate (e.g. a flat mesh).
        """
        if self.shape != "mesh":
            raise SceneError(f"obstacle '{self.name}': hull() is only defined for meshes")
        if self._hull_vertices is None:
            ctx = _Ctx(None, f"obstacle '{self.name}'")
            self._hull_vertices, self._hull_faces = _load_hull(self.path, self.scale, ctx)
        return self._hull_vertices, self._hull_faces

    def bounding_radius(self) -> float:
        """Radius of a sphere about the pose origin that encloses the shape."""
        s = self.shape
        if s == "box":
            return 0.5 * float(np.linalg.norm(self.size))
        if s == "sphere":
            return float(self.radius)
        if s == "cylinder":
            return math.hypot(self.radius, 0.5 * self.length)
        if s == "capsule":
            return 0.5 * self.length + self.radius
        if s == "ellipsoid":
            return float(np.max(self.radii))
        verts, _ = self.hull()
        return float(np.max(np.linalg.norm(verts, axis=1)))

    # -- time -------------------------------------------------------------- #
    def pose_at(self, t: float) -> Pose:
        """The pose at time ``t`` [s] (``pose`` itself if the obstacle is static)."""
        if self.motion is None:
            return self.pose
        return self.pose.translated(self.motion.offset(t))

    def max_speed(self) -> float:
        """Upper bound on the obstacle's speed [m/s]; 0 for a static one."""
        return 0.0 if self.motion is None else float(self.motion.max_speed())

    @property
    def is_moving(self) -> bool:
        """True if the obstacle has a motion with non-zero speed."""
        return self.motion is not None and self.motion.max_speed() > 0.0

    def to_dict(self) -> dict:
        """The YAML form (mesh paths as stored, i.e. absolute after loading)."""
        d: dict[str, Any] = {"name": self.name, "shape": self.shape}
        if self.size is not None:
            d["size"] = self.size.tolist()
        if self.radius is not None:
            d["radius"] = self.radius
        if self.length is not None:
            d["length"] = self.length
        if self.radii is not None:
            d["radii"] = self.radii.tolist()
        if self.path is not None:
            d["path"] = self.path
            if not np.all(self.scale == 1.0):
                d["scale"] = self.scale.tolist()
        d["position"] = self.pose.position.tolist()
        d["quaternion"] = self.pose.quaternion.tolist()
        if self.motion is not None:
            d["motion"] = self.motion.to_dict()
        return d


def _load_hull(path: str, scale: np.ndarray, ctx: _Ctx,
               fld: str = "path") -> tuple[np.ndarray, np.ndarray]:
    """Read a mesh file with trimesh, scale it and return its convex hull."""
    import trimesh  # imported lazily: only mesh obstacles need it

    if not os.path.isfile(path):
        raise ctx.field_error(fld, "names a mesh file that was not found", path)
    try:
        mesh = trimesh.load(path, force="mesh")
    except Exception as exc:  # trimesh raises many exception types
        raise ctx.field_error(fld, f"names a file that cannot be read as a mesh ({type(exc).__name__}: "
                              f"{str(exc).splitlines()[0] if str(exc) else ''})", path)
    verts = np.asarray(getattr(mesh, "vertices", np.zeros((0, 3))), dtype=float)
    if verts.ndim != 2 or verts.shape[0] < 4 or not np.all(np.isfinite(verts)):
        raise ctx.field_error(fld, "names a mesh with fewer than 4 finite vertices", path)
    verts = verts * np.asarray(scale, dtype=float)
    try:
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore")
            hull = trimesh.Trimesh(vertices=verts, process=False).convex_hull
            volume = float(abs(hull.volume))
    except Exception as exc:
        raise ctx.field_error(fld, f"names a mesh whose convex hull failed ({type(exc).__name__}); "
                              "is it flat?", path)
    hv = np.asarray(hull.vertices, dtype=float)
    hf = np.asarray(hull.faces, dtype=np.int64)
    if hv.shape[0] < 4 or hf.shape[0] < 4 or not volume > 1e-15:
        raise ctx.field_error(fld, "names a mesh whose convex hull is degenerate (flat?)", path)
    return hv, hf


# --------------------------------------------------------------------------- #
# Scene
# --------------------------------------------------------------------------- #
@dataclass(eq=False)
class Scene:
    """A set of obstacles plus the task (start, waypoints) of a benchmark scene.

    Change obstacles only through :meth:`add_or_replace`, :meth:`remove` and
    :meth:`clear`: they bump :attr:`version`, which the distance code watches
    to rebuild its structures. Editing ``obstacles`` directly does not.
    """

    obstacles: list[Obstacle] = field(default_factory=list)
    frame: str = "base_link"
    joints: list[str] | None = None
    start: np.ndarray | None = None
    waypoints: list[np.ndarray] = field(default_factory=list)
    goal_tolerance: float = 0.02
    time_limit: float = 30.0
    name: str = ""
    source: str = ""
    description: str = ""
    version: int = 0
    #: The robot the task is written for: a URDF file or ``package://`` URI
    #: (None: the package's Gen3), and its SRDF (None: found beside it).
    robot: str | None = None
    srdf: str | None = None

    def __post_init__(self) -> None:
        seen: dict[str, int] = {}
        for i, ob in enumerate(self.obstacles):
            if ob.name in seen:
                raise SceneError(
                    f"{self.source or '<scene>'}: obstacles[{i}] (name '{ob.name}'): field 'name' "
                    f"duplicates obstacles[{seen[ob.name]}]")
            seen[ob.name] = i

    # -- queries ----------------------------------------------------------- #
    def names(self) -> list[str]:
        """Obstacle names, in order."""
        return [o.name for o in self.obstacles]

    def get(self, name: str) -> Obstacle | None:
        """The obstacle called ``name``, or None."""
        for o in self.obstacles:
            if o.name == name:
                return o
        return None

    def __len__(self) -> int:
        return len(self.obstacles)

    def has_moving(self) -> bool:
        """True if any obstacle moves."""
        return any(o.is_moving for o in self.obstacles)

    def max_obstacle_speed(self) -> float:
        """The largest obstacle speed bound [m/s] (0 for a static scene)."""
        return max((o.max_speed() for o in self.obstacles), default=0.0)

    def poses_at(self, t: float) -> list[Pose]:
        """Poses of all obstacles at time ``t``, in the order of ``obstacles``."""
        return [o.pose_at(t) for o in self.obstacles]

    # -- updates ----------------------------------------------------------- #
    def add_or_replace(self, obstacle: Obstacle) -> None:
        """Add ``obstacle``, or replace the one with the same name (keeps its slot)."""
        if not isinstance(obstacle, Obstacle):
            raise TypeError(f"expected an Obstacle, got {type(obstacle).__name__}")
        for i, o in enumerate(self.obstacles):
            if o.name == obstacle.name:
                self.obstacles[i] = obstacle
                break
        else:
            self.obstacles.append(obstacle)
        self.version += 1

    def remove(self, name: str) -> bool:
        """Remove the obstacle called ``name``; False (and no version bump) if absent."""
        for i, o in enumerate(self.obstacles):
            if o.name == name:
                del self.obstacles[i]
                self.version += 1
                return True
        return False

    def clear(self) -> None:
        """Remove every obstacle (bumps the version even if already empty)."""
        self.obstacles.clear()
        self.version += 1

    def to_dict(self) -> dict:
        """The YAML form (round-trips through :func:`scene_from_dict`)."""
        d: dict[str, Any] = {"name": self.name, "frame": self.frame}
        if self.description:
            d["description"] = self.description
        if self.robot is not None:
            d["robot"] = self.robot
        if self.srdf is not None:
            d["srdf"] = self.srdf
        if self.joints is not None:
            d["joints"] = list(self.joints)
        if self.start is not None:
            d["start"] = np.asarray(self.start).tolist()
        if self.waypoints:
            d["waypoints"] = [np.asarray(w).tolist() for w in self.waypoints]
        d["goal_tolerance"] = self.goal_tolerance
        d["time_limit"] = self.time_limit
        d["obstacles"] = [o.to_dict() for o in self.obstacles]
        return d


# --------------------------------------------------------------------------- #
# loading
# --------------------------------------------------------------------------- #
def load_scene(path: str | os.PathLike) -> Scene:
    """Load a scene YAML file. Raises :class:`SceneError` with a one-line message."""
    src = os.fspath(path)
    ctx = _Ctx(src)
    if not os.path.isfile(src):
        raise ctx.error("scene file not found")
    try:
        with open(src, "r", encoding="utf-8") as fh:
            text = fh.read()
    except (OSError, UnicodeDecodeError) as exc:
        raise ctx.error(f"cannot read scene file ({type(exc).__name__}: {exc})")
    try:
        data = yaml.safe_load(text)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = exc.problem or exc.context or "invalid YAML"
        raise ctx.error(f"YAML syntax error{where}: {problem}")
    except yaml.YAMLError as exc:
        raise ctx.error(f"YAML error: {str(exc).splitlines()[0] if str(exc) else exc!r}")
    if data is None:
        raise ctx.error("scene file is empty")
    return scene_from_dict(data, source=src, base_dir=os.path.dirname(os.path.abspath(src)))


def scene_from_dict(d: Any, source: str = "<dict>", base_dir: str | None = None) -> Scene:
    """Build a :class:`Scene` from its dictionary (YAML) form.

    Relative mesh paths are resolved against ``base_dir`` (the YAML file's
    folder for :func:`load_scene`; the current directory if None).
    """
    ctx = _Ctx(source)
    ctx.mapping(d, None)
    ctx.known_keys(d, _SCENE_KEYS)

    name = ctx.string(d["name"], "name") if "name" in d else (
        os.path.splitext(os.path.basename(source))[0] if source != "<dict>" else "")
    frame = ctx.string(d.get("frame", "base_link"), "frame")
    description = d.get("description", "")
    if description is None:
        description = ""
    if not isinstance(description, str):
        raise ctx.field_error("description", "must be a string", description)

    robot = ctx.string(d["robot"], "robot") if d.get("robot") is not None else None
    srdf = ctx.string(d["srdf"], "srdf") if d.get("srdf") is not None else None

    joints: list[str] | None = None
    if d.get("joints") is not None:
        js = d["joints"]
        if not isinstance(js, list) or not js:
            raise ctx.field_error("joints", "must be a non-empty list of joint names", js)
        joints = [ctx.string(j, f"joints[{i}]") for i, j in enumerate(js)]
        dup = {j for j in joints if joints.count(j) > 1}
        if dup:
            raise ctx.field_error("joints", "has duplicate names", sorted(dup))

    n = len(joints) if joints is not None else None
    start = None
    if d.get("start") is not None:
        start = ctx.vector(d["start"], "start", n)
        if start.size == 0:
            raise ctx.field_error("start", "must not be empty", d["start"])
        n = start.size
    waypoints: list[np.ndarray] = []
    if d.get("waypoints") is not None:
        wps = d["waypoints"]
        if not isinstance(wps, list):
            raise ctx.field_error("waypoints", "must be a list of joint vectors", wps)
        for i, w in enumerate(wps):
            v = ctx.vector(w, f"waypoints[{i}]", n)
            if v.size == 0:
                raise ctx.field_error(f"waypoints[{i}]", "must not be empty", w)
            n = v.size
            waypoints.append(v)

    goal_tolerance = ctx.number(d.get("goal_tolerance", 0.02), "goal_tolerance", positive=True)
    time_limit = ctx.number(d.get("time_limit", 30.0), "time_limit", positive=True)

    obs_data = d.get("obstacles")
    if obs_data is None:
        obs_data = []
    if not isinstance(obs_data, list):
        raise ctx.field_error("obstacles", "must be a list", obs_data)
    obstacles: list[Obstacle] = []
    seen: dict[str, int] = {}
    for i, od in enumerate(obs_data):
        ob = obstacle_from_dict(od, index=i, source=source, base_dir=base_dir)
        if ob.name in seen:
            raise _Ctx(source, f"obstacles[{i}] (name '{ob.name}')").error(
                f"field 'name' duplicates obstacles[{seen[ob.name]}]")
        seen[ob.name] = i
        obstacles.append(ob)

    return Scene(obstacles=obstacles, frame=frame, joints=joints, start=start,
                 waypoints=waypoints, goal_tolerance=goal_tolerance, time_limit=time_limit,
                 name=name, source=source, description=description, robot=robot, srdf=srdf)


def obstacle_from_dict(d: Any, index: int = 0, source: str = "<dict>",
                       base_dir: str | None = None) -> Obstacle:
    """Build one :class:`Obstacle` from its dictionary form (an ``obstacles`` entry)."""
    label = f"obstacles[{index}]"
    ctx = _Ctx(source, label)
    ctx.mapping(d, None)
    if "name" in d:
        ctx.string(d["name"], "name")
        ctx = _Ctx(source, f"{label} (name '{d['name']}')")
    ctx.known_keys(d, _OBSTACLE_KEYS)

    if "shape" in d and "type" in d:
        raise ctx.error("give either field 'shape' or field 'type', not both")
    if "shape" not in d and "type" not in d:
        raise ctx.error("missing field 'shape'")
    key = "shape" if "shape" in d else "type"
    shape = d[key]
    if not isinstance(shape, str) or shape not in SHAPES:
        raise ctx.field_error(key, f"must be one of {', '.join(SHAPES)}", shape)
    name = d["name"] if "name" in d else f"{shape}_{index}"
    if "name" not in d:
        ctx = _Ctx(source, f"{label} (name '{name}')")

    if "path" in d and "mesh" in d:
        raise ctx.error("give either field 'path' or field 'mesh', not both")
    fields = dict(d)
    if "mesh" in fields:
        fields["path"] = fields.pop("mesh")
    need = _SHAPE_FIELDS[shape]
    for fld in _SIZE_FIELDS:
        if fld == "scale":
            continue
        shown = "mesh" if fld == "path" and "mesh" in d else fld
        if fld in need and fld not in fields:
            raise ctx.error(f"missing field '{shown}' (required for shape '{shape}')")
        if fld not in need and fld in fields:
            raise ctx.error(f"field '{shown}' does not apply to shape '{shape}'")
    if "scale" in fields and shape != "mesh":
        raise ctx.error(f"field 'scale' does not apply to shape '{shape}'")

    kw: dict[str, Any] = {}
    if "size" in need:
        kw["size"] = ctx.vector(fields["size"], "size", 3, positive=True)
    if "radius" in need:
        kw["radius"] = ctx.number(fields["radius"], "radius", positive=True)
    if "length" in need:
        kw["length"] = ctx.number(fields["length"], "length", positive=True)
    if "radii" in need:
        kw["radii"] = ctx.vector(fields["radii"], "radii", 3, positive=True)
    if shape == "mesh":
        pfield = "mesh" if "mesh" in d else "path"
        p = ctx.string(fields["path"], pfield)
        p = os.path.expanduser(p)
        if not os.path.isabs(p):
            p = os.path.join(base_dir or os.getcwd(), p)
        p = os.path.normpath(p)
        if not os.path.isfile(p):
            raise ctx.field_error(pfield, f"names a mesh file that was not found ({p})",
                                  fields["path"])
        kw["path"] = p
        if "scale" in fields:
            sc = fields["scale"]
            if isinstance(sc, (int, float)) and not isinstance(sc, bool):
                kw["scale"] = np.full(3, ctx.number(sc, "scale", positive=True))
            else:
                kw["scale"] = ctx.vector(sc, "scale", 3, positive=True)

    position = ctx.vector(d.get("position", [0.0, 0.0, 0.0]), "position", 3)
    if "rpy" in d and "quaternion" in d:
        raise ctx.error("give either field 'rpy' or field 'quaternion', not both")
    if "quaternion" in d:
        q = ctx.vector(d["quaternion"], "quaternion", 4)
        if np.linalg.norm(q) < 1e-12:
            raise ctx.field_error("quaternion", "must have non-zero norm", d["quaternion"])
        pose = Pose(position, q)
    else:
        rpy = ctx.vector(d.get("rpy", [0.0, 0.0, 0.0]), "rpy", 3)
        pose = Pose.from_xyz_rpy(position, rpy)

    motion = None
    if d.get("motion") is not None:
        motion = motion_from_dict(d["motion"], ctx)

    try:
        ob = Obstacle(name=name, shape=shape, pose=pose, motion=motion, **kw)
        if shape == "mesh":
            # load the mesh now so a bad file is reported against this entry
            ob._hull_vertices, ob._hull_faces = _load_hull(ob.path, ob.scale, ctx, pfield)
            ob.geometry()
    except SceneError as exc:
        msg = str(exc)
        if msg.startswith(ctx.prefix()):
            raise
        raise ctx.error(msg.split(": ", 1)[-1]) from None
    return ob


def motion_from_dict(d: Any, ctx: _Ctx | None = None) -> Motion:
    """Build a :class:`Motion` from its YAML form (``motion:`` of an obstacle).

    * ``{type: sinusoid, amplitude: [ax, ay, az], frequency: f, phase: p}``
      (``phase`` scalar or 3 values, default 0);
    * ``{type: linear, axis: [x, y, z], amplitude: a, frequency: f, phase: p}``;
    * ``{type: circular, radius: r, frequency: f, normal: [0, 0, 1], phase: p,
      center_offset: [0, 0, 0]}``.
    """
    ctx = ctx or _Ctx("<dict>")
    if not isinstance(d, dict):
        raise ctx.field_error("motion", "must be a mapping", d)
    kind = d.get("type", "sinusoid")
    if kind not in _MOTION_KEYS:
        raise ctx.field_error("motion.type", f"must be one of {', '.join(_MOTION_KEYS)}", kind)
    ctx.known_keys(d, _MOTION_KEYS[kind], where="motion.")

    def need(key: str) -> Any:
        if key not in d:
            raise ctx.error(f"missing field 'motion.{key}' (required for motion type '{kind}')")
        return d[key]

    freq = ctx.number(need("frequency"), "motion.frequency", nonnegative=True)
    if kind == "sinusoid":
        amp = ctx.vector(need("amplitude"), "motion.amplitude", 3)
        ph = d.get("phase", 0.0)
        phase: float | np.ndarray = (ctx.vector(ph, "motion.phase", 3)
                                     if isinstance(ph, (list, tuple))
                                     else ctx.number(ph, "motion.phase"))
        return Sinusoid(amp, freq, phase)
    if kind == "linear":
        axis = ctx.vector(need("axis"), "motion.axis", 3)
        if np.linalg.norm(axis) < 1e-12:
            raise ctx.field_error("motion.axis", "must be a non-zero vector", d["axis"])
        amp_s = ctx.number(need("amplitude"), "motion.amplitude", nonnegative=True)
        return LinearOscillation(axis, amp_s, freq, ctx.number(d.get("phase", 0.0), "motion.phase"))
    radius = ctx.number(need("radius"), "motion.radius", nonnegative=True)
    normal = ctx.vector(d.get("normal", [0.0, 0.0, 1.0]), "motion.normal", 3)
    if np.linalg.norm(normal) < 1e-12:
        raise ctx.field_error("motion.normal", "must be a non-zero vector", d.get("normal"))
    center = ctx.vector(d.get("center_offset", [0.0, 0.0, 0.0]), "motion.center_offset", 3)
    return CircularMotion(radius, freq, normal, ctx.number(d.get("phase", 0.0), "motion.phase"),
                          center)


# --------------------------------------------------------------------------- #
# markers
# --------------------------------------------------------------------------- #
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
    ctx = _Ctx(None, f"obstacles marker '{name}'")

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
        raise bad(f"type must be CUBE, SPHERE or CYLINDER, got {_short(marker_type)}")

    try:
        sc = [float(v) for v in scale]
    except (TypeError, ValueError):
        raise bad(f"scale must be 3 numbers, got {_short(scale)}") from None
    if len(sc) != 3:
        raise bad(f"scale must be 3 numbers, got {_short(sc)}")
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
