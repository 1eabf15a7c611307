"""What the robot model takes from yourdfpy's parse of a URDF, kept between processes.

yourdfpy parses every URDF this package loads: a document it refuses is reported in
one line before pinocchio sees it. The robot model then needs only a few facts from
that parse (:class:`UrdfFacts`): the robot's name, which links have collision
geometry, and each joint's type, parent, child, mimic and limits.

Importing yourdfpy costs 0.6-0.9 s of a process's start-up here (it imports trimesh
and scipy.spatial): with this cache a node starts in half the time
(``python -m cbf_filter.tools.bench.startup``). The parse's outcome depends on
nothing but the URDF text (collision meshes already resolved to absolute paths; no
file is opened: meshes are not loaded) and yourdfpy's version. So a successful
parse's facts are written to ``urdf-<key>.json`` in :func:`cache_dir`, the key being
the SHA-256 of :data:`FORMAT`, the yourdfpy version and the text; a later process
loading the same text reads them instead of importing yourdfpy. A document yourdfpy
refuses is never stored, so its error comes from yourdfpy every time. A file that
cannot be read, or whose content does not have the expected form, counts as absent
(and is written again); a cache folder that cannot be written only costs the speed.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable

#: The form of a stored entry: a change of :class:`UrdfFacts` changes it (and so every key).
FORMAT = "cbf_filter urdf facts 1"
#: The environment variable naming the cache folder; ``off`` (or empty) turns the cache off.
CACHE_ENV = "CBF_FILTER_CACHE_DIR"


@dataclass(frozen=True)
class JointFacts:
    """One URDF joint as the robot model reads it (``None``: not given in the URDF)."""

    name: str
    type: str
    parent: str
    child: str
    mimic: bool
    lower: float | None
    upper: float | None
    velocity: float | None


@dataclass(frozen=True)
class UrdfFacts:
    """The robot's name, its links as ``(name, has collision geometry)`` and its joints,
    in the URDF's order."""

    name: str
    links: tuple[tuple[str, bool], ...]
    joints: tuple[JointFacts, ...]

    def to_json(self) -> str:
        return json.dumps({"format": FORMAT, **asdict(self)})

    @classmethod
    def from_json(cls, text: str) -> "UrdfFacts":
        """Raises ``ValueError``/``KeyError``/``TypeError`` for anything but a stored entry."""
        doc = json.loads(text)
        if doc.get("format") != FORMAT:
            raise ValueError("another format")
        links = tuple((_text(n), _flag(g)) for n, g in doc["links"])
        joints = tuple(JointFacts(_text(j["name"]), _text(j["type"]), _text(j["parent"]),
                                  _text(j["child"]), _flag(j["mimic"]), _number(j["lower"]),
                                  _number(j["upper"]), _number(j["velocity"]))
                       for j in doc["joints"])
        return cls(_text(doc["name"]), links, joints)


def _text(v) -> str:
    if not isinstance(v, str):
        raise TypeError("not a string")
    return v


def _flag(v) -> bool:
    if not isinstance(v, bool):
        raise TypeError("not a boolean")
    return v


def _number(v) -> float | None:
    """A limit as stored: a number or null (``bool`` is refused although an ``int``)."""
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise TypeError("not a number")
    return float(v)


def from_yourdfpy(udf) -> UrdfFacts:
    """The facts of a parsed ``yourdfpy.URDF``."""
    def joint(j) -> JointFacts:
        lim = j.limit
        lower, upper, velocity = (None,) * 3 if lim is None else (lim.lower, lim.upper,
                                                                   lim.velocity)
        return JointFacts(j.name, j.type, j.parent, j.child, j.mimic is not None,
                          lower, upper, velocity)
    return UrdfFacts(udf.robot.name or "",
                     tuple((lk.name, bool(lk.collisions)) for lk in udf.robot.links),
                     tuple(joint(j) for j in udf.robot.joints))


def cache_dir() -> Path | None:
    """``$CBF_FILTER_CACHE_DIR``, else ``$XDG_CACHE_HOME/cbf_filter``, else
    ``~/.cache/cbf_filter``; ``None`` when the variable is ``off`` or empty."""
    env = os.environ.get(CACHE_ENV)
    if env is not None:
        return None if env.strip() in ("", "off") else Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "cbf_filter"


def _key(xml: str) -> str | None:
    """The entry's name; ``None`` without an installed yourdfpy (the parse then
    says why)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        text = "\n".join((FORMAT, version("yourdfpy"), xml))
    except PackageNotFoundError:
        return None
    return hashlib.sha256(text.encode()).hexdigest()


def _read(path: Path) -> UrdfFacts | None:
    try:
        return UrdfFacts.from_json(path.read_text())
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _write(path: Path, facts: UrdfFacts) -> None:
    """Atomically (a process reading it at the same time sees all or nothing)."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".urdf-", suffix=".tmp")
    except OSError:
        return
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(facts.to_json())
        os.replace(tmp, path)
    except OSError:  # a full disk, say: no half-written file is left behind
        with contextlib.suppress(OSError):
            os.unlink(tmp)


def parse_with_yourdfpy(xml: str) -> UrdfFacts:
    """yourdfpy's parse of ``xml`` (meshes not loaded); its exceptions pass through."""
    import yourdfpy

    udf = yourdfpy.URDF.load(io.BytesIO(xml.encode()), build_scene_graph=False,
                             load_meshes=False, build_collision_scene_graph=False,
                             load_collision_meshes=False, filename_handler=lambda fn: fn)
    return from_yourdfpy(udf)


def urdf_facts(xml: str, parse: Callable[[str], UrdfFacts] = parse_with_yourdfpy
               ) -> UrdfFacts:
    """The facts of ``xml``: from the cache when a process stored them, else from
    ``parse`` (stored when it succeeds). ``parse``'s exceptions pass through.

    Args:
        xml: the URDF text, collision meshes resolved.
        parse: the parse of a cache miss (yourdfpy's).
    Returns:
        The facts, the same either way.
    """
    folder = cache_dir()
    key = _key(xml) if folder is not None else None
    path = folder / f"urdf-{key}.json" if folder is not None and key else None
    facts = _read(path) if path is not None else None
    if facts is None:
        facts = parse(xml)
        if path is not None:
            _write(path, facts)
    return facts
