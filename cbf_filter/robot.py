"""Robot model: URDF (file or ``robot_description`` string) -> pinocchio model,
coal collision bodies, joint order and limits.

yourdfpy parses and validates the URDF first (and resolves ``package://`` mesh
paths), so that a malformed file is reported in one line instead of a trace
from deep inside pinocchio. pinocchio then builds the kinematic model and the
collision geometry (coal shapes).

The filter works in *joint angles* ``q ∈ R^n`` (one number per configured
joint). pinocchio represents a continuous joint by ``(cos θ, sin θ)``, so its
configuration vector has ``nq ≥ n`` entries; :meth:`Robot.to_pin` and
:meth:`Robot.from_pin` are the one place where the two are converted.
Joints of the URDF that are not configured (grippers, fingers) are locked at
zero with ``pin.buildReducedModel``.
"""

from __future__ import annotations

import io
import math
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np
import pinocchio as pin


class RobotLoadError(ValueError):
    """A URDF/SRDF that cannot be used; the message is one line naming the problem."""


@dataclass(frozen=True)
class CollisionBody:
    """One robot collision shape.

    ``joint`` is the index (0-based, in the configured joint order) of the
    last configured joint that moves the body, or ``-1`` for a body fixed to
    the world (it never moves, so it is left out of robot-vs-obstacle pairs).
    ``reach`` bounds how far the body can move per radian of each joint (see
    :func:`_reach_bounds`)."""

    name: str
    link: str
    geom_index: int
    joint: int
    geometry: object
    local_center: np.ndarray
    radius: float
    reach: np.ndarray = field(repr=False)


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text or type(exc).__name__


def _resolve_package(uri: str, package_dirs: Sequence[str]) -> str:
    """Map ``package://pkg/rest`` to a file under one of ``package_dirs``."""
    if not uri.startswith("package://"):
        return uri[len("file://"):] if uri.startswith("file://") else uri
    rest = uri[len("package://"):]
    pkg, _, sub = rest.partition("/")
    for base in package_dirs:
        for cand in (Path(base) / pkg / sub, Path(base) / sub):
            if cand.exists():
                return str(cand)
    return uri


def parse_disabled_pairs(srdf_text: str, source: str) -> set[frozenset[str]]:
    """Link pairs listed as ``<disable_collisions link1= link2=/>`` in an SRDF."""
    try:
        root = ET.fromstring(srdf_text)
    except ET.ParseError as exc:
        raise RobotLoadError(f"{source}: malformed SRDF: {_one_line(exc)}") from None
    pairs = set()
    for el in root.iter("disable_collisions"):
        a, b = el.get("link1"), el.get("link2")
        if not a or not b:
            raise RobotLoadError(f"{source}: disable_collisions needs link1 and link2")
        pairs.add(frozenset((a, b)))
    return pairs


