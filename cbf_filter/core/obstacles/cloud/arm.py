"""The arm's collision bodies as :class:`~.shapes.Shape` s and where they are at ``q``.

The bodies are the robot's own (``Robot.bodies``: the same coal geometry the
filter's pairs use; with ``collision_geometry: hull`` a mesh is its convex
hull already, with ``mesh`` the hull is taken here, which contains the mesh).
A body's world placement is ``M_joint(q) · M_local`` with ``M_local`` the
geometry's placement in its parent joint's frame (pinocchio's convention);
a body fixed to the world (``joint == -1``) has ``M_local`` in the world.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ...robot.kinematics import ChainKinematics
from ...robot.model import Robot
from .shapes import Shape, shape_from_coal


class ArmBodies:
    """The robot's collision bodies as shapes, with their placements per ``q``.

    Attributes: ``shapes`` (B,), ``names`` (B,), ``joint`` (B,) the index of
    the last configured joint moving each body (−1: fixed), ``local_R`` (B,
    3, 3) and ``local_t`` (B, 3) the geometry placements in the joint frames,
    ``reach`` (B, n): ``|Δp| ≤ Σ_j reach_bj |Δq_j|`` for every point of body
    ``b`` (see :class:`~cbf_filter.core.robot.model.CollisionBody`)."""

    def __init__(self, robot: Robot) -> None:
        self.robot = robot
        gm = robot.geom_model
        self.shapes: list[Shape] = [shape_from_coal(b.geometry, f"collision body '{b.name}'")
                                    for b in robot.bodies]
        self.names = [b.name for b in robot.bodies]
        self.joint = np.array([b.joint for b in robot.bodies], dtype=int)
        places = [gm.geometryObjects[b.geom_index].placement for b in robot.bodies]
        self.local_R = np.array([M.rotation for M in places]).reshape(-1, 3, 3)
        self.local_t = np.array([M.translation for M in places]).reshape(-1, 3)
        self.reach = np.array([b.reach for b in robot.bodies]).reshape(-1, robot.n)
        self._data = robot.model.createData()
        #: The batched chain kinematics of the arm (None: a joint neither revolute
        #: nor prismatic); the cloud pairs place their cover spheres with it.
        self.chain = ChainKinematics.from_robot(robot)
        #: What users of these bodies derive from them once instead of per
        #: cloud (the filter's hull body table, :class:`~...distance.cloud_hulls.HullBodies`).
        self.derived: dict = {}

    def __len__(self) -> int:
        return len(self.shapes)

    @property
    def moving(self) -> np.ndarray:
        """Indices of the bodies a joint moves."""
        return np.flatnonzero(self.joint >= 0)

    def placements(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World rotations (B, 3, 3) and origins (B, 3) of every body at ``q``."""
        r = self.robot
        pin.forwardKinematics(r.model, self._data, r.to_pin(q))
        R = np.empty((len(self), 3, 3))
        t = np.empty((len(self), 3))
        for b, k in enumerate(self.joint):
            if k < 0:
                R[b], t[b] = self.local_R[b], self.local_t[b]
                continue
            M = self._data.oMi[r.joint_ids[k]]
            R[b] = M.rotation @ self.local_R[b]
            t[b] = M.rotation @ self.local_t[b] + M.translation
        return R, t

    def placements_batch(self, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World rotations (N, B, 3, 3) and origins (N, B, 3) at each row of ``Q``
        (batched chain kinematics; one pinocchio call per row if the chain has
        a joint that is neither revolute nor prismatic)."""
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        N, B = Q.shape[0], len(self)
        if self.chain is None:
            out = [self.placements(q) for q in Q]
            return np.array([o[0] for o in out]), np.array([o[1] for o in out])
        R = np.broadcast_to(self.local_R, (N, B, 3, 3)).copy()
        t = np.broadcast_to(self.local_t, (N, B, 3)).copy()
        upto = int(self.joint.max())
        if upto < 0:
            return R, t
        Rj, tj = self.chain.joint_poses(Q, upto)
        for b, k in enumerate(self.joint):
            if k >= 0:
                R[:, b] = Rj[k] @ self.local_R[b]
                t[:, b] = Rj[k] @ self.local_t[b] + tj[k]
        return R, t
