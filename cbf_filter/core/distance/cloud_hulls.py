"""Convex hulls of the cloud's clusters: the cloud's bound at the samples.

Built once per cloud (:func:`cluster_hulls`, in the clearance's build, off
the tick): the kept cells are split into clusters (26-connected components
of the voxel grid; when there are more than ``max_clusters``, cells are
grouped by coarser tiles instead), and each cluster ``C_k`` gets the convex
hull ``H_k ⊇ C_k`` of its voxel centres as a coal ``ConvexBase``. Since
``C_k ⊂ H_k``, ``d(B, H_k) ≤ d(B, C_k)``, so for every body ``B``

    min_k d(B, H_k) − h ≤ d(B, C) − h ≤ d(B, points)

(``h`` half a voxel diagonal, :mod:`.cloud_clearance`): the hull distance less
``h`` is a certain lower bound of the distance to the measured points, as
the sphere cover's is. A cluster whose centres are flat or on a line (no
3-D hull) is thickened by a cube of half-side ``eps`` around each centre
first: a larger set, so still a lower bound.

Per tick (:class:`HullBounds`): at the tick's centre ``q_c`` one coal call
per body and hull gives ``d_bk(q_c)`` and the contact normal ``u_bk`` (from
the hull to the body). Hull and body are convex, so at a sample ``q_i``
(the primitives' directional bound, :meth:`DistanceModel._pair_bounds`)

    d_bk(q_i) ≥ d_bk(q_c) + s_b,i(u_bk) − slack

with ``s`` the body's :meth:`~cbf_filter.core.robot.kinematics.BodyMotion.support_shift`;
in contact (no reliable normal) the isotropic ``d_bk(q_c) − δ_b,i``. A
sample whose bound is at or above what the caller needs costs no coal call;
the others get ``d_bk(q_i)`` from coal, in increasing bound, stopping once
the next bound cannot lower the minimum.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..obstacles.cloud.preprocess import VoxelCloud


@dataclass(frozen=True)
class ClusterHulls:
    """The hulls ``H_k`` (coal ``ConvexBase``, scene frame) of one cloud, the
    number of cells each holds, and a sphere about each (K, 4): centre, radius."""

    hulls: tuple
    cells: np.ndarray
    spheres: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))

    def __len__(self) -> int:
        return len(self.hulls)


def cluster_labels(cloud: VoxelCloud, max_clusters: int = 16, pool: int = 2) -> np.ndarray:
    """Cluster index (M,) of each kept cell, ``0 … K−1`` with ``K ≤ max_clusters``:
    the 26-connected components of the occupied cells on a grid ``pool``
    times coarser (cells at most ``2·pool − 1`` cells apart join: fewer,
    larger clusters, and an eighth of the labelling work for ``pool = 2``),
    or (more of them) the cells grouped by cubic tiles of ``2, 4, 8 …`` cells
    until few enough."""
    from scipy import ndimage

    ny, nz = cloud.grid.dims[1], cloud.grid.dims[2]
    k = cloud.keys
    ijk = np.column_stack([k // (ny * nz), (k // nz) % ny, k % nz])
    lo = ijk.min(axis=0)
    local = ijk - lo
    coarse = local // pool
    occ = np.zeros(tuple(coarse.max(axis=0) + 1), dtype=bool)
    occ[tuple(coarse.T)] = True
    lab, n = ndimage.label(occ, structure=np.ones((3, 3, 3), dtype=bool))
    labels = lab[tuple(coarse.T)] - 1
    tile = 2
    while n > max_clusters:
        _, labels = np.unique(local // tile, axis=0, return_inverse=True)
        labels = labels.reshape(-1)
        n = int(labels.max()) + 1
        tile *= 2
    return labels


def _hull_vertices(P: np.ndarray, eps: float) -> np.ndarray:
    """Vertices of a 3-D polytope containing the points ``P`` (K, 3): their
    hull's vertices, or (flat, collinear or fewer than four points) the
    corners of a cube of half-side ``eps`` about each point."""
    from scipy.spatial import ConvexHull, QhullError

    if len(P) >= 4:
        try:
            return P[ConvexHull(P).vertices]
        except QhullError:
            pass
    corners = np.array([[x, y, z] for x in (-eps, eps) for y in (-eps, eps) for z in (-eps, eps)])
    V = (P[:, None, :] + corners[None, :, :]).reshape(-1, 3)
    if len(V) > 64:  # many flat points: reduce them to their (now 3-D) hull first
        V = V[ConvexHull(V).vertices]
    return V


def cluster_hulls(cloud: VoxelCloud, max_clusters: int = 16) -> ClusterHulls:
    """The clusters' hulls of ``cloud`` (see the module docstring); none for an
    empty cloud."""
    import coal

    if len(cloud.centres) == 0:
        return ClusterHulls((), np.zeros(0, dtype=int))
    labels = cluster_labels(cloud, max_clusters)
    eps = 0.05 * cloud.grid.voxel
    hulls, cells, spheres = [], [], []
    nz = cloud.grid.dims[2]
    order = np.lexsort((cloud.keys, labels))  # by cluster, then by key (column, then z)
    starts = np.flatnonzero(np.r_[True, np.diff(labels[order]) != 0])
    for idx in np.split(order, starts[1:]):
        # Only each (x, y) column's lowest and highest cell can be a hull
        # vertex (the cells between lie on the segment joining them).
        col = cloud.keys[idx] // nz
        ends = np.r_[True, col[1:] != col[:-1]] | np.r_[col[1:] != col[:-1], True]
        V = _hull_vertices(np.asarray(cloud.centres[idx[ends]], dtype=float), eps)
        c = 0.5 * (V.min(axis=0) + V.max(axis=0))
        spheres.append([*c, float(np.linalg.norm(V - c, axis=1).max())])
        pts = coal.StdVec_Vec3s()
        for v in V:
            pts.append(v)
        hulls.append(coal.ConvexBase.convexHull(pts, False, "Qt"))
        cells.append(len(idx))
    return ClusterHulls(tuple(hulls), np.array(cells), np.array(spheres).reshape(-1, 4))


class HullBodies:
    """What :class:`HullBounds` needs of the moving bodies, none of it from the
    cloud: built once per robot and body set and shared by every cloud's
    bounds (a new cloud then costs no pinocchio data, coal request or body
    table: ``set_cloud`` runs in the tick, once per camera frame).

    Args:
        robot: the filter's robot (its coal geometries).
        chain: its :class:`~cbf_filter.core.robot.kinematics.ChainKinematics`.
        body: robot body index of each cloud pair (B,).
    """

    def __init__(self, robot, chain, body: np.ndarray) -> None:
        import coal

        self.robot, self.chain = robot, chain
        self.key = tuple(int(b) for b in body)
        self.bodies = [robot.bodies[b] for b in self.key]
        gos = [robot.geom_model.geometryObjects[b.geom_index] for b in self.bodies]
        self.geom = [go.geometry for go in gos]
        # each body's frame in its joint's frame
        self.place = [(np.array(go.placement.rotation), np.array(go.placement.translation))
                      for go in gos]
        self.upto = max(b.joint for b in self.bodies)
        self.req, self.ident = coal.DistanceRequest(), coal.Transform3s()
        self.req.gjk_initial_guess = coal.GJKInitialGuess.DefaultGuess
        # Scratch, used and read back within one call, never kept across calls:
        # pinocchio's data, and one coal transform and result set per coal call
        # (creating them costs as much as the call: same inputs, same results).
        self.data = robot.model.createData()
        self.tf, self.res = coal.Transform3s(), coal.DistanceResult()
        self.fresh = (self.res.cached_gjk_guess.copy(), self.res.cached_support_func_guess.copy())
        self.jids = [robot.joint_ids[b.joint] for b in self.bodies]  # pinocchio joints
        self.lc = np.array([b.local_center for b in self.bodies])  # (B, 3) joint frame
        self.r = np.array([b.radius for b in self.bodies])

    def fits(self, robot, chain, body: np.ndarray) -> bool:
        """Whether these are ``robot``'s bodies ``body`` on ``chain``."""
        return (self.robot is robot and self.chain is chain
                and self.key == tuple(int(b) for b in body))