class Robot:
    """Kinematic + collision model of a serial arm.

    Attributes: ``joint_names`` (configured order), ``n``, ``lower``/``upper``
    (rad; ±inf for continuous joints), ``velocity`` (rad/s), ``continuous``
    (bool mask), ``model``/``data`` (pinocchio), ``geom_model``, ``bodies``
    (moving collision bodies) and ``self_pairs`` (index pairs into
    ``bodies`` checked for self-collision)."""

    def __init__(
        self,
        urdf_xml: str,
        *,
        source: str = "<robot_description>",
        joints: Sequence[str] | None = None,
        package_dirs: Sequence[str] = (),
        srdf_xml: str | None = None,
        srdf_source: str = "<srdf>",
    ) -> None:
        self.source = source
        self.package_dirs = [str(p) for p in package_dirs]
        self.urdf_xml = urdf_xml
        self.srdf_xml, self.srdf_source = srdf_xml, (srdf_source if srdf_xml else "")
        udf = self._validate_with_yourdfpy(urdf_xml)
        actuated = [
            j.name for j in udf.robot.joints
            if j.type in ("revolute", "continuous", "prismatic") and j.mimic is None
        ]
        if joints is None or len(joints) == 0:
            joints = actuated
        missing = [j for j in joints if j not in actuated]
        if missing:
            raise RobotLoadError(
                f"{source}: joint '{missing[0]}' is not a movable joint of the URDF "
                f"(movable joints: {', '.join(actuated) or 'none'})")
        if len(set(joints)) != len(joints):
            raise RobotLoadError(f"{source}: duplicate joint names in {list(joints)}")
        self.joint_names: list[str] = list(joints)
        self.n = len(self.joint_names)
        self._build_pinocchio(urdf_xml, udf)
        disabled = parse_disabled_pairs(srdf_xml, srdf_source) if srdf_xml else set()
        self._build_bodies(udf, disabled)

    # ------------------------------------------------------------------ loading
    @classmethod
    def from_file(cls, path: str | os.PathLike, *, joints: Sequence[str] | None = None,
                  package_dirs: Sequence[str] = (), srdf_path: str | os.PathLike | None = None,
                  ) -> "Robot":
        """Load ``path``; an SRDF with the same stem beside it is used when
        ``srdf_path`` is not given."""
        p = Path(path)
        if not p.is_file():
            raise RobotLoadError(f"{p}: URDF file not found")
        try:
            xml = p.read_text()
        except (OSError, UnicodeDecodeError) as exc:
            raise RobotLoadError(f"{p}: cannot read URDF: {_one_line(exc)}") from None
        if srdf_path is None and p.with_suffix(".srdf").is_file():
            srdf_path = p.with_suffix(".srdf")
        srdf = Path(srdf_path).read_text() if srdf_path else None
        dirs = list(package_dirs) + [str(p.parent), str(p.parent.parent)]
        return cls(xml, source=str(p), joints=joints, package_dirs=dirs, srdf_xml=srdf,
                   srdf_source=str(srdf_path))

    @classmethod
    def from_string(cls, xml: str, **kwargs) -> "Robot":
        return cls(xml, **kwargs)

    def _validate_with_yourdfpy(self, xml: str):
        import yourdfpy

        if not xml or not xml.strip():
            raise RobotLoadError(f"{self.source}: empty URDF")
        try:
            ET.fromstring(xml)
        except ET.ParseError as exc:
            raise RobotLoadError(f"{self.source}: malformed URDF XML: {_one_line(exc)}") from None
        dirs = self.package_dirs
        try:
            udf = yourdfpy.URDF.load(
                io.StringIO(xml), build_scene_graph=False, load_meshes=False,
                build_collision_scene_graph=False, load_collision_meshes=False,
                filename_handler=lambda fn: _resolve_package(fn, dirs))
        except Exception as exc:  # yourdfpy raises bare ValueError/KeyError/...
            raise RobotLoadError(f"{self.source}: invalid URDF: {_one_line(exc)}") from None
        if not udf.robot.links:
            raise RobotLoadError(f"{self.source}: URDF has no links")
        for j in udf.robot.joints:
            if j.type in ("revolute", "prismatic") and (j.limit is None or j.limit.lower is None
                                                       or j.limit.upper is None):
                raise RobotLoadError(f"{self.source}: joint '{j.name}' has no position limit")
            if j.type in ("revolute", "prismatic", "continuous"):
                if j.limit is None or j.limit.velocity is None or not j.limit.velocity > 0:
                    raise RobotLoadError(
                        f"{self.source}: joint '{j.name}': limit velocity must be positive")
        for link in udf.robot.links:
            for c in link.collisions:
                m = c.geometry.mesh
                if m is not None:
                    f = _resolve_package(m.filename, dirs)
                    if not Path(f).is_file():
                        raise RobotLoadError(
                            f"{self.source}: link '{link.name}': collision mesh "
                            f"'{m.filename}' not found (give its package folder)")
        return udf

    def _build_pinocchio(self, xml: str, udf) -> None:
        try:
            full = pin.buildModelFromXML(xml)
            dirs = self.package_dirs or None
            gfull = (pin.buildGeomFromUrdfString(full, xml, pin.COLLISION, package_dirs=dirs)
                     if dirs else pin.buildGeomFromUrdfString(full, xml, pin.COLLISION))
        except Exception as exc:
            raise RobotLoadError(f"{self.source}: pinocchio cannot build it: {_one_line(exc)}") from None
        lock = [full.getJointId(n) for n in full.names[1:] if n not in self.joint_names]
        if lock:
            q0 = pin.neutral(full)
            model, geom = pin.buildReducedModel(full, gfull, lock, q0)
        else:
            model, geom = full, gfull
        self.model: pin.Model = model
        self._neutral = pin.neutral(model)
        self.data: pin.Data = model.createData()
        self.geom_model: pin.GeometryModel = geom
        jid = [model.getJointId(n) for n in self.joint_names]
        self._jid = jid
        self.idx_q = np.array([model.joints[i].idx_q for i in jid])
        self.idx_v = np.array([model.joints[i].idx_v for i in jid])
        self.continuous = np.array([model.joints[i].nq == 2 for i in jid])
        lower = np.full(self.n, -np.inf)
        upper = np.full(self.n, np.inf)
        for k, i in enumerate(jid):
            if not self.continuous[k]:
                lower[k] = model.lowerPositionLimit[model.joints[i].idx_q]
                upper[k] = model.upperPositionLimit[model.joints[i].idx_q]
        self.lower, self.upper = lower, upper
        self.velocity = np.array([model.velocityLimit[model.joints[i].idx_v] for i in jid])
        # Joint ids in configured order must be a chain (serial arm): the batch
        # kinematics in distance.py relies on it.
        for a, b in zip(jid, jid[1:]):
            if model.parents[b] != a:
                raise RobotLoadError(
                    f"{self.source}: joints {self.joint_names} are not a serial chain in "
                    f"this order (the parent of '{model.names[b]}' is '{model.names[model.parents[b]]}')")

    def _build_bodies(self, udf, disabled: set[frozenset[str]]) -> None:
        jid_to_k = {j: k for k, j in enumerate(self._jid)}
        offsets = self._joint_offsets()
        bodies: list[CollisionBody] = []
        for gi, go in enumerate(self.geom_model.geometryObjects):
            link = self.model.frames[go.parentFrame].name
            k = jid_to_k.get(go.parentJoint, -1)
            geom = go.geometry
            geom.computeLocalAABB()
            center_in_joint = go.placement.act(np.asarray(geom.aabb_center, dtype=float))
            radius = float(geom.aabb_radius)
            reach = np.zeros(self.n)
            # |Δp| ≤ Σ_j ρ_j |Δq_j| with ρ_j ≥ distance of any body point from
            # joint j's axis; bounded by the chain lengths from joint j to the
            # body's joint plus the body's own extent (triangle inequality).
            tail = np.linalg.norm(center_in_joint) + radius
            acc = tail
            for j in range(k, -1, -1):  # empty for a fixed body (k = -1)
                reach[j] = acc
                if j > 0:
                    acc += offsets[j]
            bodies.append(CollisionBody(go.name, link, gi, k, geom, center_in_joint, radius, reach))
        self.bodies = bodies
        pairs = []
        for a in range(len(bodies)):
            for b in range(a + 1, len(bodies)):
                A, B = bodies[a], bodies[b]
                # Bodies on one rigid link never move relative to each other.
                if A.joint == B.joint or frozenset((A.link, B.link)) in disabled:
                    continue
                pairs.append((a, b))
        self.self_pairs: list[tuple[int, int]] = pairs

    def _joint_offsets(self) -> np.ndarray:
        """``offsets[j]`` = distance from joint j-1's origin to joint j's origin."""
        off = np.zeros(self.n)
        for k in range(1, self.n):
            off[k] = float(np.linalg.norm(self.model.jointPlacements[self._jid[k]].translation))
        return off

    # ------------------------------------------------------------- conversions
    def to_pin(self, q: np.ndarray) -> np.ndarray:
        """Joint angles (n,) or (N, n) -> pinocchio configuration(s) (nq,) or (N, nq)."""
        q = np.asarray(q, dtype=float)
        single = q.ndim == 1
        Q = np.atleast_2d(q)
        out = np.empty((Q.shape[0], len(self._neutral)))
        out[:] = self._neutral
        # (index arrays instead of a loop over joints: called several times per tick)
        c, o = self.continuous, ~self.continuous
        out[:, self.idx_q[o]] = Q[:, o]
        out[:, self.idx_q[c]] = np.cos(Q[:, c])
        out[:, self.idx_q[c] + 1] = np.sin(Q[:, c])
        return out[0] if single else out

    def from_pin(self, qp: np.ndarray) -> np.ndarray:
        """pinocchio configuration(s) -> joint angles."""
        qp = np.asarray(qp, dtype=float)
        single = qp.ndim == 1
        Q = np.atleast_2d(qp)
        out = np.empty((Q.shape[0], self.n))
        for k in range(self.n):
            i = self.idx_q[k]
            out[:, k] = np.arctan2(Q[:, i + 1], Q[:, i]) if self.continuous[k] else Q[:, i]
        return out[0] if single else out

    # --------------------------------------------------------------- kinematics
    def frame_placement(self, q: np.ndarray, frame: str) -> pin.SE3:
        """World placement of a URDF link/frame at joint angles ``q``."""
        fid = self.model.getFrameId(frame)
        if fid >= len(self.model.frames):
            raise KeyError(f"frame '{frame}' not in the model")
        pin.framesForwardKinematics(self.model, self.data, self.to_pin(q))
        return self.data.oMf[fid]

    def clamp_positions(self, q: np.ndarray) -> np.ndarray:
        return np.clip(q, self.lower, self.upper)

    def wrap(self, q: np.ndarray) -> np.ndarray:
        """Wrap continuous joints into (-π, π]."""
        q = np.array(q, dtype=float)
        c = self.continuous
        q[..., c] = (q[..., c] + math.pi) % (2 * math.pi) - math.pi
        return q
