"""Forward kinematics of a serial chain for many configurations at once (numpy).

pinocchio computes one configuration per call; the sampler needs where each
collision body is at N = 368 configurations, only to bound how far the body
moved (see :class:`BodyMotion`). One call per joint over all
N rows costs about as much as a handful of pinocchio calls.

World pose of configured joint ``k`` (a chain, ``robot.py`` checks it)::

    M_k(q) = M_{k-1}(q) · P_k · J_k(q_k),   M_{-1} = pose of the chain's root

with ``P_k`` the fixed joint placement and ``J_k`` a rotation by ``q_k`` about
a unit axis (revolute, continuous) or a translation by ``q_k`` along it
(prismatic). The axes are read off the pinocchio model once, numerically,
so any URDF axis works; a joint that is neither (a planar or spherical joint
in a reduced model) makes :meth:`ChainKinematics.from_robot` return ``None``
and the caller keeps its other bound.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin


@dataclass(frozen=True)
class ChainKinematics:
    """Batched ``M_k(q)`` for the configured joints of a :class:`~cbf_filter.core.robot.model.Robot`."""

    root_R: np.ndarray  # (3, 3) pose of the first joint's parent
    root_t: np.ndarray  # (3,)
    place_R: np.ndarray  # (n, 3, 3) P_k
    place_t: np.ndarray  # (n, 3)
    axis: np.ndarray  # (n, 3) unit axes in the joint frame
    prismatic: np.ndarray  # (n,) bool
    # per joint the (10, 3) block Bᵀ of __post_init__ (derived, not an argument)
    _blocks_T: list[np.ndarray] = field(init=False, repr=False, compare=False)

    @classmethod
    def from_robot(cls, robot, tol: float = 1e-9) -> "ChainKinematics | None":
        model, data = robot.model, robot.model.createData()
        jid = robot.joint_ids
        pin.forwardKinematics(model, data, robot.to_pin(np.zeros(robot.n)))
        root = data.oMi[model.parents[jid[0]]]
        axes, prism = np.zeros((robot.n, 3)), np.zeros(robot.n, dtype=bool)
        for k, j in enumerate(jid):
            P = model.jointPlacements[j]
            motions = []
            for theta in (0.5, 1.3):  # two angles: the motion must be linear in q
                q = np.zeros(robot.n)
                q[k] = theta
                pin.forwardKinematics(model, data, robot.to_pin(q))
                J = P.actInv(data.liMi[j])  # the joint's own motion J_k(θ)
                w = pin.log3(J.rotation) / theta
                v = J.translation / theta
                motions.append((w, v))
            (w1, v1), (w2, v2) = motions
            if np.linalg.norm(v1) < tol and np.linalg.norm(v2) < tol and \
                    abs(np.linalg.norm(w1) - 1.0) < 1e-6 and np.allclose(w1, w2, atol=1e-6):
                axes[k] = w1 / np.linalg.norm(w1)
            elif np.linalg.norm(w1) < tol and np.linalg.norm(w2) < tol and \
                    abs(np.linalg.norm(v1) - 1.0) < 1e-6 and np.allclose(v1, v2, atol=1e-6):
                axes[k], prism[k] = v1 / np.linalg.norm(v1), True
            else:
                return None
        return cls(root.rotation.copy(), root.translation.copy(),
                   np.array([model.jointPlacements[j].rotation for j in jid]),
                   np.array([model.jointPlacements[j].translation for j in jid]), axes, prism)

    def __post_init__(self) -> None:
        # Per joint one (3, 10) block B_k = [P(I − aaᵀ), P·K, P·aaᵀ, p] so
        # that the whole step is one matrix product over all N rows (R · B_k):
        #   R·P·Rot(a, θ) = cos θ·RP(I − aaᵀ) + sin θ·RPK + RPaaᵀ   (Rodrigues)
        #   t' = t + R p
        # (for a prismatic joint the first and third blocks add up to R·P).
        blocks = []
        for k in range(len(self.axis)):
            a, P = self.axis[k], self.place_R[k]
            K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
            Pa = P @ np.outer(a, a)
            blocks.append(np.hstack([P - Pa, P @ K, Pa, self.place_t[k][:, None]]))
        object.__setattr__(self, "_blocks_T", [np.ascontiguousarray(B.T) for B in blocks])

    def joint_poses(self, Q: np.ndarray, upto: int) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """World rotations (N, 3, 3) and origins (N, 3) of joints ``0..upto``
        at the rows of ``Q`` (N, n)."""
        Rs, ts = self.joint_poses_rows_last(Q, upto)
        return [R.transpose(2, 0, 1) for R in Rs], [t.T for t in ts]

    def joint_poses_rows_last(self, Q: np.ndarray,
                              upto: int) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """:meth:`joint_poses` with the rows last (every elementwise step then
        runs over contiguous N-vectors): the form the cloud's bounds place
        their bodies and cover spheres with.

        Args:
            Q: configurations (N, n), one per row.
            upto: the last joint whose pose is wanted.

        Returns:
            Per joint ``0..upto``: world rotations (3, 3, N) and origins (3, N).
        """
        N = Q.shape[0]
        R = np.repeat(self.root_R[:, :, None], N, axis=2)
        t = np.repeat(self.root_t[:, None], N, axis=1)
        BT = self._blocks_T
        Rs, ts = [], []
        for k in range(upto + 1):
            X = np.matmul(BT[k], R)  # (3, 10, N): row r of R·B_k
            t = t + X[:, 9]
            th = Q[:, k]
            if self.prismatic[k]:
                R = X[:, 0:3] + X[:, 6:9]
                t = t + th * np.einsum("rcn,c->rn", R, self.axis[k])
            else:
                R = X[:, 0:3] * np.cos(th)
                R += X[:, 3:6] * np.sin(th)
                R += X[:, 6:9]
            Rs.append(R)
            ts.append(t)
        return Rs, ts

    def body_motion(self, Q: np.ndarray, q_center: np.ndarray, bodies) -> list["BodyMotion"]:
        """How each body (its bounding sphere's centre and its orientation)
        moves from ``q_center`` to each row of ``Q``."""
        upto = max(b.joint for b in bodies)
        Rs, ts = self.joint_poses_rows_last(np.vstack([q_center[None, :], Q]), upto)
        out = []
        for b in bodies:
            R, t = Rs[b.joint], ts[b.joint]
            c = t + np.einsum("rcn,c->rn", R, b.local_center)
            out.append(BodyMotion(c[:, 1:] - c[:, :1], R[:, :, 0], R[:, :, 1:], b.radius))
        return out


@dataclass(frozen=True)
class BodyMotion:
    """One body's motion from the centre configuration to N others: centre
    shift ``dc`` (3, N), rotations ``R0`` (3, 3) and ``R`` (3, 3, N), and
    the radius ``rho`` of its bounding sphere."""

    dc: np.ndarray
    R0: np.ndarray
    R: np.ndarray
    rho: float

    def displacement(self) -> np.ndarray:
        """(N,) how far any point of the body moves, bounded through its
        bounding sphere (centre ``c``, radius ``ρ``)::

            ‖Δp‖ ≤ ‖c_i − c_0‖ + ‖R_i − R_0‖₂ ρ,   ‖R_i − R_0‖₂ = √(3 − tr(R_0ᵀ R_i))

        (``2 sin(θ/2)`` for the relative rotation angle ``θ``). A signed
        distance is 1-Lipschitz in the largest point displacement of either
        set, so ``d_p(q_i) ≥ d_p(q_c) − δ_a − δ_b`` exactly."""
        tr = np.einsum("rc,rcn->n", self.R0, self.R)
        # Rounding in the products is ~1e-15 m; 1e-9 keeps the bound certain.
        return np.sqrt(np.einsum("rn,rn->n", self.dc, self.dc)) + \
            np.sqrt(np.maximum(3.0 - tr, 0.0)) * self.rho + 1e-9

    def support_shift(self, U: np.ndarray) -> np.ndarray:
        """(len(U), N): the least change of ``min_{p ∈ body} u·p`` over the
        motion, for unit directions ``u`` (rows of ``U``)::

            min_p u·p' ≥ min_p u·p + u·Δc − ρ ‖(R_i − R_0)ᵀ u‖

        (``p' − c_i = R_i R_0ᵀ (p − c_0)`` and ``‖p − c_0‖ ≤ ρ``). Negated
        ``U`` gives the largest change of ``max_p u·p`` with the sign flipped."""
        V = np.einsum("scn,ms->mcn", self.R, U)  # R_iᵀ u
        V -= (U @ self.R0)[:, :, None]  # − R_0ᵀ u
        rot = np.sqrt(np.einsum("mcn,mcn->mn", V, V))
        return U @ self.dc - self.rho * rot - 1e-9


def pair_columns(pairs: list, bodies: list) -> tuple[list[int], list[tuple]]:
    """The moving bodies (joint ≥ 0, sorted) of ``pairs`` (``Pair`` of
    :mod:`..distance.model`) and, per moving body, ``((+1, the columns where it is
    body a), (−1, the columns where it is a self pair's body b))``: which
    columns of the pair bounds each body's :class:`BodyMotion` shifts, and
    with which sign of the contact normal."""
    moving = sorted({b for p in pairs for b in ((p.body_a, p.body_b) if p.kind == "self"
                                                 else (p.body_a,)) if bodies[b].joint >= 0})
    a = np.array([p.body_a for p in pairs], dtype=int)
    b = np.array([p.body_b if p.kind == "self" else -1 for p in pairs], dtype=int)
    return moving, [((1.0, np.flatnonzero(a == m)), (-1.0, np.flatnonzero(b == m))) for m in moving]
