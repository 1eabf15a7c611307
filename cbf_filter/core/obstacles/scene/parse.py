"""Loading scenes: YAML files and their dictionary form -> :class:`Scene`,
:class:`Obstacle` and :class:`Motion`, every error one line naming the file,
the entry and the field."""

from __future__ import annotations

import os
from typing import Any, cast

import numpy as np
import yaml

from .errors import SceneError, ErrorContext
from .model import SHAPE_FIELDS, SHAPES, Obstacle, Pose, Scene, ShapeName
from .motion import CircularMotion, LinearOscillation, Motion, Sinusoid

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


def load_scene(path: str | os.PathLike) -> Scene:
    """Load a scene YAML file. Raises :class:`SceneError` with a one-line message."""
    src = os.fspath(path)
    ctx = ErrorContext(src)
    if not os.path.isfile(src):
        raise ctx.error("scene file not found")
    try:
        with open(src, "r", encoding="utf-8") as fh:
            text = fh.read()
    except (OSError, UnicodeDecodeError) as exc:
        raise ctx.error(f"cannot read scene file ({type(exc).__name__}: {exc})") from exc
    try:
        data = yaml.safe_load(text)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = exc.problem or exc.context or "invalid YAML"
        raise ctx.error(f"YAML syntax error{where}: {problem}") from exc
    except yaml.YAMLError as exc:
        raise ctx.error(f"YAML error: {str(exc).splitlines()[0] if str(exc) else exc!r}") from exc
    if data is None:
        raise ctx.error("scene file is empty")
    return scene_from_dict(data, source=src, base_dir=os.path.dirname(os.path.abspath(src)))


def scene_from_dict(d: Any, source: str = "<dict>", base_dir: str | None = None) -> Scene:
    """Build a :class:`Scene` from its dictionary (YAML) form.

    Relative mesh paths are resolved against ``base_dir`` (the YAML file's
    folder for :func:`load_scene`; the current directory if None).
    """
    ctx = ErrorContext(source)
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

    joints = _joint_names(d, ctx)
    start, waypoints = _joint_vectors(d, ctx, len(joints) if joints is not None else None)
    goal_tolerance = ctx.number(d.get("goal_tolerance", 0.02), "goal_tolerance", positive=True)
    time_limit = ctx.number(d.get("time_limit", 30.0), "time_limit", positive=True)
    obstacles = _obstacles(d, ctx, source, base_dir)

    return Scene(obstacles=obstacles, frame=frame, joints=joints, start=start,
                 waypoints=waypoints, goal_tolerance=goal_tolerance, time_limit=time_limit,
                 name=name, source=source, description=description, robot=robot, srdf=srdf)


def _joint_names(d: dict, ctx: ErrorContext) -> list[str] | None:
    """The scene's ``joints`` field: distinct names, or None when absent."""
    if d.get("joints") is None:
        return None
    js = d["joints"]
    if not isinstance(js, list) or not js:
        raise ctx.field_error("joints", "must be a non-empty list of joint names", js)
    joints = [ctx.string(j, f"joints[{i}]") for i, j in enumerate(js)]
    dup = {j for j in joints if joints.count(j) > 1}
    if dup:
        raise ctx.field_error("joints", "has duplicate names", sorted(dup))
    return joints


def _joint_vectors(d: dict, ctx: ErrorContext, n: int | None) -> tuple[np.ndarray | None, list[np.ndarray]]:
    """The ``start`` and ``waypoints`` fields, all of one length.

    Args:
        n: the required length (the number of named joints), or None: then the
            first vector given sets it.

    Returns:
        ``(start or None, waypoints)``.
    """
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
    return start, waypoints


def _obstacles(d: dict, ctx: ErrorContext, source: str, base_dir: str | None) -> list[Obstacle]:
    """The ``obstacles`` list, each parsed by :func:`obstacle_from_dict`; names unique."""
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
            raise ErrorContext(source, f"obstacles[{i}] (name '{ob.name}')").error(
                f"field 'name' duplicates obstacles[{seen[ob.name]}]")
        seen[ob.name] = i
        obstacles.append(ob)
    return obstacles


