"""What a distance query is about and what it answers: a checked :class:`Pair`
(robot body against obstacle or robot body), an obstacle's geometry
(:class:`ObstacleGeometry`), and the :class:`DistanceReport` of the pair
that attains ``h``.

Apart from :mod:`.model` because its cloud part (:mod:`.cloud`)
builds pairs and reports too, and the method interface reads them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin


@dataclass(frozen=True)
class Pair:
    """One checked pair: ``a`` is always a robot body; ``b`` an obstacle
    (``kind == 'obstacle'``) or a robot body (``kind == 'self'``)."""

    kind: str
    name_a: str
    name_b: str
    body_a: int
    body_b: int  # robot body index, or obstacle index for kind == 'obstacle'
    lipschitz: float


@dataclass
class DistanceReport:
    """``h`` with the pair that attains it and its nearest points (world)."""

    h: float
    pair: Pair | None
    point_a: np.ndarray
    point_b: np.ndarray
    normal: np.ndarray  # unit vector from a to b

    @property
    def label(self) -> str:
        return f"{self.pair.name_a}-{self.pair.name_b}" if self.pair else "none"


@dataclass(frozen=True)
class ObstacleGeometry:
    """What distance.py needs of an obstacle: a coal shape and its placement."""

    name: str
    geometry: object
    placement: pin.SE3


def obstacle_geometries(scene, t: float = 0.0) -> list[ObstacleGeometry]:
    """The obstacles of a :class:`~..obstacles.scene.Scene` (None: none) placed at time ``t``."""
    if scene is None:
        return []
    return [ObstacleGeometry(o.name, o.geometry(), o.se3_at(t)) for o in scene.obstacles]