class HullBounds:
    """The hull distances of the moving bodies at one tick (module docstring).

    Args:
        robot: the filter's robot (its coal geometries).
        chain: its :class:`~cbf_filter.core.robot.kinematics.ChainKinematics`.
        body: robot body index of each cloud pair (B,).
        hulls: the cloud's :class:`ClusterHulls`.
        half_diagonal: ``h`` (m), subtracted from every hull distance.
        frames: the bodies' :class:`HullBodies` (shared across clouds; built
            here when None or not these bodies').
    """

    #: Below this centre distance (m) a pair's normal is not trusted (isotropic bound).
    separation_min = 1e-4
    #: Kept below the directional bound (m): coal's normals are converged to ~1e-6.
    normal_slack = 1e-6

    def __init__(self, robot, chain, body: np.ndarray, hulls: ClusterHulls,
                 half_diagonal: float, frames: "HullBodies | None" = None) -> None:
        f = frames if frames is not None and frames.fits(robot, chain, body) else \
            HullBodies(robot, chain, body)
        self._chain, self._bodies, self._geom, self._place = f.chain, f.bodies, f.geom, f.place
        self._upto, self._req, self._ident = f.upto, f.req, f.ident
        self._robot, self._data, self._jids, self._lc, self._r = f.robot, f.data, f.jids, f.lc, f.r
        self._tf, self._res, self._fresh = f.tf, f.res, f.fresh
        self.hulls = hulls
        self.h = float(half_diagonal)
        self._centre: tuple[bytes, np.ndarray, np.ndarray, np.ndarray] | None = None
        self._at: tuple[bytes, list, np.ndarray] | None = None
        # coal's results at the last configuration values() saw, {(j, k): (d, normal)}:
        # the tick's centre() asks for the same calls (same inputs, same results).
        self._seen: tuple[bytes, dict] | None = None

    def _poses(self, Q: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """Per cloud body, the joint's rotations (3, 3, N) and origins (3, N) at the rows of ``Q``."""
        Rs, ts = self._chain.joint_poses_rows_last(Q, self._upto)
        return [(Rs[b.joint], ts[b.joint]) for b in self._bodies]

    def placement(self, j: int, R: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World rotation and origin of body ``j`` from its joint's pose ``R``, ``t``."""
        Rl, tl = self._place[j]
        return R @ Rl, R @ tl + t

    def pose_gaps(self, q: np.ndarray) -> tuple[list, np.ndarray]:
        """Every body's joint pose (R (3, 3), t (3,)) at one configuration
        (pinocchio's forward kinematics: for one row cheaper than the batched
        chain) and the (B, K) bounding-sphere gaps (:meth:`gaps`); cached for
        the last ``q``."""
        import pinocchio as pin

        q = np.asarray(q, dtype=float)
        key = q.tobytes()
        if self._at is None or self._at[0] != key:
            r = self._robot
            pin.forwardKinematics(r.model, self._data, r.to_pin(q))
            oMi = self._data.oMi
            # (pinocchio's own copies: a rotation in Eigen's column-major
            # order, which numpy's product with a vector rounds differently
            # from a row-major copy of the same numbers)
            poses = [(np.array(M.rotation), np.array(M.translation))
                     for M in (oMi[i] for i in self._jids)]
            self._at = (key, poses, self._gaps(np.array([p[0] for p in poses]),
                                               np.array([p[1] for p in poses])))
        return self._at[1], self._at[2]

    def body_at(self, q: np.ndarray) -> Callable[[int], tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """``pose(j) → (R, t, gap)``: body ``j``'s joint pose and its (K,)
        bounding-sphere gaps at one configuration, computed when asked for
        (the step check's query usually needs one body, not all of them:
        pinocchio's forward kinematics once, then only that joint's copies).
        The same poses as :meth:`pose_gaps` (its cache when it has ``q``), and
        its gaps to rounding (one body's centre is placed by a matrix product).
        Use it before the next call on these bounds: it reads the shared
        pinocchio data."""
        import pinocchio as pin

        q = np.asarray(q, dtype=float)
        if self._at is not None and self._at[0] == q.tobytes():
            poses, G = self._at[1], self._at[2]
            return lambda j: (*poses[j], G[j])
        r = self._robot
        pin.forwardKinematics(r.model, self._data, r.to_pin(q))
        oMi, jids, lc, r = self._data.oMi, self._jids, self._lc, self._r

        def pose(j: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            M = oMi[jids[j]]
            R, t = np.array(M.rotation), np.array(M.translation)
            return R, t, self._sphere_gaps(R @ lc[j] + t, r[j])
        return pose

    def _distance(self, j: int, R: np.ndarray, t: np.ndarray, k: int, normal: bool = False):
        """coal distance of body ``j`` (joint pose ``R``, ``t``) to hull ``k``
        (and the unit normal from the hull to the body)."""
        import coal

        Rw, tw = self.placement(j, R, t)
        tf, res = self._tf, self._res
        tf.setRotation(Rw)
        tf.setTranslation(tw)
        # A fresh result's state: coal keeps the smaller of a result's distance
        # and the new one, and starts the hull's support search from the
        # result's cached guess (ties among coplanar cells: another vertex).
        res.clear()
        res.cached_gjk_guess, res.cached_support_func_guess = self._fresh
        coal.distance(self._geom[j], tf, self.hulls.hulls[k], self._ident, self._req, res)
        return (res.min_distance, -np.asarray(res.normal)) if normal else res.min_distance

    #: (m) a (body, hull) pair whose bounding spheres are this far apart gets
    #: the spheres' gap as its value at one configuration (a lower bound), no coal call.
    far = 0.5

    def gaps(self, q: np.ndarray) -> np.ndarray:
        """(B, K) ``|c_b − c_k| − r_b − r_k``: the bounding spheres' gap of every
        (body, hull) pair at ``q`` (a lower bound of their distance)."""
        return self.pose_gaps(q)[1]

    def _gaps(self, R: np.ndarray, t: np.ndarray) -> np.ndarray:
        """:meth:`gaps` from the joint rotations (B, 3, 3) and origins (B, 3)."""
        return self._sphere_gaps(np.einsum("brc,bc->br", R, self._lc) + t, self._r)

    def _sphere_gaps(self, c: np.ndarray, r) -> np.ndarray:
        """(..., K) ``|c − c_k| − r − r_k`` of bounding spheres centred at ``c``
        (..., 3) with radii ``r`` (...) against every hull's sphere."""
        sph = self.hulls.spheres
        return np.linalg.norm(c[..., None, :] - sph[:, :3], axis=-1) - \
            np.asarray(r)[..., None] - sph[:, 3]

    def body_min(self, j: int, R: np.ndarray, t: np.ndarray, gap: np.ndarray,
                 lim: float, seen: dict | None = None) -> float:
        """``min_k d_jk`` (coal units, no ``h``) of body ``j`` at one pose, exact
        below ``lim``: hulls in increasing sphere gap ``gap`` (K,), coal until
        the next gap is at or above ``min(best, lim)`` (then at least that).
        ``seen``: gets coal's ``(d, normal)`` of every pair called, by ``(j, k)``."""
        best = math.inf
        for k in np.argsort(gap).tolist():
            if gap[k] >= min(best, lim):
                return min(best, float(gap[k]))
            if seen is None:
                best = min(best, self._distance(j, R, t, k))
                continue
            seen[j, k] = d_n = self._distance(j, R, t, k, normal=True)
            best = min(best, d_n[0])
        return best

    def values(self, q: np.ndarray) -> np.ndarray:
        """(B,) ``min_k d_bk(q) − h`` of every cloud body at one configuration,
        exact below :attr:`far` (``inf`` without hulls). coal's results are
        kept for :meth:`centre` at the same ``q`` (the tick asks for both)."""
        out = np.full(len(self._bodies), np.inf)
        if len(self.hulls) == 0:
            return out
        poses, G = self.pose_gaps(q)
        seen: dict = {}
        for j, (R, t) in enumerate(poses):
            out[j] = self.body_min(j, R, t, G[j], self.far, seen) - self.h
        self._seen = (np.asarray(q, dtype=float).tobytes(), seen)
        return out

    def witness(self, q: np.ndarray, j: int) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
        """``(d − h, p_body, p_hull, normal)`` of body ``j``'s nearest hull at ``q``
        (coal's nearest points; the unit normal from the body to the hull)."""
        import coal

        poses, G = self.pose_gaps(q)
        R, t = poses[j]
        Rw, tw = self.placement(j, R, t)
        gap = G[j]
        best = None
        for k in np.argsort(gap).tolist():
            if best is not None and gap[k] >= best.min_distance:
                break  # no farther hull can be nearer
            res = coal.DistanceResult()
            coal.distance(self._geom[j], coal.Transform3s(Rw, tw), self.hulls.hulls[k],
                          self._ident, self._req, res)
            if best is None or res.min_distance < best.min_distance:
                best = res
        assert best is not None, "hull witness without hulls"
        return (best.min_distance - self.h, np.array(best.getNearestPoint1()),
                np.array(best.getNearestPoint2()), np.array(best.normal))

    def batch(self, Q: np.ndarray, js: np.ndarray) -> np.ndarray:
        """(N, len(js)) ``min_k d_jk(q_i) − h`` at every row of ``Q`` (reference form)."""
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        out = np.full((len(Q), len(js)), np.inf)
        poses = self._poses(Q)
        for col, j in enumerate(np.asarray(js).tolist()):
            R, t = poses[j]
            for i in range(len(Q)):
                for k in range(len(self.hulls)):
                    out[i, col] = min(out[i, col],
                                      self._distance(j, R[:, :, i], t[:, i], k) - self.h)
        return out

    def centre(self, q_c: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``d_bk(q_c)`` (B, K), the normals ``u_bk`` (B, K, 3) from hull to body,
        and which pairs are separated (B, K) (trusted normal). Cached per ``q_c``."""
        key = np.asarray(q_c, dtype=float).tobytes()
        if self._centre is not None and self._centre[0] == key:
            return self._centre[1:]
        B, K = len(self._bodies), len(self.hulls)
        U = np.zeros((B, K, 3))
        poses, G = self.pose_gaps(q_c)
        D = G.copy()  # far pairs keep the spheres' gap (isotropic bound)
        near = D < self.far
        seen = self._seen[1] if self._seen is not None and self._seen[0] == key else {}
        for j, (R, t) in enumerate(poses):
            for k in np.flatnonzero(near[j]).tolist():
                got = seen.get((j, k))
                D[j, k], U[j, k] = got if got is not None else \
                    self._distance(j, R, t, k, normal=True)
        sep = near & (D > self.separation_min)
        self._centre = (key, D, U, sep)
        return D, U, sep

    def _bounds(self, cols: np.ndarray, poses: list, D: np.ndarray, U: np.ndarray,
                sep: np.ndarray) -> np.ndarray:
        """(N, len(cols), K) lower bounds of the hull distances of the bodies
        ``cols`` at the rows of the poses (joint poses, the centre in column 0).

        :class:`~cbf_filter.core.robot.kinematics.BodyMotion`'s two bounds, for all
        bodies at once: with ``Δc`` the shift of the body's bounding-sphere
        centre and ``ρ`` its radius, separated pairs get
        ``d + u·Δc − ρ ‖(R_i − R_0)ᵀ u‖ − slack`` (``support_shift``), the
        others ``d − ‖Δc‖ − ρ ‖R_i − R_0‖₂`` (``displacement``)."""
        bodies = [self._bodies[j] for j in cols.tolist()]
        R = np.stack([poses[j][0] for j in cols.tolist()])  # (b, 3, 3, N+1)
        t = np.stack([poses[j][1] for j in cols.tolist()])  # (b, 3, N+1)
        rho = np.array([b.radius for b in bodies])
        c = t + np.einsum("brcn,bc->brn", R, np.array([b.local_center for b in bodies]))
        dc, R0, Ri = c[:, :, 1:] - c[:, :, :1], R[..., 0], R[..., 1:]
        Ub = U[cols]  # (b, K, 3)
        V = np.einsum("bscn,bks->bkcn", Ri, Ub) - np.einsum("bks,bsc->bkc", Ub, R0)[..., None]
        shift = np.einsum("bks,bsn->bkn", Ub, dc) - rho[:, None, None] * np.sqrt(
            np.einsum("bkcn,bkcn->bkn", V, V)) - 1e-9 - self.normal_slack
        tr = np.einsum("brc,brcn->bn", R0, Ri)
        disp = np.sqrt(np.einsum("brn,brn->bn", dc, dc)) + \
            np.sqrt(np.maximum(3.0 - tr, 0.0)) * rho[:, None] + 1e-9
        LB = D[cols][:, :, None] + np.where(sep[cols][:, :, None], shift, -disp[:, None, :])
        return LB.transpose(2, 0, 1)

    def tick(self, Q: np.ndarray, q_c: np.ndarray, js: np.ndarray) -> "HullTick":
        """The tick's samples ``Q`` (N, n) around ``q_c`` for the cloud pairs
        ``js``: the joint poses and every (sample, body, hull) directional
        bound, computed once (batched) for the rows the tick may evaluate."""
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        js = np.asarray(js, dtype=int)
        K = len(self.hulls)
        LB = np.full((len(Q), len(js), K), np.inf)
        poses: list = []
        if K and len(Q) and len(js):
            D, U, sep = self.centre(q_c)
            poses = self._poses(np.vstack([np.asarray(q_c, dtype=float)[None, :], Q]))
            LB = self._bounds(js, poses, D, U, sep)
        return HullTick(self, js, poses, LB)


class HullTick:
    """One tick's hull bounds (:meth:`HullBounds.tick`): ``LB`` (N, len(js), K)
    raw directional bounds (coal distances, ``h`` not subtracted)."""

    def __init__(self, owner: HullBounds, js: np.ndarray, poses: list, LB: np.ndarray) -> None:
        self.owner, self.js, self.poses, self.LB = owner, js, poses, LB

    def bounds(self) -> np.ndarray:
        """(N, len(js)) ``min_k`` bound ``− h`` per sample and cloud pair (inf: no hull)."""
        K = self.LB.shape[2]
        if K == 0:
            return np.full(self.LB.shape[:2], np.inf)
        return self.LB.min(axis=2) - self.owner.h

    def rows(self, idx: np.ndarray, need: np.ndarray, stop: np.ndarray) -> np.ndarray:
        """(n,) per tick row ``idx`` a lower bound of ``min_{j, k} d_jk(q_i) − h``
        over the needed pairs (``need`` (n, len(js))), exact where below
        ``stop`` (n,) (``h``-less raw distances): as the primitives' rows,
        the (body, hull) pairs in increasing directional bound, coal only
        while the next bound is below ``min(best, stop)``; a result ``≥ stop``
        is only known to be at least that. No pair needed: ``inf``."""
        o = self.owner
        n, K = len(idx), self.LB.shape[2]
        out = np.full(n, np.inf)
        if K == 0 or n == 0:
            return out
        LB = self.LB[idx]
        LB[~need] = np.inf
        flat = LB.reshape(n, -1)
        order = np.argsort(flat, axis=1).tolist()
        lim = (np.asarray(stop, dtype=float) + o.h).tolist()
        jl = self.js.tolist()
        for r, (i, row, lbs) in enumerate(zip(np.asarray(idx).tolist(), order, flat.tolist())):
            best = math.inf
            for e in row:
                lb = lbs[e]
                if lb >= best or lb >= lim[r]:
                    best = min(best, lb)  # the pairs left are at least this far
                    break
                j = jl[e // K]
                R, t = self.poses[j]
                best = min(best, o._distance(j, R[:, :, i + 1], t[:, i + 1], e % K))
            out[r] = best - o.h
        return out
