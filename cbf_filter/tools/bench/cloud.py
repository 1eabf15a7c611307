"""``bench --obstacles cloud``: the filter sees the scene only through a
simulated depth camera.

Per trial a :class:`CloudFeed` renders the trial's scene (its exact
geometry, moving obstacles where they are at the frame's time) **and the
arm** at the true state with the pinhole ray caster of
:mod:`cbf_filter.core.obstacles.cloud.camera`, at ``rate_hz`` of the bench's simulated
clock, with noise and dropouts. Each frame goes the way a real cloud goes:
packed into a PointCloud2 buffer, then :meth:`CloudMonitor.on_cloud` (parse,
crops, voxels, noise filter, self-filter at the joint state of its stamp,
KD-tree build), delivered to the filter ``latency`` after its stamp
(default one camera period: the age the margin sees is then one to two
periods). The filter's scene has no primitive obstacles; the ground truth
of collisions stays the exact geometry (:class:`.runner.TrueClearance`).
Until the first cloud arrives the tick sends zero (the node's ``waiting``).

Camera poses (:data:`CAMERAS`, per scene; ``look_at(eye, target)``, an
optical frame in base_link), chosen so that the face of the obstacle the
arm approaches is seen past the arm (the arm's own shadow on it is the
blind spot of a single camera) and the arm is in the picture (its
self-filter is exercised every frame): ``box_in_path`` from the front right
(the box's face towards the arriving wrist at ~45°), ``person_crossing``
from the right side, above the arm.
"""

from __future__ import annotations

import functools
import math
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from cbf_filter.core.obstacles.cloud.camera import DepthCamera, arm_targets, look_at, scene_targets
from cbf_filter.core.distance.cloud_monitor import CloudMonitor, CloudSettings, CloudSnapshot
from cbf_filter.core.distance.cloud_pairs import arm_bodies_for
from cbf_filter.core.obstacles.cloud.pointcloud import XYZ_FIELDS, pack_xyz, parse_xyz
from cbf_filter.core.obstacles.cloud.preprocess import CloudConfig
from cbf_filter.core.robot.model import Robot
from cbf_filter.core.obstacles.scene import Scene

#: (eye, target) of the camera per scene, base_link (m).
CAMERAS = {
    "box_in_path": ((1.3, 0.8, 0.8), (0.6, 0.0, 0.2)),
    "person_crossing": ((0.3, -1.5, 1.0), (0.6, 0.0, 0.45)),
}
#: Any other scene: the side view of the cloud benchmark (docs/perception.md).
DEFAULT_CAMERA = ((0.4, -1.4, 0.8), (0.35, 0.0, 0.35))


@dataclass(frozen=True)
class CloudOptions:
    """The simulated camera and the cloud settings of a cloud bench run.

    ``max_obstacle_speed`` None: the scene's fastest obstacle (the bench knows
    the truth; a deployment sets it, e.g. 1.6 m/s where people walk).
    ``latency`` None: one camera period."""

    width: int = 320
    height: int = 240
    fov_deg: float = 70.0
    rate_hz: float = 30.0
    latency: float | None = None
    noise_std: float = 0.002
    dropout: float = 0.01
    voxel: float = 0.02
    padding: float = 0.05
    shadow_depth: float = 0.4  # unseen space behind what is seen, counted as occupied (m)
    max_obstacle_speed: float | None = None
    camera: tuple | None = None  # (eye, target) instead of CAMERAS

    def validate(self) -> "CloudOptions":
        if not (self.rate_hz > 0 and math.isfinite(self.rate_hz)):
            raise ValueError(f"--camera-rate {self.rate_hz}: must be a positive number")
        if self.latency is not None and not self.latency >= 0:
            raise ValueError(f"--cloud-latency {self.latency}: must be >= 0")
        if self.max_obstacle_speed is not None and not self.max_obstacle_speed >= 0:
            raise ValueError(f"--max-obstacle-speed {self.max_obstacle_speed}: must be >= 0")
        return self

    def speed_for(self, scene: Scene) -> float:
        if self.max_obstacle_speed is not None:
            return float(self.max_obstacle_speed)
        return max((o.max_speed() for o in scene.obstacles), default=0.0)

    def pose_for(self, scene: Scene) -> tuple:
        return self.camera or CAMERAS.get(scene.name, DEFAULT_CAMERA)

    def to_json(self, scene: Scene) -> dict:
        eye, target = self.pose_for(scene)
        return {"width": self.width, "height": self.height, "fov_deg": self.fov_deg,
                "rate_hz": self.rate_hz, "latency_s": self.period_latency(),
                "noise_std_m": self.noise_std, "dropout": self.dropout, "voxel_m": self.voxel,
                "padding_m": self.padding, "shadow_depth_m": self.shadow_depth,
                "max_obstacle_speed": self.speed_for(scene),
                "camera_eye": list(eye), "camera_target": list(target)}

    def period_latency(self) -> float:
        return 1.0 / self.rate_hz if self.latency is None else float(self.latency)


