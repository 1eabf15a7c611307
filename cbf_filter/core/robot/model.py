"""Robot model: URDF (file or ``robot_description`` string) -> pinocchio model,
coal collision bodies, joint order and limits.

yourdfpy parses and validates the URDF first (``package://`` mesh paths
resolved by :mod:`.description`; what the model takes from the parse is kept
between processes by :mod:`.urdf_facts`), so that a malformed file is reported
in one line instead of a trace from deep inside pinocchio. pinocchio then
builds the kinematic model and the collision geometry (coal shapes).

The filter works in *joint angles* ``q ∈ R^n`` (one number per configured
joint). pinocchio represents a continuous joint by ``(cos θ, sin θ)``, so its
configuration vector has ``nq ≥ n`` entries; :meth:`Robot.to_pin` and
:meth:`Robot.from_pin` are the one place where the two are converted.
Joints of the URDF that are not configured (grippers, fingers) are locked at
zero with ``pin.buildReducedModel``.
"""

from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np
import pinocchio as pin

from .description import (DescriptionError, PackageResolver, check_structure, find_srdf,
                          one_line, read_xml, resolve_collision_meshes, strip_declaration)
from .urdf_facts import UrdfFacts, urdf_facts

#: Collision geometry the filter uses: ``hull`` replaces every mesh by its
#: convex hull (contains the mesh, so clearances are never over-estimated;
#: 5x faster per distance), ``mesh`` keeps the exact, non-convex BVH.
COLLISION_GEOMETRIES = ("hull", "mesh")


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
    return one_line(exc)


def parse_disabled_pairs(srdf_text: str, source: str) -> set[frozenset[str]]:
    """Link pairs listed as ``<disable_collisions link1= link2=/>`` in an SRDF."""
    try:
        root = ET.fromstring(strip_declaration(srdf_text))
    except ET.ParseError as exc:
        raise RobotLoadError(f"{source}: malformed SRDF: {_one_line(exc)}") from None
    pairs = set()
    for el in root.iter("disable_collisions"):
        a, b = el.get("link1"), el.get("link2")
        if not a or not b:
            raise RobotLoadError(f"{source}: disable_collisions needs link1 and link2")
        pairs.add(frozenset((a, b)))
    return pairs


