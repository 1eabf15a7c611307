"""The scene model: :class:`Pose`, :class:`Obstacle` (a coal shape at a pose,
optionally moving) and :class:`Scene` (the obstacles plus a benchmark task)."""

from __future__ import annotations

import math
import os
import warnings
from dataclasses import dataclass, field
from typing import Any, Literal, Sequence, TypeVar

import coal
import numpy as np
import pinocchio as pin

from ..vectors import finite_vector
from .errors import SceneError, ErrorContext, short_repr
from .motion import Motion

ShapeName = Literal["box", "sphere", "cylinder", "capsule", "ellipsoid", "mesh"]
SHAPES: tuple[str, ...] = ("box", "sphere", "cylinder", "capsule", "ellipsoid", "mesh")

#: Size fields each shape requires (and the only size fields it accepts).
SHAPE_FIELDS: dict[str, tuple[str, ...]] = {
    "box": ("size",),
    "sphere": ("radius",),
    "cylinder": ("radius", "length"),
    "capsule": ("radius", "length"),
    "ellipsoid": ("radii",),
    "mesh": ("path",),
}

_T = TypeVar("_T")


def given_value(value: _T | None) -> _T:
    """A size field the obstacle's shape requires (``Obstacle.__post_init__``
    has checked that it is set)."""
    assert value is not None
    return value

# --------------------------------------------------------------------------- #
# Pose
# --------------------------------------------------------------------------- #
def _position(position) -> np.ndarray:
    """``position`` as a (3,) float array; raises :class:`SceneError` unless 3 finite numbers."""
    p, ok = finite_vector(position)
    if not ok:
        raise SceneError(f"pose position must be 3 finite numbers, got {short_repr(p.tolist())}")
    return p


@dataclass(eq=False)
class Pose:
    """A rigid pose: ``position`` (3,) and unit quaternion ``quaternion`` (x, y, z, w).

    The quaternion is normalised on construction; a zero or non-finite
    quaternion raises :class:`SceneError`.
    """

    position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    quaternion: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 0.0, 1.0]))

    def __post_init__(self) -> None:
        p = _position(self.position)
        q = np.asarray(self.quaternion, dtype=float).reshape(-1)
        if q.shape != (4,) or not np.all(np.isfinite(q)):
            raise SceneError(f"pose quaternion must be 4 finite numbers, got {short_repr(q.tolist())}")
        n = float(np.linalg.norm(q))
        if n < 1e-12:
            raise SceneError(f"pose quaternion has zero norm, got {short_repr(q.tolist())}")
        self.position = p
        self.quaternion = q / n

    # -- constructors ------------------------------------------------------ #
    @classmethod
    def identity(cls) -> "Pose":
        """The identity pose."""
        return cls()

    @classmethod
    def from_xyz_rpy(cls, xyz: Sequence[float] | np.ndarray = (0.0, 0.0, 0.0),
                     rpy: Sequence[float] | np.ndarray = (0.0, 0.0, 0.0)) -> "Pose":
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
    # (quaternion bytes, static, rotation): se3_at's rotation for the current pose
    _rotation: tuple[bytes, bool, np.ndarray] | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        ctx = ErrorContext(None, f"obstacle '{self.name}'")
        ctx.string(self.name, "name")
        if self.shape not in SHAPES:
            raise ctx.field_error("shape", f"must be one of {', '.join(SHAPES)}", self.shape)
        if not isinstance(self.pose, Pose):
            raise ctx.field_error("pose", "must be a Pose", self.pose)
        if self.motion is not None and not isinstance(self.motion, Motion):
            raise ctx.field_error("motion", "must be a Motion or None", self.motion)
        need = SHAPE_FIELDS[self.shape]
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
                g = coal.Box(*(float(v) for v in given_value(self.size)))
            elif s == "sphere":
                g = coal.Sphere(self.radius)
            elif s == "cylinder":
                g = coal.Cylinder(self.radius, self.length)
            elif s == "capsule":
                g = coal.Capsule(self.radius, self.length)
            elif s == "ellipsoid":
                g = coal.Ellipsoid(*(float(v) for v in given_value(self.radii)))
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

    def hull(self, ctx: ErrorContext | None = None,
             fld: str = "path") -> tuple[np.ndarray, np.ndarray]:
        """Mesh only: the scaled convex hull, read on the first call.

        Args:
            ctx: where an error is reported (the scene file's entry when the
                parser loads it; default: the obstacle's name).
            fld: the field named in an error (``path``, or the field that gave it).

        Returns:
            ``(vertices (V, 3), faces (F, 3))``.

        Raises:
            SceneError: the file cannot be read or the hull is degenerate (e.g. a flat mesh).
        """
        if self.shape != "mesh":
            raise SceneError(f"obstacle '{self.name}': hull() is only defined for meshes")
        if self._hull_vertices is None:
            ctx = ctx or ErrorContext(None, f"obstacle '{self.name}'")
            self._hull_vertices, self._hull_faces = load_hull(given_value(self.path), self.scale,
                                                              ctx, fld)
        return self._hull_vertices, given_value(self._hull_faces)

    def bounding_radius(self) -> float:
        """Radius of a sphere about the pose origin that encloses the shape."""
        s = self.shape
        if s == "box":
            return 0.5 * float(np.linalg.norm(given_value(self.size)))
        if s == "sphere":
            return float(given_value(self.radius))
        if s == "cylinder":
            return math.hypot(given_value(self.radius), 0.5 * given_value(self.length))
        if s == "capsule":
            return 0.5 * given_value(self.length) + given_value(self.radius)
        if s == "ellipsoid":
            return float(np.max(given_value(self.radii)))
        verts, _ = self.hull()
        return float(np.max(np.linalg.norm(verts, axis=1)))

    # -- time -------------------------------------------------------------- #
    def pose_at(self, t: float) -> Pose:
        """The pose at time ``t`` [s] (``pose`` itself if the obstacle is static)."""
        if self.motion is None:
            return self.pose
        return self.pose.translated(self.motion.offset(t))

    def se3_at(self, t: float) -> pin.SE3:
        """``pose_at(t).to_se3()``, bit for bit, without building a :class:`Pose`
        and its rotation every call (a motion only translates: the rotation is
        that of the pose's quaternion, normalised again as ``pose_at`` does;
        16 obstacles, twice a tick: ~270 -> ~105 us)."""
        motion = self.motion
        key = self.pose.quaternion.tobytes()
        if self._rotation is None or self._rotation[:2] != (key, motion is None):
            R = (self.pose if motion is None else
                 Pose(np.zeros(3), self.pose.quaternion.copy())).rotation()
            self._rotation = (key, motion is None, R)
        if motion is None:
            return pin.SE3(self._rotation[2], self.pose.position.copy())
        return pin.SE3(self._rotation[2],
                       _position(self.pose.position + np.asarray(motion.offset(t), dtype=float)))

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


def load_hull(path: str, scale: np.ndarray, ctx: ErrorContext,
               fld: str = "path") -> tuple[np.ndarray, np.ndarray]:
    """Read a mesh file with trimesh, scale it and return its convex hull."""
    import trimesh  # imported lazily: only mesh obstacles need it

    if not os.path.isfile(path):
        raise ctx.field_error(fld, "names a mesh file that was not found", path)
    try:
        mesh = trimesh.load(path, force="mesh")
    except Exception as exc:  # trimesh raises many exception types
        raise ctx.field_error(fld, f"names a file that cannot be read as a mesh ({type(exc).__name__}: "
                              f"{str(exc).splitlines()[0] if str(exc) else ''})", path) from exc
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
                              "is it flat?", path) from exc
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