@dataclass
class CloudStats:
    """Per trial: frames rendered, clouds accepted / refused (with reasons),
    wall times (ms) of rendering and of the whole on_cloud (parse to KD-tree),
    voxels kept and arm voxels removed."""

    frames: int = 0
    accepted: int = 0
    refused: list = field(default_factory=list)
    render_ms: list = field(default_factory=list)
    preprocess_ms: list = field(default_factory=list)
    voxels: list = field(default_factory=list)
    arm_voxels: list = field(default_factory=list)


class CloudFeed:
    """The camera and the cloud side of one trial (module docstring)."""

    def __init__(self, robot: Robot, scene: Scene, opts: CloudOptions, seed: int) -> None:
        self.opts = opts.validate()
        self.bodies = arm_bodies_for(robot)
        eye, target = opts.pose_for(scene)
        R, t = look_at(eye, target)
        self.camera = DepthCamera(opts.width, opts.height, opts.fov_deg, R, t, 5.0,
                                  opts.noise_std, opts.dropout)
        self.scene = scene
        self.speed = opts.speed_for(scene)
        self._moving = [i for i, o in enumerate(scene.obstacles) if o.is_moving]
        static = [tg for i, tg in enumerate(scene_targets(scene, 0.0)) if i not in self._moving]
        self._base = self.camera.cast(static)
        self.monitor = CloudMonitor(self.bodies, CloudSettings(
            R=R, t=t, frame_id="camera", config=CloudConfig(voxel=opts.voxel, shadow_depth=opts.shadow_depth),
            padding=opts.padding, cloud_timeout=0.0, max_obstacle_speed=self.speed,
            max_update_rate=0.0, joint_tolerance=1e-6))
        self.rng = np.random.default_rng([int(seed), 20])
        self.latency = opts.period_latency()
        self._pending: deque = deque()
        self._next = 0.0
        self._frame_index = 0
        self.stats = CloudStats()

    def update(self, t: float, q: np.ndarray) -> CloudSnapshot | None:
        """Joint state at ``t``; a frame when one is due; the newest cloud whose
        delivery time has come (None: no new one this tick)."""
        self.monitor.add_joint_state(t, q)
        if t >= self._next - 1e-12:
            self._render(t, q)
            self._frame_index += 1
            self._next = self._frame_index / self.opts.rate_hz
        new = None
        while self._pending and self._pending[0][0] + self.latency <= t + 1e-12:
            stamp, msg = self._pending.popleft()
            c0 = time.perf_counter()
            reason = self.monitor.on_cloud(stamp, "camera", functools.partial(parse_xyz, **msg))
            if reason is None:
                self.stats.preprocess_ms.append((time.perf_counter() - c0) * 1e3)
                new = self.monitor.snapshot
                self.stats.accepted += 1
                self.stats.voxels.append(new.voxels)
                self.stats.arm_voxels.append(new.arm_voxels)
            else:
                self.stats.refused.append(f"{stamp:.3f} s: {reason}")
        return new

    def _render(self, t: float, q: np.ndarray) -> None:
        c0 = time.perf_counter()
        depth, label = (a.copy() for a in self._base)
        moving = [tg for i, tg in enumerate(scene_targets(self.scene, t)) if i in self._moving]
        self.camera.cast(arm_targets(self.bodies, q) + moving, depth, label, offset=1000)
        frame = self.camera.finish(depth, label, self.rng)
        data, ps, rs = pack_xyz(frame.xyz)
        self.stats.render_ms.append((time.perf_counter() - c0) * 1e3)
        self.stats.frames += 1
        msg = dict(fields=XYZ_FIELDS, point_step=ps, row_step=rs, width=self.opts.width,
                   height=self.opts.height, is_bigendian=False, data=data)
        self._pending.append((t, msg))


def stats_json(stats: list[CloudStats]) -> dict:
    """Medians and p99s over the trials' clouds."""
    def st(xs):
        a = np.asarray(xs, float)
        return {"median": float(np.median(a)), "p99": float(np.percentile(a, 99)),
                "max": float(a.max())} if a.size else {"median": math.nan, "p99": math.nan,
                                                       "max": math.nan}
    cat = lambda name: [x for s in stats for x in getattr(s, name)]  # noqa: E731
    return {"frames": sum(s.frames for s in stats), "accepted": sum(s.accepted for s in stats),
            "refused": sum(len(s.refused) for s in stats),
            "first_refusals": [r for s in stats for r in s.refused][:5],
            "render_ms": st(cat("render_ms")), "preprocess_ms": st(cat("preprocess_ms")),
            "voxels": st(cat("voxels")), "arm_voxels": st(cat("arm_voxels"))}