def adjacent_link_pairs(facts: UrdfFacts) -> set[frozenset[str]]:
    """Pairs of links joined by a joint, as the MoveIt Setup Assistant's
    ``Adjacent``: a link without collision geometry is looked through, so a
    hand on a geometry-less flange is adjacent to the link before it."""
    has_geom = dict(facts.links)
    parent = {j.child: j.parent for j in facts.joints}
    pairs = set()
    for link, geom in has_geom.items():
        if not geom:
            continue
        up = parent.get(link)
        while up is not None and not has_geom.get(up, False):
            up = parent.get(up)
        if up is not None:
            pairs.add(frozenset((link, up)))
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
        base_dir: str | None = None,
        collision_geometry: str = "hull",
    ) -> None:
        if collision_geometry not in COLLISION_GEOMETRIES:
            raise RobotLoadError(f"collision_geometry '{collision_geometry}': must be one of "
                                 f"{', '.join(COLLISION_GEOMETRIES)}")
        self.source = source
        self.package_dirs = [str(p) for p in package_dirs]
        self.urdf_xml = urdf_xml  # as given (what a bag records)
        self.srdf_xml = srdf_xml
        self.srdf_source = srdf_source if srdf_xml else None
        self.collision_geometry = collision_geometry
        #: Collision meshes replaced by their convex hulls (collision_geometry: hull).
        self.hull_count = 0
        #: Lines worth telling the user at start-up (pairs excluded without an SRDF, ...).
        self.notes: list[str] = []
        if not urdf_xml or not urdf_xml.strip():
            raise RobotLoadError(f"{source}: empty URDF")
        resolver = PackageResolver(self.package_dirs, base_dir)
        try:
            xml = resolve_collision_meshes(strip_declaration(urdf_xml), resolver, source)
        except DescriptionError as exc:
            raise RobotLoadError(str(exc)) from None
        facts = self._checked_facts(xml)
        self.name = facts.name
        #: Link pairs joined by a joint (the Setup Assistant's ``Adjacent``).
        self.adjacent_pairs = adjacent_link_pairs(facts)
        actuated = [
            j.name for j in facts.joints
            if j.type in ("revolute", "continuous", "prismatic") and not j.mimic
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
        self._build_pinocchio(xml)
        if srdf_xml:
            disabled = parse_disabled_pairs(srdf_xml, srdf_source)
        else:
            disabled = self.adjacent_pairs
            self.notes.append(f"{source}: no SRDF; {len(disabled)} adjacent link pairs are not "
                              "checked for self-collision (give srdf_path, "
                              "robot_description_semantic or --srdf; `cbf-filter srdf` writes one)")
        self._build_bodies(disabled)
        if not srdf_xml:
            self._exclude_default_contacts()

    # ------------------------------------------------------------------ loading
    @classmethod
    def from_file(cls, path: str | os.PathLike, *, joints: Sequence[str] | None = None,
                  package_dirs: Sequence[str] = (), srdf_path: str | os.PathLike | None = None,
                  collision_geometry: str = "hull", srdf_xml: str | None = None,
                  srdf_source: str = "<srdf>") -> "Robot":
        """Load ``path``. Without ``srdf_path`` (or an SRDF given as text,
        ``srdf_xml``) the SRDF is looked for beside it and in ``../srdf/``
        (see :func:`description.find_srdf`). The URDF's folder and the one
        above it are package folders of last resort."""
        p = Path(path)
        try:
            xml = read_xml(p, "URDF")
            if srdf_xml is None:
                if srdf_path is None:
                    srdf_path = find_srdf(p, xml)
                srdf_xml = read_xml(srdf_path, "SRDF") if srdf_path else None
                srdf_source = str(srdf_path)
        except DescriptionError as exc:
            raise RobotLoadError(str(exc)) from None
        dirs = list(package_dirs) + [str(p.parent), str(p.parent.parent)]
        return cls(xml, source=str(p), joints=joints, package_dirs=dirs, srdf_xml=srdf_xml,
                   srdf_source=srdf_source, base_dir=str(p.parent),
                   collision_geometry=collision_geometry)

    @classmethod
    def from_string(cls, xml: str, **kwargs) -> "Robot":
        return cls(xml, **kwargs)

    def _checked_facts(self, xml: str) -> UrdfFacts:
        """yourdfpy's facts of ``xml`` (collision meshes resolved to absolute paths
        already), checked: the structure first, then limits on the facts. The parse
        comes from the facts cache when another process stored it (:mod:`.urdf_facts`);
        the checks run either way."""
        try:
            check_structure(xml, self.source)
        except ET.ParseError as exc:
            raise RobotLoadError(f"{self.source}: malformed URDF XML: {_one_line(exc)}") from None
        except DescriptionError as exc:
            raise RobotLoadError(str(exc)) from None
        try:
            facts = urdf_facts(xml)
        except ImportError:
            raise
        except Exception as exc:  # yourdfpy raises bare ValueError/KeyError/...
            raise RobotLoadError(f"{self.source}: invalid URDF: {_one_line(exc)}") from None
        if not facts.links:
            raise RobotLoadError(f"{self.source}: URDF has no links")
        for j in facts.joints:
            if j.type in ("revolute", "prismatic") and (j.lower is None or j.upper is None):
                raise RobotLoadError(f"{self.source}: joint '{j.name}' has no position limit")
            if j.type in ("revolute", "prismatic", "continuous") and not j.mimic:
                if j.velocity is None or not j.velocity > 0:
                    raise RobotLoadError(
                        f"{self.source}: joint '{j.name}': limit velocity must be positive")
        return facts

    def _build_pinocchio(self, xml: str) -> None:
        try:
            full = pin.buildModelFromXML(xml)
            # Mesh file names are absolute already (resolve_collision_meshes).
            gfull = pin.buildGeomFromUrdfString(full, xml, pin.COLLISION)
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
        if self.collision_geometry == "hull":
            self._meshes_to_hulls(geom)
        self.geom_model: pin.GeometryModel = geom
        jid = [model.getJointId(n) for n in self.joint_names]
        self._jid = tuple(jid)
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

    def _meshes_to_hulls(self, geom: pin.GeometryModel) -> None:
        """Replace every BVH mesh by its convex hull (qhull, once at load time).

        The hull contains the mesh, so any distance to it is at most the
        distance to the mesh: conservative. It costs free space at concave
        links only; a convex-convex query is GJK instead of a BVH traversal."""
        import coal

        hulls = 0
        for go in geom.geometryObjects:
            g = go.geometry
            if isinstance(g, coal.BVHModelBase):
                try:
                    g.buildConvexHull(True, "Qt")
                    go.geometry = g.convex
                except Exception as exc:
                    raise RobotLoadError(f"{self.source}: convex hull of the collision mesh "
                                         f"of '{go.name}': {_one_line(exc)}") from None
                hulls += 1
        self.hull_count = hulls
        if hulls:
            self.notes.append(f"{self.source}: {hulls} collision meshes replaced by their "
                              "convex hulls (collision_geometry: hull)")

    def _build_bodies(self, disabled: set[frozenset[str]]) -> None:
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

    @property
    def joint_ids(self) -> tuple[int, ...]:
        """The pinocchio joint index of each controlled joint, in the order of
        :attr:`joint_names` (read only)."""
        return self._jid

    def default_configuration(self) -> np.ndarray:
        """The default pose as the MoveIt Setup Assistant takes it: 0 where
        the joint allows it, else the middle of its range."""
        q = np.zeros(self.n)
        out = (q < self.lower) | (q > self.upper)
        q[out] = 0.5 * (self.lower[out] + self.upper[out])
        return q

    def self_pair_distances(self, q: np.ndarray) -> np.ndarray:
        """Signed distance of every pair in ``self_pairs`` at ``q`` (m)."""
        import coal

        data = self.model.createData()
        gdata = pin.GeometryData(self.geom_model)
        pin.updateGeometryPlacements(self.model, data, self.geom_model, gdata, self.to_pin(q))
        req, out = coal.DistanceRequest(), np.empty(len(self.self_pairs))
        for k, (a, b) in enumerate(self.self_pairs):
            ga = self.bodies[a].geom_index
            gb = self.bodies[b].geom_index
            res = coal.DistanceResult()
            coal.distance(self.geom_model.geometryObjects[ga].geometry, gdata.oMg[ga],
                          self.geom_model.geometryObjects[gb].geometry, gdata.oMg[gb], req, res)
            out[k] = res.min_distance
        return out

    def contact_pairs(self, q: np.ndarray, tol: float = 0.0) -> list[tuple[int, int, float]]:
        """Self pairs whose distance at ``q`` is at most ``tol``: (a, b, distance)."""
        d = self.self_pair_distances(q)
        return [(a, b, float(x)) for (a, b), x in zip(self.self_pairs, d) if x <= tol]

    def exclude_pairs(self, pairs: Sequence[tuple[int, int]]) -> None:
        drop = {tuple(p) for p in pairs}
        self.self_pairs = [p for p in self.self_pairs if p not in drop]

    def _exclude_default_contacts(self) -> None:
        """Without an SRDF: pairs touching at the default pose can never be
        kept apart (the Setup Assistant's ``Default``); checking them would
        hold the arm still from the first tick. Excluded, one line each."""
        q = self.default_configuration()
        hits = self.contact_pairs(q)
        for a, b, d in hits:
            self.notes.append(f"{self.source}: links '{self.bodies[a].link}' and "
                              f"'{self.bodies[b].link}' touch at the default pose "
                              f"({d * 1e3:.1f} mm): not checked for self-collision")
        self.exclude_pairs([(a, b) for a, b, _ in hits])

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
        # (index arrays made once instead of a loop over joints: called
        # several times per tick; the masks' fancy indexing was most of it)
        ix = getattr(self, "_pin_index", None)
        if ix is None or ix[0] is not self.continuous:
            c = np.asarray(self.continuous, dtype=bool)
            ix = self._pin_index = (self.continuous, np.flatnonzero(~c), self.idx_q[~c],
                                    np.flatnonzero(c), self.idx_q[c], self.idx_q[c] + 1)
        _, o, qo, c, qc, qs = ix
        if q.ndim == 1:
            # One configuration (up to 15 calls a tick): the same values
            # without the 2-D copies (12-17 -> 2.6 us; bit-identical, test_robot).
            one = self._neutral.copy()
            one[qo] = q[o]
            if c.size:
                th = q[c]
                one[qc] = np.cos(th)
                one[qs] = np.sin(th)
            return one
        Q = np.atleast_2d(q)
        out = np.empty((Q.shape[0], len(self._neutral)))
        out[:] = self._neutral
        out[:, qo] = Q[:, o]
        if c.size:
            out[:, qc] = np.cos(Q[:, c])
            out[:, qs] = np.sin(Q[:, c])
        return out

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
