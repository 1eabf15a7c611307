"""A pinhole depth camera that ray-casts exact geometry: the scene's obstacles
and the arm's own collision bodies.

The camera frame is the optical frame of REP 103 (x right, y down, z
forward); its pose is given in the scene frame (``p_scene = R p_cam + t``,
what ``tf2_echo <scene_frame> <camera_optical_frame>`` prints). Pixel
``(u, v)`` looks along ``((u + ½ − cx) / f, (v + ½ − cy) / f, 1)`` with ``f =
(width / 2) / tan(fov / 2)`` (``fov`` horizontal, square pixels).

Every ray is tested against every target (a :class:`~.shapes.Shape` at a
placement) in numpy: first against the target's bounding sphere, then the
exact entry distance for the rays that hit it (:meth:`~.shapes.Shape.ray`),
the nearest hit winning (occlusion). The result is an organised cloud
(NaN where nothing was hit within ``max_range``, or a dropout) and, per
pixel, the index of the target hit: the ground truth the self-filter is
measured on. Gaussian noise of ``noise_std`` is added along each ray.

Shapes are exact for the primitives (the Gen3's cylinders); a mesh body or
obstacle is its convex hull, as everywhere else in the filter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from .arm import ArmBodies
from .shapes import Shape, shape_from_coal


@dataclass(frozen=True)
class Target:
    """One thing the camera can see: a shape at a placement (scene frame)."""

    name: str
    shape: Shape
    R: np.ndarray
    t: np.ndarray


@dataclass(frozen=True)
class Frame:
    """A rendered depth frame: ``xyz`` (H, W, 3) in the camera frame (NaN: no
    return), ``label`` (H, W) the index into the targets hit (−1: none or a
    dropout)."""

    xyz: np.ndarray
    label: np.ndarray


def look_at(eye: Sequence[float], target: Sequence[float],
            up: Sequence[float] = (0.0, 0.0, 1.0)) -> tuple[np.ndarray, np.ndarray]:
    """Rotation (3, 3) and origin (3,) of an optical frame at ``eye`` looking at
    ``target`` with image-up along ``up`` (columns: x right, y down, z forward).
    Looking along ``up`` (an overhead camera), image-up is the scene's +y
    instead (+x if that is the viewing direction too)."""
    e, tgt, upv = (np.asarray(v, dtype=float) for v in (eye, target, up))
    z = tgt - e
    if not np.linalg.norm(z) > 0:
        raise ValueError("look_at: eye and target coincide")
    z /= np.linalg.norm(z)
    for u in (upv, np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0])):
        y = -(u - (u @ z) * z)
        if np.linalg.norm(y) > 1e-6 * max(float(np.linalg.norm(u)), 1e-300):
            break
    else:
        raise ValueError("look_at: up must be a non-zero vector")
    y /= np.linalg.norm(y)
    return np.column_stack([np.cross(y, z), y, z]), e


@dataclass
class DepthCamera:
    """Pinhole depth camera (see the module docstring for the conventions)."""

    width: int = 160
    height: int = 120
    fov_deg: float = 70.0
    R: np.ndarray = field(default_factory=lambda: np.eye(3))
    t: np.ndarray = field(default_factory=lambda: np.zeros(3))
    max_range: float = 5.0
    noise_std: float = 0.0
    dropout: float = 0.0

    def __post_init__(self) -> None:
        if self.width < 1 or self.height < 1:
            raise ValueError(f"camera: width x height {self.width} x {self.height} must be >= 1")
        if not 0 < self.fov_deg < 180:
            raise ValueError(f"camera: fov_deg {self.fov_deg} must be in (0, 180)")
        if not (0 <= self.dropout < 1 and self.noise_std >= 0 and self.max_range > 0):
            raise ValueError("camera: need 0 <= dropout < 1, noise_std >= 0, max_range > 0")
        self.R = np.asarray(self.R, dtype=float).reshape(3, 3)
        self.t = np.asarray(self.t, dtype=float).reshape(3)
        self._dirs = self._ray_directions()

    def _ray_directions(self) -> np.ndarray:
        self._f = 0.5 * self.width / math.tan(math.radians(self.fov_deg) / 2)
        u = (np.arange(self.width) + 0.5 - 0.5 * self.width) / self._f
        v = (np.arange(self.height) + 0.5 - 0.5 * self.height) / self._f
        U, V = np.meshgrid(u, v)  # (H, W), row-major like the image
        D = np.stack([U, V, np.ones_like(U)], axis=-1).reshape(-1, 3)
        return D / np.linalg.norm(D, axis=1, keepdims=True)

    @property
    def directions(self) -> np.ndarray:
        """Unit ray directions (H·W, 3) in the camera frame, row-major."""
        return self._dirs

    def _pixels_seeing(self, c: np.ndarray, rad: float) -> np.ndarray | None:
        """Flat indices of the pixels whose rays can meet the sphere ``(c, rad)``
        (camera frame): the image rectangle of its bounding cube's corners
        (the cube contains the sphere, so its projection contains the
        sphere's). None: every pixel (the cube reaches behind the camera)."""
        if c[2] - rad <= 1e-6:
            return None
        corners = c + rad * np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1)
                                      for sz in (-1, 1)])
        x = corners[:, 0] / corners[:, 2] * self._f + 0.5 * self.width - 0.5
        y = corners[:, 1] / corners[:, 2] * self._f + 0.5 * self.height - 0.5
        u0, u1 = max(int(math.floor(x.min())), 0), min(int(math.ceil(x.max())), self.width - 1)
        v0, v1 = max(int(math.floor(y.min())), 0), min(int(math.ceil(y.max())), self.height - 1)
        if u0 > u1 or v0 > v1:
            return np.zeros(0, dtype=np.int64)
        return (np.arange(v0, v1 + 1)[:, None] * self.width + np.arange(u0, u1 + 1)).reshape(-1)

    def render(self, targets: Sequence[Target], rng: np.random.Generator | None = None) -> Frame:
        """Ray-cast ``targets`` (nearest hit per pixel), then noise and dropouts."""
        return self.finish(*self.cast(targets), rng)

    def cast(self, targets: Sequence[Target], depth: np.ndarray | None = None,
             label: np.ndarray | None = None, offset: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """Exact ray distances (H·W,) and target labels (H·W,) of ``targets``,
        numbered from ``offset``, over a previous ``depth`` / ``label`` (updated
        in place; a cast of the static targets, done once, is the base of every
        frame that adds the arm and the moving ones)."""
        D = self._dirs
        n = len(D)
        depth = np.full(n, np.inf) if depth is None else depth
        label = np.full(n, -1, dtype=np.int64) if label is None else label
        # the targets in the camera frame (x_cam = Rcᵀ (R_t x_local + t_t − t_c)),
        # nearest first: a ray already hit nearer than a target's bounding
        # sphere is not tested against it
        local = []
        for i, tg in enumerate(targets):
            tl = self.R.T @ (tg.t - self.t)
            rad = tg.shape.bounding_radius()
            if tl[2] + rad > 0:  # else behind the camera
                local.append((float(np.linalg.norm(tl)) - rad, i, tg, self.R.T @ tg.R, tl, rad))
        for near, i, tg, Rl, tl, rad in sorted(local, key=lambda e: e[:2]):
            pix = self._pixels_seeing(tl, rad)
            Dp = D if pix is None else D[pix]
            # ray-sphere about tl (|s d − tl|² = rad²), column by column
            b = Dp[:, 0] * tl[0] + Dp[:, 1] * tl[1] + Dp[:, 2] * tl[2]
            disc = b * b - (tl @ tl - rad * rad)
            open_ = depth if pix is None else depth[pix]
            keep = np.flatnonzero((disc >= 0) & (b + np.sqrt(np.maximum(disc, 0)) > 0)
                                  & (open_ > near))
            if keep.size == 0:
                continue
            cand = keep if pix is None else pix[keep]
            # rays in the target's local frame: o = −Rlᵀ tl (one origin), d = Rlᵀ D
            O = -(Rl.T @ tl)[None, :]
            Dl = np.column_stack([Dp[keep, 0] * Rl[0, j] + Dp[keep, 1] * Rl[1, j]
                                  + Dp[keep, 2] * Rl[2, j] for j in range(3)])
            s = tg.shape.ray(O, Dl)
            closer = s < depth[cand]
            depth[cand[closer]] = s[closer]
            label[cand[closer]] = i + offset
        return depth, label

    def finish(self, depth: np.ndarray, label: np.ndarray,
               rng: np.random.Generator | None = None) -> Frame:
        """The frame of a :meth:`cast`: range limit, noise along the rays, dropouts."""
        D = self._dirs
        n = len(D)
        hit = depth <= self.max_range
        label = label.copy()
        rng = rng if rng is not None else np.random.default_rng(0)
        if self.noise_std > 0:
            depth = depth + rng.normal(0.0, self.noise_std, n)
        if self.dropout > 0:
            hit &= rng.random(n) >= self.dropout
        label[~hit] = -1
        xyz = np.full((n, 3), np.nan)
        xyz[hit] = D[hit] * depth[hit, None]
        return Frame(xyz.reshape(self.height, self.width, 3), label.reshape(self.height, self.width))


def arm_targets(bodies: ArmBodies, q: np.ndarray) -> list[Target]:
    """The arm's collision bodies at ``q`` as camera targets (names ``arm/<body>``)."""
    R, t = bodies.placements(q)
    return [Target(f"arm/{name}", s, R[b], t[b])
            for b, (name, s) in enumerate(zip(bodies.names, bodies.shapes))]


def scene_targets(scene, time: float = 0.0) -> list[Target]:
    """A :class:`~cbf_filter.core.obstacles.scene.Scene`'s obstacles at ``time`` (moving
    ones placed by their motion) as camera targets."""
    out = []
    for ob, pose in zip(scene.obstacles, scene.poses_at(time)):
        shape = shape_from_coal(ob.geometry(), f"obstacle '{ob.name}'")
        out.append(Target(ob.name, shape, pose.rotation(), pose.position.copy()))
    return out
