"""Removing the arm's own points from its cloud (MoveIt's shape mask, on voxels).

MoveIt's ``padding_scale`` / ``padding_offset``: each link shape is scaled
by ``scale`` and grown by ``padding``. Here the removed set is the points
within ``padding`` of the scaled body, ``{x : d(x, scale·B) ≤ padding}`` (the
Minkowski sum; MoveIt grows a box's half-sides by ``padding``, which at a
corner reaches ``√3·padding`` out: this set lies inside MoveIt's).

It runs on the voxel filter's cells, not on the raw points (a few thousand
cells instead of 300 000 points). A cell of centre ``c`` and half-diagonal
``h`` is removed when

    d(c, scale·B) ≤ padding − h

so every point of a removed cell is within ``padding`` of the body (no
obstacle point farther than ``padding`` from the arm is ever removed), and a
point on the body's surface (``d = 0``) whose cell centre is within ``h`` of
it is removed whenever ``padding ≥ 2h`` (plus the depth noise: a noisy arm
point ``e`` off the surface needs ``padding ≥ 2h + e``). With 2 cm voxels
``2h = 3.5 cm``; the default padding is 5 cm (nvblox removes robot pixels
within 5 cm of its spheres, MoveIt's tutorial uses 10 cm).

``d`` is :meth:`~.shapes.Shape.sdf`: exact for spheres, boxes, cylinders and
capsules (the Gen3's bodies are cylinders). For a convex hull (mesh robots)
it is the largest plane value, exact on the faces and a lower bound near the
edges, so a cell just off an edge may be removed up to ``(padding − h) /
cos(θ/2)`` out (``θ`` the dihedral angle's complement): documented in
docs/perception.md.

Candidates are pruned first by each body's bounding sphere (one distance per
cell and body); the shape test runs on the cells inside it only.
"""

from __future__ import annotations

import numpy as np

from .arm import ArmBodies


class SelfFilter:
    """Mask of the cells the arm accounts for, at a joint configuration.

    Args:
        bodies: the arm's shapes and placements.
        padding: metres added around each scaled body (≥ 0).
        scale: factor on each body's dimensions (> 0), MoveIt's ``padding_scale``.
    """

    def __init__(self, bodies: ArmBodies, padding: float = 0.05, scale: float = 1.0) -> None:
        if not padding >= 0 or not scale > 0:
            raise ValueError(f"self filter: padding {padding} must be >= 0 and scale {scale} > 0")
        self.bodies = bodies
        self.padding = float(padding)
        self.scale = float(scale)
        #: every removed point is within this of the (unscaled) arm: padding,
        #: plus what a scale > 1 adds to a body (at most (scale − 1)·its radius)
        self.reach = self.padding + max(self.scale - 1.0, 0.0) * max(
            (s.bounding_radius() for s in bodies.shapes), default=0.0)
        self.shapes = [s.scaled_padded(scale, 0.0) for s in bodies.shapes]
        self.radius = np.array([s.bounding_radius() for s in self.shapes])

    def arm_mask(self, centres: np.ndarray, q: np.ndarray, half_diagonal: float) -> np.ndarray:
        """True (M,) for the cells removed as the arm's own at ``q``: those with
        ``d(c, scale·B) ≤ padding − half_diagonal`` for some body ``B``."""
        R, t = self.bodies.placements(q)
        return self.mask_at(centres, R, t, half_diagonal)

    def mask_at(self, centres: np.ndarray, R: np.ndarray, t: np.ndarray,
                half_diagonal: float) -> np.ndarray:
        """:meth:`arm_mask` with the body placements ``R`` (B, 3, 3), ``t`` (B, 3) given."""
        thr = self.padding - half_diagonal
        out = np.zeros(len(centres), dtype=bool)
        if thr < 0 or len(centres) == 0:
            return out
        # |c − t_b|² ≤ (r_b + thr)² for every cell and body at once, as
        # |c|² − 2 c·t_b + |t_b|² (one matrix product instead of a pass over
        # the cells per body); the slack covers its rounding, so no cell the
        # exact test keeps is pruned (the shape test below decides).
        d2 = (np.einsum("ij,ij->i", centres, centres)[None, :] - 2.0 * (t @ centres.T)
              + np.einsum("ij,ij->i", t, t)[:, None])
        limit = (self.radius + thr) ** 2 + 1e-9 * (1.0 + np.abs(d2).max(axis=1, initial=0.0))
        for b, shape in enumerate(self.shapes):
            near = np.flatnonzero(d2[b] <= limit[b])
            if near.size == 0:
                continue
            local = (centres[near] - t[b]) @ R[b]  # rows: Rᵀ (c − t)
            out[near[shape.sdf(local) <= thr]] = True
        return out

    def point_mask(self, P: np.ndarray, q: np.ndarray) -> np.ndarray:
        """True (N,) for the raw points within ``padding`` of a scaled body at ``q``
        (the per-point form, for checking the cell form against)."""
        return self.arm_mask(P, q, 0.0)
