"""Self-collision matrix -> SRDF, by the rules of the MoveIt Setup Assistant.

A pair of links (a link may have several collision bodies; a pair is in
contact when any two of their bodies are) is disabled for self-collision
checking, with the Setup Assistant's reasons, in this order:

- ``Adjacent``: joined by a joint (looking through links without geometry);
- ``Default``: in contact at the default pose (each joint at 0, or the middle
  of its range when 0 is outside it);
- ``Always``: in contact in at least ``always_fraction`` of ``samples``
  configurations drawn uniformly within the joint limits (continuous joints
  in [-pi, pi]). The Setup Assistant disables pairs in contact in more than
  95 % of rounds of 200 random states; one pass over K samples with the same
  fraction is the same rule, measured on more states;
- ``Never`` (only when asked): never in contact over the samples. This is
  the Setup Assistant's speed-up and its risk: a pair that collides only in a
  small part of the joint space may not be hit by any sample and is then
  never checked. The filter checks the remaining pairs at every tick, so it
  is off by default.

Contacts are computed on the geometry the filter checks (``hull`` by
default: convex hulls contain their meshes, so hulls touch in more poses than
meshes do, and the matrix then matches what the filter sees), or on the
exact meshes (``mesh``) for a filter running ``collision_geometry: mesh``.
Pairs of links on one rigid body (fixed joints) never move relative to
each other: they are checked at the default pose only.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from itertools import combinations
from typing import Callable

import numpy as np

REASONS = ("Adjacent", "Default", "Always", "Never")


@dataclass
class CollisionMatrix:
    """The disabled link pairs (``(link1, link2)`` sorted -> reason) and how
    often each sampled pair was in contact (``counts``, over ``samples``)."""

    robot_name: str
    links: list[str]
    disabled: dict[tuple[str, str], str]
    samples: int
    geometry: str
    counts: dict[tuple[str, str], int] = field(default_factory=dict)

    @property
    def checked(self) -> list[tuple[str, str]]:
        """Pairs left for the filter to check."""
        return [p for p in combinations(self.links, 2) if p not in self.disabled]

    def summary(self) -> str:
        n = {r: sum(v == r for v in self.disabled.values()) for r in REASONS}
        return (f"{len(self.links)} links with collision geometry, "
                f"{math.comb(len(self.links), 2)} pairs: "
                + ", ".join(f"{n[r]} {r}" for r in REASONS)
                + f"; {len(self.checked)} checked ({self.samples} samples, {self.geometry})")

    def to_srdf(self, comment: str = "") -> str:
        root = ET.Element("robot", name=self.robot_name)
        if comment:
            root.append(ET.Comment(f" {comment} "))
        for (a, b), reason in sorted(self.disabled.items()):
            ET.SubElement(root, "disable_collisions", link1=a, link2=b, reason=reason)
        ET.indent(root, space="    ")
        return '<?xml version="1.0" ?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def _pair(a: str, b: str) -> tuple[str, str]:
    return (a, b) if a < b else (b, a)


class _Contacts:
    """Which of the given link pairs are in contact at ``q``."""

    def __init__(self, robot, padding: float) -> None:
        import coal
        import pinocchio as pin

        self.robot, self.pin, self.coal = robot, pin, coal
        self.data = robot.model.createData()
        self.gdata = pin.GeometryData(robot.geom_model)
        self.req = coal.CollisionRequest()
        self.req.security_margin = float(padding)
        self.geoms: dict[str, list[int]] = {}
        for b in robot.bodies:
            self.geoms.setdefault(b.link, []).append(b.geom_index)

    def __call__(self, q: np.ndarray, pairs) -> list[tuple[str, str]]:
        pin, gm = self.pin, self.robot.geom_model
        pin.updateGeometryPlacements(self.robot.model, self.data, gm, self.gdata,
                                     self.robot.to_pin(q))
        hits = []
        for a, b in pairs:
            for ga in self.geoms[a]:
                if any(self._touch(ga, gb) for gb in self.geoms[b]):
                    hits.append((a, b))
                    break
        return hits

    def _touch(self, ga: int, gb: int) -> bool:
        gm, res = self.robot.geom_model, self.coal.CollisionResult()
        self.coal.collide(gm.geometryObjects[ga].geometry, self.gdata.oMg[ga],
                          gm.geometryObjects[gb].geometry, self.gdata.oMg[gb], self.req, res)
        return res.isCollision()


def random_configurations(robot, k: int, rng: np.random.Generator) -> np.ndarray:
    """``k`` configurations uniform within the joint limits (continuous: [-pi, pi])."""
    lo = np.where(np.isfinite(robot.lower), robot.lower, -math.pi)
    hi = np.where(np.isfinite(robot.upper), robot.upper, math.pi)
    return lo + (hi - lo) * rng.random((k, robot.n))


def compute_matrix(robot, samples: int = 1000, always_fraction: float = 0.95,
                   never: bool = False, padding: float = 0.0, seed: int = 0,
                   progress: Callable[[int], None] | None = None) -> CollisionMatrix:
    """The disabled pairs of ``robot`` (a :class:`robot.Robot`; its own
    SRDF, if any, is not used). See the module docstring for the rules."""
    if samples < 1 or not 0.0 < always_fraction <= 1.0:
        raise ValueError("need samples >= 1 and 0 < always_fraction <= 1")
    contacts = _Contacts(robot, padding)
    links = sorted(contacts.geoms)
    disabled = {_pair(*tuple(p)): "Adjacent" for p in robot.adjacent_pairs
                if all(link in contacts.geoms for link in p)}
    rest = [p for p in combinations(links, 2) if p not in disabled]
    for p in contacts(robot.default_configuration(), rest):
        disabled[p] = "Default"
    joint_of = {b.link: b.joint for b in robot.bodies}
    rigid = {p for p in rest if p not in disabled and joint_of[p[0]] == joint_of[p[1]]}
    moving = [p for p in rest if p not in disabled and p not in rigid]
    counts = dict.fromkeys(moving, 0)
    rng = np.random.default_rng(seed)
    for i, q in enumerate(random_configurations(robot, samples, rng)):
        for p in contacts(q, moving):
            counts[p] += 1
        if progress is not None:
            progress(i + 1)
    for p in moving:
        if counts[p] >= always_fraction * samples:
            disabled[p] = "Always"
        elif never and counts[p] == 0:
            disabled[p] = "Never"
    if never:
        disabled.update((p, "Never") for p in rigid)  # apart at the default pose, so always
    counts.update(dict.fromkeys(rigid, 0))
    return CollisionMatrix(robot.name, links, disabled, samples, robot.collision_geometry,
                           counts)


def main(args) -> int:
    """``cbf-filter srdf`` (the parsed arguments of cli.py)."""
    import sys
    from pathlib import Path

    from .description import resolve_uri
    from .model import Robot

    dirs = list(args.package_path)
    path = resolve_uri(args.urdf, dirs)
    # srdf_path='': the matrix is computed from scratch, not from an SRDF found beside it.
    robot = Robot.from_file(path, package_dirs=dirs, srdf_path="",
                            collision_geometry=args.collision_geometry)
    m = compute_matrix(robot, args.samples, args.always_fraction, args.never, args.padding,
                       args.seed)
    text = m.to_srdf(f"written by cbf-filter srdf {path.name}: Adjacent, Default, Always "
                     f"(>= {args.always_fraction:g} of {args.samples} samples)"
                     + (", Never" if args.never else "")
                     + f"; {m.geometry} geometry, seed {args.seed}")
    if args.out:
        Path(args.out).write_text(text)
    else:
        sys.stdout.write(text)
    print(f"{robot.name}: {m.summary()}" + (f" -> {args.out}" if args.out else ""),
          file=sys.stderr)
    return 0