def _size_fields(d: dict, shape: str, ctx: ErrorContext,
                 base_dir: str | None) -> tuple[dict[str, Any], str]:
    """The size fields of an obstacle of ``shape`` (checked against the shape,
    mesh paths resolved from ``base_dir``) as :class:`Obstacle` keywords, and
    the name the entry gave its mesh path ('mesh' or 'path')."""
    if "path" in d and "mesh" in d:
        raise ctx.error("give either field 'path' or field 'mesh', not both")
    pfield = "mesh" if "mesh" in d else "path"  # the entry's name for a mesh's path
    fields = dict(d)
    if "mesh" in fields:
        fields["path"] = fields.pop("mesh")
    need = SHAPE_FIELDS[shape]
    for fld in _SIZE_FIELDS:
        if fld == "scale":
            continue
        shown = pfield if fld == "path" else fld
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
    return kw, pfield


def _pose_from_dict(d: dict, ctx: ErrorContext) -> Pose:
    """An obstacle's pose: ``position`` with ``rpy`` or ``quaternion`` (not both)."""
    position = ctx.vector(d.get("position", [0.0, 0.0, 0.0]), "position", 3)
    if "rpy" in d and "quaternion" in d:
        raise ctx.error("give either field 'rpy' or field 'quaternion', not both")
    if "quaternion" in d:
        q = ctx.vector(d["quaternion"], "quaternion", 4)
        if np.linalg.norm(q) < 1e-12:
            raise ctx.field_error("quaternion", "must have non-zero norm", d["quaternion"])
        return Pose(position, q)
    rpy = ctx.vector(d.get("rpy", [0.0, 0.0, 0.0]), "rpy", 3)
    return Pose.from_xyz_rpy(position, rpy)


def obstacle_from_dict(d: Any, index: int = 0, source: str = "<dict>",
                       base_dir: str | None = None) -> Obstacle:
    """Build one :class:`Obstacle` from its dictionary form (an ``obstacles`` entry)."""
    label = f"obstacles[{index}]"
    ctx = ErrorContext(source, label)
    ctx.mapping(d, None)
    if "name" in d:
        ctx.string(d["name"], "name")
        ctx = ErrorContext(source, f"{label} (name '{d['name']}')")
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
        ctx = ErrorContext(source, f"{label} (name '{name}')")

    kw, pfield = _size_fields(d, shape, ctx, base_dir)
    pose = _pose_from_dict(d, ctx)

    motion = None
    if d.get("motion") is not None:
        motion = motion_from_dict(d["motion"], ctx)

    try:
        ob = Obstacle(name=name, shape=cast(ShapeName, shape), pose=pose, motion=motion, **kw)
        if shape == "mesh":
            # load the mesh now so a bad file is reported against this entry
            ob.hull(ctx, pfield)
            ob.geometry()
    except SceneError as exc:
        msg = str(exc)
        if msg.startswith(ctx.prefix()):
            raise
        raise ctx.error(msg.split(": ", 1)[-1]) from None
    return ob


def motion_from_dict(d: Any, ctx: ErrorContext | None = None) -> Motion:
    """Build a :class:`Motion` from its YAML form (``motion:`` of an obstacle).

    * ``{type: sinusoid, amplitude: [ax, ay, az], frequency: f, phase: p}``
      (``phase`` scalar or 3 values, default 0);
    * ``{type: linear, axis: [x, y, z], amplitude: a, frequency: f, phase: p}``;
    * ``{type: circular, radius: r, frequency: f, normal: [0, 0, 1], phase: p,
      center_offset: [0, 0, 0]}``.
    """
    ctx = ctx or ErrorContext("<dict>")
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
